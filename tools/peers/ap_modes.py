#!/usr/bin/env python3
"""ArduCopter SITL without RC: the companion's mode sequence and what each
hand-back mode does.

    python3 tools/peers/ap_modes.py [--instance 9] [--speedup 5]

1. GUID_OPTIONS = 8 (PARAM_SET, echo checked); reads MOT_THST_HOVER,
   MOT_HOVER_LEARN, GUID_TIMEOUT.
2. GUIDED -> arm -> NAV_TAKEOFF (2 m) -> GUIDED_NOGPS with SET_ATTITUDE_TARGET
   streamed once per LOCAL_POSITION_NED (50 Hz vehicle clock). The attitude
   and thrust come from a small companion controller (level-hold PD on
   position through tilt, PI on altitude through thrust): the PI integrator
   and the mean thrust over the last seconds are the hover thrust flown.
   Run with type_mask 0 (rates given, 0) and with type_mask 7 (rates ignored).
3. Open loop: thrust = MOT_THST_HOVER (as read) for 2 s: vertical acceleration.
4. Stop the SET_ATTITUDE_TARGET stream in GUIDED_NOGPS after 0.5 s of a 3 deg
   roll target: what happens (hold of the last target, timeout, level,
   altitude), with the default GUID_TIMEOUT and with 1.5 s.
5. Hand-backs from GUIDED_NOGPS hover (no new targets): GUIDED, BRAKE, LOITER
   (ended early if it descends), LAND.
LOCAL_POSITION_NED / ATTITUDE_QUATERNION time stamps in flight are joined too.
Prints one JSON object on stdout (all numbers measured; vehicle clock).
"""

import argparse
import json
import math
import os
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peer  # noqa: E402
from peer import Stack, RESULT, log, mavlink  # noqa: E402

G = 9.80665
GUIDED, LOITER, LAND, BRAKE, NOGPS = 4, 5, 9, 17, 20


class Flight:
    """State collection and the companion attitude controller (one setpoint per state)."""

    def __init__(self, link):
        self.link = link
        self.lock = threading.Lock()
        self.att = None          # last ATTITUDE_QUATERNION
        self.aq_stamps = []
        self.lpn_stamps = []
        self.rec = None          # list of samples while recording
        self.ctrl = None         # dict: controller parameters, or None = send nothing
        self.sent = 0
        link.subscribe("ATTITUDE_QUATERNION", self._aq)
        link.subscribe("LOCAL_POSITION_NED", self._lpn)

    def _aq(self, m, now):
        self.att = m
        if len(self.aq_stamps) < 20000:
            self.aq_stamps.append(m.time_boot_ms)

    def _lpn(self, m, now):
        with self.lock:
            if len(self.lpn_stamps) < 20000:
                self.lpn_stamps.append(m.time_boot_ms)
            self.t = m.time_boot_ms * 1e-3
            thrust = None
            c = self.ctrl
            if c is not None:
                thrust = self._control(c, m)
            if self.rec is not None:
                q = self.att.q1, self.att.q2, self.att.q3, self.att.q4
                w, x, y, z = q
                tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))
                self.rec.append((self.t, m.x, m.y, m.z, m.vx, m.vy, m.vz, tilt,
                                 self.link.heartbeat_mode, thrust))

    def _control(self, c, m):
        if c.get("fixed_thrust") is not None:
            thrust = c["fixed_thrust"]
            roll, pitch = c.get("roll", 0.0), 0.0
        else:
            dt = 0.0 if c.get("t_last") is None else self.t - c["t_last"]
            c["t_last"] = self.t
            ez = m.z - c["z_ref"]                   # > 0: below the target
            c["ti"] += c["ki"] * ez * dt
            thrust = c["ti"] + c["kp"] * ez + c["kd"] * m.vz
            # horizontal: desired accel (NED), tilt from it, yaw held
            an = -0.8 * (m.x - c["n_ref"]) - 1.2 * m.vx
            ae = -0.8 * (m.y - c["e_ref"]) - 1.2 * m.vy
            an, ae = max(-2, min(2, an)), max(-2, min(2, ae))
            cy, sy = math.cos(c["yaw"]), math.sin(c["yaw"])
            fwd, right = cy * an + sy * ae, -sy * an + cy * ae
            pitch, roll = -fwd / G, right / G
        thrust = max(0.0, min(1.0, thrust))
        q = peer.q_from_euler(roll, pitch, c["yaw"])
        self.link.send_attitude_target(m.time_boot_ms, q, (0.0, 0.0, 0.0), thrust,
                                       type_mask=c["type_mask"])
        self.sent += 1
        return thrust

    def start_record(self):
        with self.lock:
            self.rec = []

    def stop_record(self):
        with self.lock:
            r, self.rec = self.rec, None
        return r

    def sleep_vehicle(self, dt):
        t0 = self.t
        last, wall = self.t, time.monotonic()
        while self.t - t0 < dt:
            time.sleep(0.005)
            if self.link.errors:
                raise RuntimeError("callback failed: " + self.link.errors[0])
            if self.t != last:
                last, wall = self.t, time.monotonic()
            elif time.monotonic() - wall > 10:
                raise RuntimeError("no LOCAL_POSITION_NED for 10 s (wall)")


