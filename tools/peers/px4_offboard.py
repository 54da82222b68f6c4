#!/usr/bin/env python3
"""PX4 SITL (SIH): what a companion flying SET_ATTITUDE_TARGET in OFFBOARD
needs to know. Everything is measured on the running stack.

    python3 tools/peers/px4_offboard.py [--instance 8] [--skip-imu] [--skip-mass]

 1. Parameters (COM_OF_LOSS_T, COM_OBL_RC_ACT, MPC_THR_HOVER, SIH_*, ...).
 2. HIGHRES_IMU on the onboard link: default rate; SET_MESSAGE_INTERVAL
    100 Hz and 200 Hz: ACK and rate (time_usec stamps); specific-force noise
    on the ground (motors off) and hovering in AUTO.LOITER.
 3. OFFBOARD acceptance vs. how long the setpoint stream (SET_ATTITUDE_TARGET,
    50 Hz) ran before DO_SET_MODE: 0.1, 0.3, 0.5, 1.0, 1.5 s (one try each,
    back to AUTO.LOITER and 4 s without stream in between).
 4. Hover in OFFBOARD under a companion controller (PI on altitude through
    thrust): the thrust that hovers, against MPC_THR_HOVER.
 5. type_mask 7 (rates ignored) vs 0 (rates given: a marker 0.0123 /
    -0.0123 / 0 rad/s) vs 3 (roll/pitch rates ignored, yaw rate given):
    vehicle_rates_setpoint / vehicle_attitude_setpoint samples
    (px4-listener) and their rates (px4-uorb top).
 6. thrust vs thrust_body: thrust 0.45 + thrust_body (0, 0, -0.55), with
    type_mask 0 and with bit 32 (use thrust_body): what PX4 publishes.
 7. Hand-back to AUTO.LOITER while streaming, stream stopped: does it hold?
 8. SIH_MASS 1.0 -> 1.3 in flight under AUTO.LOITER: altitude drop, time to
    recover, hover_thrust_estimate.
 9. Offboard loss: in OFFBOARD, stop the stream: when and to what PX4 goes,
    with COM_OBL_RC_ACT = 5 (Hold) and then with the default (0).
Prints one JSON object on stdout.
"""

import argparse
import json
import math
import os
import re
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peer  # noqa: E402
from peer import Stack, RESULT, log, mavlink, px4_mode  # noqa: E402

OFFBOARD = px4_mode(6)
LOITER = px4_mode(4, 3)
ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def uorb_rates(st, topics):
    txt = ANSI.sub("", st.shell("uorb", "top", "-1", timeout=10))
    out = {}
    for line in txt.splitlines():
        f = line.split()
        if len(f) >= 4 and f[0] in topics:
            out.setdefault(f[0], {})[f[1]] = int(f[3])
    return out


def listener(st, topic):
    txt = st.shell("listener", topic, timeout=5)
    d = {}
    for line in txt.splitlines():
        line = line.strip()
        if ":" not in line:
            continue
        k, v = line.split(":", 1)
        v = v.strip()
        if v.startswith("["):
            try:
                d[k] = [float(x) for x in v[1:v.index("]")].split(",")]
            except ValueError:
                d[k] = v
        else:
            try:
                d[k] = float(v.split()[0])
            except (ValueError, IndexError):
                d[k] = v
    return d


