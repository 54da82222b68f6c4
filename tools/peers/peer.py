"""Helpers to run the real PX4 / ArduCopter SITLs (`PEERS_DIR`, default
/work/shared/peers: the directory with px4-sitl/run.sh and arducopter/run.sh)
and talk to them as a companion computer would (pymavlink, MAVLink 2).

    from peer import Stack, Link
    with Stack("px4", 8) as st:           # starts run.sh, waits for the port
        link = st.link()                  # Link on the companion port
        link.wait_autopilot()
        ...
                                          # leaving the block stops the stack

Only instance numbers 1, 2, 3, 8 and 9 are meant for these tools (others
are left to concurrent test runs on the same machine; tests/real_px4.rs and
tests/real_ardupilot.rs fly instance 2; PEER_ANY_INSTANCE=1 lifts the check). The
stacks run under `nice -n 5`. Every process started here is
stopped by its process-group id in Stack.stop() (also on exceptions and on
SIGINT/SIGTERM of the script).
"""

import math
import os
import queue
import signal
import socket
import struct
import subprocess
import traceback
import sys
import tempfile
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

PEERS = os.environ.get("PEERS_DIR", "/work/shared/peers")
ALLOWED_INSTANCES = (1, 2, 3, 8, 9)

mavlink = mavutil.mavlink

# MAV_RESULT names.
RESULT = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
          4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED", None: "NO_ACK"}

PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
            7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                8: "FOLLOW", 9: "PRECLAND"}
AP_MODES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
            9: "LAND", 16: "POSHOLD", 17: "BRAKE", 20: "GUIDED_NOGPS"}


def log(*a):
    print("[%7.2f]" % (time.monotonic() - _T0), *a, file=sys.stderr, flush=True)


_T0 = time.monotonic()


def px4_mode(main, sub=0):
    return (main << 16) | (sub << 24)


def mode_name(kind, custom_mode):
    if kind == "px4":
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        n = PX4_MAIN.get(main, str(main))
        if main == 4:
            n += "." + PX4_AUTO_SUB.get(sub, str(sub))
        return n
    return AP_MODES.get(custom_mode, str(custom_mode))


