#!/usr/bin/env python3
"""The user's trajectory (issue 18): the autopilot's own position controller
against irl-pilot (`controller.reference.kind: external`), both given the
setpoint stream of tools/examples/fly_square.py.

    python3 tools/peers/setpoint_eval.py --stack px4 --instance 8 [--only own] \
        [--binary PATH] [--out DIR] [--md table.md] > px4-setpoints.json
    python3 tools/peers/setpoint_eval.py --stack ardupilot --instance 9 [--wind 6:2] ...
    python3 tools/peers/setpoint_eval.py --stack px4 --instance 8 --stop-stream-at 40
    python3 tools/peers/setpoint_eval.py --stack px4 --instance 8 --fence-test \
        --set controller.reference.fence_radius_m=50
    python3 tools/peers/setpoint_eval.py --stack px4 --instance 8 --only daemon --global
    python3 tools/peers/setpoint_eval.py --merge px4.json ap.json > table.md

Per stack, two fresh stacks one after the other:

own     the autopilot's own position controller (PX4: take-off, AUTO.LOITER,
        OFFBOARD; ArduCopter: GUIDED take-off, GUIDED), as
        own_controller_figure8.py flies it, given exactly the setpoints the
        example sends (fly_square.UserPath, the same segments, type_masks
        and --rate), anchored at the vehicle's position when the stream
        starts, one setpoint per LOCAL_POSITION_NED (requested at --rate,
        vehicle clock; the example uses the wall clock, the same at
        speed-up 1). Yaw is held at the start heading (the example leaves
        yaw to the daemon, which holds the heading it took over with);
        position, velocity and acceleration are the example's.
daemon  the daemon as px4_eval.py / ap_eval.py start it, with
        `controller.reference: {kind: external}` and `link.gcs_url:
        udpout:127.0.0.1:(14660+N)`; it takes off (ArduCopter) or takes
        over (PX4), learns on its figure-8 and switches; the example
        (fly_square.run, in a thread of this process, on
        udpin:127.0.0.1:(14660+N)) waits for irl_phase 2, anchors at the
        daemon's POSITION_TARGET_LOCAL_NED and streams.

Errors, per segment (square, random; with --stop-stream-at "stopped"), 3-D
RMS and max of the vehicle position (the autopilot's own: LOCAL_POSITION_NED
on the companion link for own, on SERIAL0 for the ArduCopter daemon run;
PX4's vehicle_local_position through px4-listener, the topic
LOCAL_POSITION_NED is made of, for the PX4 daemon run) against
  raw     the setpoint path at the same time (the analytic path);
  shaped  (daemon) its shaped reference: flight.jsonl `ref_ned_m`
          interpolated at the sample's vehicle time.
--stop-stream-at S: the stream stops S s after it started (no setpoint
after); reported: the max distance over the next 10 s from the last
setpoint sent and from the vehicle's position at S. PX4 own: COM_OBL_RC_ACT
5 (Hold) is set first, as config/px4.yaml recommends.
--fence-test: after the square, one target (R + 100) m north of the start
point, position only, held --fence-hold-s s (R = --fence-radius, 50): the
max horizontal distance from the take-over point ever reached, and the
STATUSTEXTs that name the fence. The daemon's fence settings are its
config's (add them with --set); the own controllers have no fence.
"""

import argparse
import bisect
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time

import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "examples"))
import peer  # noqa: E402
from peer import Stack, RESULT, log, px4_mode  # noqa: E402
import fly_square  # noqa: E402

REPO = os.path.abspath(os.path.join(HERE, "..", ".."))
STOP_WATCH_S = 10.0


def make_path(a):
    """The example's path, as this run's options make it."""
    fence = None
    if a.fence_test:
        fence = [a.fence_radius + 100.0, 0.0, 0.0]
    return fly_square.UserPath(side=a.side, speed=a.speed, corner_s=a.corner_s,
                               random_s=0.0 if a.fence_test else a.random_s, seed=a.seed,
                               hold_s=a.hold_s, fence_target_ned=fence, fence_hold_s=a.fence_hold_s)


