//! irl-pilot: an outer-loop position controller for multirotors that learns
//! its own optimal policy online by integral reinforcement learning, and the
//! MAVLink daemon that flies it beside PX4 or ArduPilot.
//!
//! # Layout
//!
//! Three rooms, each depending only on the ones before it:
//!
//! 1. **The core**, crate `irl-core` (`core/`): pure and clock-free, state in
//!    -> setpoint out; re-exported here under its module names
//!    ([`learner`], the façade the pilot flies; [`controller`], [`outer_loop`], [`irl`], [`supervisor`], [`mass`],
//!    [`change_detect`], [`payload`], [`frames`], [`mod@reference`],
//!    [`lqr`], [`state`]...). No tokio, no MAVLink, no daemon types.
//! 2. **The pilot**, [`pilot`]: every decision of the daemon, sans-IO. It
//!    takes decoded MAVLink messages, solve results, ticks and a shutdown
//!    request with the wall time, and queues setpoints, commands,
//!    telemetry, records, checkpoints and solve requests. Its rooms:
//!    `vehicle` (who is the vehicle), `control` (state -> setpoint,
//!    failsafes) and `learning` (bookkeeping after each update), `mission`
//!    (the flight sequence, one method per step, with standby, re-engagement
//!    and the pilot's engagement), `request` (retried commands and parameter
//!    reads), `commands` (the ground station's command set), `telemetry`,
//!    `summary`. It speaks MAVLink through [`link`] (pure codecs: autopilot
//!    profiles, state assembly, setpoints, telemetry messages, signing,
//!    peer pinning) and checks with [`failsafe`].
//! 3. **The shell**, [`daemon`]: sockets, timers, signals and files. The
//!    vehicle link and the pilot run on their own control thread (SCHED_FIFO
//!    when allowed, `daemon::realtime`); solves on a nice +10 solver thread;
//!    the flight log and checkpoints on a writer thread ([`record`]); the
//!    ground-station link on the main runtime. `daemon::floor` is the control
//!    thread with no pilot: `bench`'s measure of what the machine costs.
//!
//! Configuration: [`config`] composes the core's `controller:` section with
//! the daemon's `link`, `mission`, `failsafe` and `records` sections (each in
//! `src/config/`), and depends on nothing else in this crate.
//!
//! Around them: [`report`] (`irl-pilot report DIR`: the figures of
//! [`plots`] and report.html from any records directory), [`demo`] (the
//! mission against the in-process SITL over loopback UDP, then the
//! report), [`compare`] (the same [`pilot`] learning
//! against the SITL's sans-IO PX4 endpoint on the simulated clock, no
//! sockets; then fixed policies, [`px4_cascade`] among them, flown by the
//! bare controller on the plant), [`mod@bench`] (`irl-pilot bench` and the
//! PX4 stand-in `FakePx4`, sans-IO, with its socket wrapper `FakeVehicle`).
//!
//! Control path: UDP frame -> `daemon::connection` (decode) -> `Pilot::handle`
//! (`pilot::vehicle` -> `link::state` -> `failsafe` -> `Learner::control`:
//! the mass estimate, then the setpoint -> `link::setpoint`) ->
//! `Output::Setpoint` -> UDP frame, one setpoint per state, stamped with the
//! state's time; the learning bookkeeping (`Learner::after`: the sample,
//! the monitors, the payload decisions, the solve and the events; then the
//! pilot's records and telemetry) runs only after the setpoint has left.

// The learning core lives in the leaf crate `irl-core`; its modules are
// re-exported under their old paths so `irl_pilot::controller` and
// `irl_core::controller` are the same thing.
pub use irl_core::{
    change_detect, controller, disturbance, frames, geo, irl, learner, lqr, mass, observer,
    outer_loop, payload, px4_cascade, reference, shaper, state, supervisor, thrust,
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
pub mod logging;
#[cfg(feature = "monitor")]
pub mod monitor;
pub mod pilot;
#[cfg(feature = "report")]
pub mod plots;
pub mod record;
#[cfg(feature = "report")]
pub mod report;
