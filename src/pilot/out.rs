//! The pilot's output queue: what the shell must do, in order.

use std::collections::VecDeque;

use mavlink::dialects::common::{MavMessage, MavSeverity};

use crate::controller::SolveRequest;
use crate::link::telemetry;
use crate::record::{EventKind, FlightRecord};

/// One thing for the shell to do.
#[derive(Debug)]
pub enum Output {
    /// The setpoint answering the state just handled: send it on the vehicle
    /// link now (the control path's latency ends here).
    Setpoint(MavMessage),
    /// A message for the vehicle only (commands, requests, TIMESYNC).
    Vehicle(MavMessage),
    /// A message for the ground-station link only (the ACK of its command).
    Gcs(MavMessage),
    /// A message for every link, vehicle and ground station (heartbeat,
    /// telemetry, STATUSTEXT).
    AllLinks(MavMessage),
    /// A flight-log line, for the writer thread.
    Record(FlightRecord),
    /// The checkpoint's new content, to be written atomically.
    Checkpoint(Vec<u8>),
    /// A policy-iteration solve to run off the control path; its result
    /// comes back as `Input::Solved`.
    Solve(Box<SolveRequest>),
}

/// The queue, with the pilot's ways of filling it. Reused: after warm-up
/// a state costs no allocation here.
#[derive(Debug, Default)]
pub(crate) struct Out {
    queue: VecDeque<Output>,
    /// `id` of the last chunked STATUSTEXT (MAVLink 2 long texts).
    text_id: u16,
}

impl Out {
    pub(crate) fn push(&mut self, o: Output) {
        self.queue.push_back(o);
    }

    pub(crate) fn pop(&mut self) -> Option<Output> {
        self.queue.pop_front()
    }

    pub(crate) fn drain(&mut self) -> Vec<Output> {
        self.queue.drain(..).collect()
    }

    pub(crate) fn vehicle(&mut self, m: MavMessage) {
        self.push(Output::Vehicle(m));
    }

    pub(crate) fn record(&mut self, t_s: f64, kind: EventKind, text: String) {
        self.push(Output::Record(FlightRecord::Event { t_s, kind, text }));
    }

    /// A STATUSTEXT on every link (chunked when longer than one message
    /// holds), logged and kept in the flight log. `t_s`: vehicle time.
    pub(crate) fn announce(&mut self, t_s: f64, severity: MavSeverity, text: String) {
        tracing::info!(%text, "statustext");
        self.send_text(severity, &text);
        self.record(t_s, EventKind::Statustext, text);
    }

    /// The STATUSTEXT messages of `text` on every link, not recorded.
    pub(crate) fn send_text(&mut self, severity: MavSeverity, text: &str) {
        self.text_id = self.text_id.wrapping_add(1).max(1);
        for m in telemetry::statustexts(severity, text, self.text_id) {
            self.push(Output::AllLinks(m));
        }
    }
}
