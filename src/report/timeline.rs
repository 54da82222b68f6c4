//! The report's event timeline: every `event` record of the flight log in
//! time order, each with the part of the flight it belongs to (take-over,
//! learning, solves, switches, mass, re-learning, failsafes, hand-back),
//! so a reader can follow the flight without reading the JSONL.

use crate::record::{EventKind, FlightRecord};

/// What part of the flight an event belongs to (a CSS class and a word).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Category {
    /// The daemon started or the run ended.
    Run,
    /// Offboard / guided accepted: the daemon flies.
    TakeOver,
    /// Phase changes, convergence, the learning window.
    Learning,
    /// A policy-iteration solve (or its failure).
    Solve,
    /// The learned policy switched in.
    Switch,
    /// The mass in (12): settled, stepped, a change confirmed.
    Mass,
    /// Re-learning after a payload change (Remark 4).
    Relearn,
    /// A failsafe fired, the fallback, a refused state.
    Failsafe,
    /// Control handed back to the flight controller.
    HandBack,
    /// The user's reference: followed, held (the stream stopped), resumed;
    /// a target clamped to the geofence.
    Reference,
    /// Any other STATUSTEXT.
    Message,
}

impl Category {
    /// The word the page shows (and its CSS class).
    pub fn name(self) -> &'static str {
        match self {
            Self::Run => "run",
            Self::TakeOver => "take-over",
            Self::Reference => "reference",
            Self::Learning => "learning",
            Self::Solve => "solve",
            Self::Switch => "switch",
            Self::Mass => "mass",
            Self::Relearn => "re-learning",
            Self::Failsafe => "failsafe",
            Self::HandBack => "hand-back",
            Self::Message => "message",
        }
    }
}

/// One row of the timeline.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Vehicle time, s since boot.
    pub t_s: f64,
    /// The record's kind.
    pub kind: EventKind,
    /// The record's text.
    pub text: String,
    /// Where it belongs.
    pub category: Category,
    /// A STATUSTEXT that repeats the event just before it ("IRL: " + its
    /// text): shown muted, not dropped (the timeline holds every event).
    pub echo: bool,
}

/// The category of an event; STATUSTEXTs by what they say (the failsafes,
/// the take-over and the hand-back are told only that way).
pub fn categorize(kind: EventKind, text: &str) -> Category {
    use EventKind as K;
    match kind {
        K::Start | K::End => Category::Run,
        K::Phase
        | K::Converged
        | K::GateRejected
        | K::WindowRestarted
        | K::WindowExhausted
        | K::LearningRetried => Category::Learning,
        K::Solve | K::SolveFailed => Category::Solve,
        K::Switch => Category::Switch,
        K::MassStep | K::MassSettled | K::MassChange => Category::Mass,
        K::Relearn | K::Relearned => Category::Relearn,
        K::Fallback | K::InvalidState => Category::Failsafe,
        K::Reference => Category::Reference,
        K::Statustext => {
            let t = text.to_ascii_lowercase();
            if t.contains("failsafe") {
                Category::Failsafe
            } else if t.contains("hand back") || t.contains("hand-back") {
                Category::HandBack
            } else if t.contains("accepted, learning") || t.contains("take-off") {
                Category::TakeOver
            } else if t.contains("setpoint") || t.contains("geofence") {
                Category::Reference
            } else {
                Category::Message
            }
        }
    }
}

/// Every event of the log, stably sorted by time (the log's order among
/// events of the same time).
pub fn timeline(recs: &[FlightRecord]) -> Vec<Entry> {
    let mut out: Vec<Entry> = recs
        .iter()
        .filter_map(|r| match r {
            FlightRecord::Event { t_s, kind, text } => Some(Entry {
                t_s: *t_s,
                kind: *kind,
                text: text.clone(),
                category: categorize(*kind, text),
                echo: false,
            }),
            _ => None,
        })
        .collect();
    out.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    for i in 1..out.len() {
        let (before, rest) = out.split_at_mut(i);
        let (prev, e) = (&before[i - 1], &mut rest[0]);
        if e.kind == EventKind::Statustext
            && prev.kind != EventKind::Statustext
            && e.text.strip_prefix("IRL: ") == Some(prev.text.as_str())
        {
            e.echo = true;
            e.category = prev.category;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(t_s: f64, kind: EventKind, text: &str) -> FlightRecord {
        FlightRecord::Event {
            t_s,
            kind,
            text: text.into(),
        }
    }

    #[test]
    fn sorted_categorized_and_echoes_marked() {
        let recs = [
            ev(7.0, EventKind::Switch, "switched to learned policy"),
            ev(
                7.0,
                EventKind::Statustext,
                "IRL: switched to learned policy",
            ),
            ev(
                2.0,
                EventKind::Statustext,
                "IRL: OFFBOARD accepted, learning",
            ),
            ev(
                9.0,
                EventKind::Statustext,
                "IRL failsafe: track err 2.10m, behaviour",
            ),
            ev(
                10.0,
                EventKind::Statustext,
                "IRL: mission complete, hand back",
            ),
        ];
        let t = timeline(&recs);
        let cats: Vec<&str> = t.iter().map(|e| e.category.name()).collect();
        assert_eq!(
            cats,
            ["take-over", "switch", "switch", "failsafe", "hand-back"]
        );
        assert!(t[2].echo && !t[1].echo);
    }
}
