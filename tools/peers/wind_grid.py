#!/usr/bin/env python3
"""Fly a grid of wind speeds and turbulence beside real ArduCopter SITL, with
ArduPilot's own position controller and the daemon in the same air, and
print the table.

    python3 tools/peers/wind_grid.py --winds 0,6 --turbs 0,2 --duration 120 \
        --binary /tmp/wind-grid-irl-pilot --out /tmp/wind-grid --json wind-grid.json

Every cell (wind W, turbulence U) is two flights, each in a fresh ArduCopter
stack on --instance:
  own:    own_controller_figure8.fly(): GUIDED, arm, NAV_TAKEOFF, ArduPilot's
          own GUIDED position controller on the figure-8 of
          config/ardupilot.yaml (SET_POSITION_TARGET_LOCAL_NED) for --duration;
  daemon: ap_eval.run(): `irl-pilot run` with config/ardupilot.yaml (only
          link.url, records.dir and mission.duration_s changed), which takes
          off, learns in GUIDED_NOGPS and hands back to GUIDED at the mission end.
Before either takes off, SIM_WIND_SPD W, SIM_WIND_DIR --dir, SIM_WIND_TURB U
and SIM_WIND_T --wind-type are set by PARAM_SET on the ground-station link
(SERIAL0) and read back; a value that did not take stops the grid.

SIM_WIND_T: ArduCopter's default, 0, scales the wind speed below
SIM_WIND_T_ALT (60 m) by sqrt(altitude / 60 m), i.e. to 0.18 x SIM_WIND_SPD
at the 2 m the figure-8 is flown at (the turbulence is not scaled). The
grid's default is 1 (no profile), so that --winds is the wind at the
vehicle. --dir is where the wind blows from (default 45: north-east, a
steady push to the south-west on both horizontal axes of the figure-8).

As a check that the air is what was asked for, the mean lean of the vehicle
(ATTITUDE on SERIAL0, above 1.5 m) is reported with its azimuth: in a steady
wind the thrust leans into it, toward --dir.

Per cell: the daemon's switch time after the GUIDED_NOGPS entry, re-learns
(summary.json relearn[]), "mass step" events (flight.jsonl; and the
STATUSTEXTs seen on SERIAL0), the fraction of the mission (entry to hand-back)
flown in the learned phase (flight.jsonl state records' phase, time-weighted),
figure-8 3-D RMS over the mission and over the learned phase, failsafes,
outcome; ArduPilot's own controller's figure-8 3-D RMS over the same span
(figure-8 time 0 to --duration) and over the times the daemon flew learned.
The markdown table goes to stdout at the end, the JSON to --json (rewritten
after every flight); --out DIR keeps each flight's records under
DIR/w<W>-t<U>/{own,daemon}/ (default: a fresh temp dir); --analyse FILE
re-reads a finished grid's JSON and files and prints the table again.
"""

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import traceback

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peer  # noqa: E402
import ap_eval  # noqa: E402
import own_controller_figure8 as own_f8  # noqa: E402
from peer import log  # noqa: E402

REPO = ap_eval.REPO
GRID_INSTANCES = (8, 9)
LEAN_MIN_ALT_M = 1.5


class WindNotSet(RuntimeError):
    """A SIM_WIND_* parameter did not take: the grid stops."""


def floats(text):
    return [float(x) for x in text.split(",") if x.strip()]


def cell_name(wind, turb):
    return "w%g-t%g" % (wind, turb)


