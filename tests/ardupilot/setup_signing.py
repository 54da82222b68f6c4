"""Sets up MAVLink 2 signing on a running ArduCopter SITL the way a ground
station does (MAVProxy `signing setup`): SETUP_SIGNING with the key and the
current signing time, sent on SERIAL0 (the ground-station port, which
ArduPilot keeps accepting unsigned). Also sets GUID_OPTIONS 8 (thrust is
thrust, which the daemon checks), and waits until the EKF publishes
LOCAL_POSITION_NED, so the daemon finds a state stream.

Usage: setup_signing.py PORT KEYHEX   (prints "READY" when done; exit 1 on timeout)
"""
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

port, key = int(sys.argv[1]), bytes.fromhex(sys.argv[2])
t0 = time.time()
m = None
while m is None:
    try:
        m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                       source_component=190, autoreconnect=True)
    except OSError:
        if time.time() - t0 > 30:
            sys.exit("ArduCopter SERIAL0 not reachable in 30 s")
        time.sleep(0.2)
if m.wait_heartbeat(timeout=30) is None:
    sys.exit("no heartbeat on SERIAL0 in 30 s")
mav = mavutil.mavlink


def set_param(name, value):
    for _ in range(10):
        m.mav.param_set_send(m.target_system, m.target_component, name.encode(), value,
                             mav.MAV_PARAM_TYPE_REAL32)
        p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
        if p and p.param_id == name and abs(p.param_value - value) < 1e-6:
            return
    sys.exit(f"{name} not set")


set_param("GUID_OPTIONS", 8)
now = int((time.time() - 1420070400) * 1e5)
m.mav.setup_signing_send(m.target_system, m.target_component, key, now)
m.mav.command_long_send(m.target_system, m.target_component, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                        mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100000, 0, 0, 0, 0, 0)
while time.time() - t0 < 120:
    if m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1) is not None:
        print("READY", flush=True)
        sys.exit(0)
sys.exit("no LOCAL_POSITION_NED (EKF origin) in 120 s")