class Stack:
    """One SITL process (PX4 SIH or ArduCopter) on an instance number."""

    def __init__(self, kind, instance, speedup=1, workdir=None, env=None, extra_args=()):
        if kind not in ("px4", "ardupilot"):
            raise ValueError(kind)
        if instance not in ALLOWED_INSTANCES and not os.environ.get("PEER_ANY_INSTANCE"):
            raise ValueError("instance %d: use one of %s (others are in use)" % (instance, ALLOWED_INSTANCES))
        self.kind, self.instance, self.speedup = kind, instance, speedup
        self.workdir = workdir or tempfile.mkdtemp(prefix="peer-%s-%d-" % (kind, instance))
        self.env = dict(os.environ, **(env or {}))
        self.extra_args = list(extra_args)
        self.proc = None
        self.logfile = None
        self._gcs_sock = None
        self.gcs = None  # the SERIAL0 Link of ap_gcs_link(), closed by stop()

    # ports
    @property
    def companion_url(self):
        if self.kind == "px4":
            return "udpin:127.0.0.1:%d" % (14540 + self.instance)
        return "tcp:127.0.0.1:%d" % (5762 + 10 * self.instance)

    @property
    def gcs_url(self):
        if self.kind == "px4":
            return None
        return "tcp:127.0.0.1:%d" % (5760 + 10 * self.instance)

    @property
    def sysid(self):
        return self.instance + 1 if self.kind == "px4" else 1

    def start(self):
        if self.kind == "px4":
            cmd = [os.path.join(PEERS, "px4-sitl/run.sh"), "-i", str(self.instance),
                   "-w", self.workdir]
        else:
            cmd = [os.path.join(PEERS, "arducopter/run.sh"), "-I", str(self.instance),
                   "-w", self.workdir, "-s", str(self.speedup)] + self.extra_args
        self.logfile = open(os.path.join(self.workdir, "stack.log"), "wb")
        log("starting", " ".join(cmd), "(log %s)" % self.logfile.name)
        self.proc = subprocess.Popen(["nice", "-n", "5"] + cmd, stdout=self.logfile,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self.env, start_new_session=True)
        _install_signal_handlers()
        _RUNNING.add(self)
        if self.kind == "ardupilot":
            # SITL waits on SERIAL0 for a connection before it runs: hold the
            # ground-station port open (we never read it beyond the buffer;
            # the companion port is SERIAL1).
            port = 5760 + 10 * self.instance
            deadline = time.monotonic() + 30
            while True:
                try:
                    self._gcs_sock = socket.create_connection(("127.0.0.1", port), timeout=1)
                    break
                except OSError:
                    if time.monotonic() > deadline or self.proc.poll() is not None:
                        raise RuntimeError("ArduCopter SERIAL0 port %d never opened" % port)
                    time.sleep(0.2)
            threading.Thread(target=self._drain_gcs, daemon=True).start()
        return self

    def _drain_gcs(self):
        s = self._gcs_sock
        try:
            while True:
                if not s.recv(65536):
                    return
        except OSError:
            return

    def link(self, timeout=30):
        deadline = time.monotonic() + timeout
        while True:
            try:
                return Link(self.companion_url, self.kind, self.sysid)
            except OSError:
                if time.monotonic() > deadline or (self.proc and self.proc.poll() is not None):
                    raise
                time.sleep(0.3)

    def shell(self, *args, timeout=10):
        """Run WORKDIR/bin/px4-<tool> --instance N args...; returns stdout text."""
        assert self.kind == "px4"
        tool, rest = args[0], args[1:]
        exe = os.path.join(self.workdir, "bin", "px4-" + tool)
        r = subprocess.run([exe, "--instance", str(self.instance)] + list(rest),
                           capture_output=True, text=True, timeout=timeout,
                           env=dict(self.env, PATH=os.path.join(self.workdir, "bin") + ":" +
                                    self.env.get("PATH", "")))
        return r.stdout + r.stderr

    def stop(self):
        if self.proc is None:
            return
        if self._gcs_sock is not None:
            try:
                self._gcs_sock.close()
            except OSError:
                pass
        if self.gcs is not None:
            self.gcs.close()  # before the stack goes: its receive thread would spin on EOF
            self.gcs = None
        if self.proc.poll() is None:
            pgid = self.proc.pid  # own session => pgid == pid
            try:
                os.killpg(pgid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(8)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(pgid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait(5)
        log("stopped %s instance %d (rc %s)" % (self.kind, self.instance, self.proc.returncode))
        _RUNNING.discard(self)
        self.proc = None
        if self.logfile:
            self.logfile.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


_RUNNING = set()
_HANDLERS = False


def _install_signal_handlers():
    global _HANDLERS
    if _HANDLERS:
        return
    _HANDLERS = True

    def handler(signum, frame):
        for st in list(_RUNNING):
            st.stop()
        sys.exit(128 + signum)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


class Link:
    """Companion-side MAVLink connection with a receive thread.

    Keeps the latest message of every type (`last[type]`), an optional
    per-type callback list (`subscribe`), and the COMMAND_ACKs in a queue.
    Sends a companion HEARTBEAT (ONBOARD_CONTROLLER, component 191, the
    vehicle's system id) at 1 Hz.
    """

    def __init__(self, url, kind, sysid, compid=191):
        self.kind = kind
        self.target = (sysid, 1)
        self.m = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid,
                                            dialect="ardupilotmega", autoreconnect=False)
        self.m.mav.robust_parsing = True
        self.lock = threading.Lock()
        self.last = {}
        self.last_wall = {}
        self.subs = {}
        self.acks = queue.Queue()
        self.params = queue.Queue()
        self.statustext = []
        self.errors = []
        self.running = True
        self.heartbeat_mode = None
        self.armed = None
        self.rx = threading.Thread(target=self._rx, daemon=True)
        self.rx.start()
        self.hb = threading.Thread(target=self._hb, daemon=True)
        self.hb.start()

    def close(self):
        self.running = False
        time.sleep(0.2)
        try:
            self.m.close()
        except Exception:
            pass

    def send(self, msg):
        with self.lock:
            self.m.mav.send(msg)

    def _hb(self):
        while self.running:
            try:
                self.send(self.m.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                    mavlink.MAV_STATE_ACTIVE))
            except OSError:
                pass
            time.sleep(1.0)

    def _rx(self):
        while self.running:
            try:
                msg = self.m.recv_match(blocking=True, timeout=0.2)
            except (OSError, ConnectionError):
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            t = msg.get_type()
            if t == "BAD_DATA":
                continue
            if msg.get_srcSystem() != self.target[0]:
                continue
            now = time.monotonic()
            if t == "HEARTBEAT":
                if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.get_srcComponent() != 1:
                    continue
                self.heartbeat_mode = msg.custom_mode
                self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            elif t == "COMMAND_ACK":
                self.acks.put((now, msg))
            elif t == "PARAM_VALUE":
                self.params.put(msg)
            elif t == "STATUSTEXT":
                self.statustext.append((now, msg.severity, msg.text))
                log("STATUSTEXT", msg.severity, msg.text)
            elif t == "TIMESYNC" and msg.tc1 == 0:
                try:
                    self.send(self.m.mav.timesync_encode(time.monotonic_ns(), msg.ts1))
                except OSError:
                    pass
            self.last[t] = msg
            self.last_wall[t] = now
            for cb in list(self.subs.get(t, ())):
                try:
                    cb(msg, now)
                except Exception:
                    self.errors.append(traceback.format_exc())
                    log("callback error:", traceback.format_exc())

    def subscribe(self, mtype, cb):
        self.subs.setdefault(mtype, []).append(cb)

    def unsubscribe(self, mtype, cb):
        self.subs.get(mtype, []).remove(cb)

    def wait(self, mtype, timeout=10, cond=None):
        """Wait for the next message of a type (received after this call) matching cond."""
        q = queue.Queue()

        def cb(msg, now):
            if cond is None or cond(msg):
                q.put(msg)
        self.subscribe(mtype, cb)
        try:
            return q.get(timeout=timeout)
        except queue.Empty:
            return None
        finally:
            self.unsubscribe(mtype, cb)

    def wait_autopilot(self, timeout=60):
        deadline = time.monotonic() + timeout
        while self.heartbeat_mode is None:
            if time.monotonic() > deadline:
                raise RuntimeError("no autopilot heartbeat")
            time.sleep(0.1)
        return self.last["HEARTBEAT"]

    # commands
    def command(self, cmd, *params, timeout=3.0, retries=1):
        """COMMAND_LONG; returns (result, ack_message or None)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries):
            while not self.acks.empty():
                self.acks.get_nowait()
            self.send(self.m.mav.command_long_encode(self.target[0], self.target[1], cmd,
                                                     attempt, *p))
            deadline = time.monotonic() + timeout
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                try:
                    _, ack = self.acks.get(timeout=left)
                except queue.Empty:
                    break
                if ack.command == cmd:
                    if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                        continue
                    return ack.result, ack
        return None, None

    def set_message_interval(self, msg_id, rate_hz):
        us = -1 if rate_hz < 0 else (0 if rate_hz == 0 else 1e6 / rate_hz)
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, us)[0]

    def set_mode(self, custom_mode, timeout=3.0):
        if self.kind == "px4":
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub, timeout=timeout)[0]
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, custom_mode, 0, timeout=timeout)[0]

    def in_mode(self, custom_mode):
        hb = self.heartbeat_mode
        if hb is None:
            return False
        if self.kind == "px4":
            main = (custom_mode >> 16) & 0xFF
            if (hb >> 16) & 0xFF != main:
                return False
            return main != 4 or ((hb >> 24) & 0xFF) == ((custom_mode >> 24) & 0xFF)
        return hb == custom_mode

    def wait_mode(self, custom_mode, timeout=5.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.in_mode(custom_mode):
                return True
            time.sleep(0.05)
        return False

    def arm(self, arm=True, force=False):
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1 if arm else 0,
                            (21196 if self.kind == "px4" else 2989) if force else 0)[0]

    def param_get(self, name, timeout=3.0, retries=3):
        for _ in range(retries):
            while not self.params.empty():
                self.params.get_nowait()
            self.send(self.m.mav.param_request_read_encode(self.target[0], self.target[1],
                                                           name.encode(), -1))
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                try:
                    p = self.params.get(timeout=max(0.01, deadline - time.monotonic()))
                except queue.Empty:
                    break
                pid = p.param_id if isinstance(p.param_id, str) else p.param_id.decode()
                if pid.rstrip("\x00") == name:
                    return _param_value(p)
        return None

    def param_set(self, name, value, ptype=None, timeout=3.0, retries=3):
        """PARAM_SET; returns the value echoed by the vehicle (None: no echo)."""
        if ptype is None:
            ptype = (mavlink.MAV_PARAM_TYPE_REAL32 if isinstance(value, float)
                     else mavlink.MAV_PARAM_TYPE_INT32)
        for _ in range(retries):
            while not self.params.empty():
                self.params.get_nowait()
            if ptype == mavlink.MAV_PARAM_TYPE_REAL32 or self.kind == "ardupilot":
                # ArduPilot takes every parameter value as a float.
                v = float(value)
            else:
                import struct
                v = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            self.send(self.m.mav.param_set_encode(self.target[0], self.target[1], name.encode(),
                                                  v, ptype))
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                try:
                    p = self.params.get(timeout=max(0.01, deadline - time.monotonic()))
                except queue.Empty:
                    break
                pid = p.param_id if isinstance(p.param_id, str) else p.param_id.decode()
                if pid.rstrip("\x00") == name:
                    return _param_value(p)
        return None

    # setpoints
    def send_position_target(self, time_boot_ms, pos_ned, vel_ned, acc_ned, yaw):
        mask = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        self.send(self.m.mav.set_position_target_local_ned_encode(
            int(time_boot_ms) & 0xFFFFFFFF, self.target[0], self.target[1],
            mavlink.MAV_FRAME_LOCAL_NED, mask, pos_ned[0], pos_ned[1], pos_ned[2],
            vel_ned[0], vel_ned[1], vel_ned[2], acc_ned[0], acc_ned[1], acc_ned[2], yaw, 0.0))

    def send_attitude_target(self, time_boot_ms, q, rates, thrust, type_mask=0,
                             thrust_body=(0.0, 0.0, 0.0)):
        """SET_ATTITUDE_TARGET with the MAVLink 2 extension thrust_body.

        pymavlink 2.4.50's generated dialects predate the extension, so the
        payload is packed here: the base fields, then thrust_body[3] (the
        MAVLink 2 packer trims trailing zeros, so a zero thrust_body is the
        same frame as without the extension; CRC_EXTRA is unchanged).
        """
        msg = self.m.mav.set_attitude_target_encode(
            int(time_boot_ms) & 0xFFFFFFFF, self.target[0], self.target[1], type_mask,
            list(q), rates[0], rates[1], rates[2], thrust)
        payload = msg.unpacker.pack(msg.time_boot_ms, q[0], q[1], q[2], q[3], rates[0], rates[1],
                                    rates[2], thrust, self.target[0], self.target[1], type_mask)
        payload += struct.pack("<3f", *thrust_body)
        with self.lock:
            buf = msg._pack(self.m.mav, msg.crc_extra, payload)
            self.m.write(buf)
            self.m.mav.seq = (self.m.mav.seq + 1) % 256


def _param_value(p):
    """PARAM_VALUE as a number: PX4 sends integers bytewise in the float."""
    v = p.param_value
    if p.param_type in (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT8,
                        mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT16,
                        mavlink.MAV_PARAM_TYPE_UINT16, mavlink.MAV_PARAM_TYPE_UINT32):
        if math.isfinite(v) and v == int(v) and abs(v) < 1e7:
            return int(v)  # ArduPilot: the value as a float
        import struct
        return struct.unpack("<i", struct.pack("<f", v))[0]  # PX4: bytewise
    return v


def yaw_from_q(q):
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def q_from_euler(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def mean(xs):
    xs = list(xs)
    return sum(xs) / len(xs) if xs else float("nan")


def std(xs):
    xs = list(xs)
    if len(xs) < 2:
        return float("nan")
    m = mean(xs)
    return math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))


def rms(xs):
    xs = list(xs)
    return math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else float("nan")


# ---- take-off sequences shared by the experiments ----

def px4_wait_ready(link, timeout=60):
    """Wait until PX4 has a position estimate (LOCAL_POSITION_NED xy valid) and is
    standing on the ground."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if "LOCAL_POSITION_NED" in link.last and "EXTENDED_SYS_STATE" in link.last \
                and link.last["EXTENDED_SYS_STATE"].landed_state == 1:
            return True
        time.sleep(0.2)
    return False