class Streamer:
    """SET_ATTITUDE_TARGET at `rate` Hz (wall = vehicle clock on PX4 SIH at 1x),
    with an optional altitude PI and horizontal PD (through tilt)."""

    def __init__(self, link, rate=50.0):
        self.link, self.rate = link, rate
        self.on = False
        self.cfg = None
        self.sent = 0
        self.thrust = None
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    def start(self, **cfg):
        self.cfg = cfg
        self.cfg.setdefault("t_last", None)
        self.on = True

    def stop(self):
        self.on = False

    def _run(self):
        period = 1.0 / self.rate
        nxt = time.monotonic()
        while True:
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
            if not self.on:
                continue
            c = self.cfg
            lp = self.link.last.get("LOCAL_POSITION_NED")
            roll = pitch = 0.0
            thrust = c["thrust"]
            now = time.monotonic()
            if c.get("pi") and lp is not None:
                dt = 0.0 if c["t_last"] is None else now - c["t_last"]
                c["t_last"] = now
                ez = lp.z - c["z_ref"]
                c["ti"] += 0.05 * ez * dt
                thrust = c["ti"] + 0.1 * ez + 0.1 * lp.vz
                an = -0.8 * (lp.x - c["n_ref"]) - 1.2 * lp.vx
                ae = -0.8 * (lp.y - c["e_ref"]) - 1.2 * lp.vy
                an, ae = max(-2, min(2, an)), max(-2, min(2, ae))
                cy, sy = math.cos(c["yaw"]), math.sin(c["yaw"])
                fwd, right = cy * an + sy * ae, -sy * an + cy * ae
                pitch, roll = -fwd / 9.80665, right / 9.80665
            thrust = max(0.0, min(1.0, thrust))
            self.thrust = thrust
            q = peer.q_from_euler(roll, pitch, c["yaw"])
            ms = int(now * 1000) & 0xFFFFFFFF
            self.link.send_attitude_target(ms, q, c.get("rates", (0.0, 0.0, 0.0)), thrust,
                                           type_mask=c.get("type_mask", 0),
                                           thrust_body=c.get("thrust_body", (0.0, 0.0, 0.0)))
            self.sent += 1


def imu_window(link, secs):
    got = []
    cb = lambda m, now: got.append(m)  # noqa: E731
    link.subscribe("HIGHRES_IMU", cb)
    time.sleep(secs)
    link.unsubscribe("HIGHRES_IMU", cb)
    if len(got) < 3:
        return {"count": len(got)}
    st = sorted(set(m.time_usec for m in got))
    return {"count": len(got), "rate_hz_by_stamp": round((len(st) - 1) / ((st[-1] - st[0]) * 1e-6), 1),
            "acc_mean_frd_mps2": [round(peer.mean(getattr(m, a) for m in got), 3) for a in ("xacc", "yacc", "zacc")],
            "acc_std_frd_mps2": [round(peer.std(getattr(m, a) for m in got), 3) for a in ("xacc", "yacc", "zacc")],
            "gyro_std_radps": [round(peer.std(getattr(m, a) for m in got), 4) for a in ("xgyro", "ygyro", "zgyro")],
            "fields_updated_last": got[-1].fields_updated}


