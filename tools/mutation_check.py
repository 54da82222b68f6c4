#!/usr/bin/env python3
"""Deliberately broken builds: each mutation is applied to a clean checkout,
the fast test set is run, and the tests that fail are listed. A mutation that
fails no test is a hole in the suite. Run from the repository root on a tree
with no uncommitted changes to the mutated files (each is restored with
`git checkout` afterwards); takes a rebuild per mutation (minutes each).

    python3 tools/mutation_check.py            # all mutations
    python3 tools/mutation_check.py sign-flip  # one by name
"""
import re
import subprocess
import sys

MUTATIONS = [
    (
        "sign-flip",
        "NED -> ENU keeps the sign of z (up is down)",
        "core/src/frames.rs",
        "pub fn enu_from_ned(v_ned: &Vector3<f64>) -> Vector3<f64> {\n    Vector3::new(v_ned.y, v_ned.x, -v_ned.z)",
        "pub fn enu_from_ned(v_ned: &Vector3<f64>) -> Vector3<f64> {\n    Vector3::new(v_ned.y, v_ned.x, v_ned.z)",
    ),
    (
        "estimator-off",
        "the learner never runs the mass estimate",
        "core/src/learner.rs",
        "    fn estimate_mass(&mut self, s: &VehicleState) {\n",
        "    fn estimate_mass(&mut self, s: &VehicleState) {\n        if s.time_us < u64::MAX {\n            return;\n        }\n",
    ),
    (
        "gate-open",
        "the safety gate accepts every solution",
        "core/src/supervisor.rs",
        ") -> Result<(), GateFailure> {\n    let w = &sol.weights;\n",
        ") -> Result<(), GateFailure> {\n    if kappa > 0.0 {\n        return Ok(());\n    }\n    let w = &sol.weights;\n",
    ),
]

# The suite minus the real stacks, the interop tests (Python) and the
# real-time socket suites: what a mutation should already fail.
TESTS = [
    "cargo", "test", "--release", "--no-fail-fast",
    "-p", "irl-core", "-p", "irl-pilot", "--lib",
    "--test", "learning_supervisor", "--test", "learning_paper",
    "--test", "learning_params", "--test", "learning_realistic",
    "--test", "pilot_protocol", "--test", "pilot_ardupilot",
    "--test", "payload_sitl", "--test", "mass_sitl", "--test", "daemon_sitl",
]


def run(name, why, path, old, new):
    text = open(path).read()
    if old not in text:
        print(f"{name}: pattern not found in {path}: update this script")
        return False
    open(path, "w").write(text.replace(old, new, 1))
    try:
        out = subprocess.run(TESTS, capture_output=True, text=True)
    finally:
        subprocess.run(["git", "checkout", "--", path], check=True)
    failed = sorted(set(re.findall(r"^test (\S+) \.\.\. FAILED", out.stdout, re.M)))
    build_error = "error[" in out.stderr and not failed
    if build_error:
        print(f"{name} ({why}): the build failed\n{out.stderr[-2000:]}")
        return True
    print(f"{name} ({why}): {len(failed)} failing tests")
    for t in failed:
        print(f"    {t}")
    return bool(failed)


def main():
    want = set(sys.argv[1:])
    caught = [run(*m) for m in MUTATIONS if not want or m[0] in want]
    if not all(caught):
        print("a mutation failed no test")
        sys.exit(1)


if __name__ == "__main__":
    main()
