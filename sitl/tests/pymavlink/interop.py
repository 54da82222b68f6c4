#!/usr/bin/env python3
"""pymavlink against irl-sitl: an independent MAVLink 2 implementation checks
the wire format and the PX4 onboard-link behaviour.

Run by sitl/tests/pymavlink_interop.rs; by hand:
    irl-sitl --scenario sitl/scenarios/paper.yaml --link udpin:127.0.0.1:14600 --speed 4 &
    MAVLINK20=1 MAVLINK_DIALECT=common python3 sitl/tests/pymavlink/interop.py \
        --port 14600 --speed 4 --hover 0.49935 --mass 1.121

Exit code 0 = every check passed; otherwise the failed check is printed.
"""

import argparse
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "common")

from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
PX4_POSCTL = 3 << 16
PX4_AUTO_LOITER = 4 << 16 | 3 << 24
PX4_OFFBOARD = 6 << 16


class Check(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Check(what)
    print(f"ok: {what}", flush=True)


class Vehicle:
    def __init__(self, port, speed):
        self.speed = speed
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=191
        )
        self.time_boot_ms = 0
        self.z = 0.0
        self.vz = 0.0
        self.texts = []

    def heartbeat(self):
        self.conn.mav.heartbeat_send(
            M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE
        )

    def recv(self, types=None, timeout=2.0):
        """Next message of `types`, keeping the latest state and status texts."""
        deadline = time.time() + timeout
        while time.time() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            t = m.get_type()
            if t == "BAD_DATA":
                raise Check(f"pymavlink could not parse a frame: {m}")
            if hasattr(m, "time_boot_ms"):
                self.time_boot_ms = max(self.time_boot_ms, m.time_boot_ms)
            if t == "LOCAL_POSITION_NED":
                self.z, self.vz = m.z, m.vz
            if t == "STATUSTEXT":
                self.texts.append((m.severity, m.text))
            if types is None or t in types:
                return m
        return None

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        deadline = time.time() + 2.0
        while time.time() < deadline:
            m = self.recv(["COMMAND_ACK"], timeout=deadline - time.time())
            if m is not None and m.command == cmd:
                return m.result
        raise Check(f"no COMMAND_ACK for command {cmd}")

    def setpoint(self, thrust, q=(1.0, 0.0, 0.0, 0.0)):
        mask = (
            M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
        )
        self.conn.mav.set_attitude_target_send(
            self.time_boot_ms, 1, 1, mask, q, 0.0, 0.0, 0.0, thrust
        )

    def stream(self, sim_seconds, thrust_fn, hz=50.0):
        """Send setpoints at `hz` wall-clock for `sim_seconds` of simulation time."""
        t_end = self.time_boot_ms + sim_seconds * 1000.0
        period = 1.0 / hz
        next_send = time.time()
        while self.time_boot_ms < t_end:
            now = time.time()
            if now >= next_send:
                self.setpoint(thrust_fn())
                next_send += period
            self.recv(["LOCAL_POSITION_NED"], timeout=period)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, required=True)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--hover", type=float, required=True, help="expected MPC_THR_HOVER")
    ap.add_argument("--mass", type=float, required=True, help="expected SIH_MASS, kg")
    a = ap.parse_args()
    v = Vehicle(a.port, a.speed)
    v.heartbeat()

    # 1. heartbeat fields
    hb = v.recv(["HEARTBEAT"], timeout=3.0)
    check(hb is not None, "HEARTBEAT received")
    check(hb.get_msgbuf()[0] == 0xFD, "frames are MAVLink 2")
    check(hb.type == M.MAV_TYPE_QUADROTOR, "type QUADROTOR")
    check(hb.autopilot == M.MAV_AUTOPILOT_PX4, "autopilot PX4")
    check(hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1, "system 1, component 1")
    check(hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, "custom mode enabled")
    check(not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "disarmed at start")
    check(hb.custom_mode == PX4_AUTO_LOITER, "PX4 custom_mode AUTO.LOITER (as PX4 SITL boots)")
    check(hb.base_mode == 29, "base_mode 29 (custom, auto, guided, stabilize) as PX4 in AUTO")
    check(hb.system_status == M.MAV_STATE_STANDBY, "system_status STANDBY")

    # 2. message interval raised to 100 Hz and measured (simulation time)
    r = v.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 10000)
    check(r == M.MAV_RESULT_ACCEPTED, "SET_MESSAGE_INTERVAL accepted")
    v.recv(["ATTITUDE_QUATERNION"])
    stamps = []
    t_wall = time.time()
    while len(stamps) < 120:
        m = v.recv(["ATTITUDE_QUATERNION"])
        if m is None:
            raise Check("ATTITUDE_QUATERNION stream stopped")
        stamps.append(m.time_boot_ms)
    wall = time.time() - t_wall
    rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000.0)
    print(f"ATTITUDE_QUATERNION: {rate:.1f} Hz sim, {len(stamps) / wall:.1f} Hz wall", flush=True)
    check(abs(rate - 100.0) < 2.0, f"ATTITUDE_QUATERNION at 100 Hz (measured {rate:.2f})")

    # 3. parameters
    v.conn.mav.param_request_read_send(1, 1, b"MPC_THR_HOVER", -1)
    p = v.recv(["PARAM_VALUE"])
    check(p is not None and p.param_id == "MPC_THR_HOVER", "PARAM_VALUE MPC_THR_HOVER")
    check(abs(p.param_value - a.hover) < 1e-4, f"MPC_THR_HOVER = {p.param_value:.5f}")
    v.conn.mav.param_request_read_send(1, 1, b"SIH_MASS", -1)
    p = v.recv(["PARAM_VALUE"])
    check(p is not None and abs(p.param_value - a.mass) < 1e-4, "SIH_MASS = scenario mass")

    # 4. arm; OFFBOARD refused before the stream
    check(v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED, "arm accepted")
    hb = v.recv(["HEARTBEAT"], timeout=3.0)
    check(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "heartbeat says armed")
    r = v.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    check(r == M.MAV_RESULT_TEMPORARILY_REJECTED, "OFFBOARD refused (armed) without a setpoint")

    # 5. one setpoint (idle thrust on the ground) is enough, as on PX4
    v.setpoint(0.0)
    r = v.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    check(r == M.MAV_RESULT_ACCEPTED, "OFFBOARD accepted after one setpoint")

    # 6. climb, then hover at 1.5 m with a vertical PD on LOCAL_POSITION_NED
    v.stream(1.0, lambda: 1.2 * a.hover)
    check(v.z < -0.3 and v.vz < -0.3, f"climbing (z {v.z:.2f} m, vz {v.vz:.2f} m/s)")
    z_ref = -1.5

    def hold():
        return max(0.0, min(1.0, a.hover * (1.0 + 0.6 * (v.z - z_ref) + 0.5 * v.vz)))

    v.stream(4.0, hold)
    zs = []
    t_end = v.time_boot_ms + 2000
    while v.time_boot_ms < t_end:
        v.setpoint(hold())
        v.recv(["LOCAL_POSITION_NED"], timeout=0.02)
        zs.append(v.z)
    check(all(abs(z - z_ref) < 0.2 for z in zs), f"hovering at 1.5 m (z {min(zs):.2f}..{max(zs):.2f})")
    check(abs(v.vz) < 0.2, f"vertical speed ~0 ({v.vz:.2f} m/s)")

    # 7. stop the stream: COM_OF_LOSS_T later the failsafe fires with a STATUSTEXT
    v.texts.clear()
    deadline = time.time() + 5.0
    while time.time() < deadline and not any("offboard" in t.lower() for _, t in v.texts):
        v.recv(timeout=0.1)
    fs = [(s, t) for s, t in v.texts if "offboard" in t.lower()]
    check(fs, f"failsafe STATUSTEXT ({fs[0][1] if fs else 'none'})")
    check(fs[0][0] <= M.MAV_SEVERITY_WARNING, "failsafe text is warning or worse")
    hb = v.recv(["HEARTBEAT"], timeout=3.0)
    check(hb.custom_mode == PX4_POSCTL, "failsafe switched to POSCTL (COM_OBL_RC_ACT 0)")
    check(hb.system_status == M.MAV_STATE_CRITICAL, "system_status CRITICAL in failsafe")
    check(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "still armed, holding")
    print("all pymavlink checks passed", flush=True)


if __name__ == "__main__":
    try:
        main()
    except Check as e:
        print(f"FAILED: {e}", file=sys.stderr, flush=True)
        sys.exit(1)
