#!/usr/bin/env python3
"""One client script, run unchanged against irl-sitl and against real PX4 SITL
(SIH), recording what a companion program sees on the onboard link. It
listens (udpin) on --port like a companion beside PX4 SITL, finds the vehicle
from its heartbeat, and prints one JSON object on stdout (progress on stderr).

Phases (wall time, the vehicle must run at real time):
  A  5 s passive: stream set and rates, HEARTBEAT, SYS_STATUS, landed state
  B  parameters: name -> (type, value) or missing
  C  commands while disarmed: COMMAND_ACK results, OFFBOARD entry rules
  D  flight: arm, NAV_TAKEOFF, OFFBOARD on velocity setpoints, setpoint loss
     (mode sequence and timing), NAV_LAND, landed state, auto-disarm

Needs pymavlink (MAVLINK20=1 is set here).
"""
import argparse
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--port", type=int, required=True)
ap.add_argument("--passive", type=float, default=5.0)
args = ap.parse_args()


def log(*a):
    print(*a, file=sys.stderr, flush=True)


m = mavutil.mavlink_connection(
    f"udpin:127.0.0.1:{args.port}", dialect="common", source_system=1, source_component=191
)
res = {"streams": {}, "params": {}, "acks": {}, "events": []}
state = {"hb": None, "landed": None, "sys": None, "home": None, "lpos": None}
t_start = time.time()
last_own_hb = [0.0]
counts = {}
count_window = [None, None]
mode_log = []  # (t, custom_mode, base_mode, system_status)
texts = []


def own_heartbeat():
    now = time.time()
    if now - last_own_hb[0] >= 1.0:
        last_own_hb[0] = now
        m.mav.heartbeat_send(
            mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
        )


def on_msg(x):
    t = x.get_type()
    if t == "BAD_DATA":
        return
    if target[0] is not None and x.get_srcSystem() != target[0]:
        return
    if count_window[0] is not None and count_window[1] is None:
        counts[t] = counts.get(t, 0) + 1
    if t == "HEARTBEAT" and x.get_srcComponent() == 1:
        hb = (x.custom_mode, x.base_mode, x.system_status)
        if not mode_log or mode_log[-1][1:] != hb:
            mode_log.append((round(time.time() - t_start, 2),) + hb)
        state["hb"] = x
    elif t == "EXTENDED_SYS_STATE":
        if state["landed"] != x.landed_state:
            res["events"].append([round(time.time() - t_start, 2), "landed_state", x.landed_state])
        state["landed"] = x.landed_state
    elif t == "SYS_STATUS":
        state["sys"] = x
    elif t == "LOCAL_POSITION_NED":
        state["lpos"] = x
    elif t == "STATUSTEXT":
        texts.append(x.text)


def pump(seconds, until=None, tick=None):
    """Receive for up to `seconds`; stop early when until(msg) is true."""
    end = time.time() + seconds
    while time.time() < end:
        own_heartbeat()
        if tick:
            tick()
        x = m.recv_match(blocking=True, timeout=0.02)
        if x is None:
            continue
        on_msg(x)
        if until and until(x):
            return x
    return None


target = [None]
log("waiting for the vehicle's heartbeat")
hb = pump(30, lambda x: x.get_type() == "HEARTBEAT" and x.autopilot != mav.MAV_AUTOPILOT_INVALID)
if hb is None:
    print(json.dumps({"error": "no heartbeat in 30 s"}))
    sys.exit(1)
target[0] = hb.get_srcSystem()
sysid = target[0]
log(f"vehicle system {sysid}")
pump(1.0)

# ---- A: passive
count_window[0] = time.time()
pump(args.passive)
count_window[1] = time.time()
dur = count_window[1] - count_window[0]
res["streams"] = {k: round(v / dur, 1) for k, v in sorted(counts.items())}
hb = state["hb"]
res["heartbeat"] = {
    "type": hb.type,
    "autopilot": hb.autopilot,
    "base_mode": hb.base_mode,
    "custom_mode": hb.custom_mode,
    "system_status": hb.system_status,
    "mavlink_version": hb.mavlink_version,
}
s = state["sys"]
res["sys_status"] = (
    {
        "present": s.onboard_control_sensors_present,
        "enabled": s.onboard_control_sensors_enabled,
        "health": s.onboard_control_sensors_health,
    }
    if s
    else None
)
res["landed_state_idle"] = state["landed"]
log("streams", res["streams"])
# heartbeats at 10 Hz from here on, to time mode changes to 0.1 s
res["acks_setup"] = {}

