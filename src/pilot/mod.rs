//! The pilot: everything the daemon decides, with no I/O (sans-IO).
//!
//! A [`Pilot`] takes decoded MAVLink messages from the vehicle, solve
//! results, ticks and a shutdown request, each with the wall time, and
//! queues what to do: setpoints and commands for the vehicle, telemetry for
//! every link, flight-log records, checkpoints, solve requests. It owns the
//! learner (`irl_core::learner`: controller, mass estimate, learning gate),
//! the failsafe, the autopilot profile and the mission state machine; it reads no clock, opens no socket and writes
//! no file. The tokio shell (`crate::daemon`) owns sockets, timers, signals
//! and files and drives a Pilot; the protocol tests drive one on a fake
//! clock.
//!
//! # Rooms
//! - [`vehicle`]: which system and component is the vehicle,
//!   and what of its traffic is ours to read.
//! - `control`: state -> setpoint, one per state; control modes; failsafe
//!   checks and actions. `learning`: what the pilot does with the learner's
//!   work after each update (solve hand-off, events told, records,
//!   checkpoints).
//! - `mission`: the flight sequence as a state machine (vehicle, streams,
//!   parameters, take-off, offboard handshake, fly, hand back), with
//!   `request` for commands and parameter reads that are retried.
//! - `telemetry`: heartbeat, NAMED_VALUE_FLOAT / `irl_w` and STATUSTEXT.
//! - `summary`: `summary.json` at the end of the run.
//! - [`drive`]: the one loop that flies a pilot against a sans-IO vehicle
//!   on a simulated clock (the protocol tests, `compare`).
//!
//! Time: control and learning run on the vehicle's clock (the state's
//! `time_usec`); timeouts, retries, the stale-state check and heartbeats on
//! the wall time passed in.

mod commands;
mod control;
pub mod drive;
mod events;
mod learning;
mod mission;
mod origin;
mod out;
mod rate;
mod request;
pub mod setpoints;
mod status;
mod summary;
mod telemetry;
pub mod vehicle;

use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::common::{MavMessage, MavSeverity};
use mavlink::MavHeader;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::config::ReferenceConfig;
use crate::controller::SolveResult;
use crate::failsafe::TriggerName;
use crate::learner::Learner;
use crate::record::FlightRecord;

pub use out::Output;
pub use setpoints::SetpointCounts;
pub use status::{LearnStatus, Status};

use control::Control;
use mission::Mission;
use out::Out;
use telemetry::Telemetry;
use vehicle::Vehicle;

/// How a run ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum Outcome {
    /// The mission ran its full duration and the vehicle was handed back.
    Completed,
    /// SIGTERM/SIGINT (or the caller) asked to stop; the vehicle was handed back.
    Shutdown,
    /// A failsafe ended control.
    Failsafe {
        /// Which one.
        trigger: TriggerName,
    },
    /// A ground station commanded the hand-back (MAV_CMD_USER_2).
    Commanded,
    /// The mission could not start (no vehicle, offboard refused...).
    Aborted {
        /// Why.
        reason: String,
    },
}

/// One thing that happened to the pilot.
#[derive(Debug)]
pub enum Input<'a> {
    /// A decoded frame from the vehicle link.
    Vehicle(&'a MavHeader, &'a MavMessage),
    /// A policy-iteration solve asked for with [`Output::Solve`] finished.
    Solved(Box<SolveResult>),
    /// Only time passed: the shell sends one after 20 ms without any other
    /// input handed to the pilot (none while states flow), and one for a
    /// malformed frame on the vehicle link.
    Tick,
    /// Stop: hand the vehicle back, save, end (SIGTERM, SIGINT).
    Shutdown,
    /// The vehicle link failed for good (TCP peer gone, serial unplugged).
    LinkClosed(String),
    /// A decoded frame from the ground-station link.
    Gcs(&'a MavHeader, &'a MavMessage),
}

/// What a pilot starts with besides its configuration.
#[derive(Clone, Default)]
pub struct PilotOptions {
    /// The controller resumes a checkpoint's learned policy.
    pub resumed: bool,
    /// `--resume` was asked but the checkpoint's policy was refused (why).
    pub resume_refused: Option<String>,
    /// The STATUSTEXT announcing `resume_refused` (default: "IRL:
    /// checkpoint policy refused, learning").
    pub resume_statustext: Option<String>,
    /// The true mass, for the flight log (in-process SITL only).
    pub truth_mass_kg: Option<Arc<dyn Fn() -> f64 + Send + Sync>>,
}

/// What a finished pilot leaves behind.
pub struct PilotReport {
    /// How it ended.
    pub outcome: Outcome,
    /// The learner with everything it learned.
    pub learner: Learner,
    /// The last status.
    pub status: Status,
    /// `summary.json` (without the shell's latency figures).
    pub summary: serde_json::Value,
    /// Frames from other systems, ignored.
    pub wrong_sysid: u64,
    /// Frames missing from the autopilot's sequence.
    pub sequence_gaps: u64,
}

