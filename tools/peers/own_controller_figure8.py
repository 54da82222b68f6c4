#!/usr/bin/env python3
"""Baseline: the autopilot's OWN position controller flying the daemon's
figure-8 (core/src/reference.rs, eq. 52), for comparison with irl-pilot.

    python3 tools/peers/own_controller_figure8.py --stack px4 [--instance 8]
    python3 tools/peers/own_controller_figure8.py --stack ardupilot --speedup 5

Starts the SITL on the instance (or, with --no-start, uses one that is
already running there), takes off to `mission.takeoff_altitude_m` of the
config, and flies `controller.reference` for `mission.duration_s` with
SET_POSITION_TARGET_LOCAL_NED (position + velocity + acceleration, yaw held
at its start value):
  PX4:        MIS_TAKEOFF_ALT, arm, NAV_TAKEOFF, AUTO.LOITER; then the setpoint
              stream, DO_SET_MODE OFFBOARD (retried), figure-8 in OFFBOARD.
  ArduPilot:  GUIDED, arm, NAV_TAKEOFF; figure-8 in GUIDED.
One setpoint per LOCAL_POSITION_NED received (requested at --rate Hz, vehicle
clock), for the reference at that state's time_boot_ms, like the daemon's
"one setpoint per state". The reference is anchored, like the daemon's
(controller.rs: first state of the controller = offboard entry), at the
position of the first state after the mode is confirmed (PX4: OFFBOARD in the
heartbeat; ArduPilot: after take-off and --hold-s of hold).

The figure-8 (ENU, m, s): p_d(t) = c + (a_x cos(w t), a_y sin(2 w t), 0),
w = 2 pi / period; anchor: start translates it so p_d(0) = start position,
i.e. p_d(t) = p0 + (a_x (cos(w t) - 1), a_y sin(2 w t), 0). In NED that is
north = y_enu, east = x_enu, down = -z_enu.

Output (stdout, JSON): 3-D tracking RMS of the measured position against the
reference at the same vehicle time, over [settle, duration], per axis, max,
and the same over the whole flight.
"""

import argparse
import json
import math
import os
import sys
import threading
import time

import yaml

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peer  # noqa: E402
from peer import Stack, RESULT, log, px4_mode  # noqa: E402

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


class Figure8:
    def __init__(self, ref):
        if ref.get("kind") != "figure8":
            raise SystemExit("controller.reference.kind must be figure8, got %r" % ref.get("kind"))
        self.c = [float(v) for v in ref.get("center_enu_m", [0.0, 0.0, 0.0])]
        self.a = [float(v) for v in ref.get("amplitude_m", [1.0, 1.0])]
        self.period = float(ref.get("period_s", 120.0))
        self.anchor = ref.get("anchor", "start")
        self.w = 2 * math.pi / self.period
        self.offset = [0.0, 0.0, 0.0]

    def _shape(self, t):
        ax, ay = self.a
        w = self.w
        p = [self.c[0] + ax * math.cos(w * t), self.c[1] + ay * math.sin(2 * w * t), self.c[2]]
        v = [-ax * w * math.sin(w * t), 2 * ay * w * math.cos(2 * w * t), 0.0]
        acc = [-ax * w * w * math.cos(w * t), -4 * ay * w * w * math.sin(2 * w * t), 0.0]
        return p, v, acc

    def anchor_at(self, start_enu):
        if self.anchor == "start":
            p0, _, _ = self._shape(0.0)
            self.offset = [s - p for s, p in zip(start_enu, p0)]

    def sample_ned(self, t):
        p, v, a = self._shape(t)
        p = [x + o for x, o in zip(p, self.offset)]
        enu2ned = lambda x: [x[1], x[0], -x[2]]  # noqa: E731
        return enu2ned(p), enu2ned(v), enu2ned(a)

    def describe(self):
        return {"formula_enu": "p0 + (a_x (cos(w t) - 1), a_y sin(2 w t), 0)" if self.anchor == "start"
                else "c + (a_x cos(w t), a_y sin(2 w t), 0)",
                "center_enu_m": self.c, "amplitude_m": self.a, "period_s": self.period,
                "omega_radps": self.w, "anchor": self.anchor,
                "peak_speed_mps": round(max(math.hypot(-self.a[0] * self.w * math.sin(self.w * t),
                                                       2 * self.a[1] * self.w * math.cos(2 * self.w * t))
                                            for t in [k * self.period / 2000 for k in range(2000)]), 4),
                "peak_accel_mps2": round(max(math.hypot(self.a[0] * self.w ** 2 * math.cos(self.w * t),
                                                        4 * self.a[1] * self.w ** 2 * math.sin(2 * self.w * t))
                                             for t in [k * self.period / 2000 for k in range(2000)]), 5)}


