//! The one loop that flies a [`Pilot`] against a sans-IO vehicle on a
//! simulated clock: the vehicle publishes what is due, the pilot answers
//! everything at that instant (the vehicle's answers to it too), solves run
//! inline and come back as [`Input::Solved`], the pilot ticks. No socket,
//! no sleep, no wall clock: every bound a test sets on it is exact. The
//! protocol tests fly it against the PX4 and ArduPilot stand-ins, `compare`
//! against the SITL's PX4 endpoint.

use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;

use super::{Input, Outcome, Output, Pilot, PilotReport};
use crate::record::FlightRecord;

/// The companion's component id (MAV_COMP_ID_ONBOARD_COMPUTER).
pub const COMPANION_COMPID: u8 = 191;

/// A vehicle a [`Drive`] flies the pilot against.
pub trait Vehicle {
    /// What the vehicle publishes up to `now` (its own clock advanced to it).
    fn poll(&mut self, now: Duration) -> Vec<(MavHeader, MavMessage)>;
    /// A message from the companion `from` at `now`; the vehicle's answers,
    /// delivered to the pilot at the same instant.
    fn on_message(
        &mut self,
        now: Duration,
        from: &MavHeader,
        m: &MavMessage,
    ) -> Vec<(MavHeader, MavMessage)>;
}

/// A pilot and a vehicle on one simulated clock, with what the pilot wrote.
pub struct Drive<V: Vehicle> {
    pilot: Option<Pilot>,
    /// The vehicle (tests script it between steps).
    pub vehicle: V,
    now: Duration,
    step: Duration,
    tick_every: Duration,
    next_tick: Duration,
    companion_seq: u8,
    /// Flight-log records, in order.
    pub records: Vec<FlightRecord>,
    /// Checkpoints, parsed.
    pub checkpoints: Vec<serde_json::Value>,
    /// What the pilot sent to the ground-station link only.
    pub gcs: Vec<MavMessage>,
    /// Solves the pilot asked for.
    pub solve_count: usize,
}

impl<V: Vehicle> Drive<V> {
    /// `pilot` beside `vehicle`, the clock advancing `step` per
    /// [`Drive::step`] and the pilot ticked every `tick_every` (the daemon's
    /// shell ticks after 20 ms without input; a test may tick every step).
    /// The pilot gets its first tick at time zero.
    pub fn new(pilot: Pilot, vehicle: V, step: Duration, tick_every: Duration) -> Self {
        let mut d = Self {
            pilot: Some(pilot),
            vehicle,
            now: Duration::ZERO,
            step,
            tick_every,
            next_tick: tick_every,
            companion_seq: 0,
            records: Vec::new(),
            checkpoints: Vec::new(),
            gcs: Vec::new(),
            solve_count: 0,
        };
        d.input(Input::Tick);
        d
    }

    /// The simulated time.
    pub fn now(&self) -> Duration {
        self.now
    }

    /// The pilot (until [`Drive::finish`]).
    pub fn pilot(&self) -> &Pilot {
        self.pilot.as_ref().expect("the pilot has finished")
    }

    /// The mission's outcome, once it has one.
    pub fn outcome(&self) -> Option<&Outcome> {
        self.pilot().outcome()
    }

    /// The mission has ended.
    pub fn done(&self) -> bool {
        self.outcome().is_some()
    }

    /// Hands an input to the pilot and delivers everything that follows (the
    /// vehicle's answers, inline solves) at the same instant.
    pub fn input(&mut self, input: Input<'_>) {
        let pilot = self.pilot.as_mut().expect("the pilot has finished");
        pilot.handle(self.now, input);
        let me = MavHeader {
            system_id: pilot.sysid() as u32,
            component_id: COMPANION_COMPID,
            sequence: self.companion_seq,
        };
        let (mut answers, mut solved) = (Vec::new(), Vec::new());
        while let Some(o) = pilot.poll_output() {
            match o {
                Output::Gcs(m) => self.gcs.push(m),
                Output::Setpoint(m) | Output::Vehicle(m) | Output::AllLinks(m) => {
                    self.companion_seq = self.companion_seq.wrapping_add(1);
                    answers.extend(self.vehicle.on_message(self.now, &me, &m));
                }
                Output::Record(r) => self.records.push(r),
                Output::Checkpoint(b) => self
                    .checkpoints
                    .push(serde_json::from_slice(&b).unwrap_or(serde_json::Value::Null)),
                Output::Solve(req) => {
                    self.solve_count += 1;
                    solved.push(req.solve());
                }
            }
        }
        for (h, m) in answers {
            self.input(Input::Vehicle(&h, &m));
        }
        for r in solved {
            self.input(Input::Solved(Box::new(r)));
        }
    }

    /// A message to the pilot from `(sysid, compid)` (a stranger, a ground
    /// station on the vehicle link).
    pub fn inject(&mut self, sysid: u8, compid: u8, m: &MavMessage) {
        let h = MavHeader {
            system_id: sysid as u32,
            component_id: compid,
            sequence: 0,
        };
        self.input(Input::Vehicle(&h, m));
    }

    /// One step of the clock: the vehicle publishes what is due, the pilot
    /// takes it, and ticks when a tick is due.
    pub fn step(&mut self) {
        self.now += self.step;
        for (h, m) in self.vehicle.poll(self.now) {
            if self.done() {
                return;
            }
            self.input(Input::Vehicle(&h, &m));
        }
        if self.now >= self.next_tick && !self.done() {
            self.next_tick = self.now + self.tick_every;
            self.input(Input::Tick);
        }
    }

    /// Steps for `d` of simulated time, or until the mission ends.
    pub fn run_for(&mut self, d: Duration) {
        let end = self.now + d;
        while self.now < end && !self.done() {
            self.step();
        }
    }

    /// Steps until `f` holds; panics, naming `what`, after `limit` of
    /// simulated time or when the mission ends first.
    pub fn run_until(&mut self, what: &str, limit: Duration, f: impl Fn(&Self) -> bool) {
        let end = self.now + limit;
        while !f(self) {
            assert!(self.now < end, "no {what} within {limit:?}");
            assert!(
                !self.done(),
                "run ended before {what}: {:?}",
                self.outcome()
            );
            self.step();
        }
    }

    /// Runs until the mission ends (panics after `limit`), then finishes.
    pub fn end(mut self, limit: Duration) -> (PilotReport, Self) {
        let end = self.now + limit;
        while !self.done() {
            assert!(self.now < end, "the run did not end within {limit:?}");
            self.step();
        }
        self.finish()
    }

    /// SIGTERM: the pilot hands back, the vehicle answers; then finishes
    /// (panics if the hand-back takes over 5 s).
    pub fn stop(mut self) -> (PilotReport, Self) {
        self.input(Input::Shutdown);
        let limit = self.now + Duration::from_secs(5);
        while !self.done() {
            assert!(self.now < limit, "hand-back did not end");
            self.step();
        }
        self.finish()
    }

    /// Ends the run where it is: the pilot's report, its last records and
    /// checkpoint kept.
    pub fn finish(mut self) -> (PilotReport, Self) {
        let (report, rest) = self.pilot.take().expect("the pilot has finished").finish();
        for o in rest {
            match o {
                Output::Record(r) => self.records.push(r),
                Output::Checkpoint(b) => self
                    .checkpoints
                    .push(serde_json::from_slice(&b).unwrap_or(serde_json::Value::Null)),
                _ => {}
            }
        }
        (report, self)
    }
}