# ---- B: parameters
PARAMS = [
    "MAV_SYS_ID",
    "MPC_THR_HOVER",
    "COM_OF_LOSS_T",
    "COM_OBL_RC_ACT",
    "COM_FAIL_ACT_T",
    "COM_DISARM_LAND",
    "COM_DISARM_PRFLT",
    "MIS_TAKEOFF_ALT",
    "MPC_LAND_SPEED",
    "SIH_MASS",
    "SIH_T_MAX",
    "THR_MDL_FAC",
    "NAV_RCL_ACT",
    "COM_RC_IN_MODE",
]
TYPES = {v: k for k, v in mav.enums["MAV_PARAM_TYPE"].items()}
got = {}


def want_param(x):
    if x.get_type() == "PARAM_VALUE":
        pid = x.param_id if isinstance(x.param_id, str) else x.param_id.decode()
        got[pid] = x
    return False


for attempt in range(2):
    for p in PARAMS:
        if p not in got:
            m.mav.param_request_read_send(sysid, 1, p.encode(), -1)
    pump(1.5, want_param)
for p in PARAMS:
    x = got.get(p)
    if x is None:
        res["params"][p] = None
    else:
        ty = mav.enums["MAV_PARAM_TYPE"][x.param_type].name.replace("MAV_PARAM_TYPE_", "")
        val = x.param_value
        if x.param_type == mav.MAV_PARAM_TYPE_INT32:
            import struct

            val = struct.unpack("<i", struct.pack("<f", x.param_value))[0]
        res["params"][p] = [ty, round(val, 4)]
log("params", res["params"])


# ---- C: commands while disarmed
def command(cmd, p=(0, 0, 0, 0, 0, 0, 0), timeout=1.5, tick=None):
    """COMMAND_LONG, returns the MAV_RESULT (retries once) or None."""
    for _ in range(2):
        m.mav.command_long_send(sysid, 1, cmd, 0, *p)
        a = pump(timeout, lambda x: x.get_type() == "COMMAND_ACK" and x.command == cmd, tick)
        if a is not None:
            if a.result == mav.MAV_RESULT_IN_PROGRESS:
                a = pump(timeout, lambda x: x.get_type() == "COMMAND_ACK" and x.command == cmd and x.result != 5, tick) or a
            return a.result
    return None


def set_mode(main, sub=0, tick=None):
    return command(mav.MAV_CMD_DO_SET_MODE, (1, main, sub, 0, 0, 0, 0), tick=tick)


def cur_mode():
    hb = state["hb"]
    return ((hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF)


def wait_mode(main, sub, seconds, tick=None):
    pump(
        seconds,
        lambda x: x.get_type() == "HEARTBEAT" and x.get_srcComponent() == 1 and cur_mode() == (main, sub),
        tick,
    )
    return cur_mode() == (main, sub)


# velocity setpoints, LOCAL_NED, velocity + yaw
VEL_MASK = 0b0000_1001_1100_0111


def send_velocity(vn, ve, vd, yaw=0.0):
    m.mav.set_position_target_local_ned_send(
        int((time.time() - t_start) * 1000), sysid, 1, mav.MAV_FRAME_LOCAL_NED, VEL_MASK,
        0, 0, 0, vn, ve, vd, 0, 0, 0, yaw, 0,
    )


def next_heartbeats(n=2):
    for _ in range(n):
        pump(1.5, lambda x: x.get_type() == "HEARTBEAT" and x.get_srcComponent() == 1)
    return list(cur_mode()) + [state["hb"].system_status]


acks = res["acks"]
res["acks_setup"]["heartbeat_10hz"] = command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (0, 100000, 0, 0, 0, 0, 0))
acks["offboard_no_setpoint"] = set_mode(6)
res["mode_offboard_no_setpoint_disarmed"] = next_heartbeats()
acks["get_home_position_410"] = command(mav.MAV_CMD_GET_HOME_POSITION)
acks["request_message_home_242"] = command(mav.MAV_CMD_REQUEST_MESSAGE, (242, 0, 0, 0, 0, 0, 0))
acks["request_message_version_148"] = command(mav.MAV_CMD_REQUEST_MESSAGE, (148, 0, 0, 0, 0, 0, 0))
acks["set_interval_odometry_100hz"] = command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (331, 10000, 0, 0, 0, 0, 0))
acks["set_interval_odometry_default"] = command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (331, 0, 0, 0, 0, 0, 0))
acks["unsupported_panorama_2800"] = command(mav.MAV_CMD_PANORAMA_CREATE)
acks["takeoff_disarmed"] = command(mav.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan")))
acks["posctl_no_rc"] = set_mode(3)
res["mode_after_posctl_request"] = next_heartbeats()
acks["altctl_no_rc"] = set_mode(2)
acks["manual_no_rc"] = set_mode(1)
acks["loiter"] = set_mode(4, 3)
acks["disarm_disarmed"] = command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (0, 0, 0, 0, 0, 0, 0))
# one setpoint, then OFFBOARD at once (disarmed)
send_velocity(0, 0, 0)
acks["offboard_after_one_setpoint"] = set_mode(6)
# read it once the setpoint is stale (> COM_OF_LOSS_T): OFFBOARD, not armable
pump(1.3)
res["mode_after_offboard_disarmed"] = next_heartbeats(1)
acks["loiter_again"] = set_mode(4, 3)
wait_mode(4, 3, 2)
# a stale setpoint (older than COM_OF_LOSS_T): is OFFBOARD still refused?
pump(1.6)
acks["offboard_stale_setpoint"] = set_mode(6)
res["mode_offboard_stale_disarmed"] = next_heartbeats()
acks["arm_in_offboard_no_signal"] = command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))
if next_heartbeats(1) and state["hb"].base_mode & 128:
    command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196, 0, 0, 0, 0, 0))
