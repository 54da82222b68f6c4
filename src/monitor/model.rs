//! What the monitor knows about each daemon on the link, built from the
//! frames alone (sans I/O: the frames and the monitor's clock come in, the
//! panels and `--once` read it out). One [`VehicleView`] per system id whose
//! component 191 speaks: several daemons on one link are several views.

use std::collections::{BTreeMap, VecDeque};
use std::time::Duration;

use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, MavSeverity};
use mavlink::MavHeader;

use crate::link::telemetry::{
    char_array_str, COMPANION_COMPONENT_ID, OPTIMUM_ARRAY_ID, WEIGHTS_ARRAY_ID,
};

/// Points kept per time series (at 4 Hz: 10 minutes).
pub const SERIES_LEN: usize = 2400;
/// STATUSTEXTs kept per vehicle.
pub const TEXTS_KEPT: usize = 8;
/// Link rates are measured over this window.
pub const RATE_WINDOW: Duration = Duration::from_secs(5);

/// The daemon's phase names, by `irl_phase` code (docs/daemon.md).
pub const PHASE_NAMES: [&str; 5] = ["learning", "switching", "learned", "fallback", "behaviour"];

/// The name of an `irl_phase` code.
pub fn phase_name(code: f32) -> &'static str {
    let i = code.round();
    if (0.0..PHASE_NAMES.len() as f32).contains(&i) {
        PHASE_NAMES[i as usize]
    } else {
        "unknown"
    }
}

/// A time series on vehicle time (s since the daemon's vehicle booted).
#[derive(Debug, Default, Clone)]
pub struct Series {
    /// (vehicle time s, value), oldest first.
    pub points: VecDeque<(f64, f64)>,
}

impl Series {
    fn push(&mut self, t_s: f64, v: f64) {
        // A rebooted vehicle starts its clock again: start the plot again.
        if self.points.back().is_some_and(|&(t, _)| t > t_s + 1.0) {
            self.points.clear();
        }
        if self.points.len() == SERIES_LEN {
            self.points.pop_front();
        }
        self.points.push_back((t_s, v));
    }

    /// The newest value.
    pub fn last(&self) -> Option<f64> {
        self.points.back().map(|&(_, v)| v)
    }
}

/// The learning numbers of one daemon, each over time.
#[derive(Debug, Default, Clone)]
pub struct Learning {
    /// `irl_phase`.
    pub phase: Series,
    /// `irl_iter`: policy iterations of the last solve.
    pub iteration: Series,
    /// `irl_resid`: relative Bellman residual.
    pub residual: Series,
    /// `irl_cost`: cost rate, integrand of (14).
    pub cost_rate: Series,
    /// `irl_mass`: mass used in (12), kg.
    pub mass_used_kg: Series,
    /// `irl_mest`: the estimator's mass, kg.
    pub mass_estimate_kg: Series,
    /// `irl_aerr`: largest relative actor-gain error against the optimum.
    pub actor_error: Series,
    /// `irl_perr`: distance to the reference, m.
    pub position_error_m: Series,
}

/// Health of the link as seen from this end, per sending system.
#[derive(Debug, Default, Clone)]
pub struct LinkHealth {
    /// Frames received.
    pub frames: u64,
    /// Frames missing from the sequence numbers (lost on the way).
    pub lost: u64,
    /// Frames refused by the signature check.
    pub refused: u64,
    last_seq: Option<u8>,
    /// (monitor time, frame bytes) in the rate window.
    window: VecDeque<(Duration, usize)>,
    /// Monitor time of the last HEARTBEAT of component 191.
    pub last_heartbeat: Option<Duration>,
    /// Monitor time of the first and the last frame.
    first: Option<Duration>,
    last: Option<Duration>,
}

impl LinkHealth {
    fn frame(&mut self, now: Duration, seq: u8, bytes: usize) {
        self.frames += 1;
        if let Some(prev) = self.last_seq {
            // A gap of more than half the sequence space is a restart, not a loss.
            let gap = seq.wrapping_sub(prev).wrapping_sub(1);
            if gap < 128 {
                self.lost += u64::from(gap);
            }
        }
        self.last_seq = Some(seq);
        self.first.get_or_insert(now);
        self.last = Some(now);
        self.window.push_back((now, bytes));
        while self
            .window
            .front()
            .is_some_and(|&(t, _)| now.saturating_sub(t) > RATE_WINDOW)
        {
            self.window.pop_front();
        }
    }

