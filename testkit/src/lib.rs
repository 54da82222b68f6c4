//! irl-testkit: what the tests of irl-pilot share, in one dev-only crate
//! (a workspace member that no binary depends on, so nothing here reaches
//! the flight build).
//!
//! - [`Drive`] (re-exported from `irl_pilot::pilot::drive`, where `compare`
//!   uses it too): the one loop that flies a `Pilot` against a sans-IO
//!   vehicle on a fake clock, and its [`Vehicle`] trait.
//! - The stand-ins: [`FakePx4`] (kept in `irl_pilot::bench`, which
//!   `irl-pilot bench` needs on a socket) and [`ardupilot::FakeArdupilot`].
//! - [`px4_flight`], [`ardupilot_flight`]: a fresh learner's pilot beside
//!   each, ticked every millisecond.
//! - [`prereq`]: what a test needs from outside Rust (the real stacks of
//!   `../shared/peers`, a Python venv with the pinned packages), found or
//!   skipped loudly; [`peers`]: the real stacks' processes and flight logs.

pub mod ardupilot;
pub mod peers;
pub mod prereq;

use std::sync::Arc;
use std::time::Duration;

pub use irl_pilot::bench::FakePx4;
pub use irl_pilot::pilot::drive::{Drive, Vehicle, COMPANION_COMPID};

use ardupilot::FakeArdupilot;
use irl_pilot::config::Config;
use irl_pilot::learner::Learner;
use irl_pilot::pilot::{Pilot, PilotOptions};

/// The fake clock's step: 1 ms, ticking the pilot every step.
pub const STEP: Duration = Duration::from_millis(1);

/// A pilot with a fresh learner for `cfg` and `opts`.
pub fn pilot(cfg: Config, opts: PilotOptions) -> Pilot {
    let learner = Learner::new(&cfg.controller).expect("the test's config is valid");
    Pilot::new(Arc::new(cfg), learner, opts)
}

/// A fresh pilot beside the PX4 stand-in (100 Hz ODOMETRY).
pub fn px4_flight(cfg: Config) -> Drive<FakePx4> {
    Drive::new(
        pilot(cfg, PilotOptions::default()),
        FakePx4::new(100.0),
        STEP,
        STEP,
    )
}

/// A fresh pilot beside `ap`.
pub fn ardupilot_flight(cfg: Config, ap: FakeArdupilot) -> Drive<FakeArdupilot> {
    Drive::new(pilot(cfg, PilotOptions::default()), ap, STEP, STEP)
}
