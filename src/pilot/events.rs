//! The core's events as the flight log and STATUSTEXT tell them.

use crate::controller::ControllerEvent;
use crate::record::EventKind;

/// What the records make of one core event.
pub(crate) struct Told {
    /// Vehicle time, us.
    pub time_us: u64,
    pub kind: EventKind,
    pub text: String,
    /// Worth a STATUSTEXT (phase changes, switches, fallbacks...), not
    /// every solve.
    pub announce: bool,
}

pub(crate) fn tell(e: &ControllerEvent) -> Told {
    let (time_us, kind, text, announce) = match e {
        ControllerEvent::PhaseChanged { time_us, from, to } => (
            *time_us,
            EventKind::Phase,
            format!("phase {} -> {}", phase_name(*from), phase_name(*to)),
            true,
        ),
        ControllerEvent::SolveCompleted {
            time_us,
            iterations,
            weight_change,
            residual,
        } => (
            *time_us,
            EventKind::Solve,
            format!("solve: {iterations} it, dw {weight_change:.1e}, res {residual:.1e}"),
            false,
        ),
        ControllerEvent::SolveFailed { time_us, reason } => (
            *time_us,
            EventKind::SolveFailed,
            format!("solve failed: {reason}"),
            false,
        ),
        ControllerEvent::Converged { time_us } => (
            *time_us,
            EventKind::Converged,
            "learning converged".to_string(),
            true,
        ),
        ControllerEvent::GateRejected { time_us, reason } => (
            *time_us,
            EventKind::GateRejected,
            format!("gate refused: {reason}"),
            true,
        ),
        ControllerEvent::Switched { time_us } => (
            *time_us,
            EventKind::Switch,
            "switched to learned policy".to_string(),
            true,
        ),
        ControllerEvent::Fallback { time_us, error_m } => (
            *time_us,
            EventKind::Fallback,
            format!("fallback to behaviour, err {error_m:.2} m"),
            true,
        ),
        ControllerEvent::ReferenceChanged { time_us, text } => {
            (*time_us, EventKind::Reference, text.clone(), true)
        }
        ControllerEvent::Relearn { time_us, reason } => (
            *time_us,
            EventKind::Relearn,
            format!("re-learning: {reason}"),
            true,
        ),
        ControllerEvent::WindowRestarted { time_us, reason } => (
            *time_us,
            EventKind::WindowRestarted,
            format!("learning from now: {reason}"),
            true,
        ),
        ControllerEvent::LearningWindowExhausted { time_us } => (
            *time_us,
            EventKind::WindowExhausted,
            "learning window exhausted: flying on without probing".to_string(),
            true,
        ),
        ControllerEvent::LearningRetried { time_us, after_s } => (
            *time_us,
            EventKind::LearningRetried,
            format!("learning again, {after_s:.0} s after the window ran out"),
            true,
        ),
        ControllerEvent::InvalidState { time_us } => (
            *time_us,
            EventKind::InvalidState,
            "controller refused a state".to_string(),
            false,
        ),
    };
    Told {
        time_us,
        kind,
        text,
        announce,
    }
}

/// A phase as the records spell it.
pub(crate) fn phase_name(p: crate::supervisor::Phase) -> &'static str {
    use crate::supervisor::Phase;
    match p {
        Phase::Learning => "learning",
        Phase::Switching => "switching",
        Phase::Learned => "learned",
        Phase::Fallback => "fallback",
        Phase::Behaviour => "behaviour",
    }
}