def err_stats(pairs):
    """pairs: (vehicle_pos, target_pos) -> RMS / max 3-D and horizontal, m."""
    d = [math.dist(p, q) for p, q in pairs]
    h = [math.hypot(p[0] - q[0], p[1] - q[1]) for p, q in pairs]
    if not d:
        return None
    return {"samples": len(d), "rms_3d_m": round(peer.rms(d), 4), "max_3d_m": round(max(d), 4),
            "rms_horizontal_m": round(peer.rms(h), 4)}


def per_segment(samples, key, settle_s=2.0):
    """samples: dicts with t, seg, pos and key (target) -> {segment: stats};
    each segment's stats also over its time from settle_s s after its first
    sample (`after_settle`: the lag carried over from the segment before
    left out)."""
    out = {}
    for seg in ("square", "random", "fence", "hold", "stopped"):
        sel = [s for s in samples if s["seg"] == seg and s.get(key) is not None]
        if sel:
            out[seg] = err_stats([(s["pos"], s[key]) for s in sel])
            late = [(s["pos"], s[key]) for s in sel if s["t"] >= sel[0]["t"] + settle_s]
            if late:
                out[seg]["after_settle"] = dict(err_stats(late), settle_s=settle_s)
    return out


def stop_report(samples, stop_at, last_sent):
    """The vehicle over STOP_WATCH_S after the stream stopped."""
    after = [s for s in samples if stop_at <= s["t"] <= stop_at + STOP_WATCH_S]
    before = [s for s in samples if s["t"] < stop_at]
    if not after or not before or last_sent is None:
        return None
    p0 = before[-1]["pos"]
    return {"stop_at_s": stop_at, "watched_s": round(after[-1]["t"] - stop_at, 2),
            "last_setpoint_ned_m": [round(x, 3) for x in last_sent],
            "vehicle_at_stop_ned_m": [round(x, 3) for x in p0],
            "max_dist_from_last_setpoint_m": round(max(math.dist(s["pos"], last_sent) for s in after), 4),
            "max_dist_from_position_at_stop_m": round(max(math.dist(s["pos"], p0) for s in after), 4),
            "end_dist_from_last_setpoint_m": round(math.dist(after[-1]["pos"], last_sent), 4)}


def fence_report(samples, takeover, statustext):
    if takeover is None or not samples:
        return None
    dmax = max(math.hypot(s["pos"][0] - takeover[0], s["pos"][1] - takeover[1]) for s in samples)
    return {"takeover_ned_m": [round(x, 3) for x in takeover],
            "max_horizontal_dist_from_takeover_m": round(dmax, 3),
            "statustext_fence": [t for t in statustext if "fence" in t.lower()]}


# ---------------------------------------------------------------------------
# own: the autopilot's position controller

