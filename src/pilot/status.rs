//! What the pilot knows at any moment: the vehicle, its last state, the
//! stream, the landed state, what was sent, the learning status.

use mavlink::dialects::common::MavLandedState;
use serde::{Deserialize, Serialize};

use crate::link::profile::Autopilot;
use crate::state::VehicleState;
use crate::supervisor::Phase;

/// Learning status, published as telemetry and in the records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnStatus {
    /// Supervisor phase.
    pub phase: Phase,
    /// Policy iteration count.
    pub iteration: u64,
    /// Bellman residual of the last solve.
    pub bellman_residual: f64,
    /// Cost rate (integrand of (14)).
    pub cost_rate: f64,
    /// Mass in use in (12), kg.
    pub mass_kg: f64,
    /// The 24 weights in the paper's order.
    pub weights: [f64; 24],
    /// The mass estimator's estimate, kg (None: estimator off or not yet).
    pub estimated_mass_kg: Option<f64>,
    /// Distance to the reference, m.
    pub position_error_m: f64,
    /// With `reference.kind: external`: the shaped reference now, NED
    /// (position m, velocity m/s, acceleration m/s^2), for
    /// POSITION_TARGET_LOCAL_NED.
    pub reference_ned: Option<[[f64; 3]; 3]>,
}

impl Default for LearnStatus {
    fn default() -> Self {
        Self {
            phase: Phase::Learning,
            iteration: 0,
            bellman_residual: 0.0,
            cost_rate: 0.0,
            mass_kg: 0.0,
            weights: [0.0; 24],
            estimated_mass_kg: None,
            position_error_m: 0.0,
            reference_ned: None,
        }
    }
}

impl LearnStatus {
    /// The phase as a number for NAMED_VALUE_FLOAT `irl_phase`.
    pub fn phase_code(&self) -> f32 {
        self.phase as u8 as f32
    }
}

/// The pilot's status; see the module docs.
#[derive(Debug, Clone, Default)]
pub struct Status {
    /// The vehicle: system id, component id, autopilot.
    pub vehicle: Option<(u8, u8, Autopilot)>,
    /// The last valid state.
    pub last_state: Option<VehicleState>,
    /// Measured state rate, Hz (vehicle clock).
    pub state_rate_hz: Option<f64>,
    /// The vehicle's landed state.
    pub landed: Option<MavLandedState>,
    /// Vehicle time of the first hold setpoint, us.
    pub hold_since_us: Option<u64>,
    /// Vehicle time of the first learning-controller setpoint, us.
    pub fly_since_us: Option<u64>,
    /// Vehicle time under the learning controller, s.
    pub flight_time_s: f64,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// Valid states received.
    pub valid_states: u64,
    /// States dropped as invalid or uninterpretable.
    pub states_dropped: u64,
    /// The learning status after the last update.
    pub learn: LearnStatus,
    /// Vehicle time of the first switch to a learned policy, s.
    pub switched_at_s: Option<f64>,
    /// Failsafes that fired, in order.
    pub failsafes: Vec<crate::failsafe::TriggerName>,
    /// Where the vehicle's local frame is on the earth, as far as it said.
    pub geo: crate::link::origin::GeoFrame,
}

impl Status {
    /// Vehicle time of the last state, s (0 before any).
    pub fn vehicle_time_s(&self) -> f64 {
        self.last_state
            .map(|s| s.time_us as f64 * 1e-6)
            .unwrap_or(0.0)
    }
}
