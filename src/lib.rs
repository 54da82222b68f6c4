//! irl-pilot: an outer-loop position controller for multirotors that learns
//! its own optimal policy online by integral reinforcement learning, and the
//! async MAVLink shell that flies it beside PX4 or ArduPilot.
//!
//! # Layout
//!
//! The crate is a pure, clock-free core wrapped by a thin async shell. The
//! core takes decoded vehicle state (time is in the state) and returns an
//! attitude + thrust setpoint; the shell owns sockets, clocks and files.
//! The module list and the data flow are documented in `docs/interfaces.md`
//! and kept current below as modules land.
//!
//! Core, state in -> setpoint out (see `docs/learning.md`):
//! - [`state`]: `VehicleState` (NED/FRD in) and `AttitudeSetpoint` (NED/FRD out).
//! - [`config`]: the typed, validated YAML tree.
//! - [`frames`]: ENU/FLU <-> NED/FRD, quaternion helpers (the only place).
//! - [`mod@reference`]: p_d, p_d', p_d'' (figure-8 (52), hover, circle, waypoints).
//! - [`outer_loop`], [`observer`], [`disturbance`]: u_c -> thrust (12) and
//!   attitude (13)/(41), the high-gain observer (42)-(45), the external-force
//!   observer.
//! - [`irl`]: bases (54)-(57), cost (15), sample buffer, per-axis least-squares
//!   policy iteration, the gradient law (39), the offline smoother.
//! - [`lqr`]: the closed-form optimum (test oracle).
//! - [`supervisor`]: behaviour+probing -> gate -> learned -> fallback / re-learning.
//! - [`controller`]: composes the above; the API of `docs/interfaces.md` section 3.
//! - [`compare`], [`px4_cascade`]: the `irl-pilot compare` evaluation (uses the SITL).
//!
//! Data flow: VehicleState -> frames -> error state vs reference -> supervisor
//! policy -> outer loop -> frames -> AttitudeSetpoint; samples -> buffer ->
//! SolveRequest (off the control path) -> SolveResult -> supervisor.
//!
//! Shell, MAVLink in -> MAVLink out (see `docs/daemon.md`):
//! - [`link`]: connections (any `mavlink` URL), identity heartbeat, autopilot
//!   profiles (PX4 OFFBOARD, ArduPilot GUIDED_NOGPS), state assembly from
//!   ODOMETRY / HIGHRES_IMU / EXTENDED_SYS_STATE, SET_ATTITUDE_TARGET, telemetry.
//! - [`failsafe`]: stale / invalid state, tracking error, learner divergence ->
//!   ordered actions (pure, wall time passed in).
//! - [`daemon`]: tokio tasks (control path, mission, telemetry, writer), the
//!   offboard handshake, hand-back, SIGTERM, sd_notify watchdog; one job per
//!   file under `src/daemon/` (`control/`, `mission/`, `telemetry.rs`,
//!   `writer.rs`, `summary.rs`, options and the `mission:` config).
//! - [`record`]: JSONL flight log, `summary.json`, atomic checkpoint.
//! - [`demo`], [`plots`]: `irl-pilot demo` (SITL in-process over loopback UDP) and its figures.
//! - [`bench`]: scripted PX4 stand-in, `irl-pilot bench`.
//!
//! Control path: UDP frame -> `link::state` (body-frame velocity rotated to
//! NED) -> `failsafe` -> `Controller::update` -> `link::setpoint` -> UDP frame,
//! in one task, one setpoint per state, stamped with the state's time.

// The learning core lives in the leaf crate `irl-core`; its modules are
// re-exported under their old paths so `irl_pilot::controller` and
// `irl_core::controller` are the same thing.
pub use irl_core::{
    change_detect, controller, disturbance, frames, irl, lqr, mass, observer, outer_loop, payload,
    px4_cascade, reference, state, supervisor,
};

#[cfg(feature = "sim")]
pub mod compare;
pub mod config;

// The daemon shell (MAVLink, tasks, records).
pub mod bench;
pub mod daemon;
#[cfg(feature = "sim")]
pub mod demo;
pub mod failsafe;
pub mod link;
pub mod pilot;
#[cfg(feature = "sim")]
pub mod plots;
pub mod record;