class Air:
    """Sets the wind on a stack's SERIAL0 and watches the lean there."""

    def __init__(self, wind, turb, direction, wind_type):
        self.params = {"SIM_WIND_T": int(wind_type), "SIM_WIND_SPD": float(wind),
                       "SIM_WIND_DIR": float(direction), "SIM_WIND_TURB": float(turb)}
        self.read_back = None
        self.gcs = None
        self.alt_m = None
        self.lean = []  # (north, east) of the thrust direction, unit of g

    def set(self, gcs):
        self.gcs = gcs
        try:
            self.read_back = peer.ap_set_params_checked(gcs, self.params)
        except RuntimeError as e:
            raise WindNotSet(str(e))
        gcs.subscribe("LOCAL_POSITION_NED", self._on_lpn)
        gcs.subscribe("ATTITUDE", self._on_att)
        gcs.set_message_interval(30, 10)  # ATTITUDE on SERIAL0 only
        gcs.set_message_interval(32, 10)

    def _on_lpn(self, m, now):
        self.alt_m = -m.z

    def _on_att(self, m, now):
        if self.alt_m is None or self.alt_m < LEAN_MIN_ALT_M:
            return
        cr, sr = math.cos(m.roll), math.sin(m.roll)
        sp = math.sin(m.pitch)
        cy, sy = math.cos(m.yaw), math.sin(m.yaw)
        # horizontal part of the thrust direction R (0, 0, -1), NED
        self.lean.append((-(cy * sp * cr + sy * sr), -(sy * sp * cr - cy * sr)))

    def own_hook(self, st):
        # own_controller_figure8 holds SERIAL0 as a raw socket: make it a Link
        self.set(peer.ap_gcs_link(st))

    def daemon_hook(self, st, gcs):
        self.set(gcs)

    def report(self):
        out = {"params": self.read_back}
        if self.lean:
            n = peer.mean(x[0] for x in self.lean)
            e = peer.mean(x[1] for x in self.lean)
            out["mean_lean_deg"] = round(math.degrees(math.asin(min(1.0, math.hypot(n, e)))), 2)
            out["lean_toward_deg"] = round(math.degrees(math.atan2(e, n)) % 360, 1)
            out["lean_samples"] = len(self.lean)
        return out

    def close(self):
        if self.gcs is not None:
            self.gcs.close()
            self.gcs = None


def rms3(rows):
    err = [sum((p - r) ** 2 for p, r in zip(x["pos_ned_m"], x["ref_ned_m"])) for x in rows]
    return round(math.sqrt(sum(err) / len(err)), 4) if err else None


def outcome_text(o):
    """summary.json flight.outcome ({"outcome": "completed", ...}) as one word or line."""
    if isinstance(o, dict):
        rest = ", ".join("%s" % v for k, v in o.items() if k != "outcome")
        return o.get("outcome", "?") + (" (%s)" % rest if rest else "")
    return o


def learned_intervals(span, t0):
    """[[from, to], ...] figure-8 time (s from the entry) of the runs of learned
    state records."""
    out, start, prev = [], None, None
    for x in span:
        if x["phase"] == "learned":
            if start is None:
                start = x["t_s"]
            prev = x["t_s"]
        elif start is not None:
            out.append([round(start - t0, 2), round(prev - t0, 2)])
            start = None
    if start is not None:
        out.append([round(start - t0, 2), round(prev - t0, 2)])
    return out


def gate_reason(text):
    """A gate refusal without its numbers: "axis 2: linearised gains not positive"."""
    t = text.replace("gate refused: ", "")
    return " ".join(w for w in t.split() if not any(c.isdigit() for c in w.strip("(),:"))
                    or w.startswith("axis") or w.rstrip(":").isdigit())


