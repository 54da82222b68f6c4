//! The daemon's [`Pilot`] flying the bundled SITL's sans-IO PX4
//! [`Endpoint`] in one thread, on the simulation's clock: the pilot's wall
//! time is the simulated time, messages pass as values (no socket, no
//! encoding), solves run inline. The mission is the daemon's own (vehicle,
//! streams, MPC_THR_HOVER, hold stream, OFFBOARD, fly); only its I/O is
//! replaced, as the shell (`crate::daemon`) or the protocol tests do.
//!
//! Each setpoint reaches the vehicle at the instant of the state it answers
//! (a link with no latency), so a state measured at t acts from t to the next
//! state, as in the paper's loop.

use std::sync::Arc;
use std::time::Duration;

use irl_sitl::endpoint::{Endpoint, COMPONENT_ID};
use irl_sitl::{Scenario, Sim};
use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;

use crate::config::Config;
use crate::learner::Learner;
use crate::pilot::drive::{Drive, Vehicle};
use crate::pilot::{Outcome, Pilot, PilotOptions, Status};
use crate::record::{EventKind, FlightRecord};

/// The pilot gets a tick at least this often (the shell ticks after 20 ms
/// without input).
const TICK: Duration = Duration::from_millis(20);

/// The SITL's PX4 endpoint as a vehicle of the drive loop: its clock is
/// the plant's, one physics step per step of the loop.
struct SitlPx4 {
    ep: Endpoint,
    seq: u8,
}

impl SitlPx4 {
    fn out(&mut self) -> Vec<(MavHeader, MavMessage)> {
        let (sysid, mut seq) = (self.ep.system_id() as u32, self.seq);
        let out = self
            .ep
            .take_out()
            .map(|(_, m)| {
                let h = MavHeader {
                    system_id: sysid,
                    component_id: COMPONENT_ID,
                    sequence: seq,
                };
                seq = seq.wrapping_add(1);
                (h, m)
            })
            .collect();
        self.seq = seq;
        out
    }
}

impl Vehicle for SitlPx4 {
    fn poll(&mut self, now: Duration) -> Vec<(MavHeader, MavMessage)> {
        while Duration::from_micros(self.ep.sim().time_us()) < now {
            self.ep.advance();
        }
        self.ep.publish_due();
        self.out()
    }

    fn on_message(
        &mut self,
        _now: Duration,
        from: &MavHeader,
        m: &MavMessage,
    ) -> Vec<(MavHeader, MavMessage)> {
        self.ep.handle(0, from, m);
        self.out()
    }
}

/// A pilot and the vehicle on one simulated clock.
pub struct PilotFlight {
    drive: Drive<SitlPx4>,
}

impl PilotFlight {
    /// `cfg` flown by a fresh learner against `scenario` (noise seed `seed`).
    pub fn new(cfg: Config, scenario: &Scenario, seed: u64) -> Result<Self, String> {
        let learner = Learner::new(&cfg.controller).map_err(|e| e.to_string())?;
        let pilot = Pilot::new(Arc::new(cfg), learner, PilotOptions::default());
        let vehicle = SitlPx4 {
            ep: Endpoint::new(scenario, seed, 1),
            seq: 0,
        };
        let step = Duration::from_micros(vehicle.ep.sim().dt_us());
        Ok(Self {
            drive: Drive::new(pilot, vehicle, step, TICK),
        })
    }

    /// One physics step: the plant advances, the vehicle publishes what is
    /// due, the pilot answers everything at that instant.
    pub fn step(&mut self) {
        self.drive.step();
    }

    /// Advances the plant alone (the pilot is not asked) to the instant the
    /// next state is due: where a bare-controller flight takes over.
    pub fn advance_to_next_state(&mut self) {
        let ep = &mut self.drive.vehicle.ep;
        while !ep.odometry_due(0) {
            ep.advance();
        }
    }

    /// A message from a ground station (`sysid`, `compid`) on the
    /// ground-station link, at the current instant.
    pub fn gcs(&mut self, sysid: u8, compid: u8, m: &MavMessage) {
        let h = MavHeader {
            system_id: u32::from(sysid),
            component_id: compid,
            sequence: 0,
        };
        self.drive.input(crate::pilot::Input::Gcs(&h, m));
    }

    /// A message from a stranger on the vehicle link (a router between).
    pub fn inject(&mut self, sysid: u8, compid: u8, m: &MavMessage) {
        self.drive.inject(sysid, compid, m);
    }

    /// What became of the user's setpoints.
    pub fn setpoint_counts(&self) -> crate::pilot::SetpointCounts {
        self.drive.pilot().setpoint_counts()
    }

    /// What the pilot sent on the ground-station link only (its
    /// POSITION_TARGET_* telemetry, command ACKs), in order.
    pub fn gcs_sent(&self) -> &[MavMessage] {
        &self.drive.gcs
    }

    /// The flight log so far.
    pub fn records(&self) -> &[FlightRecord] {
        &self.drive.records
    }

    /// The learner (its reference, telemetry).
    pub fn learner(&self) -> &Learner {
        self.drive.pilot().learner()
    }

    /// What the pilot knows.
    pub fn status(&self) -> &Status {
        self.drive.pilot().status()
    }

    /// Set once the mission ended (aborted, failsafe, duration flown).
    pub fn outcome(&self) -> Option<&Outcome> {
        self.drive.outcome()
    }

    /// The plant.
    pub fn sim(&self) -> &Sim {
        self.drive.vehicle.ep.sim()
    }

    /// Ends the flight where it is (no hand-back: the plant is frozen here)
    /// and returns the plant, the learner with what it learned and the
    /// flight log's events (vehicle time s, kind): the core's events
    /// (solves, convergence, switch...) as the pilot recorded them.
    pub fn into_parts(self) -> (Sim, Learner, Vec<(f64, EventKind)>) {
        let sim = self.sim().clone();
        let events = self
            .drive
            .records
            .iter()
            .filter_map(|r| match r {
                FlightRecord::Event { t_s, kind, .. } => Some((*t_s, *kind)),
                _ => None,
            })
            .collect();
        let (report, _) = self.drive.finish();
        (sim, report.learner, events)
    }
}
