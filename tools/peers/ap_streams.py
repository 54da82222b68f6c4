#!/usr/bin/env python3
"""ArduCopter SITL: which state messages a companion can get on SERIAL1 with
SET_MESSAGE_INTERVAL, the COMMAND_ACK, the rate achieved (vehicle clock), the
time stamps of LOCAL_POSITION_NED vs ATTITUDE_QUATERNION (can they be joined
into one state?), and the units of the IMU messages (vehicle on the ground,
level: specific force is (0, 0, -g) in FRD).

    python3 tools/peers/ap_streams.py [--instance 9] [--speedup 5] [--rates 50,100,200,400]

Prints one JSON object on stdout.
"""

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peer  # noqa: E402
from peer import Stack, RESULT, log, mavlink  # noqa: E402

MSGS = {
    "LOCAL_POSITION_NED": (32, "time_boot_ms", 1e-3),
    "ATTITUDE_QUATERNION": (31, "time_boot_ms", 1e-3),
    "ATTITUDE": (30, "time_boot_ms", 1e-3),
    "HIGHRES_IMU": (105, "time_usec", 1e-6),
    "SCALED_IMU": (26, "time_boot_ms", 1e-3),
    "RAW_IMU": (27, "time_usec", 1e-6),
    "EXTENDED_SYS_STATE": (245, None, None),
    "ODOMETRY": (331, "time_usec", 1e-6),
}


class Clock:
    """Vehicle clock from SYSTEM_TIME.time_boot_ms (requested at 20 Hz)."""

    def __init__(self, link):
        self.t = None
        link.subscribe("SYSTEM_TIME", self._cb)

    def _cb(self, m, now):
        self.t = m.time_boot_ms * 1e-3

    def sleep_vehicle(self, dt):
        t0 = self.t
        while self.t is None or t0 is None or self.t - t0 < dt:
            time.sleep(0.01)
            if t0 is None:
                t0 = self.t


def measure(link, clock, name, window_s):
    """Collect messages of `name` over window_s of vehicle time."""
    got = []

    def cb(m, now):
        got.append(m)
    link.subscribe(name, cb)
    t_start = clock.t
    clock.sleep_vehicle(window_s)
    t_end = clock.t
    link.unsubscribe(name, cb)
    return got, t_end - t_start


