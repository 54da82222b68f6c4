#!/usr/bin/env python3
"""Compare what client.py saw on real PX4 SIH and on irl-sitl; print the
table (markdown) and exit 1 if anything that must match differs.

Usage: compare.py PX4.json SITL.json
Verdicts: `same`; `close` (within the stated tolerance); `DIFFERS` (a
conformance failure); `known` (a difference documented in docs/sitl.md,
"Conformance with PX4 SIH", with its reason).
"""
import json
import sys

px4 = json.load(open(sys.argv[1]))
sitl = json.load(open(sys.argv[2]))
rows = []
failed = []

# PX4 streams irl-sitl does not simulate (docs/sitl.md says why).
KNOWN_MISSING_STREAMS = {
    "DISTANCE_SENSOR": "no rangefinder simulated",
    "OPEN_DRONE_ID_LOCATION": "no Remote ID",
    "OPEN_DRONE_ID_SYSTEM": "no Remote ID",
    "PING": "PX4 link-latency probe, not vehicle state",
    "SERVO_OUTPUT_RAW": "no mixer / motor PWM",
    "UNKNOWN_8": "LINK_NODE_STATUS, not in the common dialect",
    "UNKNOWN_380": "TIME_ESTIMATE_TO_TARGET, not in the common dialect",
    "UNKNOWN_411": "CURRENT_EVENT_SEQUENCE, not in the common dialect (events protocol)",
    "UNKNOWN_436": "CURRENT_MODE, not in the common dialect of mavlink 0.21",
}
KNOWN_MISSING_PARAMS = {
    "NAV_RCL_ACT": "no RC simulated",
    "COM_RC_IN_MODE": "no RC simulated",
}


def row(group, item, a, b, verdict, note=""):
    rows.append((group, item, a, b, verdict, note))
    if verdict == "DIFFERS":
        failed.append(f"{group}: {item}: PX4 {a} vs irl-sitl {b} {note}")


def exact(group, item, a, b, note=""):
    row(group, item, a, b, "same" if a == b else "DIFFERS", note)


MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
SUB = {2: ".TAKEOFF", 3: ".LOITER", 4: ".MISSION", 5: ".RTL", 6: ".LAND"}


def mode_name(custom):
    main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
    return MAIN.get(main, str(main)) + (SUB.get(sub, f".{sub}") if main == 4 else "")


def mode_triple(v):
    # [main, sub, system_status]
    if v is None:
        return None
    main, sub, st = v
    return f"{mode_name(main << 16 | sub << 24)} st{st}"


# --- heartbeat
for k in ["type", "autopilot", "mavlink_version", "base_mode", "system_status"]:
    exact("heartbeat (idle)", k, px4["heartbeat"][k], sitl["heartbeat"][k])
exact(
    "heartbeat (idle)",
    "mode",
    mode_name(px4["heartbeat"]["custom_mode"]),
    mode_name(sitl["heartbeat"]["custom_mode"]),
)
for phase in px4["base_mode_by_mode"]:
    a = px4["base_mode_by_mode"][phase]
    b = sitl["base_mode_by_mode"].get(phase)
    if phase == "takeoff":
        # 1 Hz heartbeat: PX4's may still show the previous mode; compare flags only
        exact("base_mode/status by phase", phase, [a[0], a[2]], [b[0], b[2]] if b else None,
              "(base_mode, status)")
    else:
        fa = f"{a[0]} {mode_name(a[1])} st{a[2]}"
        fb = f"{b[0]} {mode_name(b[1])} st{b[2]}" if b else None
        exact("base_mode/status by phase", phase, fa, fb)

# --- SYS_STATUS
for k in ["sys_status", "sys_status_armed"]:
    for f in ["present", "enabled", "health"]:
        a = px4[k][f] if px4.get(k) else None
        b = sitl[k][f] if sitl.get(k) else None
        exact("SYS_STATUS sensors", f"{k.replace('sys_status', 'idle').replace('idle_armed', 'armed')} {f}",
              hex(a) if a is not None else None, hex(b) if b is not None else None)
exact("landed state", "idle", px4["landed_state_idle"], sitl["landed_state_idle"])


def landed_seq(r):
    seq = []
    for _, _, v in r["events"]:
        if not seq or seq[-1] != v:
            seq.append(v)
    return seq


px4_seq, sitl_seq = landed_seq(px4), landed_seq(sitl)
if px4_seq != sitl_seq and px4_seq == [v for v in sitl_seq if v != 4] and 4 in sitl_seq:
    # LANDING (4) is a transient on PX4: it is reported only if the land
    # setpoint reaches the EXTENDED_SYS_STATE stream before the land detector
    # flips, which on a loaded machine it sometimes does not (seen on CI,
    # even at 50 Hz). Every other state and the order must still match.
    row("landed state", "sequence over the flight", px4_seq, sitl_seq, "known",
        "PX4 skipped the transient LANDING (4) this run")
else:
    exact("landed state", "sequence over the flight", px4_seq, sitl_seq)

