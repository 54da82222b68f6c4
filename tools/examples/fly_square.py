#!/usr/bin/env python3
"""Fly your own trajectory with irl-pilot: a square, then a smooth random path.

    python3 tools/examples/fly_square.py --url udpin:127.0.0.1:14561 \
        [--sysid N] [--side 2] [--speed 1] [--random-s 60] [--seed 1] [--rate 20] \
        [--csv fly_square.csv] [--global] > summary.json

What the daemon needs (its config file):

    link:
      gcs_url: "udpout:127.0.0.1:14561"    # the daemon's telemetry goes to this port
    controller:
      reference:
        kind: external                      # learn on the figure-8, then follow the user

The daemon sends its telemetry to that port; this script listens there
(`udpin:127.0.0.1:14561`) and answers the sender, so the setpoints reach the
daemon on the same link. Step by step:

1. wait for the daemon's HEARTBEAT (component 191, MAV_COMP_ID_ONBOARD_COMPUTER);
   its system id is the vehicle's (or give --sysid);
2. wait until the daemon says it has learned: NAMED_VALUE_FLOAT `irl_phase` = 2
   (0 learning, 1 switching, 2 learned, 3 fallback, 4 behaviour);
3. take the daemon's current reference (POSITION_TARGET_LOCAL_NED from
   component 191) as the start point ("anchor");
4. stream SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, addressed to
   target_system = the vehicle, target_component = 191) at --rate Hz:
   (a) a square, --side m sides at --speed m/s, position + velocity, held
       --corner-s s at each corner;
   (b) a smooth random path for --random-s s: per horizontal axis a sum of
       three sinusoids with random phases (--seed), faded in and out, within
       +-2 m of the start point and below ~1 m/s; position + velocity +
       acceleration;
   (c) the start point, held for --hold-s s;
   With --global the same points go as SET_POSITION_TARGET_GLOBAL_INT
   (MAV_FRAME_GLOBAL: latitude, longitude, altitude AMSL), offset from the
   daemon's reference in latitude and longitude (POSITION_TARGET_GLOBAL_INT)
   by pymavlink's own `mavextra.gps_offset`;
5. write a CSV (t, the position sent, the daemon's shaped reference it
   published) and print a JSON summary on stdout.

The daemon does not fly the raw setpoints: each one goes through its shaper
(velocity / acceleration / jerk limits), and what it flies is the shaped
reference it publishes as POSITION_TARGET_LOCAL_NED. Yaw is left to the
daemon (type_mask bit 10 set: it keeps the heading it took over with).

Only pymavlink is needed (`pip install pymavlink==2.4.50`). The path itself
(`UserPath`) is plain Python: tools/peers/setpoint_eval.py imports it to give
PX4's and ArduCopter's own position controllers exactly the same setpoints.
"""

import argparse
import csv
import json
import math
import os
import random
import sys
import time

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported

# ---------------------------------------------------------------------------
# SET_POSITION_TARGET_LOCAL_NED type_mask: a set bit means "ignore this field".
# (bits 0-2 position x/y/z, 3-5 velocity, 6-8 acceleration, 10 yaw, 11 yaw rate)
IGNORE_POS = 0b000000111
IGNORE_VEL = 0b000111000
IGNORE_ACC = 0b111000000
IGNORE_YAW = 1 << 10
IGNORE_YAW_RATE = 1 << 11
MASK_POS_VEL = IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE          # 3520
MASK_POS_VEL_ACC = IGNORE_YAW | IGNORE_YAW_RATE                   # 3072
MASK_POS = IGNORE_VEL | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE  # 3576

DAEMON_COMPONENT = 191     # MAV_COMP_ID_ONBOARD_COMPUTER: irl-pilot
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_GLOBAL = 0       # latitude, longitude, altitude AMSL (SET_POSITION_TARGET_GLOBAL_INT)
PHASES = {0: "learning", 1: "switching", 2: "learned", 3: "fallback", 4: "behaviour"}


# ---------------------------------------------------------------------------
# The path: offsets (NED, m) from the start point as a function of time.

