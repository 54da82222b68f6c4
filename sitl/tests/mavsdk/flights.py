#!/usr/bin/env python3
"""MAVSDK-Python (gRPC API, mavsdk 3.x) against irl-sitl, with the same API
calls as MAVSDK-Python's stock examples (takeoff_and_land.py, telemetry.py,
offboard_velocity_ned.py, offboard_position_ned.py, offboard_attitude.py,
offboard_velocity_body.py), but checked: every step asserts what a PX4
vehicle would show. The stock examples hard-code udpin://0.0.0.0:14540 and
the gRPC port 50051; this script takes both as arguments so that tests can
run in parallel (sitl/tests/mavsdk_examples.rs).

Usage: flights.py --port UDP_PORT --grpc-port PORT [--speed X]
Prints "ok: ..." per check and "all MAVSDK checks passed" at the end.
"""
import argparse
import asyncio
import math
import sys

from mavsdk import System
from mavsdk.offboard import Attitude, OffboardError, PositionNedYaw, VelocityNedYaw
from mavsdk.telemetry import FlightMode, LandedState

ap = argparse.ArgumentParser()
ap.add_argument("--port", type=int, required=True)
ap.add_argument("--grpc-port", type=int, required=True)
ap.add_argument("--speed", type=float, default=1.0, help="the SITL's --speed: waits are in simulation time")
args = ap.parse_args()


async def sim_sleep(s):
    await asyncio.sleep(s / args.speed)


def check(cond, what):
    if not cond:
        print(f"FAILED: {what}", flush=True)
        sys.exit(1)
    print(f"ok: {what}", flush=True)


async def first(gen, timeout=5.0):
    async def get():
        async for x in gen:
            return x

    return await asyncio.wait_for(get(), timeout)


async def until(gen, pred, timeout):
    async def get():
        async for x in gen:
            if pred(x):
                return x

    try:
        return await asyncio.wait_for(get(), timeout)
    except asyncio.TimeoutError:
        return None