def stats(rows, t_from, t_to):
    sel = [r for r in rows if t_from <= r[0] <= t_to]
    if not sel:
        return None
    e = [[r[1][i] - r[2][i] for i in range(3)] for r in sel]
    n3 = [math.sqrt(x * x + y * y + z * z) for x, y, z in e]
    nh = [math.hypot(x, y) for x, y, _ in e]
    return {"t_from_s": t_from, "t_to_s": round(sel[-1][0], 3), "samples": len(sel),
            "rms_3d_m": round(peer.rms(n3), 4), "rms_horizontal_m": round(peer.rms(nh), 4),
            "rms_north_m": round(peer.rms(x[0] for x in e), 4),
            "rms_east_m": round(peer.rms(x[1] for x in e), 4),
            "rms_down_m": round(peer.rms(x[2] for x in e), 4),
            "mean_ned_m": [round(peer.mean(x[i] for x in e), 4) for i in range(3)],
            "max_3d_m": round(max(n3), 4)}


def fly(stack, instance=8, speedup=5, config=None, duration=None, settle=10.0, rate=50.0,
        hold_s=2.0, no_start=False, csv=None, workdir=None, before_takeoff=None):
    """The flight main() runs, as a function (the arguments are main()'s
    options). before_takeoff(st), if given, is called once the autopilot's
    heartbeat came on the companion link, before the wait for the EKF and the
    take-off (wind_grid.py sets the wind there). Returns (out, rows): out is
    the JSON main() prints, rows the (t, pos_ned, ref_ned) per state of the
    figure-8 (t from the anchor, vehicle s)."""
    a = argparse.Namespace(stack=stack, instance=instance, speedup=speedup, config=config,
                           duration=duration, settle=settle, rate=rate, hold_s=hold_s,
                           no_start=no_start, csv=csv, workdir=workdir)
    cfg_path = a.config or os.path.join(REPO, "config", "px4.yaml" if a.stack == "px4" else "ardupilot.yaml")
    with open(cfg_path) as f:
        cfg = yaml.safe_load(f)
    ref = Figure8(cfg["controller"]["reference"])
    alt = float(cfg["mission"]["takeoff_altitude_m"])
    duration = a.duration if a.duration is not None else float(cfg["mission"]["duration_s"])

    st = Stack(a.stack, a.instance, speedup=a.speedup, workdir=a.workdir)
    if not a.no_start:
        st.start()
    out = {"stack": a.stack, "instance": a.instance, "config": os.path.relpath(cfg_path, REPO),
           "speedup": a.speedup if a.stack == "ardupilot" else 1,
           "takeoff_altitude_m": alt, "duration_s": duration, "settle_s": a.settle,
           "setpoint": "SET_POSITION_TARGET_LOCAL_NED pos+vel+acc+yaw (type_mask 2048), "
                       "one per LOCAL_POSITION_NED", "state_rate_hz": a.rate,
           "reference": ref.describe()}
    try:
        link = st.link()
        link.wait_autopilot(60)
        if before_takeoff is not None:
            before_takeoff(st)
        r = link.set_message_interval(32, a.rate)
        out["lpn_interval_ack"] = RESULT.get(r)
        link.set_message_interval(30, 10)  # ATTITUDE (yaw)
        if a.stack == "ardupilot":
            link.set_message_interval(193, 5)  # EKF_STATUS_REPORT
            link.set_message_interval(245, 5)  # EXTENDED_SYS_STATE
            log("waiting for the EKF (GPS)")
            if not peer.ap_wait_ready(link, 180):
                raise RuntimeError("ArduCopter EKF never ready")
            link.set_message_interval(32, a.rate)
            peer.ap_takeoff(link, alt)
        else:
            if not peer.px4_wait_ready(link, 60):
                raise RuntimeError("PX4 never ready")
            peer.px4_takeoff(link, alt)
        att = link.last.get("ATTITUDE") or link.wait("ATTITUDE", 5)
        yaw0 = att.yaw
        lp = link.last["LOCAL_POSITION_NED"]
        hold = [lp.x, lp.y, lp.z]
        out["start_yaw_rad"] = round(yaw0, 4)

        state = {"mode": "hold", "t0": None, "rows": [], "n_sp": 0}
        lock = threading.Lock()

        def on_lpn(m, now):
            with lock:
                if state["mode"] == "hold":
                    link.send_position_target(m.time_boot_ms, hold, [0, 0, 0], [0, 0, 0], yaw0)
                    state["n_sp"] += 1
                    return
                if state["mode"] == "fly":
                    if state["t0"] is None:
                        state["t0"] = m.time_boot_ms
                        ref.anchor_at([m.y, m.x, -m.z])  # ENU of NED
                    t = (m.time_boot_ms - state["t0"]) * 1e-3
                    if t < 0:  # reordered frame
                        return
                    p_ref, _, _ = ref.sample_ned(t)
                    state["rows"].append((t, (m.x, m.y, m.z), p_ref))
                    # the setpoint for this state's time
                    p, v, acc = ref.sample_ned(t)
                    link.send_position_target(m.time_boot_ms, p, v, acc, yaw0)
                    state["n_sp"] += 1
                    if t >= duration:
                        state["mode"] = "done"
                        state["end_pos"] = (m.x, m.y, m.z)
        link.subscribe("LOCAL_POSITION_NED", on_lpn)

        if a.stack == "px4":
            # stream >= 1 s before asking for OFFBOARD, then retry while rejected
            time.sleep(1.0)
            deadline = time.monotonic() + 10
            while True:
                r = link.set_mode(px4_mode(6))
                if r == 0 and link.wait_mode(px4_mode(6), 3):
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError("OFFBOARD refused: %s" % RESULT.get(r))
                time.sleep(0.5)
            out["offboard_ack"] = RESULT.get(r)
        else:
            lp0 = link.last["LOCAL_POSITION_NED"].time_boot_ms
            while link.last["LOCAL_POSITION_NED"].time_boot_ms - lp0 < a.hold_s * 1000:
                time.sleep(0.02)
        with lock:
            state["mode"] = "fly"
        log("flying the figure-8 for %.0f s (vehicle)" % duration)
        t_wall0 = time.monotonic()
        last_print = 0
        while state["mode"] != "done":
            time.sleep(0.2)
            if link.heartbeat_mode is not None and a.stack == "px4" and not link.in_mode(px4_mode(6)):
                raise RuntimeError("left OFFBOARD: %s" % peer.mode_name("px4", link.heartbeat_mode))
            if a.stack == "ardupilot" and not link.in_mode(4):
                raise RuntimeError("left GUIDED: %s" % peer.mode_name("ardupilot", link.heartbeat_mode))
            rows = state["rows"]
            if rows and rows[-1][0] - last_print > 20:
                last_print = rows[-1][0]
                s = stats(rows, 0, 1e9)
                log("t=%.0f s rms so far %.3f m" % (last_print, s["rms_3d_m"]))
            if time.monotonic() - t_wall0 > duration * 3 + 60:
                raise RuntimeError("flight took too long (wall)")
        rows = state["rows"]
        out["wall_s"] = round(time.monotonic() - t_wall0, 1)
        out["setpoints_sent"] = state["n_sp"]
        out["states"] = len(rows)
        out["tracking_after_settle"] = stats(rows, a.settle, duration)
        out["tracking_whole_flight"] = stats(rows, 0.0, duration)
        if len(rows) > 1:
            dts = [b[0] - r[0] for r, b in zip(rows, rows[1:])]
            out["state_period_s_mean_max"] = [round(peer.mean(dts), 4), round(max(dts), 4)]
        if a.csv:
            with open(a.csv, "w") as f:
                f.write("t,n,e,d,ref_n,ref_e,ref_d\n")
                for t, p, r_ in rows:
                    f.write("%.3f,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f\n" % ((t,) + tuple(p) + tuple(r_)))
        # hand back while the stream is still running
        if a.stack == "px4":
            r = link.set_mode(px4_mode(4, 3))
            out["hand_back"] = "AUTO.LOITER " + RESULT.get(r)
        else:
            end = state.get("end_pos")
            with lock:
                hold[:] = list(end)
                state["mode"] = "hold"
            time.sleep(1.0)
            out["hand_back"] = "GUIDED hold at the last position"
        link.unsubscribe("LOCAL_POSITION_NED", on_lpn)
        link.close()
    finally:
        if not a.no_start:
            st.stop()
    return out, rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stack", choices=("px4", "ardupilot"), required=True)
    ap.add_argument("--instance", type=int, default=8)
    ap.add_argument("--speedup", type=float, default=5, help="ArduCopter SITL speedup")
    ap.add_argument("--config", help="daemon config (default config/px4.yaml or config/ardupilot.yaml)")
    ap.add_argument("--duration", type=float, help="override mission.duration_s (vehicle s)")
    ap.add_argument("--settle", type=float, default=10.0, help="s excluded at the start of the RMS")
    ap.add_argument("--rate", type=float, default=50.0, help="state / setpoint rate, Hz (vehicle)")
    ap.add_argument("--hold-s", type=float, default=2.0, help="ArduPilot: hold before the anchor")
    ap.add_argument("--no-start", action="store_true", help="use a stack already running")
    ap.add_argument("--csv", help="write t,pos_ned,ref_ned per state to this file")
    ap.add_argument("--workdir")
    a = ap.parse_args()
    out, _ = fly(**vars(a))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