def daemon_metrics(records, statustext):
    """The grid's numbers from one daemon flight's records."""
    s, ev, states = ap_eval.read_records(records)
    entry = ap_eval.entry_time(ev)
    hand_back = next((e["t_s"] for e in ev if "hand back to" in e.get("text", "")
                      and (entry is None or e["t_s"] >= entry)), None)
    # the first switch to a learned policy (summary.json's learned.switched_at_s
    # is the current generation's: None after a re-learn that did not finish)
    switch = next((e["t_s"] for e in ev if e.get("kind") == "switch"
                   and (entry is None or e["t_s"] >= entry)), None)
    t0 = entry if entry is not None else (states[0]["t_s"] if states else 0.0)
    t1 = hand_back if hand_back is not None else (states[-1]["t_s"] if states else t0)
    span = [x for x in states if t0 <= x["t_s"] <= t1]
    phase_s = {}
    for a, b in zip(span, span[1:]):
        phase_s[a["phase"]] = phase_s.get(a["phase"], 0.0) + (b["t_s"] - a["t_s"])
    total = sum(phase_s.values())
    ref = [x for x in span if x.get("ref_ned_m") is not None]
    learned = [x for x in ref if x["phase"] == "learned"]
    flight = s.get("flight", {})
    m = {
        "entry_t_s": entry, "hand_back_t_s": hand_back,
        "mission_s": round(t1 - t0, 2),
        "switch_after_entry_s": round(switch - entry, 2) if None not in (switch, entry) else None,
        "relearns": len(s.get("relearn") or []),
        "relearns_switched": sum(1 for r in s.get("relearn") or [] if r.get("switched_at_s") is not None),
        "relearn_triggers": [r.get("trigger") for r in s.get("relearn") or []],
        "mass_steps": sum(1 for e in ev if e.get("kind") == "mass_step"),
        "mass_steps_statustext": sum(1 for _, _, t in statustext if "mass step" in t),
        "mass_changes": sum(1 for e in ev if e.get("kind") == "mass_change"),
        "fallbacks": sum(1 for e in ev if e.get("kind") == "fallback"),
        "gate_rejections": sum(1 for e in ev if e.get("kind") == "gate_rejected"),
        "gate_reasons": sorted({gate_reason(e["text"]) for e in ev if e.get("kind") == "gate_rejected"}),
        "window_exhausted": any(e.get("kind") == "window_exhausted" for e in ev),
        "phase_s": {k: round(v, 2) for k, v in sorted(phase_s.items())},
        "learned_fraction": round(phase_s.get("learned", 0.0) / total, 4) if total > 0 else None,
        "rms_mission_m": rms3(ref),
        "rms_learned_m": rms3(learned),
        "learned_intervals_s": learned_intervals(span, t0),
        "failsafes": flight.get("failsafes"),
        "outcome": outcome_text(flight.get("outcome")),
        "outcome_json": flight.get("outcome"),
        "mass_estimate_kg": flight.get("mass_estimate_kg"),
        "summary_tracking": s.get("tracking"),
        "payload_events": [(round(e["t_s"] - t0, 2), e.get("text")) for e in ev
                             if e.get("kind") in ("mass_step", "mass_change", "relearned")],
    }
    return m


def fly_own(cell_dir, air, a):
    d = os.path.join(cell_dir, "own")
    os.makedirs(os.path.join(d, "stack"), exist_ok=True)
    try:
        out, rows = own_f8.fly("ardupilot", instance=a.instance, speedup=a.speedup,
                               duration=a.duration, csv=os.path.join(d, "own.csv"),
                               workdir=os.path.join(d, "stack"), before_takeoff=air.own_hook)
    finally:
        air.close()
    with open(os.path.join(d, "own.json"), "w") as f:
        json.dump(out, f, indent=1)
    whole = out.get("tracking_whole_flight") or {}
    return {"rms_mission_m": whole.get("rms_3d_m"), "max_3d_m": whole.get("max_3d_m"),
            "mean_error_ned_m": whole.get("mean_ned_m"), "states": out.get("states"),
            "wall_s": out.get("wall_s"), "rows": rows}


def fly_daemon(cell_dir, air, a):
    d = os.path.join(cell_dir, "daemon")
    os.makedirs(os.path.join(d, "stack"), exist_ok=True)
    try:
        res = ap_eval.run(instance=a.instance, speedup=a.speedup, duration=a.duration,
                          out=d, binary=a.binary, workdir=os.path.join(d, "stack"),
                          before_daemon=air.daemon_hook, overrides=a.overrides or None)
        statustext = list(air.gcs.statustext) if air.gcs is not None else []
    finally:
        air.close()
    with open(os.path.join(d, "eval.json"), "w") as f:
        json.dump(res, f, indent=1)
    m = daemon_metrics(os.path.join(d, "records"), statustext)
    m["daemon_rc"] = res.get("daemon_rc")
    m["daemon_wall_s"] = res.get("daemon_wall_s")
    m["learned_tracking_switch_plus_10s"] = res.get("learned_tracking")
    m["after_hand_back"] = res.get("after_hand_back")
    return m