async def run():
    drone = System(port=args.grpc_port)
    await drone.connect(system_address=f"udpin://127.0.0.1:{args.port}")
    state = await until(drone.core.connection_state(), lambda s: s.is_connected, 15)
    check(state is not None, "connected (core.connection_state)")

    # what the stock examples wait for; health_all_ok() is the strict form
    h = await until(drone.telemetry.health(), lambda h: h.is_global_position_ok and h.is_home_position_ok, 10)
    check(h is not None, "health: global position and home position ok")
    ok = await until(drone.telemetry.health_all_ok(), lambda x: x, 10)
    check(ok, "health_all_ok() becomes true")
    h = await first(drone.telemetry.health())
    check(h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
          and h.is_magnetometer_calibration_ok and h.is_local_position_ok and h.is_armable,
          f"calibration, local position and armable flags ({h})")

    # telemetry.py and friends
    gps = await first(drone.telemetry.gps_info())
    check(gps.num_satellites >= 6 and "FIX_3D" in str(gps.fix_type), f"gps_info {gps}")
    pos = await first(drone.telemetry.position())
    check(abs(pos.latitude_deg - 47.397742) < 1e-4 and abs(pos.relative_altitude_m) < 0.2, f"position {pos}")
    home = await first(drone.telemetry.home())
    check(abs(home.latitude_deg - 47.397742) < 1e-4, f"home {home}")
    bat = await first(drone.telemetry.battery())
    check(bat.remaining_percent > 50, f"battery {bat.remaining_percent}")
    check(await first(drone.telemetry.in_air()) is False, "in_air False on the ground")
    check(await first(drone.telemetry.landed_state()) == LandedState.ON_GROUND, "landed_state ON_GROUND")
    check(await first(drone.telemetry.flight_mode()) == FlightMode.HOLD, "flight_mode HOLD at boot (PX4 AUTO.LOITER)")
    eul = await first(drone.telemetry.attitude_euler())
    check(abs(eul.roll_deg) < 2 and abs(eul.pitch_deg) < 2, f"attitude_euler {eul}")
    alt = await first(drone.telemetry.altitude())
    check(abs(alt.altitude_relative_m) < 0.2, f"altitude {alt.altitude_relative_m}")
    hover = await drone.param.get_param_float("MPC_THR_HOVER")
    check(0.1 < hover < 0.9, f"param MPC_THR_HOVER {hover}")
    check(await drone.param.get_param_int("COM_OBL_RC_ACT") == 0, "param COM_OBL_RC_ACT 0 (int)")
    check(abs(await drone.param.get_param_float("SIH_MASS") - 1.0) < 1e-6, "param SIH_MASS 1.0")
    version = await drone.info.get_version()
    check(version.flight_sw_major == 1, f"info.get_version {version.flight_sw_major}.{version.flight_sw_minor}")

    # takeoff_and_land.py
    await drone.action.arm()
    check(await until(drone.telemetry.armed(), lambda a: a, 3), "armed")
    await drone.action.takeoff()
    check(await until(drone.telemetry.in_air(), lambda a: a, 5), "in_air after takeoff")
    m = await until(drone.telemetry.flight_mode(), lambda f: f == FlightMode.HOLD, 15)
    check(m == FlightMode.HOLD, "takeoff ends in HOLD")
    pos = await first(drone.telemetry.position())
    check(1.5 < pos.relative_altitude_m < 3.2, f"take-off altitude {pos.relative_altitude_m:.2f} m (MIS_TAKEOFF_ALT 2.5)")

    # offboard_velocity_ned.py: one setpoint, then start (PX4 accepts at once)
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    try:
        await drone.offboard.start()
    except OffboardError as e:
        check(False, f"offboard.start() after one setpoint: {e._result.result}")
    check(await until(drone.telemetry.flight_mode(), lambda f: f == FlightMode.OFFBOARD, 3), "flight_mode OFFBOARD")
    p0 = await first(drone.telemetry.position_velocity_ned())
    await drone.offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 90.0))
    await sim_sleep(3)
    pv = await first(drone.telemetry.position_velocity_ned())
    dn = pv.position.north_m - p0.position.north_m
    check(1.0 < dn < 4.5 and abs(pv.velocity.north_m_s - 1.0) < 0.3,
          f"velocity NED: north {dn:.2f} m at {pv.velocity.north_m_s:.2f} m/s")
    eul = await first(drone.telemetry.attitude_euler())
    check(abs(eul.yaw_deg - 90) < 15, f"turned to face east (yaw {eul.yaw_deg:.1f})")

    # offboard_position_ned.py
    target = PositionNedYaw(pv.position.north_m, pv.position.east_m + 4.0, -4.0, 0.0)
    await drone.offboard.set_position_ned(target)
    await sim_sleep(7)
    pv = await first(drone.telemetry.position_velocity_ned())
    err = math.dist((pv.position.north_m, pv.position.east_m, pv.position.down_m),
                    (target.north_m, target.east_m, target.down_m))
    check(err < 0.6, f"position NED reached within {err:.2f} m")

    # offboard_velocity_body.py: forward in the body frame (facing north now)
    from mavsdk.offboard import VelocityBodyYawspeed
    p0 = pv
    await drone.offboard.set_velocity_body(VelocityBodyYawspeed(1.0, 0.0, 0.0, 0.0))
    await sim_sleep(2)
    pv = await first(drone.telemetry.position_velocity_ned())
    check(pv.position.north_m - p0.position.north_m > 0.7, "velocity body: forward = north")

    # offboard_attitude.py: roll 10 deg at hover thrust
    await drone.offboard.set_attitude(Attitude(10.0, 0.0, 0.0, hover))
    await sim_sleep(1.0)
    eul = await first(drone.telemetry.attitude_euler())
    check(abs(eul.roll_deg - 10.0) < 3.0, f"attitude setpoint flown (roll {eul.roll_deg:.1f} deg)")
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await sim_sleep(1.5)

    await drone.offboard.stop()
    check(await until(drone.telemetry.flight_mode(), lambda f: f == FlightMode.HOLD, 3), "offboard.stop() -> HOLD")
    await drone.action.land()
    check(await until(drone.telemetry.flight_mode(), lambda f: f == FlightMode.LAND, 3), "flight_mode LAND")
    check(await until(drone.telemetry.in_air(), lambda a: not a, 15) is not None, "landed (in_air False)")
    check(await until(drone.telemetry.armed(), lambda a: not a, 8) is not None, "auto-disarmed after landing")
    print("all MAVSDK checks passed", flush=True)


asyncio.run(run())