def fly_own(a, out_dir):
    path = make_path(a)
    cfg_path = a.config or os.path.join(REPO, "config", "px4.yaml" if a.stack == "px4" else "ardupilot.yaml")
    with open(cfg_path) as f:
        alt = float(yaml.safe_load(f)["mission"]["takeoff_altitude_m"])
    st = Stack(a.stack, a.instance, speedup=a.speedup, workdir=os.path.join(out_dir, "stack"))
    os.makedirs(st.workdir, exist_ok=True)
    res = {"controller": "own", "takeoff_altitude_m": alt, "rate_hz": a.rate,
           "setpoint": "SET_POSITION_TARGET_LOCAL_NED, fly_square.UserPath; yaw held at the start heading"}
    air = None
    st.start()
    try:
        link = st.link()
        link.wait_autopilot(60)
        if a.stack == "ardupilot" and a.wind:
            import wind_grid
            air = wind_grid.Air(a.wind[0], a.wind[1], a.wind_dir, 1)
            air.own_hook(st)
            res["air"] = {"wind_mps": a.wind[0], "turb_mps": a.wind[1], "dir_deg": a.wind_dir}
        link.set_message_interval(32, a.rate)
        link.set_message_interval(30, 10)
        if a.stack == "ardupilot":
            link.set_message_interval(193, 5)
            log("waiting for the EKF (GPS)")
            if not peer.ap_wait_ready(link, 180):
                raise RuntimeError("ArduCopter EKF never ready")
            link.set_message_interval(32, a.rate)
            peer.ap_takeoff(link, alt)
        else:
            if not peer.px4_wait_ready(link, 60):
                raise RuntimeError("PX4 never ready")
            if a.stop_stream_at is not None:
                res["COM_OBL_RC_ACT"] = link.param_set("COM_OBL_RC_ACT", 5)
            peer.px4_takeoff(link, alt)
        yaw0 = (link.last.get("ATTITUDE") or link.wait("ATTITUDE", 5)).yaw
        lp = link.last["LOCAL_POSITION_NED"]
        hold = [lp.x, lp.y, lp.z]
        mask_yaw = ~fly_square.IGNORE_YAW & 0xFFFF  # the example's masks, yaw not ignored
        state = {"mode": "hold", "t0": None, "anchor": None, "samples": [], "last_sent": None,
                 "n_sp": 0}
        lock = threading.Lock()

        def send(m, pos, vel, acc, mask):
            link.send(link.m.mav.set_position_target_local_ned_encode(
                m.time_boot_ms, link.target[0], link.target[1], 1, mask & mask_yaw,
                pos[0], pos[1], pos[2], vel[0], vel[1], vel[2], acc[0], acc[1], acc[2], yaw0, 0.0))
            state["n_sp"] += 1

        def on_lpn(m, now):
            with lock:
                if state["mode"] == "hold":
                    send(m, hold, [0, 0, 0], [0, 0, 0], fly_square.MASK_POS_VEL)
                    return
                if state["mode"] != "fly":
                    return
                if state["t0"] is None:
                    state["t0"] = m.time_boot_ms
                    state["anchor"] = [m.x, m.y, m.z]
                t = (m.time_boot_ms - state["t0"]) * 1e-3
                if t < 0:
                    return
                seg, p, v, acc, mask = path.sample(t)
                pos = [state["anchor"][i] + p[i] for i in range(3)]
                stopped = a.stop_stream_at is not None and t >= a.stop_stream_at
                if not stopped:
                    send(m, pos, v, acc, mask)
                    state["last_sent"] = pos
                state["samples"].append({"t": t, "seg": "stopped" if stopped else seg,
                                         "pos": (m.x, m.y, m.z), "raw": None if stopped else pos})
                end = path.duration if a.stop_stream_at is None else a.stop_stream_at + STOP_WATCH_S
                if t >= end:
                    state["mode"] = "done"
        link.subscribe("LOCAL_POSITION_NED", on_lpn)
        if a.stack == "px4":
            time.sleep(1.0)
            deadline = time.monotonic() + 10
            while True:
                r = link.set_mode(px4_mode(6))
                if r == 0 and link.wait_mode(px4_mode(6), 3):
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError("OFFBOARD refused: %s" % RESULT.get(r))
                time.sleep(0.5)
        else:
            time.sleep(2.0 / a.speedup)
        with lock:
            state["mode"] = "fly"
        log("own controller: streaming %.0f s of setpoints (vehicle)" % path.duration)
        t_wall0 = time.monotonic()
        while state["mode"] != "done":
            time.sleep(0.2)
            if time.monotonic() - t_wall0 > 3 * path.duration + 60:
                raise RuntimeError("the stream took too long (wall)")
        res["mode_at_end"] = peer.mode_name(a.stack, link.heartbeat_mode or 0)
        if a.stop_stream_at is not None:
            res["stop_stream_mode_after"] = res["mode_at_end"]
        link.unsubscribe("LOCAL_POSITION_NED", on_lpn)
        res["setpoints_sent"] = state["n_sp"]
        res["anchor_ned_m"] = [round(x, 3) for x in state["anchor"]]
        samples = state["samples"]
        res["raw"] = per_segment(samples, "raw")
        if a.stop_stream_at is not None:
            res["stop_stream"] = stop_report(samples, a.stop_stream_at, state["last_sent"])
        if a.fence_test:
            res["fence"] = fence_report(samples, state["anchor"], [s[2] for s in link.statustext])
        with open(os.path.join(out_dir, "own.csv"), "w") as f:
            f.write("t,segment,n,e,d,raw_n,raw_e,raw_d\n")
            for s in samples:
                f.write("%.3f,%s,%s,%s\n" % (s["t"], s["seg"], ",".join("%.4f" % x for x in s["pos"]),
                                             ",".join("%.4f" % x for x in s["raw"] or [float("nan")] * 3)))
        if air is not None:
            res["air"].update(air.report())
        if a.stack == "px4":
            res["hand_back"] = "AUTO.LOITER " + str(RESULT.get(link.set_mode(px4_mode(4, 3))))
        link.close()
    finally:
        if air is not None:
            air.close()
        st.stop()
    res["path"] = path.describe()
    return res


