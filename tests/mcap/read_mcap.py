"""Reads a flight.mcap with the Python `mcap` package (pinned in
testkit/python-requirements.txt) and prints what it found as one JSON object,
for tests/mcap_log.rs to compare against flight.jsonl.

    read_mcap.py FILE indexed   the seeking reader: summary, channels with
                                their schemas, statistics, every message
                                (a finished file: fails without a summary)
    read_mcap.py FILE stream    the non-seeking stream reader, record by
                                record, stopping at the first error (a torn
                                file after a kill has no footer)

Message payloads are passed on as their JSON text, so that the Rust side
parses them with the same parser as flight.jsonl.
"""

import json
import sys

from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader


def channel_info(channel, schema):
    return {
        "topic": channel.topic,
        "message_encoding": channel.message_encoding,
        "schema_name": schema.name if schema else None,
        "schema_encoding": schema.encoding if schema else None,
        "schema": schema.data.decode() if schema else None,
    }


def message_info(channel, message):
    return {
        "topic": channel.topic,
        "sequence": message.sequence,
        "log_time": message.log_time,
        "publish_time": message.publish_time,
        "data": message.data.decode(),
    }


def indexed(f):
    reader = make_reader(f)
    summary = reader.get_summary()
    if summary is None:
        raise SystemExit("no summary: not a finished MCAP")
    stats = summary.statistics
    out = {
        "complete": True,
        "profile": reader.get_header().profile,
        "library": reader.get_header().library,
        "channels": [
            channel_info(c, summary.schemas.get(c.schema_id))
            for c in summary.channels.values()
        ],
        "message_count": stats.message_count if stats else None,
        "chunk_count": stats.chunk_count if stats else None,
        "metadata": {m.name: dict(m.metadata) for m in reader.iter_metadata()},
        "messages": [],
    }
    for _schema, channel, message in reader.iter_messages(log_time_order=False):
        out["messages"].append(message_info(channel, message))
    return out


def stream(f):
    schemas, channels = {}, {}
    out = {"complete": False, "error": None, "channels": [], "messages": []}
    try:
        for r in StreamReader(f, skip_magic=False).records:
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                channels[r.id] = r
                out["channels"].append(channel_info(r, schemas.get(r.schema_id)))
            elif isinstance(r, Message):
                out["messages"].append(message_info(channels[r.channel_id], r))
            elif isinstance(r, Footer):
                out["complete"] = True
    except Exception as e:  # the torn end of a killed run's file
        out["error"] = f"{type(e).__name__}: {e}"
    return out


def main():
    path, mode = sys.argv[1], sys.argv[2]
    with open(path, "rb") as f:
        out = indexed(f) if mode == "indexed" else stream(f)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