    /// The time the window covers: [`RATE_WINDOW`], or since the first
    /// frame if that is shorter (at least a second, so that the first
    /// frames do not read as a flood).
    fn span_s(&self) -> f64 {
        match (self.first, self.last) {
            (Some(a), Some(b)) => (b - a)
                .clamp(Duration::from_secs(1), RATE_WINDOW)
                .as_secs_f64(),
            _ => RATE_WINDOW.as_secs_f64(),
        }
    }

    /// Bytes per second over the rate window.
    pub fn bytes_per_s(&self) -> f64 {
        self.window.iter().map(|&(_, b)| b).sum::<usize>() as f64 / self.span_s()
    }

    /// Frames per second over the rate window.
    pub fn frames_per_s(&self) -> f64 {
        self.window.len() as f64 / self.span_s()
    }

    /// Share of frames lost, 0..1.
    pub fn loss(&self) -> f64 {
        let all = self.frames + self.lost;
        if all == 0 {
            0.0
        } else {
            self.lost as f64 / all as f64
        }
    }
}

/// A STATUSTEXT as shown.
#[derive(Debug, Clone, PartialEq)]
pub struct Text {
    /// Vehicle time of the telemetry just before it, s (None: none yet).
    pub t_s: Option<f64>,
    /// Severity.
    pub severity: MavSeverity,
    /// The whole text (chunks joined).
    pub text: String,
}

/// A command the monitor sent and what came of it.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandState {
    /// What was sent.
    pub command: MavCmd,
    /// param1.
    pub param1: f32,
    /// Monitor time it was sent.
    pub sent_at: Duration,
    /// The ACK's result and how long it took.
    pub ack: Option<(MavResult, Duration)>,
}

/// One daemon: everything the monitor shows about it.
#[derive(Debug, Default, Clone)]
pub struct VehicleView {
    /// Its system id.
    pub sysid: u8,
    /// The learning numbers over time.
    pub learning: Learning,
    /// Phase changes: (vehicle time s, phase name), oldest first.
    pub phase_history: Vec<(f64, &'static str)>,
    /// The 24 weights (`irl_w`), the paper's order.
    pub weights: Option<[f32; 24]>,
    /// The closed-form optimum for the mass in use (`irl_wopt`).
    pub optimum: Option<[f32; 24]>,
    /// The last STATUSTEXTs, oldest first.
    pub texts: VecDeque<Text>,
    /// STATUSTEXT chunks waiting for their end: (id, text so far).
    partial: Option<(u16, String, MavSeverity)>,
    /// The link as seen from here.
    pub link: LinkHealth,
    /// The last command sent to it.
    pub command: Option<CommandState>,
    /// The newest vehicle time heard, s.
    pub t_s: Option<f64>,
}

impl VehicleView {
    /// The newest phase name.
    pub fn phase(&self) -> Option<&'static str> {
        self.learning.phase.last().map(|c| phase_name(c as f32))
    }

    fn named(&mut self, t_s: f64, name: &str, v: f64) {
        let l = &mut self.learning;
        let series = match name {
            "irl_phase" => {
                let p = phase_name(v as f32);
                if self.phase_history.last().map(|&(_, q)| q) != Some(p) {
                    self.phase_history.push((t_s, p));
                }
                &mut l.phase
            }
            "irl_iter" => &mut l.iteration,
            "irl_resid" => &mut l.residual,
            "irl_cost" => &mut l.cost_rate,
            "irl_mass" => &mut l.mass_used_kg,
            "irl_mest" => &mut l.mass_estimate_kg,
            "irl_aerr" => &mut l.actor_error,
            "irl_perr" => &mut l.position_error_m,
            _ => return,
        };
        series.push(t_s, v);
        self.t_s = Some(t_s);
    }

    fn statustext(&mut self, severity: MavSeverity, chunk: String, id: u16, seq: u8, ended: bool) {
        if id == 0 {
            self.keep_text(severity, chunk);
            return;
        }
        let mut text = match self.partial.take() {
            Some((pid, t, _)) if pid == id && seq > 0 => t,
            Some((_, t, s)) => {
                // A new text began before the old one ended: show what came.
                self.keep_text(s, t);
                String::new()
            }
            None => String::new(),
        };
        text.push_str(&chunk);
        if ended {
            self.keep_text(severity, text);
        } else {
            self.partial = Some((id, text, severity));
        }
    }

    fn keep_text(&mut self, severity: MavSeverity, text: String) {
        if self.texts.len() == TEXTS_KEPT {
            self.texts.pop_front();
        }
        self.texts.push_back(Text {
            t_s: self.t_s,
            severity,
            text,
        });
    }

    /// The linear actor gains (position, velocity) per axis of `w`.
    pub fn gains(w: &[f32; 24]) -> [[f32; 2]; 3] {
        let a = |i: usize| [w[9 + 5 * i], w[10 + 5 * i]];
        [a(0), a(1), a(2)]
    }
}