/// The daemon's decisions; see the module docs.
pub struct Pilot {
    cfg: Arc<Config>,
    vehicle: Vehicle,
    control: Control,
    mission: Mission,
    telemetry: Telemetry,
    /// The user's setpoints (`controller.reference.kind: external`).
    setpoints: setpoints::Setpoints,
    origin: origin::Origin,
    out: Out,
    /// Wall time of the input being handled.
    now: Duration,
    /// A start-up announcement waiting for the vehicle to be heard.
    first_words: Option<(MavSeverity, String)>,
}

impl Pilot {
    /// A pilot flying `learner` (fresh, or resumed from a checkpoint).
    pub fn new(cfg: Arc<Config>, learner: Learner, opts: PilotOptions) -> Self {
        let mut out = Out::default();
        out.record(
            0.0,
            crate::record::EventKind::Start,
            format!(
                "irl-pilot {} on {}{}",
                env!("CARGO_PKG_VERSION"),
                cfg.link.url,
                if opts.resumed || opts.resume_refused.is_some() {
                    " (resume)"
                } else {
                    ""
                }
            ),
        );
        // Said once the vehicle is heard: before that a `udpin` vehicle link
        // has no peer to send to. Recorded now.
        let mut first_words = None;
        if let Some(why) = &opts.resume_refused {
            tracing::warn!(%why, "--resume: not flying the checkpoint's learned policy");
            let text = opts
                .resume_statustext
                .clone()
                .unwrap_or_else(|| "IRL: checkpoint policy refused, learning".into());
            out.record(0.0, crate::record::EventKind::Statustext, text.clone());
            first_words = Some((MavSeverity::MAV_SEVERITY_WARNING, text));
        }
        Self {
            vehicle: Vehicle::new(&cfg.link),
            control: Control::new(cfg.clone(), learner, opts.truth_mass_kg),
            mission: Mission::new(opts.resumed && opts.resume_refused.is_none()),
            telemetry: Telemetry::new(cfg.link.telemetry_rate_hz, cfg.controller.cost.clone()),
            setpoints: setpoints::Setpoints::new(&cfg),
            origin: origin::Origin::new(&cfg),
            cfg,
            out,
            now: Duration::ZERO,
            first_words,
        }
    }

    /// Takes one input at wall time `now` (any monotonic origin); what to do
    /// is then read with [`Pilot::poll_output`].
    pub fn handle(&mut self, now: Duration, input: Input<'_>) {
        if self.control.has_deferred() {
            // The last state's outputs were not drained: its work first.
            self.after_input();
        }
        self.now = now;
        // A user's setpoint addressed to us, parsed once, from either link.
        let setpoint = match input {
            Input::Vehicle(h, m) | Input::Gcs(h, m) => {
                crate::link::setpoint_in::parse(m, self.sysid(), &self.control.st.geo)
                    .map(|p| (h, p))
            }
            _ => None,
        };
        match input {
            _ if setpoint.is_some() => {
                let Some((h, parsed)) = setpoint else {
                    unreachable!("checked by the guard")
                };
                let link = match input {
                    Input::Gcs(..) => crate::config::SetpointLink::Gcs,
                    _ => crate::config::SetpointLink::Vehicle,
                };
                let from = u8::try_from(h.system_id).unwrap_or(0);
                self.setpoints.on_message(
                    now,
                    (link, from),
                    parsed,
                    &self.cfg,
                    &mut self.control,
                    &mut self.out,
                );
            }
            Input::Vehicle(h, m) if self.is_command(m) => {
                let ack = self.command(h, m);
                self.out.vehicle(ack);
            }
            Input::Gcs(h, m) => {
                if self.is_command(m) {
                    let ack = self.command(h, m);
                    self.out.push(Output::Gcs(ack));
                }
            }
            Input::Vehicle(h, m) => {
                if let Some(from) = self.vehicle.route(h, m) {
                    if let Some((sev, text)) = self.first_words.take() {
                        self.out.send_text(sev, &text);
                    }
                    self.control.on_message(now, m, from, &mut self.out);
                    self.origin
                        .on_message(m, &mut self.control.st, &mut self.out);
                    self.mission.on_message(now, m, from.0);
                }
            }
            Input::Solved(r) => self.control.apply_solve(*r),
            Input::Tick => {}
            Input::Shutdown => self.mission.request_shutdown(),
            Input::LinkClosed(reason) => self.mission.link_closed(reason),
        }
        // A setpoint is queued: everything else waits until it has been
        // taken (see `poll_output`), so nothing sits on the control path.
        if !self.control.has_deferred() {
            self.after_input();
        }
    }

