//! PX4 vehicle behaviour on top of [`Sim`]: arming, flight modes, the
//! offboard entry rule and loss failsafe, take-off, landing and auto-disarm.
//! Pure: time is the simulation time passed in; no sockets, no clock.

use crate::position::{PositionController, PositionSetpoint};
use crate::scenario::Scenario;
use crate::sim::{AttitudeTarget, Sim};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// PX4 command results (MAV_RESULT).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CmdResult {
    Accepted,
    TemporarilyRejected,
    Denied,
    Unsupported,
    Failed,
}

/// Flight modes the SITL implements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// POSCTL: hold the position (the SITL's own position controller).
    Position,
    AutoTakeoff,
    AutoLoiter,
    AutoLand,
    Offboard,
}

/// PX4 main modes.
pub const MAIN_ALTCTL: u8 = 2;
pub const MAIN_POSCTL: u8 = 3;
pub const MAIN_AUTO: u8 = 4;
pub const MAIN_OFFBOARD: u8 = 6;
/// PX4 AUTO sub modes.
pub const SUB_TAKEOFF: u8 = 2;
pub const SUB_LOITER: u8 = 3;
pub const SUB_RTL: u8 = 5;
pub const SUB_LAND: u8 = 6;

impl Mode {
    /// PX4 HEARTBEAT custom_mode: `main << 16 | sub << 24`.
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = match self {
            Mode::Position => (MAIN_POSCTL, 0),
            Mode::AutoTakeoff => (MAIN_AUTO, SUB_TAKEOFF),
            Mode::AutoLoiter => (MAIN_AUTO, SUB_LOITER),
            Mode::AutoLand => (MAIN_AUTO, SUB_LAND),
            Mode::Offboard => (MAIN_OFFBOARD, 0),
        };
        (main as u32) << 16 | (sub as u32) << 24
    }

    pub fn name(self) -> &'static str {
        match self {
            Mode::Position => "POSCTL",
            Mode::AutoTakeoff => "AUTO.TAKEOFF",
            Mode::AutoLoiter => "AUTO.LOITER",
            Mode::AutoLand => "AUTO.LAND",
            Mode::Offboard => "OFFBOARD",
        }
    }
}

/// Parameters a companion can read and set (PX4 names).
#[derive(Debug, Clone, PartialEq)]
pub struct Px4Params {
    pub mav_sys_id: i32,
    pub mpc_thr_hover: f64,
    pub com_of_loss_t_s: f64,
    pub com_obl_rc_act: i32,
    pub com_disarm_land_s: f64,
    pub com_disarm_prflt_s: f64,
    pub mis_takeoff_alt_m: f64,
    pub mpc_land_speed_mps: f64,
}

/// A STATUSTEXT to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusText {
    /// MAV_SEVERITY: 2 critical, 4 warning, 6 info.
    pub severity: u8,
    pub text: String,
}

/// Offboard proof of life: when the current unbroken stream of setpoints started.
#[derive(Debug, Clone, Default)]
struct SetpointStream {
    started_us: Option<u64>,
    last_us: Option<u64>,
}

/// Gap that breaks a "> 2 Hz" stream, us.
const STREAM_GAP_US: u64 = 500_000;
/// Period of the SITL's position controller, us (250 Hz).
const POS_CTL_PERIOD_US: u64 = 4_000;
/// How long the stream must have run before OFFBOARD is allowed, us.
const STREAM_PROOF_US: u64 = 1_000_000;

/// The PX4 side of the simulated vehicle.
#[derive(Debug, Clone)]
pub struct Vehicle {
    pub params: Px4Params,
    mode: Mode,
    failsafe: bool,
    hold: PositionSetpoint,
    pos_ctl: PositionController,
    stream: SetpointStream,
    last_offboard_target: Option<AttitudeTarget>,
    armed_at_us: u64,
    flown_since_arm: bool,
    landed_since_us: Option<u64>,
    texts: Vec<StatusText>,
    cfg: crate::scenario::PositionControlConfig,
    vehicle_cfg: crate::scenario::VehicleConfig,
    gravity_mps2: f64,
}