def rate_of(msgs, name, window):
    _, field, scale = MSGS[name]
    n = len(msgs)
    out = {"count": n, "rate_hz_by_count": round(n / window, 1) if window > 0 else None}
    if field and n >= 2:
        stamps = [getattr(m, field) * scale for m in msgs]
        uniq = sorted(set(stamps))
        span = uniq[-1] - uniq[0]
        out["unique_stamps"] = len(uniq)
        out["rate_hz_by_stamp"] = round((len(uniq) - 1) / span, 1) if span > 0 else None
        gaps = [b - a for a, b in zip(uniq, uniq[1:])]
        if gaps:
            out["gap_ms_min_max"] = [round(min(gaps) * 1e3, 2), round(max(gaps) * 1e3, 2)]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--instance", type=int, default=9)
    ap.add_argument("--speedup", type=float, default=5)
    ap.add_argument("--rates", default="50,100,200,400")
    ap.add_argument("--window", type=float, default=5.0, help="vehicle seconds per measurement")
    ap.add_argument("--workdir")
    a = ap.parse_args()
    rates = [float(r) for r in a.rates.split(",")]
    res = {"stack": "ArduCopter SITL", "instance": a.instance, "speedup": a.speedup,
           "port": "SERIAL1 tcp %d" % (5762 + 10 * a.instance), "window_vehicle_s": a.window}
    with Stack("ardupilot", a.instance, speedup=a.speedup, workdir=a.workdir) as st:
        link = st.link()
        hb = link.wait_autopilot(60)
        res["autopilot"] = hb.autopilot
        ver = link.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148)  # AUTOPILOT_VERSION
        res["system_time_ack"] = RESULT[link.set_message_interval(2, 20)]
        clock = Clock(link)
        while clock.t is None:
            time.sleep(0.05)
        # Turn everything under test off first (the SRn defaults of SERIAL1 may stream some).
        for name, (mid, _, _) in MSGS.items():
            link.set_message_interval(mid, -1)
        # LOCAL_POSITION_NED appears only once the EKF has an origin: wait for it.
        link.set_message_interval(32, 10)
        log("waiting for LOCAL_POSITION_NED (EKF origin)")
        if link.wait("LOCAL_POSITION_NED", timeout=120) is None:
            raise RuntimeError("no LOCAL_POSITION_NED")
        link.set_message_interval(32, -1)
        res["vehicle_time_at_origin_s"] = clock.t
        per = {}
        for name, (mid, _, _) in MSGS.items():
            per[name] = {}
            for r in rates:
                result = link.set_message_interval(mid, r)
                clock.sleep_vehicle(0.5)
                msgs, win = measure(link, clock, name, a.window)
                e = {"ack": RESULT.get(result)}
                e.update(rate_of(msgs, name, win))
                per[name]["%g" % r] = e
                log(name, r, e)
                if result != 0 and not msgs:
                    break
            # what a GET of the interval says: MESSAGE_INTERVAL reply
            gi = link.command(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mid)[0]
            mi = link.last.get("MESSAGE_INTERVAL")
            per[name]["get_interval"] = {"ack": RESULT.get(gi),
                                         "interval_us": mi.interval_us if mi and mi.message_id == mid else None}
            link.set_message_interval(mid, -1)
        res["per_message"] = per

        # All the daemon would ask for at once (100 Hz each, ESS 5 Hz).
        together = {}
        want = {"LOCAL_POSITION_NED": 100, "ATTITUDE_QUATERNION": 100, "SCALED_IMU": 100,
                "EXTENDED_SYS_STATE": 5}
        for name, r in want.items():
            link.set_message_interval(MSGS[name][0], r)
        clock.sleep_vehicle(0.5)
        coll = {n: [] for n in want}
        cbs = {}
        for n in want:
            cbs[n] = (lambda n: lambda m, now: coll[n].append(m))(n)
            link.subscribe(n, cbs[n])
        t0 = clock.t
        clock.sleep_vehicle(a.window)
        win = clock.t - t0
        for n in want:
            link.unsubscribe(n, cbs[n])
            together[n] = dict(requested_hz=want[n], **rate_of(coll[n], n, win))
        res["together_100hz"] = together

        # Join LOCAL_POSITION_NED and ATTITUDE_QUATERNION by time_boot_ms.
        lp = [m.time_boot_ms for m in coll["LOCAL_POSITION_NED"]]
        aq = sorted(set(m.time_boot_ms for m in coll["ATTITUDE_QUATERNION"]))
        same = sum(1 for t in lp if t in set(aq))
        offs = []
        for t in lp:
            best = min(aq, key=lambda s: abs(s - t))
            offs.append(t - best)
        # order on the wire: does ATTITUDE_QUATERNION with the same stamp come before?
        res["join_lpn_aq"] = {
            "lpn_count": len(lp), "aq_count": len(aq),
            "lpn_with_equal_aq_stamp": same,
            "offset_ms_lpn_minus_nearest_aq": {"min": min(offs), "max": max(offs),
                                               "mean": round(peer.mean(offs), 3)},
        }
        # Units: on the ground, level.
        imu = coll["SCALED_IMU"]
        if imu:
            res["scaled_imu_on_ground"] = {
                "xacc_mean": round(peer.mean(m.xacc for m in imu), 2),
                "yacc_mean": round(peer.mean(m.yacc for m in imu), 2),
                "zacc_mean": round(peer.mean(m.zacc for m in imu), 2),
                "xgyro_mean": round(peer.mean(m.xgyro for m in imu), 2),
                "unit_note": "xacc..zacc mG, xgyro mrad/s (MAVLink spec); zacc ~ -1000 "
                             "means FRD specific force -1 g when level",
            }
        for name in ("HIGHRES_IMU", "RAW_IMU"):
            m = link.last.get(name)
            if m is not None:
                res["last_" + name] = {k: getattr(m, k) for k in
                                       ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro")}
        link.close()
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
