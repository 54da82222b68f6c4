#!/usr/bin/env python3
"""Fly `irl-pilot run --config config/ardupilot.yaml` beside real ArduCopter
SITL as a user following docs/autopilots.md would, and measure it.

    python3 tools/peers/ap_eval.py --instance 1 --speedup 1 --duration 150 \
        [--sigterm-at 120] [--out /tmp/ap-eval] > result.json

What it does, step by step (each step printed to stderr, numbers as JSON on
stdout):
1. starts ArduCopter SITL (`../shared/peers/arducopter/run.sh -I N -s K`),
   connects to SERIAL0 as the ground station would, and sets the parameters
   the config file asks for (GUID_OPTIONS 8), echoed;
2. waits until the EKF uses GPS (EKF_STATUS_REPORT), as a pilot waits for
   "ready to arm";
3. writes the shipped config with only `link.url` (SERIAL1, tcpout:5762+10N),
   `records.dir` and `mission.duration_s` changed, and runs the built daemon
   (`target/release/irl-pilot run --config ...`), which arms, takes off in
   GUIDED, enters GUIDED_NOGPS, learns, switches, flies the figure-8 and
   hands back to GUIDED;
4. with --sigterm-at T: SIGTERM to the daemon T s (vehicle clock, from the
   GUIDED_NOGPS entry) into the flight instead of the mission end;
5. after the daemon exits, watches the altitude for --watch s (vehicle
   clock) on SERIAL0;
6. reads summary.json and flight.jsonl: switch time after entry, actor
   against the closed-form optimum, quadratic terms, re-learning events,
   failsafes, figure-8 tracking RMS of the learned policy (from the switch
   + settle to the end), hand-back altitude band, latency.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time

import yaml

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peer  # noqa: E402
from peer import Stack, log  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEFAULT_BINARY = os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target")),
                              "release", "irl-pilot")


def daemon_config(instance, records, duration, overrides=None):
    """The shipped config, as text, with url, records dir and duration changed
    (and `overrides`, {dotted.key: value}, for callers such as setpoint_eval.py)."""
    with open(os.path.join(REPO, "config", "ardupilot.yaml")) as f:
        cfg = yaml.safe_load(f)
    cfg["link"]["url"] = "tcpout:127.0.0.1:%d" % (5762 + 10 * instance)
    cfg["records"]["dir"] = records
    cfg["mission"]["duration_s"] = float(duration)
    for dotted, value in (overrides or {}).items():
        d = cfg
        keys = dotted.split(".")
        for k in keys[:-1]:
            d = d.setdefault(k, {})
        d[keys[-1]] = value
    return cfg


def read_records(out_dir):
    """The daemon's records dir: (summary.json, flight.jsonl events, flight.jsonl
    states), the last two as lists of dicts in file order."""
    with open(os.path.join(out_dir, "summary.json")) as f:
        s = json.load(f)
    ev, states = [], []
    with open(os.path.join(out_dir, "flight.jsonl")) as f:
        for line in f:
            d = json.loads(line)
            if d["type"] == "event":
                ev.append(d)
            elif d["type"] == "state":
                states.append(d)
    return s, ev, states


def entry_time(events):
    """Vehicle time (s) of the daemon's GUIDED_NOGPS entry event, or None."""
    return next((e["t_s"] for e in events if "GUIDED_NOGPS accepted" in e.get("text", "")), None)


def analyse(out_dir, watch_rows, cfg):
    s, ev, states = read_records(out_dir)
    res = {"summary": {k: s[k] for k in ("learned", "optimal", "relearn", "flight")}}
    entry = entry_time(ev)
    learned = s["learned"]
    res["entry_t_s"] = entry
    if learned.get("switched_at_s") is not None and entry is not None:
        res["switch_after_entry_s"] = round(learned["switched_at_s"], 2)
    a = learned.get("actor")
    # the closed-form optimum for the mass estimate in use, as the daemon
    # wrote it (core/src/lqr.rs, src/pilot/summary.rs)
    opt = s["optimal_for_mass_in_use"]
    o = opt["actor"]
    res["optimal_actor_for_mass_in_use"] = {"mass_kg": opt["mass_kg"], "actor_row": o[0][:2]}
    if a:
        rel = [max(abs(a[i][j] - o[i][j]) / abs(o[i][j]) for j in (0, 1)) for i in range(3)]
        res["actor_rel_err_max"] = max(rel)
        res["actor_quadratic_max"] = max(abs(x) for row in a for x in row[2:])
    res["events"] = [(round(e["t_s"], 2), e.get("kind"), e.get("text")) for e in ev]
    # tracking of the learned policy from switch + 10 s
    fly = [x for x in states if x.get("phase") == "learned"]
    if fly:
        t0 = fly[0]["t_s"] + 10.0
        err = [sum((p - r) ** 2 for p, r in zip(x["pos_ned_m"], x["ref_ned_m"]))
               for x in fly if x["t_s"] >= t0]
        errh = [sum((p - r) ** 2 for p, r in zip(x["pos_ned_m"][:2], x["ref_ned_m"][:2]))
                for x in fly if x["t_s"] >= t0]
        if err:
            res["learned_tracking"] = {
                "from_t_s": round(t0, 2), "to_t_s": round(fly[-1]["t_s"], 2), "samples": len(err),
                "rms_3d_m": round((sum(err) / len(err)) ** 0.5, 4),
                "rms_horizontal_m": round((sum(errh) / len(errh)) ** 0.5, 4),
                "max_3d_m": round(max(err) ** 0.5, 4)}
    if watch_rows:
        z0 = watch_rows[0][1]
        dz = [z - z0 for _, z in watch_rows]
        res["after_hand_back"] = {"watched_s": round(watch_rows[-1][0] - watch_rows[0][0], 2),
                                  "alt_change_min_m": round(-max(dz), 3),
                                  "alt_change_max_m": round(-min(dz), 3),
                                  "mode": None}
    return res


