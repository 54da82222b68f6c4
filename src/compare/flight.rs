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
use crate::pilot::{Input, Outcome, Output, Pilot, PilotOptions, Status};
use crate::record::{EventKind, FlightRecord};

/// Component id the pilot sends as (the daemon's).
const COMPANION_COMPID: u8 = 191;

/// The pilot gets a tick at least this often (the shell ticks every 20 ms).
const TICK: Duration = Duration::from_millis(20);

/// A pilot and the vehicle on one simulated clock.
pub struct PilotFlight {
    pilot: Pilot,
    vehicle: Endpoint,
    /// Messages from the vehicle not yet handed to the pilot.
    inbox: Vec<(usize, MavMessage)>,
    vehicle_seq: u8,
    companion_seq: u8,
    next_tick: Duration,
    /// The flight log's events (vehicle time s, kind): the core's events
    /// (solves, convergence, switch...) as the pilot recorded them.
    events: Vec<(f64, EventKind)>,
}

impl PilotFlight {
    /// `cfg` flown by a fresh controller against `scenario` (noise seed `seed`).
    pub fn new(cfg: Config, scenario: &Scenario, seed: u64) -> Result<Self, String> {
        let learner = Learner::new(&cfg.controller).map_err(|e| e.to_string())?;
        let pilot = Pilot::new(Arc::new(cfg), learner, PilotOptions::default());
        let mut f = Self {
            pilot,
            vehicle: Endpoint::new(scenario, seed, 1),
            inbox: Vec::new(),
            vehicle_seq: 0,
            companion_seq: 0,
            next_tick: Duration::ZERO,
            events: Vec::new(),
        };
        f.pilot.handle(Duration::ZERO, Input::Tick);
        f.drain_pilot();
        Ok(f)
    }

    /// The pilot's wall time: the simulated time.
    fn now(&self) -> Duration {
        Duration::from_micros(self.vehicle.sim().time_us())
    }

    /// One physics step: the vehicle publishes what is due, the pilot answers
    /// everything at that instant, then the plant advances.
    pub fn step(&mut self) {
        self.vehicle.publish_due();
        self.deliver_vehicle();
        let now = self.now();
        if now >= self.next_tick && self.outcome().is_none() {
            self.next_tick = now + TICK;
            self.pilot.handle(now, Input::Tick);
            self.drain_pilot();
            self.deliver_vehicle();
        }
        self.vehicle.advance();
    }

    /// Hands every queued vehicle message to the pilot, and the vehicle's
    /// answers to those, until both are quiet.
    fn deliver_vehicle(&mut self) {
        loop {
            self.inbox.extend(self.vehicle.take_out());
            if self.inbox.is_empty() {
                return;
            }
            let now = self.now();
            for (_, m) in std::mem::take(&mut self.inbox) {
                if self.outcome().is_some() {
                    return;
                }
                let h = MavHeader {
                    system_id: self.vehicle.system_id() as u32,
                    component_id: COMPONENT_ID,
                    sequence: self.vehicle_seq,
                };
                self.vehicle_seq = self.vehicle_seq.wrapping_add(1);
                self.pilot.handle(now, Input::Vehicle(&h, &m));
                self.drain_pilot();
            }
        }
    }

    /// Everything the pilot queued: messages to the vehicle, solves inline
    /// (their results handed back once the queue is empty), the events of
    /// the flight log; other records, checkpoints and ground-station
    /// messages have no reader here.
    fn drain_pilot(&mut self) {
        loop {
            let mut solved = Vec::new();
            while let Some(o) = self.pilot.poll_output() {
                match o {
                    Output::Setpoint(m) | Output::Vehicle(m) | Output::AllLinks(m) => {
                        let h = MavHeader {
                            system_id: self.pilot.sysid() as u32,
                            component_id: COMPANION_COMPID,
                            sequence: self.companion_seq,
                        };
                        self.companion_seq = self.companion_seq.wrapping_add(1);
                        self.vehicle.handle(0, &h, &m);
                    }
                    Output::Solve(req) => solved.push(req.solve()),
                    Output::Record(FlightRecord::Event { t_s, kind, .. }) => {
                        self.events.push((t_s, kind))
                    }
                    Output::Gcs(_) | Output::Record(_) | Output::Checkpoint(_) => {}
                }
            }
            if solved.is_empty() {
                return;
            }
            for r in solved {
                self.pilot.handle(self.now(), Input::Solved(Box::new(r)));
            }
        }
    }

    /// Advances the plant alone (the pilot is not asked) to the instant the
    /// next state is due: where a bare-controller flight takes over.
    pub fn advance_to_next_state(&mut self) {
        while !self.vehicle.odometry_due(0) {
            self.vehicle.advance();
        }
    }

    /// What the pilot knows.
    pub fn status(&self) -> &Status {
        self.pilot.status()
    }

    /// Set once the mission ended (aborted, failsafe, duration flown).
    pub fn outcome(&self) -> Option<&Outcome> {
        self.pilot.outcome()
    }

    /// The plant.
    pub fn sim(&self) -> &Sim {
        self.vehicle.sim()
    }

    /// Ends the flight where it is (no hand-back: the plant is frozen here)
    /// and returns the plant, the learner with what it learned and the
    /// flight log's events.
    pub fn into_parts(self) -> (Sim, Learner, Vec<(f64, EventKind)>) {
        let sim = self.vehicle.sim().clone();
        let (report, _) = self.pilot.finish();
        (sim, report.learner, self.events)
    }
}
