#!/usr/bin/env python3
"""The daemon beside real PX4 SIH, as a user following docs/autopilots.md
flies it: the long numbers that CI does not measure.

    python3 tools/peers/px4_eval.py --instance 1 --duration 200 > eval.json
    python3 tools/peers/px4_eval.py --instance 1 --duration 120 --mass-step-after 30
    python3 tools/peers/px4_eval.py --instance 1 --duration 300 --sigterm-after 40
    python3 tools/peers/px4_eval.py --instance 3 --duration 40 --daemon-first
    python3 tools/peers/px4_eval.py --analyse DIR      # re-read a finished run

One run: boots PX4 SIH (`px4-sitl/run.sh -i N`, SIH_MASS 1.0), takes off
with `px4-commander takeoff` (PX4's own take-off to MIS_TAKEOFF_ALT, then
AUTO.LOITER), starts the built daemon
(`target/release/irl-pilot run --config C`) with the shipped
config/px4.yaml changed only in `link.url` (udpin:127.0.0.1:14540+N),
`records.dir` and `mission.duration_s`, and lets it take over
(`--daemon-first`: the daemon is started on the ground 2 s before the
take-off and must wait for PX4's take-off to end; the report's `takeoff`
gives its take-over against PX4's AUTO.TAKEOFF/AUTO.LOITER). Optional
events, each timed from the daemon's switch to the learned policy (wall
clock): `--mass-step-after S` sets SIH_MASS 1.3 (`--mass-step-to M`) with
`px4-param`; `--sih-mass M` boots SIH with another mass;
`--sigterm-after S` sends SIGTERM to the daemon (its hand-back on shutdown).
PX4's own view (vehicle_local_position, vehicle_status) is polled with
`px4-listener` at ~10 Hz for the whole run, through the hand-back and 12 s
after the daemon has exited: that is the altitude the hand-back numbers
use. Everything goes to DIR (default a temp dir): config.yaml,
daemon.log, flight.jsonl, summary.json, px4.csv, eval.json; the JSON
report is printed to stdout.

Times in the report are vehicle time (PX4 boot clock, the clock of
flight.jsonl) relative to the OFFBOARD entry unless named otherwise.
"""

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

import yaml

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peer  # noqa: E402
from peer import Stack, log  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def closed_form_actor(m, qp, qv, r, kappa):
    """core/src/lqr.rs ideal_weights: [K1/kappa, K2/kappa] per axis."""
    p12 = m * math.sqrt(qp * r)
    return [math.sqrt(qp / r) / kappa, math.sqrt((2 * p12 + qv) / r) / kappa]


class Poller(threading.Thread):
    """px4-listener vehicle_local_position + vehicle_status at ~10 Hz."""

    def __init__(self, st):
        super().__init__(daemon=True)
        self.st = st
        # (vehicle_t_s, wall, x, y, z, vz, nav_state, failsafe, arming_state, true z, vx, vy):
        # PX4's estimate, and SIH's ground truth (vehicle_local_position_groundtruth).
        self.rows = []
        self.running = True

    @staticmethod
    def _fields(text):
        d = {}
        for line in text.splitlines():
            line = line.strip()
            if ":" in line:
                k, v = line.split(":", 1)
                d.setdefault(k.strip(), v.strip())
        return d

    def run(self):
        while self.running:
            try:
                lp = self._fields(self.st.shell("listener", "vehicle_local_position", "-n", "1"))
                vs = self._fields(self.st.shell("listener", "vehicle_status", "-n", "1"))
                gt = self._fields(self.st.shell("listener", "vehicle_local_position_groundtruth",
                                                "-n", "1"))
                t = int(lp["timestamp"].split()[0]) * 1e-6
                self.rows.append((t, time.monotonic(), float(lp["x"]), float(lp["y"]),
                                  float(lp["z"]), float(lp["vz"]), int(vs.get("nav_state", -1)),
                                  vs.get("failsafe", "?") in ("True", "true", "1"),
                                  int(vs.get("arming_state", -1)), float(gt.get("z", "nan")),
                                  float(lp["vx"]), float(lp["vy"])))
            except (KeyError, ValueError, subprocess.TimeoutExpired, IndexError, OSError):
                pass
            time.sleep(0.1)

    def last(self):
        return self.rows[-1] if self.rows else None


