//! Messages between the tasks, and the status the control task publishes.

use mavlink::dialects::common::{
    MavLandedState, COMMAND_ACK_DATA, HEARTBEAT_DATA, PARAM_VALUE_DATA,
};
use serde::{Deserialize, Serialize};

use crate::failsafe::Trigger;
use crate::link::profile::Autopilot;
use crate::state::VehicleState;

/// Learning status, published for telemetry and records.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnStatus {
    /// Phase name.
    pub phase: String,
    /// Phase as a number (for NAMED_VALUE_FLOAT).
    pub phase_code: f32,
    /// Policy iteration count.
    pub iteration: u64,
    /// Bellman residual of the last solve.
    pub bellman_residual: f64,
    /// Cost rate (integrand of (14)).
    pub cost_rate: f64,
    /// Mass estimate, kg.
    pub mass_kg: f64,
    /// The 24 weights in the paper's order.
    pub weights: [f64; 24],
}

/// What the control task sends on each state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum ControlMode {
    /// No setpoints.
    Idle,
    /// Level hover setpoints (before offboard: PX4 needs the stream).
    Hold,
    /// The learning controller flies.
    Fly,
    /// A hand-back mode command is on its way: level hold setpoints keep
    /// the stream alive until the autopilot confirms the mode (or a
    /// timeout), so its own offboard-loss failsafe never decides first.
    HandingBack,
    /// No setpoints ever again (handed back or lost).
    Stopped,
}

pub(super) enum ControlCmd {
    Mode(ControlMode),
    HoverThrust(f64),
    Checkpoint(String),
}

/// What the control task tells the mission.
#[derive(Debug, Clone)]
pub(super) enum VehicleEvent {
    Heartbeat(HEARTBEAT_DATA),
    Ack(COMMAND_ACK_DATA),
    Param(PARAM_VALUE_DATA),
    Failsafe(Trigger),
    LinkClosed(String),
}

/// Published by the control task after every state.
#[derive(Debug, Clone, Default)]
pub(super) struct ControlStatus {
    pub(super) vehicle: Option<(u8, u8, Autopilot)>,
    pub(super) last_state: Option<VehicleState>,
    pub(super) state_rate_hz: Option<f64>,
    pub(super) landed: Option<MavLandedState>,
    pub(super) hold_since_us: Option<u64>,
    pub(super) fly_since_us: Option<u64>,
    pub(super) flight_time_s: f64,
    pub(super) setpoints_sent: u64,
    pub(super) states_dropped: u64,
    pub(super) learn: LearnStatus,
    pub(super) switched_at_s: Option<f64>,
    pub(super) failsafes: Vec<String>,
}