# ---------------------------------------------------------------------------
# daemon: irl-pilot with controller.reference.kind external

class Example(threading.Thread):
    """fly_square.run() in a thread: the user's script, unchanged."""

    def __init__(self, a, path, port):
        super().__init__(daemon=True)
        self.ns = fly_square.arg_parser().parse_args([])
        self.ns.url = "udpin:127.0.0.1:%d" % port
        self.ns.rate = a.rate
        self.ns.timeout = a.learn_timeout
        self.ns.csv = os.path.join(a.out_dir, "fly_square.csv")
        self.ns.use_global = a.use_global
        self.path, self.stop_at = path, a.stop_stream_at
        self.daemon_view = fly_square.Daemon(self.ns.url)
        self.summary = self.rows = self.error = None
        self.t_stream0 = None

    def run(self):
        def first(row):
            if self.t_stream0 is None:
                self.t_stream0 = row[0]
        try:
            self.summary, self.rows = fly_square.run(self.ns, self.daemon_view, self.path,
                                                     stop_at=self.stop_at, on_row=first)
        except BaseException as e:  # SystemExit on a timeout included
            self.error = repr(e)
            log("example:", self.error)


def interp(ts, vals, t):
    i = bisect.bisect_left(ts, t)
    if i <= 0 or i >= len(ts):
        return None
    t0, t1 = ts[i - 1], ts[i]
    if t1 - t0 > 0.5:
        return None
    u = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    return [vals[i - 1][k] + u * (vals[i][k] - vals[i - 1][k]) for k in range(3)]