/// All daemons heard on the link, by system id.
#[derive(Debug, Default, Clone)]
pub struct Fleet {
    /// The views, by system id.
    pub vehicles: BTreeMap<u8, VehicleView>,
    /// Frames from anyone but a daemon (autopilots, other GCSs): ignored.
    pub others: u64,
}

impl Fleet {
    /// Takes one frame: its header, message and size on the wire.
    pub fn on_frame(&mut self, now: Duration, h: &MavHeader, m: &MavMessage, bytes: usize) {
        if h.component_id != COMPANION_COMPONENT_ID {
            self.others += 1;
            return;
        }
        let Ok(sysid) = u8::try_from(h.system_id) else {
            self.others += 1;
            return;
        };
        let v = self.vehicles.entry(sysid).or_insert_with(|| VehicleView {
            sysid,
            ..Default::default()
        });
        v.link.frame(now, h.sequence, bytes);
        match m {
            MavMessage::HEARTBEAT(_) => v.link.last_heartbeat = Some(now),
            MavMessage::NAMED_VALUE_FLOAT(n) => {
                v.named(
                    f64::from(n.time_boot_ms) / 1000.0,
                    &char_array_str(&n.name[..]),
                    f64::from(n.value),
                );
            }
            MavMessage::DEBUG_FLOAT_ARRAY(a) => {
                let mut w = [0f32; 24];
                w.copy_from_slice(&a.data[..24]);
                match a.array_id {
                    WEIGHTS_ARRAY_ID => v.weights = Some(w),
                    OPTIMUM_ARRAY_ID => v.optimum = Some(w),
                    _ => {}
                }
            }
            MavMessage::STATUSTEXT(s) => {
                let raw: &[u8] = &s.text[..];
                let ended = raw.contains(&0);
                v.statustext(s.severity, char_array_str(raw), s.id, s.chunk_seq, ended);
            }
            MavMessage::COMMAND_ACK(a) => {
                if let Some(c) = v.command.as_mut().filter(|c| c.command == a.command) {
                    c.ack = Some((a.result, now.saturating_sub(c.sent_at)));
                }
            }
            _ => {}
        }
    }

    /// Counts a frame refused by the signature check (its sender, if known).
    pub fn on_refused(&mut self, sysid: Option<u8>) {
        match sysid.and_then(|s| self.vehicles.get_mut(&s)) {
            Some(v) => v.link.refused += 1,
            None => self.others += 1,
        }
    }