def own_learned_span(cell, rows, duration):
    """The own controller's figure-8 RMS over the times (figure-8 s) the daemon
    flew in the learned phase, into cell["own"]; True if set."""
    iv = (cell.get("daemon") or {}).get("learned_intervals_s")
    if not rows or not iv or "error" in (cell.get("own") or {"error": 1}):
        return False
    sel = [r for r in rows if any(a <= r[0] <= b for a, b in iv)]
    st = own_f8.stats(sel, 0.0, duration)
    cell["own"]["rms_learned_span_m"] = st["rms_3d_m"] if st else None
    cell["own"]["learned_span_samples"] = len(sel)
    return True


def read_own_csv(path):
    rows = []
    with open(path) as f:
        next(f)
        for line in f:
            v = [float(x) for x in line.split(",")]
            rows.append((v[0], tuple(v[1:4]), tuple(v[4:7])))
    return rows


def reanalyse(grid):
    """Recompute the daemon's and the own controller's numbers of a finished
    grid from the flights' files under grid["out"] (the STATUSTEXT count and
    the lean are kept: they were seen live)."""
    for c in grid["cells"]:
        cell_dir = os.path.join(grid["out"], cell_name(c["wind_mps"], c["turb_mps"]))
        dm = c.get("daemon")
        if dm and "error" not in dm:
            seen = [(0, 0, "mass step")] * dm.get("mass_steps_statustext", 0)
            dm.update(daemon_metrics(os.path.join(cell_dir, "daemon", "records"), seen))
        csv = os.path.join(cell_dir, "own", "own.csv")
        if c.get("own") and os.path.exists(csv):
            own_learned_span(c, read_own_csv(csv), grid["duration_s"])
    return grid


def fmt(x, f="%.3f"):
    return "-" if x is None else (f % x if isinstance(x, (int, float)) else str(x))