set_mode(4, 3)
wait_mode(4, 3, 2)

# ---- D: flight
res["base_mode_by_mode"] = {}


def note_base(name):
    hb = state["hb"]
    res["base_mode_by_mode"][name] = [hb.base_mode, hb.custom_mode, hb.system_status]


note_base("disarmed_idle")
acks["arm"] = command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0))
pump(1.2, lambda x: x.get_type() == "HEARTBEAT" and x.base_mode & 128)
note_base("armed_idle")
s = state["sys"]
res["sys_status_armed"] = {
    "present": s.onboard_control_sensors_present,
    "enabled": s.onboard_control_sensors_enabled,
    "health": s.onboard_control_sensors_health,
}
# poll the heartbeat at 10 Hz (REQUEST_MESSAGE 0) to time mode changes (the climb's
# end, the offboard loss): at 1 Hz the altitude of the switch to LOITER
# varied 1.5-2.4 m on PX4 from the sampling alone
last_poll = [0.0]


def poll_heartbeat():
    if time.time() - last_poll[0] >= 0.1:
        last_poll[0] = time.time()
        m.mav.command_long_send(sysid, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)


acks["takeoff"] = command(mav.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan")))
pump(1.0, lambda x: x.get_type() == "HEARTBEAT" and cur_mode() == (4, 2))
note_base("takeoff")
took_off = wait_mode(4, 3, 15, tick=poll_heartbeat)
res["takeoff_reached_loiter"] = took_off
res["takeoff_alt_m"] = round(-state["lpos"].z, 1) if state["lpos"] else None
note_base("loiter_airborne")

# OFFBOARD armed with only a stale setpoint (last one > COM_OF_LOSS_T ago)
acks["offboard_airborne_stale"] = set_mode(6)
res["mode_after_offboard_airborne_stale"] = next_heartbeats(1)
# OFFBOARD after one setpoint, armed and airborne
send_velocity(0, 0, 0)
acks["offboard_airborne_one_setpoint"] = set_mode(6)
last_sp = [time.time()]


def stream_velocity(vn, ve, vd):
    def tick():
        if time.time() - last_sp[0] >= 0.05:
            last_sp[0] = time.time()
            send_velocity(vn, ve, vd)

    return tick


ok = wait_mode(6, 0, 2, stream_velocity(0, 0, 0))
note_base("offboard")
p0 = state["lpos"]
pump(2.0, tick=stream_velocity(1.0, 0, 0))
p1 = state["lpos"]
pump(1.0, tick=stream_velocity(0, 0, 0))
res["offboard_velocity_north_2s_m"] = round(p1.x - p0.x, 1) if (p0 and p1) else None
res["offboard_vn_after_2s"] = round(p1.vx, 1) if p1 else None
# setpoint loss
t_loss = time.time()
n0 = len(mode_log)
pump(4.0, tick=poll_heartbeat)
pump(3.0)
res["offboard_loss"] = [
    [round(t - (t_loss - t_start), 1), (cm >> 16) & 0xFF, (cm >> 24) & 0xFF, bm, ss]
    for (t, cm, bm, ss) in mode_log[n0:]
]
log("loss", res["offboard_loss"])
note_base("after_loss")
# The landed state at 50 Hz from here: LANDING (4) is a transient that the
# default rate sometimes misses on PX4, which made the sequence flaky.
command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, (245, 20000, 0, 0, 0, 0, 0))
acks["land"] = command(mav.MAV_CMD_NAV_LAND)
pump(1.0)
note_base("land")
t_land = time.time()
pump(20.0, lambda x: x.get_type() == "HEARTBEAT" and not (x.base_mode & 128))
res["land_to_disarm_s"] = round(time.time() - t_land, 1) if not (state["hb"].base_mode & 128) else None
pump(1.2)
note_base("after_land")
res["texts"] = texts[-12:]
res["wall_s"] = round(time.time() - t_start, 1)
print(json.dumps(res))