def px4_takeoff(link, alt_m, timeout=40):
    """MIS_TAKEOFF_ALT, arm, NAV_TAKEOFF (param7 NaN), wait for AUTO.LOITER near alt."""
    link.param_set("MIS_TAKEOFF_ALT", float(alt_m))
    deadline = time.monotonic() + 30
    while True:
        r = link.arm(True)
        if r == 0:
            break
        if time.monotonic() > deadline:
            raise RuntimeError("PX4 refused to arm: %s" % RESULT.get(r))
        time.sleep(1.0)
    # LOCAL_POSITION_NED z drifts by a metre in the first seconds after boot
    # (EKF height alignment): take the ground level just before the take-off.
    zs = []
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        zs.append(link.last["LOCAL_POSITION_NED"].z)
        time.sleep(0.05)
    z_ground = mean(zs)
    r, _ = link.command(mavlink.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, float("nan"), float("nan"),
                        float("nan"), float("nan"))
    log("PX4 NAV_TAKEOFF ack", RESULT.get(r), "ground z %.2f" % z_ground)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        lp = link.last.get("LOCAL_POSITION_NED")
        ess = link.last.get("EXTENDED_SYS_STATE")
        if lp is not None and z_ground - lp.z > alt_m - 0.3 and abs(lp.vz) < 0.2 \
                and link.in_mode(px4_mode(4, 3)) and ess is not None and ess.landed_state == 2:
            time.sleep(2.0)  # let it settle in the hold
            return z_ground
        time.sleep(0.1)
    lp = link.last.get("LOCAL_POSITION_NED")
    raise RuntimeError("PX4 take-off did not reach %.1f m (z %.2f, ground %.2f, mode %s, armed %s)"
                       % (alt_m, lp.z, z_ground, mode_name("px4", link.heartbeat_mode or 0),
                          link.armed))