def table(cells):
    head = ("| wind m/s | turb m/s | switch s | re-learns | mass steps (log / STATUSTEXT) | learned % "
            "| daemon RMS mission m | daemon RMS learned m | failsafes | outcome "
            "| own RMS mission m | own RMS, daemon's learned times m | lean own / daemon deg |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for c in cells:
        dm, ow = c.get("daemon") or {}, c.get("own") or {}
        lean = "%s / %s" % (fmt((ow.get("air") or {}).get("mean_lean_deg"), "%.1f"),
                            fmt((dm.get("air") or {}).get("mean_lean_deg"), "%.1f"))
        if "error" in dm:
            dcols = ["error: %s" % dm["error"].splitlines()[-1][:60]] + ["-"] * 7
        elif dm:
            lf = dm.get("learned_fraction")
            fs = dm.get("failsafes")
            dcols = [fmt(dm.get("switch_after_entry_s"), "%.1f"),
                     "%d (%d done)" % (dm.get("relearns", 0), dm.get("relearns_switched", 0)),
                     "%d / %d" % (dm.get("mass_steps", 0), dm.get("mass_steps_statustext", 0)),
                     fmt(None if lf is None else 100 * lf, "%.1f"),
                     fmt(dm.get("rms_mission_m"), "%.4f"), fmt(dm.get("rms_learned_m"), "%.4f"),
                     (", ".join(fs) if fs else "none") if fs is not None else "-",
                     fmt(dm.get("outcome"), "%s")]
        else:
            dcols = ["-"] * 8
        if "error" in ow:
            ocols = ["error: %s" % ow["error"].splitlines()[-1][:60], "-"]
        else:
            ocols = [fmt(ow.get("rms_mission_m"), "%.4f"), fmt(ow.get("rms_learned_span_m"), "%.4f")]
        lines.append("| %g | %g | " % (c["wind_mps"], c["turb_mps"]) + " | ".join(dcols + ocols + [lean]) + " |")
    return "\n".join(lines)


def git_head():
    try:
        return subprocess.run(["git", "-C", REPO, "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--winds", type=floats, default=floats("0,3,6,9"), help="SIM_WIND_SPD, m/s")
    ap.add_argument("--turbs", type=floats, default=floats("0,1,2,3"), help="SIM_WIND_TURB, m/s")
    ap.add_argument("--dir", type=float, default=45.0, help="SIM_WIND_DIR, deg, where it blows from")
    ap.add_argument("--wind-type", type=int, default=1, choices=(0, 1, 2),
                    help="SIM_WIND_T (1: no altitude profile; 0, ArduCopter's default: "
                         "sqrt(alt / SIM_WIND_T_ALT) below SIM_WIND_T_ALT)")
    ap.add_argument("--cells", help="only these W:U pairs, e.g. 0:0,6:2 (instead of the full grid)")
    ap.add_argument("--duration", type=float, default=120.0, help="mission, vehicle s")
    ap.add_argument("--instance", type=int, default=8, choices=GRID_INSTANCES)
    ap.add_argument("--speedup", type=float, default=1)
    ap.add_argument("--only", choices=("daemon", "own", "both"), default="both")
    ap.add_argument("--out", help="keep each flight's records here (default: a temp dir)")
    ap.add_argument("--json", help="write the grid's JSON here")
    ap.add_argument("--binary", default=ap_eval.DEFAULT_BINARY)
    ap.add_argument("--set", action="append", default=[], metavar="KEY.PATH=YAML",
                    help="daemon config override (repeatable), e.g. "
                         "controller.outer_loop.disturbance_observer.vertical_bandwidth_radps=16")
    ap.add_argument("--analyse", metavar="GRID_JSON",
                    help="re-read a finished grid (its --json and --out files), print the table")
    a = ap.parse_args()
    import yaml
    a.overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in a.set)}
    if a.analyse:
        with open(a.analyse) as f:
            grid = reanalyse(json.load(f))
        if a.json:
            with open(a.json, "w") as f:
                json.dump(grid, f, indent=1)
        print(table(grid["cells"]))
        return
    if a.only != "own" and not os.access(a.binary, os.X_OK):
        raise SystemExit("no daemon binary at %s (cargo build --release -p irl-pilot, or --binary)"
                         % a.binary)
    a.out = os.path.abspath(a.out or tempfile.mkdtemp(prefix="wind-grid-"))
    os.makedirs(a.out, exist_ok=True)
    log("records under", a.out)
    if a.cells:
        pairs = [tuple(float(v) for v in p.split(":")) for p in a.cells.split(",") if p.strip()]
    else:
        pairs = [(w, u) for w in a.winds for u in a.turbs]
    grid = {"date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "repo_commit": git_head(), "instance": a.instance, "speedup": a.speedup,
            "duration_s": a.duration, "dir_deg": a.dir, "wind_type": a.wind_type,
            "only": a.only, "out": a.out, "cells": []}
    if a.only != "own":
        grid["binary"] = a.binary
        grid["binary_sha256"] = sha256(a.binary)
    t_wall0 = time.monotonic()

    def save():
        grid["wall_s"] = round(time.monotonic() - t_wall0, 1)
        if a.json:
            with open(a.json, "w") as f:
                json.dump(grid, f, indent=1)

    for wind, turb in pairs:
        cell = {"wind_mps": wind, "turb_mps": turb}
        grid["cells"].append(cell)
        cell_dir = os.path.join(a.out, cell_name(wind, turb))
        log("cell wind %g m/s, turbulence %g m/s, from %g deg" % (wind, turb, a.dir))
        own_rows = None
        for who in ("own", "daemon"):
            if a.only not in (who, "both"):
                continue
            air = Air(wind, turb, a.dir, a.wind_type)
            t0 = time.monotonic()
            try:
                r = (fly_own if who == "own" else fly_daemon)(cell_dir, air, a)
            except WindNotSet:
                save()
                raise
            except Exception:
                log("%s flight failed:" % who, traceback.format_exc())
                r = {"error": traceback.format_exc()}
            if who == "own":
                own_rows = r.pop("rows", None)
            r["air"] = air.report()
            r["cell_wall_s"] = round(time.monotonic() - t0, 1)
            cell[who] = r
            save()
        if own_learned_span(cell, own_rows, a.duration):
            save()
    save()
    print(table(grid["cells"]))
    failed = [(c["wind_mps"], c["turb_mps"], who) for c in grid["cells"] for who in ("own", "daemon")
              if "error" in (c.get(who) or {})]
    if failed:
        log("flights that failed (wind, turbulence, controller):", failed)
        sys.exit(1)


if __name__ == "__main__":
    main()