def track(link, secs, step=0.05):
    """Sample position / mode for secs; returns summary."""
    rows = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < secs:
        lp = link.last["LOCAL_POSITION_NED"]
        rows.append((time.monotonic() - t0, lp.x, lp.y, lp.z, lp.vz, link.heartbeat_mode, link.armed))
        time.sleep(step)
    modes = []
    for r in rows:
        n = peer.mode_name("px4", r[5])
        if not modes or modes[-1][1] != n:
            modes.append((round(r[0], 2), n))
    n0, e0, d0 = rows[0][1:4]
    return {"secs": secs, "alt_change_m": round(-(rows[-1][3] - d0), 3),
            "alt_min_change_m": round(min(-(r[3] - d0) for r in rows), 3),
            "horizontal_drift_m": round(math.hypot(rows[-1][1] - n0, rows[-1][2] - e0), 3),
            "horizontal_drift_max_m": round(max(math.hypot(r[1] - n0, r[2] - e0) for r in rows), 3),
            "alt_change_by_s_m": [round(-(next(r for r in rows if r[0] >= k)[3] - d0), 3)
                                  for k in range(int(secs))],
            "armed_end": rows[-1][6], "modes": modes}, rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--instance", type=int, default=8)
    ap.add_argument("--alt", type=float, default=2.0)
    ap.add_argument("--skip-imu", action="store_true")
    ap.add_argument("--skip-mass", action="store_true")
    ap.add_argument("--workdir")
    a = ap.parse_args()
    out = {"stack": "PX4 SITL SIH", "instance": a.instance}
    with Stack("px4", a.instance, workdir=a.workdir) as st:
        link = st.link()
        link.wait_autopilot(60)
        params = {}
        for p in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RC_IN_MODE", "NAV_RCL_ACT",
                  "COM_FAIL_ACT_T", "MPC_THR_HOVER", "MPC_USE_HTE", "THR_MDL_FAC",
                  "SIH_MASS", "SIH_T_MAX", "SIH_Q_MAX", "MIS_TAKEOFF_ALT", "MAV_1_MODE",
                  "MPC_THR_MIN", "MPC_THR_MAX"):
            params[p] = link.param_get(p)
            if isinstance(params[p], float):
                params[p] = round(params[p], 5)
        out["params"] = params
        hover_param = params["MPC_THR_HOVER"]
        if not peer.px4_wait_ready(link, 60):
            raise RuntimeError("PX4 not ready")

        # 2. HIGHRES_IMU
        if not a.skip_imu:
            imu = {"default_on_ground": imu_window(link, 3.0)}
            for hz in (100, 200):
                r = link.set_message_interval(105, hz)
                time.sleep(0.5)
                imu["set_%d_hz" % hz] = dict(ack=RESULT.get(r), **imu_window(link, 3.0))
            link.set_message_interval(105, 100)
            out["highres_imu"] = imu
            log("imu", imu)

        z_ground = peer.px4_takeoff(link, a.alt)
        yaw = link.last["ATTITUDE"].yaw
        if not a.skip_imu:
            time.sleep(2)
            out["highres_imu"]["hover_auto_loiter_100hz"] = imu_window(link, 10.0)
            log("imu hover", out["highres_imu"]["hover_auto_loiter_100hz"])

        sm = Streamer(link)
        lp = link.last["LOCAL_POSITION_NED"]
        hold = dict(z_ref=z_ground - a.alt, n_ref=lp.x, e_ref=lp.y, yaw=yaw)

        # 3. OFFBOARD acceptance vs stream time
        acc = {}
        for d in (0.1, 0.3, 0.5, 1.0, 1.5):
            sm.start(thrust=hover_param, type_mask=7, pi=True, ti=hover_param, **hold)
            time.sleep(d)
            r = link.set_mode(OFFBOARD, timeout=1.5)
            ok = link.wait_mode(OFFBOARD, 1.0)
            acc["%.1f_s" % d] = {"ack": RESULT.get(r), "in_offboard": ok}
            log("offboard after", d, acc["%.1f_s" % d])
            r2 = link.set_mode(LOITER)
            link.wait_mode(LOITER, 2)
            sm.stop()
            time.sleep(4.0)
        # retrying every 0.1 s from the stream start: time to the first ACCEPTED
        sm.start(thrust=hover_param, type_mask=7, pi=True, ti=hover_param, **hold)
        t0 = time.monotonic()
        tries = []
        while time.monotonic() - t0 < 5:
            r = link.set_mode(OFFBOARD, timeout=1.0)
            tries.append((round(time.monotonic() - t0, 2), RESULT.get(r)))
            if r == 0:
                break
            time.sleep(0.1)
        acc["retry_every_0.1s"] = {"first_accept_after_s": tries[-1][0] if tries[-1][1] == "ACCEPTED" else None,
                                   "tries": tries}
        out["offboard_acceptance"] = acc
        log("retry", acc["retry_every_0.1s"])
        link.wait_mode(OFFBOARD, 2)

        # 4. hover thrust in OFFBOARD (companion PI), type_mask 7
        time.sleep(15.0)
        thr = []
        t_end = time.monotonic() + 8
        while time.monotonic() < t_end:
            thr.append(sm.thrust)
            time.sleep(0.02)
        lp = link.last["LOCAL_POSITION_NED"]
        hte = listener(st, "hover_thrust_estimate")
        out["offboard_attitude_hover"] = {
            "thrust_mean_8s": round(peer.mean(thr), 4), "thrust_std_8s": round(peer.std(thr), 4),
            "pi_integrator": round(sm.cfg["ti"], 4), "alt_err_m": round((z_ground - lp.z) - a.alt, 3),
            "mpc_thr_hover": hover_param,
            "hover_thrust_estimate_in_offboard": {k: hte.get(k) for k in ("hover_thrust", "valid", "timestamp")}}
        log("hover", out["offboard_attitude_hover"])
        th_hover = sm.cfg["ti"]

        # 5. type_mask 0 (rates given) vs 7 (rates ignored)
        masks = {}
        marker = (0.0123, -0.0123, 0.0)
        for tm in (7, 0, 3):
            sm.cfg.update(type_mask=tm, rates=marker if tm != 7 else (0.0, 0.0, 0.0))
            time.sleep(1.0)
            rates = uorb_rates(st, ("vehicle_rates_setpoint", "vehicle_attitude_setpoint",
                                    "vehicle_thrust_setpoint", "vehicle_torque_setpoint"))
            samples = [listener(st, "vehicle_rates_setpoint") for _ in range(150)]
            marked = [s for s in samples if abs(s.get("roll", 9) - marker[0]) < 1e-4
                      and abs(s.get("pitch", 9) - marker[1]) < 1e-4]
            if tm == 3:  # roll/pitch rates ignored: look for the exact yaw rate 0 + zero roll/pitch
                marked = [s for s in samples if s.get("roll") == 0.0 and s.get("pitch") == 0.0]
            stamps = sorted(set(s.get("timestamp") for s in samples if "timestamp" in s))
            att = listener(st, "vehicle_attitude_setpoint")
            masks["type_mask_%d" % tm] = {
                "uorb_rates_hz": rates,
                "rates_setpoint_samples": len(samples),
                "samples_equal_to_the_sent_rates": len(marked),
                "example_marked": marked[0] if marked else None,
                "example_other": next((s for s in samples if s not in marked), None),
                "vehicle_attitude_setpoint": {k: att.get(k) for k in ("q_d", "thrust_body", "yaw_sp_move_rate")},
                "unique_stamps": len(stamps)}
            log("mask", tm, masks["type_mask_%d" % tm]["uorb_rates_hz"], len(marked))
        out["type_mask"] = masks
        sm.cfg.update(type_mask=7, rates=(0.0, 0.0, 0.0))
        time.sleep(1.0)

        # 6. thrust vs thrust_body (open loop, 0.4 s each, PI paused)
        tb = {}
        for name, tm in (("type_mask_7", 7), ("type_mask_7_plus_32_use_thrust_body", 7 | 32)):
            sm.cfg.update(pi=False, thrust=0.45, thrust_body=(0.0, 0.0, -0.55), type_mask=tm)
            time.sleep(0.3)
            att = listener(st, "vehicle_attitude_setpoint")
            ts = listener(st, "vehicle_thrust_setpoint")
            tb[name] = {"sent": {"thrust": 0.45, "thrust_body": [0, 0, -0.55]},
                        "vehicle_attitude_setpoint.thrust_body": att.get("thrust_body"),
                        "vehicle_thrust_setpoint.xyz": ts.get("xyz")}
            sm.cfg.update(pi=True, thrust=th_hover, thrust_body=(0.0, 0.0, 0.0), type_mask=7, t_last=None)
            time.sleep(3.0)
        out["thrust_field"] = tb
        log("thrust field", tb)
        time.sleep(3.0)

        # 7. hand-back to AUTO.LOITER while streaming, then stop the stream
        r = link.set_mode(LOITER)
        ok = link.wait_mode(LOITER, 2)
        sm.stop()
        s, _ = track(link, 10.0)
        out["hand_back_auto_loiter"] = {"ack": RESULT.get(r), "in_loiter": ok, **s}
        log("hand-back", out["hand_back_auto_loiter"])

        # 8. SIH_MASS 1.0 -> 1.3 in AUTO.LOITER
        if not a.skip_mass:
            hte0 = listener(st, "hover_thrust_estimate")
            echo = link.param_set("SIH_MASS", 1.3)
            s, rows = track(link, 15.0, step=0.02)
            d0 = rows[0][3]
            alt = [-(r[3] - d0) for r in rows]
            i_min = min(range(len(alt)), key=lambda i: alt[i])
            rec = next((rows[i][0] for i in range(i_min, len(rows)) if abs(alt[i]) < 0.05), None)
            hte1 = listener(st, "hover_thrust_estimate")
            out["sih_mass_step"] = {
                "param_echo": echo, "alt_drop_max_m": round(-alt[i_min], 3),
                "t_of_max_drop_s": round(rows[i_min][0], 2),
                "t_back_within_5cm_s": round(rec, 2) if rec is not None else None,
                "first_drop_over_2cm_s": next((round(r[0], 2) for r, z in zip(rows, alt) if z < -0.02), None),
                "hover_thrust_estimate_before": hte0.get("hover_thrust"),
                "hover_thrust_estimate_after_15s": hte1.get("hover_thrust"), **s}
            log("mass", out["sih_mass_step"])
            link.param_set("SIH_MASS", 1.0)
            time.sleep(8.0)

        # 9. offboard loss, with COM_OBL_RC_ACT = 5 (Hold) and then the default
        def loss(act):
            echo = link.param_set("COM_OBL_RC_ACT", act)
            if link.last["EXTENDED_SYS_STATE"].landed_state != 2:
                peer.px4_takeoff(link, a.alt)
            lp = link.last["LOCAL_POSITION_NED"]
            hold = dict(z_ref=lp.z, n_ref=lp.x, e_ref=lp.y, yaw=yaw)
            sm.start(thrust=th_hover, type_mask=7, pi=True, ti=th_hover, **hold)
            time.sleep(1.5)
            r = link.set_mode(OFFBOARD)
            ok = link.wait_mode(OFFBOARD, 2)
            time.sleep(3.0)
            # vehicle_status.nav_state polled at ~10 Hz (the heartbeat is 1 Hz)
            navs = []
            poll_on = [True]

            def poll():
                while poll_on[0]:
                    vs = listener(st, "vehicle_status")
                    navs.append((time.monotonic(), vs.get("nav_state"), vs.get("failsafe"),
                                 vs.get("arming_state")))
                    time.sleep(0.08)
            pt = threading.Thread(target=poll, daemon=True)
            pt.start()
            time.sleep(0.5)
            sm.stop()
            t_stop = time.monotonic()
            s, rows = track(link, 16.0)
            poll_on[0] = False
            pt.join()
            first_change = next((r_[0] for r_ in rows if (r_[5] >> 16) & 0xFF != 6), None)
            seq = []
            for t, ns, fs, arm in navs:
                if not seq or seq[-1][1:] != (ns, fs, arm):
                    seq.append((round(t - t_stop, 2), ns, fs, arm))
            res = {"com_obl_rc_act_echo": echo, "entry_ack": RESULT.get(r), "in_offboard": ok,
                   "left_offboard_heartbeat_s": round(first_change, 2) if first_change is not None else None,
                   "vehicle_status_seq": seq,
                   "seq_note": "(s after the last setpoint, nav_state, failsafe, arming_state); nav_state "
                               "14 OFFBOARD, 4 AUTO_LOITER, 2 POSCTL, 1 ALTCTL, 18 AUTO_LAND, 5 AUTO_RTL, "
                               "20 DESCEND; arming_state 2 armed, 1 disarmed", **s,
                   "landed_state_end": link.last["EXTENDED_SYS_STATE"].landed_state}
            log("loss", act, res)
            return res
        out["offboard_loss"] = {"com_of_loss_t": params["COM_OF_LOSS_T"],
                                "COM_OBL_RC_ACT_5": loss(5),
                                "COM_OBL_RC_ACT_%d_default" % params["COM_OBL_RC_ACT"]: loss(params["COM_OBL_RC_ACT"])}
        out["setpoints_sent"] = sm.sent
        link.close()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