def _smoothstep5(u):
    """Quintic 0 -> 1 on u in [0, 1] with zero 1st and 2nd derivative at both
    ends; returns (value, d/du, d2/du2)."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0
    return (u ** 3 * (10 - 15 * u + 6 * u * u),
            30 * u * u * (1 - u) ** 2,
            60 * u * (1 - u) * (1 - 2 * u))


class UserPath:
    """The setpoints this example streams, as offsets from the start point.

    sample(t) -> (segment, pos_ned, vel_ned, acc_ned, type_mask) for t s after
    the stream's start; the segments follow one another:
      "square"  corners N, N+E, E, start; --corner-s hold at each corner
                (the start corner first and last), legs at --speed, pos+vel;
      "random"  sum of sinusoids per axis, faded in/out over fade_s, pos+vel+acc;
      "fence"   (tests only) one far target, position only, for fence_hold_s;
      "hold"    the start point, pos+vel (zero velocity), for hold_s; after
                it sample() keeps returning the hold.
    """

    def __init__(self, side=2.0, speed=1.0, corner_s=1.0, random_s=60.0, seed=1,
                 bound_m=2.0, vmax=0.95, fade_s=4.0, hold_s=10.0,
                 fence_target_ned=None, fence_hold_s=15.0):
        self.side, self.speed, self.corner_s = float(side), float(speed), float(corner_s)
        self.random_s, self.seed, self.bound_m, self.vmax = float(random_s), seed, bound_m, vmax
        self.fade_s = min(float(fade_s), self.random_s / 2) if self.random_s > 0 else 0.0
        self.hold_s = float(hold_s)
        self.fence_target = fence_target_ned
        self.fence_hold_s = float(fence_hold_s) if fence_target_ned is not None else 0.0
        # square: the corners (north, east), clockwise seen from above
        s = self.side
        self.corners = [(0.0, 0.0), (s, 0.0), (s, s), (0.0, s), (0.0, 0.0)]
        self.leg_s = s / self.speed
        self.square_s = 5 * self.corner_s + 4 * self.leg_s
        # random: three sinusoids per axis (periods ~24, ~13, ~7.5 s), random
        # phases and slightly random periods, then one scale factor so that
        # the path stays within bound_m and below vmax (checked on a 10 ms grid)
        rng = random.Random(seed)
        self.waves = []  # per axis: [(amplitude, omega, phase)]
        for _axis in range(2):
            w = []
            for period, amp in ((24.0, 1.0), (13.0, 0.5), (7.5, 0.25)):
                w.append((amp, 2 * math.pi / (period * rng.uniform(0.85, 1.15)),
                          rng.uniform(0, 2 * math.pi)))
            self.waves.append(w)
        self.scale = 1.0
        if self.random_s > 0:
            pmax = vmaxh = 0.0
            for k in range(int(self.random_s * 100) + 1):
                p, v, _ = self._random(k * 0.01)
                pmax = max(pmax, abs(p[0]), abs(p[1]))
                vmaxh = max(vmaxh, math.hypot(v[0], v[1]))
            self.scale = min(bound_m / pmax, vmax / vmaxh)
        self.segments = []
        t = 0.0
        for name, d in (("square", self.square_s), ("random", self.random_s),
                        ("fence", self.fence_hold_s), ("hold", self.hold_s)):
            if d > 0:
                self.segments.append((name, t, t + d))
                t += d
        self.duration = t

    def _random(self, t):
        """The random path at t s into its segment (unscaled until self.scale set)."""
        T, f = self.random_s, self.fade_s
        # fade in over [0, f], out over [T - f, T]: e(t) = in(t) * out(t)
        ei, ei1, ei2 = _smoothstep5(t / f)
        eo, eo1, eo2 = _smoothstep5((T - t) / f)
        e = ei * eo
        e1 = ei1 / f * eo - ei * eo1 / f
        e2 = ei2 / f ** 2 * eo - 2 * ei1 * eo1 / f ** 2 + ei * eo2 / f ** 2
        p, v, a = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for axis, waves in enumerate(self.waves):
            s = sum(A * math.sin(w * t + ph) for A, w, ph in waves)
            s1 = sum(A * w * math.cos(w * t + ph) for A, w, ph in waves)
            s2 = sum(-A * w * w * math.sin(w * t + ph) for A, w, ph in waves)
            k = getattr(self, "scale", 1.0)
            p[axis] = k * e * s
            v[axis] = k * (e1 * s + e * s1)
            a[axis] = k * (e2 * s + 2 * e1 * s1 + e * s2)
        return p, v, a

    def _square(self, t):
        per = self.corner_s + self.leg_s
        i = int(t // per)
        if i >= 4:  # the last hold, at the start corner
            return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        tau = t - i * per
        (n0, e0), (n1, e1) = self.corners[i], self.corners[i + 1]
        if tau < self.corner_s:
            return [n0, e0, 0.0], [0.0, 0.0, 0.0]
        u = (tau - self.corner_s) / self.leg_s
        dn, de = (n1 - n0) / self.leg_s, (e1 - e0) / self.leg_s
        return [n0 + (n1 - n0) * u, e0 + (e1 - e0) * u, 0.0], [dn, de, 0.0]

    def segment_at(self, t):
        for name, t0, t1 in self.segments:
            if t0 <= t < t1:
                return name, t0
        return "hold", self.segments[-1][1] if self.segments else 0.0

    def sample(self, t):
        seg, t0 = self.segment_at(max(0.0, t))
        tau = max(0.0, t) - t0
        zero = [0.0, 0.0, 0.0]
        if seg == "square":
            p, v = self._square(tau)
            return seg, p, v, zero, MASK_POS_VEL
        if seg == "random":
            p, v, a = self._random(tau)
            return seg, p, v, a, MASK_POS_VEL_ACC
        if seg == "fence":
            return seg, list(self.fence_target), zero, zero, MASK_POS
        return "hold", zero, zero, zero, MASK_POS_VEL

    def describe(self):
        return {"segments": [{"name": n, "from_s": round(a, 3), "to_s": round(b, 3)}
                             for n, a, b in self.segments],
                "square": {"side_m": self.side, "speed_mps": self.speed, "corner_hold_s": self.corner_s},
                "random": {"seconds": self.random_s, "seed": self.seed, "bound_m": self.bound_m,
                           "vmax_mps": self.vmax, "fade_s": self.fade_s, "scale": round(self.scale, 4),
                           "waves_per_axis_amp_omega_phase": [
                               [[round(self.scale * A, 4), round(w, 4), round(ph, 4)] for A, w, ph in ws]
                               for ws in self.waves]},
                "hold_s": self.hold_s, "duration_s": round(self.duration, 3)}


# ---------------------------------------------------------------------------
# Talking to the daemon.

def _name(msg):
    n = msg.name
    return (n.decode(errors="replace") if isinstance(n, bytes) else n).rstrip("\x00")


class Daemon:
    """What we heard from irl-pilot on its ground-station link."""

    def __init__(self, url, sysid=None):
        from pymavlink import mavutil
        self.mavutil = mavutil
        # we are a ground station: system 255, component 190 (MAV_COMP_ID_MISSIONPLANNER)
        self.m = mavutil.mavlink_connection(url, source_system=255, source_component=190,
                                            dialect="common", autoreconnect=True)
        self.sysid = sysid
        self.phase = None
        self.perr = None
        self.ref = None          # latest POSITION_TARGET_LOCAL_NED from the daemon
        self.ref_wall = None
        self.refs = []           # every POSITION_TARGET_LOCAL_NED: (wall, time_boot_ms, (n, e, d))
        self.ref_global = None   # latest POSITION_TARGET_GLOBAL_INT from the daemon
        # --global: (lat deg, lon deg, alt AMSL m, local NED of that point)
        self.global_anchor = None
        self.statustext = []     # (wall, severity, text)
        self.heard_daemon = False
        self._last_hb = 0.0

    def poll(self, timeout=0.0):
        """Read everything waiting (and up to `timeout` s for the first message);
        sends our 1 Hz GCS heartbeat."""
        now = time.monotonic()
        if now - self._last_hb >= 1.0 and self.heard_daemon:
            self._last_hb = now
            self.m.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, ACTIVE
        msg = self.m.recv_match(blocking=timeout > 0, timeout=timeout if timeout > 0 else None)
        while msg is not None:
            self._handle(msg)
            msg = self.m.recv_match(blocking=False)

    def _handle(self, msg):
        t = msg.get_type()
        if msg.get_srcComponent() != DAEMON_COMPONENT:
            return
        if self.sysid is not None and msg.get_srcSystem() != self.sysid:
            return
        if t == "HEARTBEAT":
            if self.sysid is None:
                self.sysid = msg.get_srcSystem()
            self.heard_daemon = True
        elif t == "NAMED_VALUE_FLOAT":
            if _name(msg) == "irl_phase":
                p = int(round(msg.value))
                if p != self.phase:
                    print("irl_phase %d (%s)" % (p, PHASES.get(p, "?")), file=sys.stderr, flush=True)
                self.phase = p
            elif _name(msg) == "irl_perr":
                self.perr = msg.value
        elif t == "POSITION_TARGET_LOCAL_NED":
            self.ref = msg
            self.ref_wall = time.monotonic()
            self.refs.append((self.ref_wall, msg.time_boot_ms, (msg.x, msg.y, msg.z)))
        elif t == "POSITION_TARGET_GLOBAL_INT":
            self.ref_global = msg
        elif t == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else msg.text
            self.statustext.append((time.monotonic(), msg.severity, text.rstrip("\x00")))
            print("STATUSTEXT", msg.severity, text, file=sys.stderr, flush=True)

    def wait(self, what, cond, timeout):
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise SystemExit("timed out waiting for %s" % what)
            self.poll(0.2)

    def send_setpoint(self, time_boot_ms, pos, vel, acc, type_mask):
        if self.global_anchor is not None:
            # The same point in latitude and longitude, by pymavlink's own
            # flat-earth offsets from the anchor (not the daemon's projection).
            from pymavlink import mavextra
            lat0, lon0, alt0, local0 = self.global_anchor
            north, east, down = (pos[i] - local0[i] for i in range(3))
            lat, lon = mavextra.gps_offset(lat0, lon0, east, north)
            self.m.mav.set_position_target_global_int_send(
                int(time_boot_ms) & 0xFFFFFFFF, self.sysid, DAEMON_COMPONENT, MAV_FRAME_GLOBAL,
                type_mask, int(round(lat * 1e7)), int(round(lon * 1e7)), alt0 - down,
                vel[0], vel[1], vel[2], acc[0], acc[1], acc[2], 0.0, 0.0)
            return
        self.m.mav.set_position_target_local_ned_send(
            int(time_boot_ms) & 0xFFFFFFFF, self.sysid, DAEMON_COMPONENT, MAV_FRAME_LOCAL_NED,
            type_mask, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2], acc[0], acc[1], acc[2],
            0.0, 0.0)


def stream(daemon, path, anchor, rate=20.0, stop_at=None, after_stop_s=10.0, on_row=None):
    """Send path.sample(t) + anchor at `rate` Hz (wall clock) until the path
    ends (or `stop_at` s: then keep listening `after_stop_s` s, sending
    nothing). Returns the rows: (wall, t, segment, sent_pos, ref_pos or None,
    ref_vel or None, sent) - one per tick."""
    rows = []
    t_start = time.monotonic()
    end = path.duration if stop_at is None else min(stop_at + after_stop_s, path.duration + 60)
    k = 0
    while True:
        tick = t_start + k / rate
        now = time.monotonic()
        if tick > now:
            daemon.poll(tick - now)   # listen while we wait for the tick
            continue
        t = tick - t_start
        if t > end:
            break
        seg, p, v, a, mask = path.sample(t)
        pos = [anchor[i] + p[i] for i in range(3)]
        sent = stop_at is None or t < stop_at
        if sent:
            daemon.send_setpoint((now - t_start) * 1e3, pos, v, a, mask)
        r = daemon.ref
        row = (now, t, seg if sent else "stopped", pos,
               (r.x, r.y, r.z) if r is not None else None,
               (r.vx, r.vy, r.vz) if r is not None else None, sent)
        rows.append(row)
        if on_row is not None:
            on_row(row)
        k += 1
        daemon.poll()
    return rows


def summarise(rows):
    """Per segment: how many setpoints, and how far the daemon's shaped reference
    was from what we sent (RMS / max 3-D, m)."""
    out = {}
    for seg in sorted({r[2] for r in rows}):
        sel = [r for r in rows if r[2] == seg]
        d = [math.dist(r[3], r[4]) for r in sel if r[4] is not None]
        out[seg] = {"ticks": len(sel), "from_s": round(sel[0][1], 3), "to_s": round(sel[-1][1], 3),
                    "ref_minus_sent_rms_m": round(math.sqrt(sum(x * x for x in d) / len(d)), 4) if d else None,
                    "ref_minus_sent_max_m": round(max(d), 4) if d else None}
    return out


def write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "segment", "sent", "sent_n", "sent_e", "sent_d",
                    "ref_n", "ref_e", "ref_d", "ref_vn", "ref_ve", "ref_vd"])
        for wall, t, seg, pos, ref, refv, sent in rows:
            w.writerow(["%.3f" % t, seg, int(sent)] + ["%.4f" % x for x in pos] +
                       (["%.4f" % x for x in ref] if ref else ["", "", ""]) +
                       (["%.4f" % x for x in refv] if refv else ["", "", ""]))


def build_path(a):
    return UserPath(side=a.side, speed=a.speed, corner_s=a.corner_s, random_s=a.random_s,
                    seed=a.seed, hold_s=a.hold_s)


def run(a, daemon=None, path=None, stop_at=None, on_row=None):
    """main() as a function: returns (summary, rows)."""
    daemon = daemon or Daemon(a.url, a.sysid)
    path = path or build_path(a)
    print("waiting for the daemon's heartbeat on %s" % a.url, file=sys.stderr, flush=True)
    daemon.wait("the daemon's heartbeat (component 191)", lambda: daemon.heard_daemon, a.timeout)
    print("daemon: system %d; waiting for irl_phase 2 (learned)" % daemon.sysid,
          file=sys.stderr, flush=True)
    daemon.wait("irl_phase = 2 (learned)", lambda: daemon.phase == 2, a.timeout)
    # the start point: the daemon's reference now (or the first one we hear)
    daemon.wait("POSITION_TARGET_LOCAL_NED from the daemon", lambda: daemon.ref is not None, 10)
    anchor = [daemon.ref.x, daemon.ref.y, daemon.ref.z]
    if a.use_global:
        # The anchor in latitude and longitude: the daemon publishes its
        # reference both ways (it knows the vehicle's GPS_GLOBAL_ORIGIN).
        daemon.ref_global = None
        daemon.wait("POSITION_TARGET_GLOBAL_INT from the daemon",
                    lambda: daemon.ref_global is not None, 10)
        g, r = daemon.ref_global, daemon.ref
        anchor = [r.x, r.y, r.z]
        daemon.global_anchor = (g.lat_int * 1e-7, g.lon_int * 1e-7, g.alt, list(anchor))
        print("anchor (global) %.7f %.7f %.2f m AMSL" % daemon.global_anchor[:3],
              file=sys.stderr, flush=True)
    print("anchor (NED) %.2f %.2f %.2f; streaming %.0f s at %g Hz"
          % (anchor[0], anchor[1], anchor[2], path.duration, a.rate), file=sys.stderr, flush=True)
    t0_wall = time.monotonic()
    rows = stream(daemon, path, anchor, a.rate, stop_at=stop_at, on_row=on_row)
    if a.csv:
        write_csv(a.csv, rows)
    # Did the daemon take our setpoints? Its reference should have moved along
    # the square (2 m); if it stayed where it was, the setpoints did not reach
    # it (link.gcs_url, mission.setpoint_sources, the system id).
    moved = max((math.dist(r[4], anchor) for r in rows if r[4] is not None), default=0.0)
    followed = moved > 0.5 * min(path.side, path.bound_m)
    if not followed:
        print("WARNING: the daemon's reference stayed within %.2f m of the start: it did not "
              "follow the setpoints" % moved, file=sys.stderr, flush=True)
    summary = {"sysid": daemon.sysid, "anchor_ned_m": [round(x, 4) for x in anchor],
               "daemon_followed": followed, "daemon_ref_max_move_m": round(moved, 3),
               "frame": "global" if a.use_global else "local_ned",
               "rate_hz": a.rate, "path": path.describe(), "setpoints_sent": sum(r[6] for r in rows),
               "wall_s": round(time.monotonic() - t0_wall, 2), "csv": a.csv,
               "segments": summarise(rows), "phase_at_end": daemon.phase,
               "statustext": [s[2] for s in daemon.statustext]}
    return summary, rows


def arg_parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--url", default="udpin:127.0.0.1:14561",
                    help="where the daemon's link.gcs_url sends to (default %(default)s)")
    ap.add_argument("--sysid", type=int, help="the vehicle's system id (default: the daemon's)")
    ap.add_argument("--side", type=float, default=2.0, help="square side, m")
    ap.add_argument("--speed", type=float, default=1.0, help="square speed, m/s")
    ap.add_argument("--corner-s", type=float, default=1.0, help="hold at each corner, s")
    ap.add_argument("--random-s", type=float, default=60.0, help="random path, s (0: none)")
    ap.add_argument("--seed", type=int, default=1, help="random path's phases")
    ap.add_argument("--rate", type=float, default=20.0, help="setpoints per second")
    ap.add_argument("--hold-s", type=float, default=10.0, help="hold at the start point at the end, s")
    ap.add_argument("--timeout", type=float, default=600.0, help="wait for the daemon / learning, s")
    ap.add_argument("--global", dest="use_global", action="store_true",
                    help="send SET_POSITION_TARGET_GLOBAL_INT (latitude, longitude, AMSL) instead")
    ap.add_argument("--csv", default="fly_square.csv", help="log of what was sent (default %(default)s)")
    return ap


def main():
    a = arg_parser().parse_args()
    summary, _ = run(a)
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