def summarize(rec):
    if not rec:
        return None
    t0, n0, e0, d0 = rec[0][0], rec[0][1], rec[0][2], rec[0][3]
    z_alt = [-(r[3]) for r in rec]
    horiz = [math.hypot(r[1] - n0, r[2] - e0) for r in rec]
    spd = [math.hypot(r[4], r[5]) for r in rec]
    modes = []
    for r in rec:
        name = peer.mode_name("ardupilot", r[8])
        if not modes or modes[-1][1] != name:
            modes.append((round(r[0] - t0, 2), name))
    return {"duration_s": round(rec[-1][0] - t0, 2), "alt_start_m": round(z_alt[0], 3),
            "alt_end_m": round(z_alt[-1], 3), "alt_min_m": round(min(z_alt), 3),
            "alt_max_m": round(max(z_alt), 3), "horizontal_drift_end_m": round(horiz[-1], 3),
            "horizontal_drift_max_m": round(max(horiz), 3), "speed_h_max_mps": round(max(spd), 3),
            "vz_min_max_mps": [round(min(r[6] for r in rec), 3), round(max(r[6] for r in rec), 3)],
            "tilt_max_deg": round(max(r[7] for r in rec), 2), "modes_seen": modes}


def descent_rate(rec, t_from, t_to):
    sel = [r for r in rec if t_from <= r[0] - rec[0][0] <= t_to]
    return round(peer.mean(r[6] for r in sel), 3) if sel else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--instance", type=int, default=9)
    ap.add_argument("--speedup", type=float, default=5)
    ap.add_argument("--alt", type=float, default=2.0)
    ap.add_argument("--workdir")
    a = ap.parse_args()
    out = {"stack": "ArduCopter SITL", "speedup": a.speedup, "takeoff_alt_m": a.alt}
    with Stack("ardupilot", a.instance, speedup=a.speedup, workdir=a.workdir) as st:
        link = st.link()
        link.wait_autopilot(60)
        for mid, hz in ((32, 50), (31, 50), (30, 10), (245, 5), (193, 5), (74, 10), (36, 10)):
            link.set_message_interval(mid, hz)
        params = {}
        for p in ("GUID_OPTIONS", "GUID_TIMEOUT", "MOT_THST_HOVER", "MOT_HOVER_LEARN",
                  "MOT_THST_EXPO", "FS_THR_ENABLE", "FS_GCS_ENABLE", "FS_OPTIONS",
                  "PILOT_SPEED_DN", "PILOT_SPEED_UP", "LAND_SPEED", "WPNAV_SPEED_DN"):
            params[p] = link.param_get(p)
        out["params_at_boot"] = params
        out["guid_options_set_echo"] = link.param_set("GUID_OPTIONS", 8)
        fl = Flight(link)
        log("waiting for the EKF")
        if not peer.ap_wait_ready(link, 180):
            raise RuntimeError("EKF never ready")
        peer.ap_takeoff(link, a.alt)
        fl.sleep_vehicle(3.0)
        lp = link.last["LOCAL_POSITION_NED"]
        yaw = link.last["ATTITUDE"].yaw
        hover0 = link.param_get("MOT_THST_HOVER")
        out["mot_thst_hover_after_takeoff"] = hover0

        def hover_ctrl(type_mask):
            lp = link.last["LOCAL_POSITION_NED"]
            return {"type_mask": type_mask, "z_ref": -a.alt, "n_ref": lp.x, "e_ref": lp.y,
                    "yaw": yaw, "ti": hover0, "kp": 0.07, "kd": 0.07, "ki": 0.04}

        def enter_nogps(type_mask):
            fl.ctrl = hover_ctrl(type_mask)
            fl.sleep_vehicle(0.2)
            r = link.set_mode(NOGPS)
            ok = link.wait_mode(NOGPS, 5)
            return RESULT.get(r), ok

        # --- hover in GUIDED_NOGPS, type_mask 0 and 7 ---
        hov = {}
        for tm in (0, 7):
            ack, ok = enter_nogps(tm)
            fl.start_record()
            fl.sleep_vehicle(20.0)
            rec = fl.stop_record()
            last = [r for r in rec if r[0] - rec[0][0] >= 12.0]
            hov["type_mask_%d" % tm] = {
                "mode_ack": ack, "in_guided_nogps": ok, "summary": summarize(rec),
                "thrust_mean_last_8s": round(peer.mean(r[9] for r in last), 4),
                "thrust_std_last_8s": round(peer.std(r[9] for r in last), 4),
                "pi_integrator": round(fl.ctrl["ti"], 4),
                "alt_err_mean_last_8s_m": round(peer.mean(-r[3] - a.alt for r in last), 4),
                "mot_thst_hover_now": link.param_get("MOT_THST_HOVER")}
            log("hover", tm, hov["type_mask_%d" % tm])
        out["guided_nogps_hover"] = hov
        th_hover = hov["type_mask_0"]["thrust_mean_last_8s"]

        # join of LOCAL_POSITION_NED and ATTITUDE_QUATERNION stamps in flight
        lps = fl.lpn_stamps[-1000:]
        aqs = set(fl.aq_stamps)
        out["join_in_flight_50hz"] = {"lpn": len(lps),
                                      "with_equal_aq_stamp": sum(1 for t in lps if t in aqs)}

        # --- open loop: thrust = MOT_THST_HOVER read now ---
        hov_param = link.param_get("MOT_THST_HOVER")
        c = hover_ctrl(0)
        c["fixed_thrust"] = hov_param
        fl.ctrl = c
        fl.start_record()
        fl.sleep_vehicle(2.0)
        rec = fl.stop_record()
        vz = [(r[0], r[6]) for r in rec]
        # least-squares slope of vz(t): vertical acceleration (NED, + = down)
        tm_ = peer.mean(t for t, _ in vz)
        vm_ = peer.mean(v for _, v in vz)
        slope = sum((t - tm_) * (v - vm_) for t, v in vz) / sum((t - tm_) ** 2 for t, _ in vz)
        out["open_loop_thrust_at_mot_thst_hover"] = {
            "thrust": hov_param, "accel_down_mps2": round(slope, 3),
            "alt_change_m": round(-(rec[-1][3] - rec[0][3]), 3)}
        # back to hover
        fl.ctrl = hover_ctrl(0)
        fl.ctrl["ti"] = th_hover
        fl.sleep_vehicle(6.0)

        # --- stream stops in GUIDED_NOGPS ---
        # A 3 deg roll target for 0.5 s, then no more SET_ATTITUDE_TARGET: is the
        # last target held, for how long, and what comes after? With the
        # default GUID_TIMEOUT and with GUID_TIMEOUT = 1.5 s.
        stops = {}
        for gt in (params["GUID_TIMEOUT"], 1.5):
            echo = link.param_set("GUID_TIMEOUT", float(gt))
            c = hover_ctrl(0)
            c["ti"] = th_hover
            fl.ctrl = c
            fl.sleep_vehicle(6.0)
            c = dict(hover_ctrl(0), fixed_thrust=th_hover, roll=math.radians(3.0))
            fl.ctrl = c
            fl.sleep_vehicle(0.5)
            fl.start_record()
            fl.ctrl = None   # no more SET_ATTITUDE_TARGET
            fl.sleep_vehicle(8.0)
            rec = fl.stop_record()
            t0 = rec[0][0]
            lvl = next((r[0] - t0 for r in rec if r[7] < 0.5), None)
            stops["GUID_TIMEOUT_%g" % gt] = {
                "param_echo": echo, "summary": summarize(rec),
                "tilt_deg_at_stop": round(rec[0][7], 2),
                "levelled_below_0.5deg_after_s": round(lvl, 2) if lvl is not None else None,
                "vz_mean_0_1s": descent_rate(rec, 0, 1.0),
                "vz_mean_after_timeout_plus_1s": descent_rate(rec, gt + 1.0, 8.0),
                "tilt_deg_by_s": [round(max(r[7] for r in rec if k <= r[0] - t0 < k + 1), 2)
                                  for k in range(8)],
                "hspeed_mps_by_s": [round(max(math.hypot(r[4], r[5]) for r in rec
                                              if k <= r[0] - t0 < k + 1), 3) for k in range(8)]}
            log("stream stop", stops["GUID_TIMEOUT_%g" % gt])
        link.param_set("GUID_TIMEOUT", float(params["GUID_TIMEOUT"]))
        out["stream_stop_in_guided_nogps"] = stops

        # --- hand-backs ---
        hb = {}

        def handback(mode, secs, stop_if_below=None):
            ack, ok = enter_nogps(0)
            fl.ctrl["ti"] = th_hover
            fl.sleep_vehicle(6.0)   # settle in GUIDED_NOGPS hover
            fl.start_record()
            fl.sleep_vehicle(0.3)
            r = link.set_mode(mode)
            fl.ctrl = None           # stream stops right after the ack, like the daemon
            t_end = fl.t + secs
            while fl.t < t_end:
                time.sleep(0.01)
                if stop_if_below is not None and -link.last["LOCAL_POSITION_NED"].z < stop_if_below:
                    break
            rec = fl.stop_record()
            s = {"nogps_entry_ack": ack, "ack": RESULT.get(r), "summary": summarize(rec),
                 "vz_mean_1_3s_after": descent_rate(rec, 1.3, 3.3),
                 "landed_state": link.last["EXTENDED_SYS_STATE"].landed_state,
                 "armed": link.armed}
            log("hand-back", peer.mode_name("ardupilot", mode), s)
            return s

        hb["GUIDED"] = handback(GUIDED, 15.0)
        hb["BRAKE"] = handback(BRAKE, 10.0)
        hb["LOITER"] = handback(LOITER, 6.0, stop_if_below=0.8)
        # rescue from LOITER: GUIDED and climb back
        link.set_mode(GUIDED)
        link.wait_mode(GUIDED, 3)
        if link.last["EXTENDED_SYS_STATE"].landed_state == 1 or not link.armed:
            hb["LOITER"]["note"] = "landed: re-arming and taking off again"
            peer.ap_takeoff(link, a.alt)
        else:
            lp = link.last["LOCAL_POSITION_NED"]
            link.send_position_target(lp.time_boot_ms, [lp.x, lp.y, -a.alt], [0, 0, 0], [0, 0, 0], yaw)
            t_end = fl.t + 15
            while fl.t < t_end and -link.last["LOCAL_POSITION_NED"].z < a.alt - 0.1:
                time.sleep(0.05)
        fl.sleep_vehicle(2.0)
        hb["LAND"] = handback(LAND, 15.0)
        out["hand_back_from_guided_nogps"] = hb
        out["setpoints_sent"] = fl.sent
        link.close()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