def run(instance=1, speedup=1, duration=150, sigterm_at=None, watch=12.0, out="/tmp/ap-eval",
        binary=DEFAULT_BINARY, workdir=None, before_daemon=None, overrides=None):
    """The flight main() runs, as a function (the arguments are main()'s
    options; workdir: the stack's, default a fresh temp dir). before_daemon(st,
    gcs), if given, is called with the stack and its SERIAL0 Link after
    GUID_OPTIONS is set, before the wait for the EKF (wind_grid.py sets the
    wind there). Returns the JSON main() prints; the records are in
    out/records. overrides: {dotted.key: value} changed in the config too."""
    a = argparse.Namespace(instance=instance, speedup=speedup, duration=duration,
                           sigterm_at=sigterm_at, watch=watch, out=out, binary=binary)
    os.makedirs(a.out, exist_ok=True)
    records = os.path.join(a.out, "records")
    os.makedirs(records, exist_ok=True)
    for f in os.listdir(records):
        os.remove(os.path.join(records, f)) if os.path.isfile(os.path.join(records, f)) else None
    result = {"instance": a.instance, "speedup": a.speedup, "duration_s": a.duration,
              "sigterm_at_s": a.sigterm_at}
    st = Stack("ardupilot", a.instance, speedup=a.speedup, workdir=workdir)
    daemon = None
    try:
        st.start()
        # the ground station: SERIAL0 (Stack holds it open with a raw socket; replace it)
        gcs = peer.ap_gcs_link(st)
        for name, v in (("GUID_OPTIONS", 8),):
            echo = gcs.param_set(name, v)
            log("PARAM_SET", name, v, "echo", echo)
            result.setdefault("params", {})[name] = echo
        if before_daemon is not None:
            before_daemon(st, gcs)
        gcs.set_message_interval(193, 5)  # EKF_STATUS_REPORT
        gcs.set_message_interval(32, 20)  # LOCAL_POSITION_NED
        log("waiting for the EKF (GPS)")
        if not peer.ap_wait_ready(gcs, 240):
            raise RuntimeError("EKF never ready")
        cfg = daemon_config(a.instance, records, a.duration, overrides)
        cfg_path = os.path.join(a.out, "ardupilot-sitl.yaml")
        with open(cfg_path, "w") as f:
            yaml.safe_dump(cfg, f, sort_keys=False)
        log_path = os.path.join(a.out, "daemon.log")
        log("daemon:", a.binary, "run --config", cfg_path)
        t_start = time.monotonic()
        daemon = subprocess.Popen([a.binary, "run", "--config", cfg_path],
                                  stdout=open(log_path, "w"), stderr=subprocess.STDOUT,
                                  start_new_session=True)
        entry_boot_ms = None
        sent_term = False
        while daemon.poll() is None:
            time.sleep(0.1)
            hb = gcs.heartbeat_mode
            lp = gcs.last.get("LOCAL_POSITION_NED")
            if entry_boot_ms is None and hb == 20 and lp is not None:
                entry_boot_ms = lp.time_boot_ms
                log("GUIDED_NOGPS at %.1f s wall after daemon start" % (time.monotonic() - t_start))
            if (a.sigterm_at is not None and not sent_term and entry_boot_ms is not None
                    and lp.time_boot_ms - entry_boot_ms >= a.sigterm_at * 1000):
                log("SIGTERM to the daemon")
                daemon.send_signal(signal.SIGTERM)
                sent_term = True
            if time.monotonic() - t_start > (a.duration + 200) / a.speedup + 120:
                raise RuntimeError("daemon ran too long")
        result["daemon_rc"] = daemon.returncode
        result["daemon_wall_s"] = round(time.monotonic() - t_start, 1)
        log("daemon exited", daemon.returncode)
        rows = []
        lp = gcs.last["LOCAL_POSITION_NED"]
        t_end = lp.time_boot_ms + a.watch * 1000
        while True:
            lp = gcs.wait("LOCAL_POSITION_NED", 5)
            if lp is None:
                break
            rows.append((lp.time_boot_ms * 1e-3, lp.z))
            if lp.time_boot_ms >= t_end:
                break
        result.update(analyse(records, rows, cfg))
        if "after_hand_back" in result:
            result["after_hand_back"]["mode"] = peer.mode_name("ardupilot", gcs.heartbeat_mode or 0)
        gcs.close()
    finally:
        if daemon is not None and daemon.poll() is None:
            os.killpg(daemon.pid, signal.SIGKILL)
        st.stop()
    return result


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--instance", type=int, default=1)
    ap.add_argument("--speedup", type=float, default=1)
    ap.add_argument("--duration", type=float, default=150, help="mission.duration_s (vehicle s)")
    ap.add_argument("--sigterm-at", type=float, help="SIGTERM the daemon this long after entry")
    ap.add_argument("--watch", type=float, default=12.0, help="s (vehicle) watched after exit")
    ap.add_argument("--out", default="/tmp/ap-eval")
    ap.add_argument("--binary", default=DEFAULT_BINARY)
    a = ap.parse_args()
    print(json.dumps(run(**vars(a)), indent=1))


if __name__ == "__main__":
    main()