    fn is_command(&self, m: &MavMessage) -> bool {
        commands::addressed_to_us(m, self.sysid()).is_some()
    }

    /// A command addressed to us (see `commands`): done, and its ACK.
    fn command(&mut self, h: &MavHeader, m: &MavMessage) -> MavMessage {
        use mavlink::dialects::common::{MavCmd, MavResult};
        let Some((cmd, p1)) = commands::addressed_to_us(m, self.sysid()) else {
            unreachable!("checked by is_command");
        };
        let result = match cmd {
            MavCmd::MAV_CMD_USER_1 => self.control.relearn_now(&mut self.out),
            MavCmd::MAV_CMD_USER_2 => self.mission.request_hand_back(
                (p1, "ground station"),
                &self.cfg,
                &self.control,
                &mut self.out,
            ),
            MavCmd::MAV_CMD_USER_3 if p1 == 1.0 || p1 == 0.0 => {
                self.control.pause_learning(p1 == 1.0, &mut self.out)
            }
            MavCmd::MAV_CMD_USER_3 => MavResult::MAV_RESULT_DENIED,
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        tracing::info!(command = ?cmd, param1 = p1, ?result, from = h.system_id, "command");
        commands::ack(h, cmd, result)
    }

    /// What follows every input: failsafe and mission timers, telemetry.
    fn after_input(&mut self) {
        let now = self.now;
        self.control.run_deferred(&mut self.out);
        self.control.check_stale(now, &mut self.out);
        self.mission
            .advance(now, &self.cfg, &mut self.control, &mut self.out);
        self.origin.poll(now, self.control.status(), &mut self.out);
        if let Some(p1) = self.setpoints.poll(now, &mut self.control, &mut self.out) {
            self.mission.request_hand_back(
                (p1, "plan complete"),
                &self.cfg,
                &self.control,
                &mut self.out,
            );
        }
        self.telemetry
            .poll(now, self.control.status(), &mut self.out);
    }

    /// The next thing to do, in order. The setpoint answering a state is
    /// the first output of that state's [`Pilot::handle`], and the work
    /// after it (learning bookkeeping, mission, telemetry) only runs once it
    /// has been taken: drain this until `None` after every input.
    pub fn poll_output(&mut self) -> Option<Output> {
        if let Some(o) = self.out.pop() {
            return Some(o);
        }
        if self.control.has_deferred() {
            self.after_input();
            return self.out.pop();
        }
        None
    }

    /// Set once the run is over (the vehicle handed back or lost): the shell
    /// stops feeding inputs and calls [`Pilot::finish`].
    pub fn outcome(&self) -> Option<&Outcome> {
        self.mission.outcome()
    }

    /// The system id the daemon sends as: the vehicle's once found (the
    /// companion shows under its vehicle in a GCS), else the configured one.
    pub fn sysid(&self) -> u8 {
        match (self.vehicle.id(), self.cfg.link.vehicle_sysid) {
            (Some((s, _, _)), _) => s,
            (None, 0) => 1,
            (None, s) => s,
        }
    }

    /// What the pilot knows now (for tests, progress bars and the report).
    pub fn status(&self) -> &Status {
        self.control.status()
    }

    /// The learner flying (its reference, telemetry), for tests.
    pub fn learner(&self) -> &Learner {
        &self.control.learner
    }

    /// What became of the user's setpoints (`reference.kind: external`).
    pub fn setpoint_counts(&self) -> setpoints::SetpointCounts {
        self.setpoints.counts
    }

    /// Ends the run: the final checkpoint and the end record are queued
    /// (drain them with [`Pilot::poll_output`] before dropping the queue),
    /// and the report is returned.
    pub fn finish(mut self) -> (PilotReport, Vec<Output>) {
        self.control.run_deferred(&mut self.out);
        let outcome = self.mission.outcome().cloned().unwrap_or(Outcome::Shutdown);
        self.control.save_checkpoint("shutdown", &mut self.out);
        let mut summary = self.control.summary(&outcome);
        if let ReferenceConfig::External { .. } = &self.cfg.controller.reference {
            summary["setpoints_in"] =
                serde_json::to_value(self.setpoints.counts).unwrap_or_default();
        }
        let t_s = self.control.status().vehicle_time_s();
        self.out
            .record(t_s, crate::record::EventKind::End, format!("{outcome:?}"));
        let rest = self.out.drain();
        let (learner, status) = self.control.into_parts();
        (
            PilotReport {
                outcome,
                learner,
                status,
                summary,
                wrong_sysid: self.vehicle.wrong_sysid,
                sequence_gaps: self.vehicle.sequence_gaps,
            },
            rest,
        )
    }
}

impl From<FlightRecord> for Output {
    fn from(r: FlightRecord) -> Self {
        Output::Record(r)
    }
}