impl Vehicle {
    /// The vehicle as the scenario starts it: airborne -> armed in POSCTL
    /// holding the start position; else disarmed on the ground.
    pub fn new(scenario: &Scenario, sim: &Sim) -> Vehicle {
        let px = &scenario.px4;
        let pc = &scenario.position_control;
        let m = sim.truth();
        let yaw = yaw_of(m.q_ned_frd);
        Vehicle {
            params: Px4Params {
                mav_sys_id: px.system_id as i32,
                mpc_thr_hover: scenario.hover_thrust_norm(),
                com_of_loss_t_s: px.com_of_loss_t_s,
                com_obl_rc_act: px.com_obl_rc_act,
                com_disarm_land_s: px.com_disarm_land_s,
                com_disarm_prflt_s: px.com_disarm_prflt_s,
                mis_takeoff_alt_m: pc.takeoff_alt_m,
                mpc_land_speed_mps: pc.land_speed_mps,
            },
            mode: Mode::Position,
            failsafe: false,
            hold: PositionSetpoint {
                pos_ned_m: Vector3::from(m.pos_ned_m),
                yaw_rad: yaw,
                descend_mps: None,
            },
            pos_ctl: PositionController::default(),
            stream: SetpointStream::default(),
            last_offboard_target: None,
            armed_at_us: 0,
            flown_since_arm: !m.landed,
            landed_since_us: None,
            texts: Vec::new(),
            cfg: pc.clone(),
            vehicle_cfg: scenario.vehicle.clone(),
            gravity_mps2: scenario.vehicle.gravity_mps2,
        }
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// A failsafe fired and no mode has been commanded since.
    pub fn failsafe(&self) -> bool {
        self.failsafe
    }

    /// STATUSTEXTs raised since the last call.
    pub fn take_texts(&mut self) -> Vec<StatusText> {
        std::mem::take(&mut self.texts)
    }

    fn say(&mut self, severity: u8, text: impl Into<String>) {
        let text = text.into();
        tracing::info!(severity, %text, "statustext");
        self.texts.push(StatusText { severity, text });
    }

    /// The offboard stream has run above 2 Hz for about a second.
    pub fn offboard_stream_ok(&self, now_us: u64) -> bool {
        match (self.stream.started_us, self.stream.last_us) {
            (Some(s), Some(l)) => {
                now_us.saturating_sub(l) <= STREAM_GAP_US && l.saturating_sub(s) >= STREAM_PROOF_US
            }
            _ => false,
        }
    }

    /// A SET_ATTITUDE_TARGET arrived (already validated). Counts as offboard
    /// proof of life; flown only in OFFBOARD.
    pub fn on_setpoint(&mut self, now_us: u64, target: AttitudeTarget, sim: &mut Sim) {
        match self.stream.last_us {
            Some(l) if now_us.saturating_sub(l) <= STREAM_GAP_US => {}
            _ => self.stream.started_us = Some(now_us),
        }
        self.stream.last_us = Some(now_us);
        self.last_offboard_target = Some(target);
        if self.mode == Mode::Offboard {
            sim.set_attitude_target(target);
        }
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM.
    pub fn command_arm(&mut self, now_us: u64, arm: bool, force: bool, sim: &mut Sim) -> CmdResult {
        if arm {
            if sim.armed() {
                return CmdResult::Accepted;
            }
            if self.mode == Mode::Offboard && !self.offboard_stream_ok(now_us) {
                self.say(4, "Arming denied: no offboard signal");
                return CmdResult::Denied;
            }
            self.arm(now_us, sim);
            CmdResult::Accepted
        } else {
            if !sim.armed() {
                return CmdResult::Accepted;
            }
            if !sim.landed() && !force {
                self.say(4, "Disarming denied: not landed");
                return CmdResult::Denied;
            }
            self.disarm(sim, "Disarmed by command");
            CmdResult::Accepted
        }
    }

    fn arm(&mut self, now_us: u64, sim: &mut Sim) {
        sim.set_armed(true);
        self.armed_at_us = now_us;
        self.flown_since_arm = !sim.landed();
        self.landed_since_us = None;
        self.pos_ctl.reset();
        self.hold_here(sim);
        self.say(6, "Armed by external command");
    }

    fn disarm(&mut self, sim: &mut Sim, why: &str) {
        sim.set_armed(false);
        self.pos_ctl.reset();
        self.say(6, why.to_string());
    }

    fn hold_here(&mut self, sim: &Sim) {
        let m = sim.truth();
        self.hold = PositionSetpoint {
            pos_ned_m: Vector3::from(m.pos_ned_m),
            yaw_rad: yaw_of(m.q_ned_frd),
            descend_mps: None,
        };
    }

    /// A mode request by PX4 main / sub mode (DO_SET_MODE, SET_MODE).
    pub fn command_mode(&mut self, now_us: u64, main: u8, sub: u8, sim: &mut Sim) -> CmdResult {
        let mode = match (main, sub) {
            (MAIN_POSCTL, _) | (MAIN_ALTCTL, _) => Mode::Position,
            (MAIN_AUTO, SUB_TAKEOFF) => Mode::AutoTakeoff,
            (MAIN_AUTO, SUB_LOITER) => Mode::AutoLoiter,
            (MAIN_AUTO, SUB_LAND) | (MAIN_AUTO, SUB_RTL) => Mode::AutoLand,
            (MAIN_OFFBOARD, _) => Mode::Offboard,
            (1 | 5 | 7 | 8, _) => {
                self.say(4, "Mode denied: no RC (manual modes need sticks)");
                return CmdResult::Denied;
            }
            _ => return CmdResult::Unsupported,
        };
        self.set_mode(now_us, mode, sim)
    }

    fn set_mode(&mut self, now_us: u64, mode: Mode, sim: &mut Sim) -> CmdResult {
        match mode {
            Mode::Offboard => {
                if !self.offboard_stream_ok(now_us) {
                    self.say(4, "Switching to Offboard is currently not available");
                    return CmdResult::TemporarilyRejected;
                }
                if let Some(t) = self.last_offboard_target {
                    sim.set_attitude_target(t);
                }
            }
            Mode::AutoTakeoff => {
                if !sim.armed() {
                    self.say(4, "Takeoff denied: disarmed");
                    return CmdResult::TemporarilyRejected;
                }
                self.hold_here(sim);
                self.hold.pos_ned_m.z = -self.params.mis_takeoff_alt_m;
            }
            Mode::AutoLand => {
                self.hold_here(sim);
                self.hold.descend_mps = Some(self.params.mpc_land_speed_mps);
            }
            Mode::Position | Mode::AutoLoiter => {
                if self.mode != Mode::Position && self.mode != Mode::AutoLoiter {
                    self.hold_here(sim);
                }
            }
        }
        if mode != self.mode {
            tracing::info!(from = self.mode.name(), to = mode.name(), "mode change");
        }
        self.mode = mode;
        self.failsafe = false;
        CmdResult::Accepted
    }

    /// MAV_CMD_NAV_TAKEOFF: `alt_m` above home (NaN or <= 0: MIS_TAKEOFF_ALT).
    pub fn command_takeoff(&mut self, now_us: u64, alt_m: f64, sim: &mut Sim) -> CmdResult {
        let r = self.set_mode(now_us, Mode::AutoTakeoff, sim);
        if r == CmdResult::Accepted && alt_m.is_finite() && alt_m > 0.0 {
            self.hold.pos_ned_m.z = -alt_m;
        }
        r
    }

    /// MAV_CMD_NAV_LAND: land here.
    pub fn command_land(&mut self, now_us: u64, sim: &mut Sim) -> CmdResult {
        if !sim.armed() {
            return CmdResult::TemporarilyRejected;
        }
        self.set_mode(now_us, Mode::AutoLand, sim)
    }

    /// Run before each physics step: failsafes, auto-disarm, and the mode's
    /// own controller (every mode but OFFBOARD flies the position controller).
    pub fn tick(&mut self, now_us: u64, sim: &mut Sim) {
        if sim.armed() {
            self.supervise(now_us, sim.landed(), sim);
        }
        if !sim.armed() || self.mode == Mode::Offboard {
            return;
        }
        // The position loop runs at POS_CTL_PERIOD_US (like PX4's, at the rate of
        // its local position estimate); the attitude loop at every physics step.
        let period = POS_CTL_PERIOD_US.max(sim.dt_us());
        if now_us % period >= sim.dt_us() {
            return;
        }
        let truth = sim.truth();
        if self.mode == Mode::AutoTakeoff
            && (truth.pos_ned_m[2] - self.hold.pos_ned_m.z).abs() < 0.1
        {
            self.say(6, "Takeoff complete, loitering");
            self.mode = Mode::AutoLoiter;
        }
        let on_ground_idle = truth.landed
            && match self.mode {
                Mode::AutoLand => true,
                _ => self.hold.pos_ned_m.z > -0.3,
            };
        if on_ground_idle {
            sim.set_attitude_target(AttitudeTarget::level(self.hold.yaw_rad, 0.0));
            self.pos_ctl.reset();
            return;
        }
        let vc = &self.vehicle_cfg;
        let hover_n = vc.thrust_n(self.params.mpc_thr_hover);
        let thrust_norm_of = |ratio: f64| vc.thrust_norm_for(ratio * hover_n);
        let target = self.pos_ctl.update(
            &self.cfg,
            &thrust_norm_of,
            self.gravity_mps2,
            &truth,
            &self.hold,
            period as f64 * 1e-6,
        );
        sim.set_attitude_target(target);
    }

    fn supervise(&mut self, now_us: u64, landed: bool, sim: &mut Sim) {
        // Offboard loss.
        if self.mode == Mode::Offboard {
            let last = self.stream.last_us.unwrap_or(0);
            let loss_us = (self.params.com_of_loss_t_s * 1e6) as u64;
            if now_us.saturating_sub(last) > loss_us {
                self.offboard_lost(now_us, sim);
            }
        }
        // Land detector and auto-disarm.
        if landed {
            let since = *self.landed_since_us.get_or_insert(now_us);
            let landed_for = now_us.saturating_sub(since) as f64 * 1e-6;
            let armed_for = now_us.saturating_sub(self.armed_at_us) as f64 * 1e-6;
            if self.flown_since_arm && landed_for >= self.params.com_disarm_land_s {
                self.disarm(sim, "Disarmed by landing");
                self.mode = Mode::Position;
                self.hold_here(sim);
            } else if !self.flown_since_arm && armed_for >= self.params.com_disarm_prflt_s {
                self.disarm(sim, "Disarmed: no takeoff after arming");
            }
        } else {
            self.landed_since_us = None;
            self.flown_since_arm = true;
        }
    }

    fn offboard_lost(&mut self, now_us: u64, sim: &mut Sim) {
        let act = self.params.com_obl_rc_act;
        let (mode, name) = match act {
            3 | 4 => (Mode::AutoLand, "Land"),
            5 => (Mode::AutoLoiter, "Hold"),
            6 | 7 => {
                self.say(2, "Failsafe: offboard lost, disarming");
                self.disarm(sim, "Disarmed by failsafe");
                self.failsafe = true;
                self.mode = Mode::Position;
                return;
            }
            _ => (Mode::Position, "Position"),
        };
        self.say(2, format!("Failsafe: offboard lost, {name} mode"));
        self.hold_here(sim);
        if mode == Mode::AutoLand {
            self.hold.descend_mps = Some(self.params.mpc_land_speed_mps);
        }
        self.mode = mode;
        self.failsafe = true;
        tracing::warn!(now_us, mode = mode.name(), "offboard loss failsafe");
    }

    /// EXTENDED_SYS_STATE landed_state: 1 on ground, 2 in air, 3 takeoff, 4 landing.
    pub fn landed_state(&self, sim: &Sim) -> u8 {
        if sim.landed() {
            1
        } else if !sim.armed() {
            2
        } else {
            match self.mode {
                Mode::AutoTakeoff => 3,
                Mode::AutoLand => 4,
                _ => 2,
            }
        }
    }
}

fn yaw_of(q: [f64; 4]) -> f64 {
    UnitQuaternion::new_normalize(Quaternion::new(q[0], q[1], q[2], q[3]))
        .euler_angles()
        .2
}