def fly_daemon(a, out_dir):
    import ap_eval
    import px4_eval
    path = make_path(a)
    port = 14660 + a.instance
    over = {"controller.reference": {"kind": "external"},
            "link.gcs_url": "udpout:127.0.0.1:%d" % port}
    for kv in a.set or ():
        k, v = kv.split("=", 1)
        over[k] = yaml.safe_load(v)
    duration = a.duration or (a.learn_budget + path.duration + 15.0)
    a.out_dir = out_dir
    ex = Example(a, path, port)
    ex.start()
    vehicle = []  # (wall, vehicle_t_s, (n, e, d)): the autopilot's own position
    res = {"controller": "daemon", "overrides": over, "mission_duration_s": duration,
           "gcs_link": "udpout:127.0.0.1:%d" % port}
    if a.stack == "px4":
        ns = argparse.Namespace(config=a.config or os.path.join(REPO, "config", "px4.yaml"),
                                instance=a.instance, duration=duration,
                                set=["%s=%s" % (k, json.dumps(v)) for k, v in over.items()],
                                mass_step_after=None, sigterm_after=None, daemon_first=False,
                                binary=a.binary)
        px4_eval.fly(ns, out_dir)
        with open(os.path.join(out_dir, "px4.csv")) as f:
            next(f)
            for line in f:
                v = line.strip().split(",")
                vehicle.append((float(v[1]), float(v[0]), (float(v[2]), float(v[3]), float(v[4]))))
        res["vehicle_position_source"] = "px4-listener vehicle_local_position"
    else:
        air = None

        def hook(st, gcs):
            nonlocal air
            if a.wind:
                import wind_grid
                air = wind_grid.Air(a.wind[0], a.wind[1], a.wind_dir, 1)
                air.set(gcs)
                res["air"] = {"wind_mps": a.wind[0], "turb_mps": a.wind[1], "dir_deg": a.wind_dir}
            gcs.subscribe("LOCAL_POSITION_NED", lambda m, now: vehicle.append(
                (now, m.time_boot_ms * 1e-3, (m.x, m.y, m.z))))
        os.makedirs(os.path.join(out_dir, "stack"), exist_ok=True)
        res["ap_eval"] = ap_eval.run(instance=a.instance, speedup=1, duration=duration,
                                     out=out_dir, binary=a.binary, workdir=os.path.join(out_dir, "stack"),
                                     before_daemon=hook, overrides=over)
        res["ap_eval"].pop("events", None)
        if air is not None:
            res["air"].update(air.report())
        res["vehicle_position_source"] = "LOCAL_POSITION_NED on SERIAL0"
    ex.join(5)
    res["example_error"] = ex.error
    res["example"] = ex.summary
    if ex.rows is None or not vehicle:
        return res
    # flight.jsonl: the daemon's shaped reference on the vehicle clock
    rec_dir = out_dir if a.stack == "px4" else os.path.join(out_dir, "records")
    states = [r for r in px4_eval.read_jsonl(os.path.join(rec_dir, "flight.jsonl"))
              if r.get("type") == "state" and r.get("ref_ned_m")]
    st_t = [s["t_s"] for s in states]
    st_ref = [s["ref_ned_m"] for s in states]
    # the example's wall clock -> the stream's t
    t0 = ex.rows[0][0] - ex.rows[0][1]
    anchor = ex.summary["anchor_ned_m"]
    # the daemon's published reference (POSITION_TARGET_LOCAL_NED), each as
    # received (wall clock)
    pt_t = [r[0] for r in ex.daemon_view.refs]
    pt_v = [r[2] for r in ex.daemon_view.refs]
    # the vehicle clock -> wall: the smallest (receipt - vehicle time) is the
    # offset with the least delay (px4-listener's rows are stamped after three
    # listener calls; LOCAL_POSITION_NED on receipt)
    off = min(w - tv for w, tv, _ in vehicle)
    samples, last_sent = [], None
    sent_rows = [r for r in ex.rows if r[6]]
    if sent_rows:
        last_sent = sent_rows[-1][3]
    for _wall, tv, pos in vehicle:
        wall = tv + off
        t = wall - t0
        if t < 0 or t > ex.rows[-1][1]:
            continue
        seg, p, _, _, _ = path.sample(t)
        stopped = a.stop_stream_at is not None and t >= a.stop_stream_at
        s = {"t": t, "seg": "stopped" if stopped else seg, "pos": pos,
             "raw": None if stopped else [anchor[i] + p[i] for i in range(3)],
             "shaped": interp(st_t, st_ref, tv) if states else None,
             "published": interp(pt_t, pt_v, wall)}
        samples.append(s)
    res["raw"] = per_segment(samples, "raw")
    res["shaped"] = per_segment(samples, "shaped")
    res["shaped_published"] = per_segment(samples, "published")
    res["vehicle_clock_to_wall_offset_s"] = round(off, 4)
    res["vehicle_samples_in_stream"] = len(samples)
    if a.stop_stream_at is not None:
        res["stop_stream"] = stop_report(samples, a.stop_stream_at, last_sent)
    if a.fence_test:
        take = states[0].get("pos_ned_m") if states else anchor
        fr = fence_report([{"pos": p} for _, _, p in vehicle], take,
                          [s[2] for s in ex.daemon_view.statustext])
        res["fence"] = fr
    with open(os.path.join(out_dir, "daemon_samples.csv"), "w") as f:
        f.write("t,segment,n,e,d,raw_n,raw_e,raw_d,shaped_n,shaped_e,shaped_d\n")
        for s in samples:
            cols = [s["pos"], s["raw"] or [float("nan")] * 3, s["shaped"] or [float("nan")] * 3]
            f.write("%.3f,%s,%s\n" % (s["t"], s["seg"], ",".join("%.4f" % x for c in cols for x in c)))
    return res


# ---------------------------------------------------------------------------

def fmt(d, seg, key="rms_3d_m"):
    x = (d or {}).get(seg) or {}
    return "%.3f" % x[key] if key in x else "-"


