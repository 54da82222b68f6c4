//! Controller adapter: the one place that knows the core's API beyond the
//! interface contract's update().

use crate::controller::{Controller, ControllerEvent, Phase};
use crate::daemon::messages::LearnStatus;

pub use crate::controller::Checkpoint;

/// Phase names as the checkpoint and the flight log spell them.
pub fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::Learning => "learning",
        Phase::Switching => "switching",
        Phase::Learned => "learned",
        Phase::Fallback => "fallback",
        Phase::Behaviour => "behaviour",
    }
}

/// The learning status the daemon publishes.
pub fn status(ctl: &Controller) -> LearnStatus {
    let t = ctl.telemetry();
    LearnStatus {
        phase: phase_name(t.phase).to_string(),
        phase_code: t.phase as u8 as f32,
        iteration: t.iteration as u64,
        bellman_residual: t.bellman_residual,
        cost_rate: t.cost_rate,
        mass_kg: t.mass_estimate_kg,
        weights: t.weights,
    }
}

/// One core event, flattened.
pub struct CoreEvent {
    pub t_s: f64,
    pub kind: String,
    pub text: String,
    pub is_switch: bool,
    /// Worth a STATUSTEXT (phase changes, switches, fallbacks...), not
    /// every solve.
    pub announce: bool,
}

fn flatten(e: &ControllerEvent) -> CoreEvent {
    let (time_us, kind, text, announce) = match e {
        ControllerEvent::PhaseChanged { time_us, from, to } => (
            *time_us,
            "phase",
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
            "solve",
            format!("solve: {iterations} it, dw {weight_change:.1e}, res {residual:.1e}"),
            false,
        ),
        ControllerEvent::SolveFailed { time_us, reason } => (
            *time_us,
            "solve_failed",
            format!("solve failed: {reason}"),
            false,
        ),
        ControllerEvent::Converged { time_us } => (
            *time_us,
            "converged",
            "learning converged".to_string(),
            true,
        ),
        ControllerEvent::GateRejected { time_us, reason } => (
            *time_us,
            "gate_rejected",
            format!("gate refused: {reason}"),
            true,
        ),
        ControllerEvent::Switched { time_us } => (
            *time_us,
            "switch",
            "switched to learned policy".to_string(),
            true,
        ),
        ControllerEvent::Fallback { time_us, error_m } => (
            *time_us,
            "fallback",
            format!("fallback to behaviour, err {error_m:.2} m"),
            true,
        ),
        ControllerEvent::Relearn { time_us, reason } => {
            (*time_us, "relearn", format!("re-learning: {reason}"), true)
        }
        ControllerEvent::LearningWindowExhausted { time_us } => (
            *time_us,
            "window_exhausted",
            "learning window exhausted".to_string(),
            true,
        ),
        ControllerEvent::InvalidState { time_us } => (
            *time_us,
            "invalid_state",
            "controller refused a state".to_string(),
            false,
        ),
    };
    CoreEvent {
        t_s: time_us as f64 * 1e-6,
        kind: kind.to_string(),
        text,
        is_switch: matches!(e, ControllerEvent::Switched { .. }),
        announce,
    }
}

pub fn drain_events(ctl: &mut Controller) -> Vec<CoreEvent> {
    ctl.drain_events().iter().map(flatten).collect()
}

/// Position tracking error of the last update, m.
pub fn tracking_error_m(ctl: &Controller) -> f64 {
    ctl.telemetry().position_error_m
}