def ap_wait_ready(link, timeout=120):
    """Wait until ArduCopter's EKF has an origin and GPS (LOCAL_POSITION_NED streams)
    and arming checks pass (we simply retry arming later)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if "LOCAL_POSITION_NED" in link.last and "EKF_STATUS_REPORT" in link.last:
            f = link.last["EKF_STATUS_REPORT"].flags
            # const_pos_mode (128) off and pred_pos_horiz_abs (512) on
            if (f & 512) and not (f & 128):
                return True
        time.sleep(0.2)
    return False


def ap_takeoff(link, alt_m, timeout_arm=120, timeout=60):
    """GUIDED, arm (retrying until the pre-arm checks pass), NAV_TAKEOFF alt_m,
    wait until within 0.1 m of it."""
    link.set_mode(4)
    if not link.wait_mode(4, 5):
        raise RuntimeError("ArduCopter did not enter GUIDED")
    deadline = time.monotonic() + timeout_arm
    while True:
        r = link.arm(True)
        if r == 0:
            break
        if time.monotonic() > deadline:
            raise RuntimeError("ArduCopter refused to arm: %s" % RESULT.get(r))
        time.sleep(1.0)
    r, _ = link.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, float(alt_m))
    log("ArduCopter NAV_TAKEOFF ack", RESULT.get(r))
    if r != 0:
        raise RuntimeError("NAV_TAKEOFF refused: %s" % RESULT.get(r))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        lp = link.last.get("LOCAL_POSITION_NED")
        if lp is not None and -lp.z > alt_m - 0.1:
            return
        time.sleep(0.05)
    raise RuntimeError("ArduCopter take-off did not reach %.1f m" % alt_m)


def ap_gcs_link(stack, compid=190, timeout=60):
    """A Link on ArduCopter's ground-station port (SERIAL0) as component
    `compid`, in place of the raw socket Stack.start() holds open there;
    Stack.stop() closes it."""
    if stack._gcs_sock is not None:
        stack._gcs_sock.close()
        stack._gcs_sock = None
    gcs = Link(stack.gcs_url, "ardupilot", 1, compid=compid)
    stack.gcs = gcs
    gcs.wait_autopilot(timeout)
    return gcs


def ap_set_params_checked(link, params, tol=1e-4):
    """PARAM_SET each {name: value}, then read each back with PARAM_REQUEST_READ;
    raises RuntimeError naming every parameter whose echo or read-back is
    missing or differs from the value by more than tol (relative, or absolute
    below 1). Returns {name: {"set", "echo", "read_back"}}."""
    out, bad = {}, []
    for name, v in params.items():
        echo = link.param_set(name, v)
        out[name] = {"set": v, "echo": echo}
    for name, v in params.items():
        back = link.param_get(name)
        out[name]["read_back"] = back
        for what in ("echo", "read_back"):
            got = out[name][what]
            if got is None or abs(got - v) > tol * max(1.0, abs(v)):
                bad.append("%s %s %r (set %r)" % (name, what, got, v))
    log("PARAM_SET", ", ".join("%s %r -> %r" % (n, d["set"], d["read_back"]) for n, d in out.items()))
    if bad:
        raise RuntimeError("parameters did not take: " + "; ".join(bad))
    return out


def ap_request_streams(link, rates):
    """SET_MESSAGE_INTERVAL for {msg_id: Hz}; returns {msg_id: result}."""
    return {mid: link.set_message_interval(mid, hz) for mid, hz in rates.items()}