def set_path(cfg, dotted, value):
    keys = dotted.split(".")
    d = cfg
    for k in keys[:-1]:
        d = d.setdefault(k, {})
    d[keys[-1]] = value


def read_jsonl(path):
    out = []
    if not os.path.exists(path):
        return out
    with open(path) as f:
        for line in f:
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
    return out


def fly(a, out_dir):
    with open(a.config) as f:
        cfg = yaml.safe_load(f)
    n = a.instance
    set_path(cfg, "link.url", "udpin:127.0.0.1:%d" % (14540 + n))
    set_path(cfg, "records.dir", out_dir)
    set_path(cfg, "mission.duration_s", a.duration)
    for kv in a.set or ():
        k, v = kv.split("=", 1)
        set_path(cfg, k, yaml.safe_load(v))
    cfg_path = os.path.join(out_dir, "config.yaml")
    with open(cfg_path, "w") as f:
        yaml.safe_dump(cfg, f, sort_keys=False)
    meta = {"instance": n, "config": os.path.relpath(a.config, REPO), "duration_s": a.duration,
            "overrides": a.set or [], "mass_step_after_s": a.mass_step_after,
            "sigterm_after_s": a.sigterm_after, "daemon_first": a.daemon_first,
            "sih_mass_kg": a.sih_mass, "mass_step_to_kg": a.mass_step_to}

    os.makedirs(os.path.join(out_dir, "px4"), exist_ok=True)
    env = {"PX4_PARAM_SIH_MASS": str(a.sih_mass)} if a.sih_mass is not None else None
    st = Stack("px4", n, workdir=os.path.join(out_dir, "px4"), env=env)
    st.start()
    poll = Poller(st)
    daemon = None
    try:
        deadline = time.monotonic() + 20
        while not os.path.exists(os.path.join(st.workdir, "bin", "px4-commander")):
            if time.monotonic() > deadline:
                raise RuntimeError("run.sh made no px4-commander")
            time.sleep(0.1)
        time.sleep(0.5)
        poll.start()
        exe = getattr(a, "binary", None) or os.path.join(
            os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target")), "release", "irl-pilot")
        dlog = open(os.path.join(out_dir, "daemon.log"), "wb")
        if a.daemon_first:
            # Started on the ground, before the take-off (docs step 3): it
            # must wait for PX4's take-off to be over.
            log("starting the daemon before the take-off", exe)
            daemon = subprocess.Popen([exe, "run", "--config", cfg_path], stdout=dlog,
                                      stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      start_new_session=True)
            time.sleep(2.0)
        # The pilot takes off: PX4's take-off (MIS_TAKEOFF_ALT 2.5 m default),
        # repeated until it arms (it refuses until "Ready for takeoff").
        deadline = time.monotonic() + 60
        while True:
            r = poll.last()
            if r and r[8] == 2:
                break
            if time.monotonic() > deadline:
                raise RuntimeError("PX4 never armed for take-off")
            st.shell("commander", "takeoff")
            time.sleep(1.0)
        log("armed, taking off")
        if not a.daemon_first:
            deadline = time.monotonic() + 40
            while True:
                r = poll.last()
                if r and r[6] == 4 and abs(r[5]) < 0.2 and time.monotonic() > deadline - 35:
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError("take-off did not end in AUTO.LOITER")
                time.sleep(0.2)
            time.sleep(2.0)
            meta["takeoff_hold_z_m"] = poll.last()[4]
            log("starting the daemon", exe)
            daemon = subprocess.Popen([exe, "run", "--config", cfg_path], stdout=dlog,
                                      stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      start_new_session=True)
        flight = os.path.join(out_dir, "flight.jsonl")
        switched_wall = None
        done_step = done_term = False
        while daemon.poll() is None:
            time.sleep(0.5)
            if switched_wall is None:
                for rec in read_jsonl(flight):
                    if rec.get("kind") == "switch" or (rec.get("event") == "switch"):
                        switched_wall = time.monotonic()
                        log("switched")
                        break
                continue
            since = time.monotonic() - switched_wall
            if a.mass_step_after is not None and not done_step and since >= a.mass_step_after:
                t0 = poll.last()[0]
                st.shell("param", "set", "SIH_MASS", str(a.mass_step_to))
                meta["mass_step_vehicle_s"] = t0
                meta["mass_step_after_switch_wall_s"] = round(since, 2)
                done_step = True
                log("SIH_MASS %s at vehicle %.2f s" % (a.mass_step_to, t0))
            if a.sigterm_after is not None and not done_term and since >= a.sigterm_after:
                meta["sigterm_vehicle_s"] = poll.last()[0]
                daemon.send_signal(signal.SIGTERM)
                done_term = True
                log("SIGTERM to the daemon")
        meta["daemon_rc"] = daemon.returncode
        meta["daemon_exit_vehicle_s"] = poll.last()[0]
        log("daemon exited rc", daemon.returncode, "; watching PX4 for 12 s")
        time.sleep(12.0)
    finally:
        poll.running = False
        if daemon is not None and daemon.poll() is None:
            os.killpg(daemon.pid, signal.SIGKILL)
            daemon.wait()
        st.stop()
    with open(os.path.join(out_dir, "px4.csv"), "w") as f:
        f.write("t_vehicle_s,wall_s,x,y,z,vz,nav_state,failsafe,arming_state,z_true,vx,vy\n")
        for r in poll.rows:
            f.write(",".join(str(v) for v in r) + "\n")
    with open(os.path.join(out_dir, "meta.json"), "w") as f:
        json.dump(meta, f, indent=1)


def rms(xs):
    xs = list(xs)
    return math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else None


def tracking(states, t_from, t_to):
    """3-D and per-axis RMS of position - reference (NED) over [t_from, t_to]."""
    sel = [s for s in states if t_from <= s["t_s"] <= t_to]
    if not sel:
        return None
    e = [[s["pos_ned_m"][i] - s["ref_ned_m"][i] for i in range(3)] for s in sel]
    r = lambda v: round(v, 4) if v is not None else None  # noqa: E731
    return {"from_s": round(t_from, 2), "to_s": round(sel[-1]["t_s"], 2), "samples": len(sel),
            "rms_3d_m": r(rms(math.sqrt(x * x + y * y + z * z) for x, y, z in e)),
            "rms_north_east_down_m": [r(rms(x[i] for x in e)) for i in range(3)],
            "max_3d_m": r(max(math.sqrt(x * x + y * y + z * z) for x, y, z in e))}


def hold_after(rows, t0, window=10.0):
    """PX4's own altitude (vehicle_local_position z) over `window` s after t0,
    against its value at t0: the hand-back hold."""
    if t0 is None:
        return None
    before = [r for r in rows if r[0] <= t0]
    after = [r for r in rows if t0 < r[0] <= t0 + window]
    if not before or not after:
        return None
    out = {"at_s": round(t0, 2), "window_s": round(after[-1][0] - t0, 2), "samples": len(after)}
    for name, col in (("true", 9), ("estimate", 4)):
        z0 = before[-1][col]
        dz = [r[col] - z0 for r in after]
        out[name] = {"altitude_change_min_max_m": [round(-max(dz), 3), round(-min(dz), 3)],
                     "max_abs_altitude_change_m": round(max(abs(d) for d in dz), 3)}
    return dict(out, **{
            "nav_states": sorted({r[6] for r in after}),
            "failsafe": any(r[7] for r in after)})


def analyse(out_dir):
    meta = json.load(open(os.path.join(out_dir, "meta.json")))
    cfg = yaml.safe_load(open(os.path.join(out_dir, "config.yaml")))
    summ = json.load(open(os.path.join(out_dir, "summary.json")))
    recs = read_jsonl(os.path.join(out_dir, "flight.jsonl"))
    rows = []
    with open(os.path.join(out_dir, "px4.csv")) as f:
        next(f)
        for line in f:
            v = line.strip().split(",")
            rows.append((float(v[0]), float(v[1]), float(v[2]), float(v[3]), float(v[4]),
                         float(v[5]), int(v[6]), v[7] == "True", int(v[8]),
                         float(v[9]) if len(v) > 9 else float("nan")))
    events = [r for r in recs if r.get("type") == "event"]
    states = [r for r in recs if r.get("type") == "state"]
    learning = [r for r in recs if r.get("type") == "learning"]
    first = lambda pred: next((e["t_s"] for e in events if pred(e)), None)  # noqa: E731
    t_entry = first(lambda e: "OFFBOARD accepted" in e["text"])
    t_switch = first(lambda e: e["kind"] == "switch")
    # the hand-back command (mission end or shutdown); PX4 holds from then
    t_hand = first(lambda e: "hand back" in e["text"])
    if meta.get("sigterm_vehicle_s") is not None:
        t_hand = min(t for t in (t_hand, meta["sigterm_vehicle_s"]) if t is not None)
    c = cfg["controller"]["cost"]
    rep = {"run": meta, "outcome": summ["flight"]["outcome"],
           "offboard_entry_s": t_entry,
           "switched_after_entry_s": round(t_switch - t_entry, 2) if t_switch and t_entry else None}
    if t_switch is not None:
        m_use = [r for r in learning if r["t_s"] <= t_switch][-1]["mass_kg"]
        opt = closed_form_actor(m_use, c["q_position"], c["q_velocity"], c["r"], c["kappa_n"])
        sw = [r for r in learning if r["t_s"] >= t_switch][0]["weights"]
        actor = [sw[9 + 5 * i: 14 + 5 * i] for i in range(3)]
        rep["first_switch"] = {
            "mass_in_use_kg": round(m_use, 4), "optimal_actor_row": [round(v, 5) for v in opt],
            "actor": [[round(v, 5) for v in a] for a in actor],
            "actor_max_rel_error": round(max(abs(a[k] / opt[k] - 1) for a in actor
                                             for k in range(2)), 4),
            "quadratic_max_abs": round(max(abs(v) for a in actor for v in a[2:]), 5)}
    kinds = {}
    for e in events:
        kinds.setdefault(e["kind"], []).append([round(e["t_s"], 2), e["text"]])
    rep["events"] = {k: v for k, v in kinds.items()
                     if k not in ("solve", "statustext", "phase", "start")}
    rep["statustext"] = [x[1] for x in kinds.get("statustext", [])]
    t_end = t_hand if t_hand is not None else (states[-1]["t_s"] if states else None)
    step = meta.get("mass_step_vehicle_s")
    if t_switch is not None:
        rep["tracking_learned"] = tracking(states, t_switch + 1.0,
                                           min(t_end, step) if step else t_end)
        rep["tracking_learned_after_10s"] = tracking(states, t_entry + 10.0,
                                                     min(t_end, step) if step else t_end)
    if step is not None:
        det = next((e for e in events if e["t_s"] > step and e["kind"] in ("mass_step", "mass_change")), None)
        chg = next((e for e in events if e["t_s"] > step and e["kind"] == "mass_change"), None)
        rel = [r for r in summ.get("relearn", []) if r["detected_at_s"] > step - 1]
        # The step response: 20 s from the step (detection, re-learning and
        # the switch fall inside), PX4's estimate and SIH's truth against
        # their values at the step, and the daemon's altitude error.
        win_end = step + 20.0
        z0 = [r for r in rows if r[0] <= step][-1][4]
        win = [r[4] - z0 for r in rows if step < r[0] <= win_end]
        zt0 = [r for r in rows if r[0] <= step][-1][9]
        wint = [r[9] - zt0 for r in rows if step < r[0] <= win_end]
        dz_ref = [abs(x["pos_ned_m"][2] - x["ref_ned_m"][2]) for x in states
                  if step < x["t_s"] <= win_end]
        dz_ref_before = [abs(x["pos_ned_m"][2] - x["ref_ned_m"][2]) for x in states
                         if step - 20.0 < x["t_s"] <= step]
        rep["mass_step"] = {
            "at_s": round(step, 2),
            "first_detection_after_s": round(det["t_s"] - step, 2) if det else None,
            "first_detection": det["text"] if det else None,
            "change_confirmed_after_s": round(chg["t_s"] - step, 2) if chg else None,
            "relearned_switched_after_s": round(rel[0]["switched_at_s"] - step, 2)
            if rel and rel[0]["switched_at_s"] else None,
            "relearn": rel,
            "altitude_deviation_max_m_20s": {
                "estimate_from_step_value": round(max(abs(d) for d in win), 3) if win else None,
                "true_from_step_value": round(max(abs(d) for d in wint), 3) if wint else None,
                "error_to_reference": round(max(dz_ref), 3) if dz_ref else None,
                "error_to_reference_20s_before": round(max(dz_ref_before), 3)
                if dz_ref_before else None}}
        t2 = rel[0]["switched_at_s"] if rel and rel[0]["switched_at_s"] else None
        if t2:
            rep["tracking_relearned"] = tracking(states, t2 + 1.0, t_end)
    rep["hand_back"] = {"at_s": t_hand, "hold": hold_after(rows, t_hand)}
    rep["px4_failsafe_flag_seen"] = any(r[7] for r in rows if t_entry and r[0] >= t_entry
                                        and (t_hand is None or r[0] <= t_hand))
    rep["px4_nav_states_in_flight"] = sorted({r[6] for r in rows if t_entry and t_entry + 1 < r[0]
                                               and (t_hand is None or r[0] < t_hand)})
    # The take-off: PX4's nav_state 17 (AUTO.TAKEOFF), then 4 (AUTO.LOITER),
    # polled at ~10 Hz on PX4's clock (the flight log's clock).
    t_to = next((r[0] for r in rows if r[6] == 17), None)
    t_loiter = next((r[0] for r in rows if t_to and r[0] > t_to and r[6] == 4), None)
    t_steady = first(lambda e: "airborne and steady" in e["text"])
    rep["takeoff"] = {
        "auto_takeoff_first_s": t_to, "auto_loiter_first_s": t_loiter,
        "steady_announced_s": t_steady,
        "steady_after_loiter_s": round(t_steady - t_loiter, 2) if t_steady and t_loiter else None,
        "entry_after_loiter_s": round(t_entry - t_loiter, 2) if t_entry and t_loiter else None,
        "nav_states_before_entry": sorted({r[6] for r in rows if t_entry and r[0] < t_entry}),
        "offboard_seen_before_loiter": any(r[6] == 14 for r in rows
                                           if t_loiter and r[0] < t_loiter)}
    fl = summ["flight"]
    rep["summary_flight"] = {k: fl.get(k) for k in ("outcome", "flight_time_s", "failsafes",
                                                    "mass_estimate_kg", "state_rate_hz",
                                                    "states_dropped", "control_latency_us")}
    rep["relearn_count"] = len(summ.get("relearn", []))
    return rep


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--instance", type=int, default=1)
    ap.add_argument("--config", default=os.path.join(REPO, "config", "px4.yaml"))
    ap.add_argument("--duration", type=float, default=200.0)
    ap.add_argument("--mass-step-after", type=float)
    ap.add_argument("--mass-step-to", type=float, default=1.3, help="SIH_MASS after the step, kg")
    ap.add_argument("--sih-mass", type=float, help="SIH_MASS at boot, kg (default PX4's, 1.0)")
    ap.add_argument("--sigterm-after", type=float)
    ap.add_argument("--daemon-first", action="store_true",
                    help="start the daemon before the take-off (it waits for it to end)")
    ap.add_argument("--set", action="append", help="KEY.PATH=YAML override (tuning only)")
    ap.add_argument("--out")
    ap.add_argument("--binary", help="irl-pilot binary (default $CARGO_TARGET_DIR/release/irl-pilot)")
    ap.add_argument("--analyse", metavar="DIR")
    a = ap.parse_args()
    if a.analyse:
        print(json.dumps(analyse(a.analyse), indent=1))
        return
    out_dir = os.path.abspath(a.out or tempfile.mkdtemp(prefix="px4-eval-"))
    os.makedirs(out_dir, exist_ok=True)
    log("run dir", out_dir)
    fly(a, out_dir)
    rep = analyse(out_dir)
    with open(os.path.join(out_dir, "eval.json"), "w") as f:
        json.dump(rep, f, indent=1)
    print(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
