"""A minimal PX4 written with pymavlink (an independent MAVLink
implementation) for the daemon's wire-format test: it publishes HEARTBEAT,
EXTENDED_SYS_STATE and ODOMETRY (body-frame velocity, as PX4), answers
commands and MPC_THR_HOVER, accepts OFFBOARD after 1 s of setpoints, decodes
everything the daemon sends and prints a JSON report on stdout.

Usage: python3 fake_px4_for_daemon.py SECONDS [KEYHEX]  (prints "PORT <n>" first)

With KEYHEX (64 hex digits) the link is signed as ArduPilot signs it:
everything sent is signed, unsigned or wrongly signed frames are refused
(and counted in the report), and every 0.5 s the script also forges a
HEARTBEAT saying MANUAL, unsigned and signed with a wrong key, which the
daemon must refuse (it would end its flight on a mode change).
"""
import json
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

seconds = float(sys.argv[1])
key = bytes.fromhex(sys.argv[2]) if len(sys.argv) > 2 else None
conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1, dialect="common")
print("PORT", conn.port.getsockname()[1], flush=True)
m = conn.mav
forgers = []
if key:
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None, link_id=0)
    unsigned = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    wrong = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    wrong.signing.secret_key = bytes(31) + b"\x01"
    wrong.signing.sign_outgoing = True
    wrong.signing.link_id = 0
    wrong.signing.timestamp = m.signing.timestamp + 1000
    forgers = [unsigned, wrong]
next_forge = 1.0
forged = 0
t0 = time.time()
offboard = False
first_sp = None
sent_stamps = set()
rep = {"heartbeats": [], "setpoints": 0, "setpoint_stamps_matched": 0, "type_masks": [],
       "max_q_norm_err": 0.0, "thrust_range": [1.0, 0.0], "statustexts": [], "named": [],
       "arrays": [], "commands": [], "bad": 0}
next_pub = 0.0
n = 0
while time.time() - t0 < seconds:
    now = time.time() - t0
    if now >= next_pub:
        next_pub = now + 0.02
        n += 1
        if conn.clients:
            t_us = int(now * 1e6) + 1_000_000
            if n % 10 == 0:
                mode = (6 << 16) if offboard else (3 << 16)
                m.heartbeat_send(mavutil.mavlink.MAV_TYPE_QUADROTOR, mavutil.mavlink.MAV_AUTOPILOT_PX4,
                                 mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128, mode,
                                 mavutil.mavlink.MAV_STATE_ACTIVE)
                m.extended_sys_state_send(mavutil.mavlink.MAV_VTOL_STATE_MC, mavutil.mavlink.MAV_LANDED_STATE_IN_AIR)
            nan = float("nan")
            m.odometry_send(t_us, mavutil.mavlink.MAV_FRAME_LOCAL_NED, mavutil.mavlink.MAV_FRAME_BODY_FRD,
                            0.0, 0.0, -1.5, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                            [nan] * 21, [nan] * 21, 0, mavutil.mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)
            sent_stamps.add(t_us // 1000)
            if forgers and now >= next_forge:
                next_forge = now + 0.5
                for f in forgers:
                    hb = f.heartbeat_encode(mavutil.mavlink.MAV_TYPE_QUADROTOR, mavutil.mavlink.MAV_AUTOPILOT_PX4,
                                            mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128, 1 << 16,
                                            mavutil.mavlink.MAV_STATE_ACTIVE)
                    conn.write(hb.pack(f))
                    forged += 1
    msg = conn.recv_match(blocking=True, timeout=0.005)
    if msg is None:
        continue
    t = msg.get_type()
    if t == "BAD_DATA":
        rep["bad"] += 1
        continue
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    if t == "HEARTBEAT":
        rep["heartbeats"].append([src[0], src[1], msg.type, msg.autopilot, msg.base_mode, msg.system_status])
    elif t == "SET_ATTITUDE_TARGET":
        rep["setpoints"] += 1
        if first_sp is None:
            first_sp = time.time()
        if msg.time_boot_ms in sent_stamps:
            rep["setpoint_stamps_matched"] += 1
        if msg.type_mask not in rep["type_masks"]:
            rep["type_masks"].append(msg.type_mask)
        qn = sum(x * x for x in msg.q) ** 0.5
        rep["max_q_norm_err"] = max(rep["max_q_norm_err"], abs(qn - 1.0))
        rep["thrust_range"] = [min(rep["thrust_range"][0], msg.thrust), max(rep["thrust_range"][1], msg.thrust)]
    elif t == "COMMAND_LONG":
        rep["commands"].append([msg.command, msg.param1, msg.param2])
        result = mavutil.mavlink.MAV_RESULT_ACCEPTED
        if msg.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE and int(msg.param2) == 6:
            if first_sp is None or time.time() - first_sp < 1.0:
                result = mavutil.mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                offboard = True
        elif msg.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE:
            offboard = False
        m.command_ack_send(msg.command, result, 0, 0, src[0], src[1])
    elif t == "PARAM_REQUEST_READ":
        m.param_value_send(b"MPC_THR_HOVER", 0.5, mavutil.mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)
    elif t == "STATUSTEXT":
        rep["statustexts"].append(msg.text)
    elif t == "NAMED_VALUE_FLOAT":
        if msg.name not in rep["named"]:
            rep["named"].append(msg.name)
    elif t == "DEBUG_FLOAT_ARRAY":
        rep["arrays"].append([msg.name, msg.array_id, len(msg.data), list(msg.data[:24])])
rep["offboard"] = offboard
rep["forged"] = forged
if key:
    rep["goodsig"] = m.signing.goodsig_count
    rep["badsig"] = m.signing.badsig_count
    rep["unsigned_rejected"] = m.signing.reject_count
print(json.dumps(rep), flush=True)