# --- streams
names = sorted(set(px4["streams"]) | set(sitl["streams"]))
for n in names:
    a, b = px4["streams"].get(n), sitl["streams"].get(n)
    if a is None:
        row("streams (Hz, onboard link)", n, a, b, "DIFFERS", "PX4 does not send it")
    elif b is None:
        if n in KNOWN_MISSING_STREAMS:
            row("streams (Hz, onboard link)", n, a, b, "known", KNOWN_MISSING_STREAMS[n])
        else:
            row("streams (Hz, onboard link)", n, a, b, "DIFFERS", "not sent")
    else:
        ok = abs(a - b) <= max(0.6, 0.2 * a)
        row("streams (Hz, onboard link)", n, a, b, ("same" if abs(a - b) < 0.05 else "close") if ok else "DIFFERS",
            "" if ok else "rate")

# --- parameters
for p, a in px4["params"].items():
    b = sitl["params"].get(p)
    if b is None and p in KNOWN_MISSING_PARAMS:
        row("parameters (type, value)", p, a, b, "known", KNOWN_MISSING_PARAMS[p])
    elif p in ("MAV_SYS_ID", "MPC_THR_HOVER"):
        # vehicle-specific values (PX4 instance N has system N+1; hover from the model)
        row("parameters (type, value)", p, a, b,
            "close" if (a and b and a[0] == b[0]) else "DIFFERS", "type equal, value vehicle-specific")
    else:
        exact("parameters (type, value)", p, a, b)

# --- commands
for k, a in px4["acks"].items():
    exact("COMMAND_ACK result", k, a, sitl["acks"].get(k))
for k, a in px4.get("acks_setup", {}).items():
    exact("COMMAND_ACK result", k, a, sitl.get("acks_setup", {}).get(k))

# --- modes after requests
for k in [
    "mode_offboard_no_setpoint_disarmed",
    "mode_after_posctl_request",
    "mode_after_offboard_disarmed",
    "mode_offboard_stale_disarmed",
    "mode_after_offboard_airborne_stale",
]:
    exact("mode after request (mode, status)", k.replace("mode_", ""), mode_triple(px4.get(k)), mode_triple(sitl.get(k)))

# --- flight
exact("flight", "NAV_TAKEOFF reaches AUTO.LOITER", px4["takeoff_reached_loiter"], sitl["takeoff_reached_loiter"])
a, b = px4["takeoff_alt_m"], sitl["takeoff_alt_m"]
row("flight", "altitude when LOITER reported (m)", a, b,
    "close" if (a is not None and b is not None and abs(a - b) <= 0.8) else "DIFFERS", "+-0.8 m")
a, b = px4["offboard_velocity_north_2s_m"], sitl["offboard_velocity_north_2s_m"]
row("flight", "OFFBOARD vn=1 m/s for 2 s: distance (m)", a, b,
    "close" if (a is not None and b is not None and 0.5 <= a <= 2.5 and 0.5 <= b <= 2.5) else "DIFFERS",
    "both 0.5..2.5 m")


def loss_first(r):
    l = r["offboard_loss"]
    return l[0] if l else None


a, b = loss_first(px4), loss_first(sitl)
exact("offboard loss", "mode entered", mode_triple(a[1:3] + [a[4]]) if a else None,
      mode_triple(b[1:3] + [b[4]]) if b else None)
exact("offboard loss", "base_mode", a[3] if a else None, b[3] if b else None)
exact("offboard loss", "further mode changes (7 s)", len(px4["offboard_loss"]) - 1, len(sitl["offboard_loss"]) - 1)
row("offboard loss", "seen after last setpoint (s)", a[0] if a else None, b[0] if b else None,
    "close" if (a and b and abs(a[0] - b[0]) <= 0.35) else "DIFFERS",
    "heartbeat polled at 10 Hz; +-0.35 s")
a, b = px4["land_to_disarm_s"], sitl["land_to_disarm_s"]
row("flight", "NAV_LAND to auto-disarm (s)", a, b,
    "close" if (a is not None and b is not None and a < 15 and b < 15) else "DIFFERS", "both < 15 s")

# --- print
w = [max(len(str(r[i])) for r in rows + [("group", "item", "PX4 SIH", "irl-sitl", "verdict", "note")]) for i in range(6)]
hdr = ("group", "item", "PX4 SIH", "irl-sitl", "verdict", "note")
print("| " + " | ".join(str(h).ljust(w[i]) for i, h in enumerate(hdr)) + " |")
print("|" + "|".join("-" * (x + 2) for x in w) + "|")
for r in rows:
    print("| " + " | ".join(str(v).ljust(w[i]) for i, v in enumerate(r)) + " |")
n = {v: sum(1 for r in rows if r[4] == v) for v in ("same", "close", "known", "DIFFERS")}
print(f"\n{len(rows)} rows: {n['same']} same, {n['close']} close, {n['known']} known differences, {n['DIFFERS']} DIFFERS")
if failed:
    print("\nconformance FAILED:\n  " + "\n  ".join(failed))
    sys.exit(1)
print("conformance ok")