    /// Notes a command sent to `sysid`, for its ACK.
    pub fn sent(&mut self, now: Duration, sysid: u8, command: MavCmd, param1: f32) {
        if let Some(v) = self.vehicles.get_mut(&sysid) {
            v.command = Some(CommandState {
                command,
                param1,
                sent_at: now,
                ack: None,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::telemetry;

    fn h(sys: u32, comp: u8, seq: u8) -> MavHeader {
        MavHeader {
            system_id: sys,
            component_id: comp,
            sequence: seq,
        }
    }

    #[test]
    fn two_daemons_are_two_views_and_the_autopilot_is_ignored() {
        let mut f = Fleet::default();
        let t = Duration::from_secs(1);
        f.on_frame(
            t,
            &h(1, 191, 0),
            &telemetry::named_value(2000, "irl_phase", 2.0),
            30,
        );
        f.on_frame(
            t,
            &h(2, 191, 0),
            &telemetry::named_value(2000, "irl_phase", 0.0),
            30,
        );
        f.on_frame(
            t,
            &h(1, 1, 0),
            &telemetry::named_value(2000, "irl_phase", 4.0),
            30,
        );
        assert_eq!(f.vehicles.len(), 2);
        assert_eq!(f.vehicles[&1].phase(), Some("learned"));
        assert_eq!(f.vehicles[&2].phase(), Some("learning"));
        assert_eq!(f.others, 1);
    }

    #[test]
    fn phase_history_keeps_changes_only() {
        let mut f = Fleet::default();
        let t = Duration::ZERO;
        for (ms, code) in [
            (1000, 0.0),
            (1250, 0.0),
            (7270, 1.0),
            (7770, 2.0),
            (8000, 2.0),
        ] {
            f.on_frame(
                t,
                &h(1, 191, 0),
                &telemetry::named_value(ms, "irl_phase", code),
                30,
            );
        }
        assert_eq!(
            f.vehicles[&1].phase_history,
            vec![(1.0, "learning"), (7.27, "switching"), (7.77, "learned")]
        );
    }

    #[test]
    fn weights_and_optimum_arrays_are_told_apart_and_gains_read_from_them() {
        let mut f = Fleet::default();
        let mut w = [0.0; 24];
        w[9] = 0.1;
        w[10] = 0.18;
        w[20] = 0.3; // z axis velocity gain
        let mut o = w;
        o[10] = 0.2;
        let t = Duration::ZERO;
        f.on_frame(t, &h(1, 191, 0), &telemetry::weights_array(1, &w), 100);
        f.on_frame(t, &h(1, 191, 1), &telemetry::optimum_array(1, &o), 100);
        let v = &f.vehicles[&1];
        let g = VehicleView::gains(&v.weights.unwrap());
        assert_eq!(g[0], [0.1, 0.18]);
        assert_eq!(g[2][1], 0.3);
        assert_eq!(VehicleView::gains(&v.optimum.unwrap())[0][1], 0.2);
    }

    #[test]
    fn sequence_gaps_count_as_lost_and_rates_cover_the_window() {
        let mut f = Fleet::default();
        let m = telemetry::named_value(0, "irl_cost", 1.0);
        for (i, seq) in [0u8, 1, 2, 5, 6].iter().enumerate() {
            f.on_frame(Duration::from_secs(i as u64), &h(1, 191, *seq), &m, 50);
        }
        let l = &f.vehicles[&1].link;
        assert_eq!((l.frames, l.lost), (5, 2));
        assert!((l.loss() - 2.0 / 7.0).abs() < 1e-12);
        // Frames at 0..4 s, all inside the 5 s window: 250 bytes over the
        // 4 s heard so far.
        assert!((l.bytes_per_s() - 250.0 / 4.0).abs() < 1e-9);
        for k in 5..20u64 {
            f.on_frame(Duration::from_secs(k), &h(1, 191, k as u8 + 2), &m, 50);
        }
        // Now a full window: the frames of t = 14..19 s... at 1 per s.
        let l = &f.vehicles[&1].link;
        assert!(
            (l.frames_per_s() - 1.0).abs() < 0.21,
            "{}",
            l.frames_per_s()
        );
        // Sequence wrap 255 -> 0 is no loss.
        let mut g = Fleet::default();
        g.on_frame(Duration::ZERO, &h(1, 191, 255), &m, 1);
        g.on_frame(Duration::ZERO, &h(1, 191, 0), &m, 1);
        assert_eq!(g.vehicles[&1].link.lost, 0);
    }

    #[test]
    fn chunked_statustexts_are_joined() {
        let mut f = Fleet::default();
        let long = "IRL: policy residual 0.31 over 0.20; mass 1.532 kg (+20% since the switch)";
        for m in telemetry::statustexts(MavSeverity::MAV_SEVERITY_NOTICE, long, 7) {
            f.on_frame(Duration::ZERO, &h(1, 191, 0), &m, 60);
        }
        for m in telemetry::statustexts(MavSeverity::MAV_SEVERITY_INFO, "IRL: short", 0) {
            f.on_frame(Duration::ZERO, &h(1, 191, 0), &m, 60);
        }
        let texts: Vec<_> = f.vehicles[&1]
            .texts
            .iter()
            .map(|t| t.text.as_str())
            .collect();
        assert_eq!(texts, vec![long, "IRL: short"]);
    }

    #[test]
    fn an_ack_for_the_command_sent_is_shown_with_its_latency() {
        let mut f = Fleet::default();
        let hb = telemetry::heartbeat(mavlink::dialects::common::MavState::MAV_STATE_ACTIVE);
        f.on_frame(Duration::ZERO, &h(1, 191, 0), &hb, 21);
        f.sent(Duration::from_millis(100), 1, MavCmd::MAV_CMD_USER_1, 0.0);
        let ack = |cmd| {
            MavMessage::COMMAND_ACK(mavlink::dialects::common::COMMAND_ACK_DATA {
                command: cmd,
                result: MavResult::MAV_RESULT_ACCEPTED,
                ..Default::default()
            })
        };
        // An ACK of another command is not ours.
        f.on_frame(
            Duration::from_millis(110),
            &h(1, 191, 1),
            &ack(MavCmd::MAV_CMD_USER_2),
            20,
        );
        assert_eq!(f.vehicles[&1].command.as_ref().unwrap().ack, None);
        f.on_frame(
            Duration::from_millis(130),
            &h(1, 191, 2),
            &ack(MavCmd::MAV_CMD_USER_1),
            20,
        );
        assert_eq!(
            f.vehicles[&1].command.as_ref().unwrap().ack,
            Some((MavResult::MAV_RESULT_ACCEPTED, Duration::from_millis(30)))
        );
    }
}