def table(results):
    lines = ["| stack | controller | air | square RMS / max vs raw (m) | random RMS / max vs raw (m) | "
             "square RMS / max vs shaped (m) | random RMS / max vs shaped (m) |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        for name in ("own", "daemon"):
            x = r.get(name)
            if not x:
                continue
            air = x.get("air")
            air = "%g m/s, turb %g" % (air["wind_mps"], air["turb_mps"]) if air else "still"
            cell = lambda d, seg: "%s / %s" % (fmt(d, seg), fmt(d, seg, "max_3d_m"))  # noqa: E731
            lines.append("| %s | %s | %s | %s | %s | %s | %s |" % (
                r["stack"], name, air, cell(x.get("raw"), "square"), cell(x.get("raw"), "random"),
                cell(x.get("shaped"), "square") if name == "daemon" else "-",
                cell(x.get("shaped"), "random") if name == "daemon" else "-"))
    return "\n".join(lines)


def git_head():
    try:
        return subprocess.run(["git", "-C", REPO, "rev-parse", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
    except OSError:
        return None


def wind(text):
    s, t = text.split(":")
    return float(s), float(t)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stack", choices=("px4", "ardupilot"))
    ap.add_argument("--instance", type=int, default=8)
    ap.add_argument("--only", choices=("own", "daemon"))
    ap.add_argument("--speedup", type=float, default=1.0, help="ArduCopter, own run only (daemon: 1)")
    ap.add_argument("--config", help="default config/px4.yaml or config/ardupilot.yaml")
    ap.add_argument("--binary", default=os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target")),
                                                     "release", "irl-pilot"))
    ap.add_argument("--set", action="append", help="daemon config KEY.PATH=YAML (repeatable)")
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--side", type=float, default=2.0)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--corner-s", type=float, default=1.0)
    ap.add_argument("--random-s", type=float, default=60.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--hold-s", type=float, default=10.0)
    ap.add_argument("--wind", type=wind, help="SPD:TURB (ArduCopter), m/s")
    ap.add_argument("--wind-dir", type=float, default=45.0)
    ap.add_argument("--stop-stream-at", type=float, help="stop the stream S s after its start")
    ap.add_argument("--fence-test", action="store_true")
    ap.add_argument("--global", dest="use_global", action="store_true",
                    help="daemon run: the example streams SET_POSITION_TARGET_GLOBAL_INT (fly_square.py --global)")
    ap.add_argument("--fence-radius", type=float, default=50.0)
    ap.add_argument("--fence-hold-s", type=float, default=15.0)
    ap.add_argument("--learn-budget", type=float, default=60.0,
                    help="daemon: mission s before the stream (take-over, learning)")
    ap.add_argument("--learn-timeout", type=float, default=400.0, help="example's wait, wall s")
    ap.add_argument("--duration", type=float, help="daemon mission.duration_s (default budget + path)")
    ap.add_argument("--out", help="run dir (default a temp dir)")
    ap.add_argument("--md", help="also write the markdown table here")
    ap.add_argument("--merge", nargs="+", metavar="JSON", help="print one table of finished runs")
    a = ap.parse_args()
    if a.merge:
        print(table([json.load(open(p)) for p in a.merge]))
        return
    if not a.stack:
        ap.error("--stack is required")
    if a.instance not in peer.ALLOWED_INSTANCES and not os.environ.get("PEER_ANY_INSTANCE"):
        ap.error("instance %d: use one of %s" % (a.instance, peer.ALLOWED_INSTANCES))
    if a.wind and a.stack != "ardupilot":
        ap.error("--wind: ArduCopter only (PX4 SIH has no wind)")
    out = os.path.abspath(a.out or tempfile.mkdtemp(prefix="setpoint-eval-"))
    log("run dir", out)
    res = {"stack": a.stack, "instance": a.instance, "repo_commit": git_head(),
           "speedup_own": a.speedup if a.stack == "ardupilot" else 1,
           "stop_stream_at_s": a.stop_stream_at, "fence_test": a.fence_test}
    for name, fn in (("own", fly_own), ("daemon", fly_daemon)):
        if a.only and a.only != name:
            continue
        d = os.path.join(out, name)
        os.makedirs(d, exist_ok=True)
        t = time.monotonic()
        res[name] = fn(a, d)
        res[name]["wall_s"] = round(time.monotonic() - t, 1)
        with open(os.path.join(out, "setpoint_eval.json"), "w") as f:
            json.dump(res, f, indent=1)
    md = table([res])
    log("\n" + md)
    if a.md:
        with open(a.md, "w") as f:
            f.write(md + "\n")
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
