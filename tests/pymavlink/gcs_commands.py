"""A ground station written with pymavlink: listens for the daemon's
ground-station link, waits until it flies (irl_phase telemetry), sends the
documented command set to component 191 and prints one JSON line: the
COMMAND_ACK result of each command and the daemon's STATUSTEXTs.

Usage: python3 gcs_commands.py TIMEOUT_S  (prints "PORT <n>" first)
"""
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

timeout = float(sys.argv[1])
conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190,
                                  dialect="common")
print("PORT", conn.port.getsockname()[1], flush=True)
m = conn.mav
t0 = time.time()
texts = []
rep = {"acks": [], "texts": texts, "daemon": None, "error": None}


def pump(until):
    """Reads until `until(msg)` is true for a message; False on the timeout."""
    while time.time() - t0 < timeout:
        msg = conn.recv_match(blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
        if until(msg):
            return msg
    return None


hb = pump(lambda x: x.get_type() == "HEARTBEAT" and x.get_srcComponent() == 191)
if hb is None:
    rep["error"] = "no daemon heartbeat"
else:
    rep["daemon"] = [hb.get_srcSystem(), hb.get_srcComponent(), hb.type]
    sysid = hb.get_srcSystem()
    if pump(lambda x: x.get_type() == "NAMED_VALUE_FLOAT" and x.name == "irl_phase") is None:
        rep["error"] = "no irl_phase"
    for name, cmd, p1 in [("takeoff", mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0),
                          ("pause", mavutil.mavlink.MAV_CMD_USER_3, 1),
                          ("resume", mavutil.mavlink.MAV_CMD_USER_3, 0),
                          ("bad_pause", mavutil.mavlink.MAV_CMD_USER_3, 5),
                          ("relearn", mavutil.mavlink.MAV_CMD_USER_1, 0),
                          ("hand_back", mavutil.mavlink.MAV_CMD_USER_2, 1)]:
        m.command_long_send(sysid, 191, cmd, 0, p1, 0, 0, 0, 0, 0, 0)
        ack = pump(lambda x: x.get_type() == "COMMAND_ACK" and x.command == cmd)
        rep["acks"].append([name, None if ack is None else ack.result,
                            None if ack is None else [ack.target_system, ack.target_component]])
    pump(lambda x: x.get_type() == "STATUSTEXT" and "hand back to Hold" in x.text
         and ("accepted" in x.text or "NOT" in x.text))
print(json.dumps(rep), flush=True)
