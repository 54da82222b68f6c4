//! PX4 vehicle behaviour on top of [`Sim`]: arming, flight modes, the
//! offboard entry rule and loss failsafe, take-off, landing and auto-disarm.
//! Pure: time is the simulation time passed in; no sockets, no clock.

use crate::position::{PositionController, PositionSetpoint};
use crate::scenario::Scenario;
use crate::sim::{AttitudeTarget, Sim};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// A SET_POSITION_TARGET_LOCAL_NED, decoded to NED: what OFFBOARD tracks with
/// the SITL's position controller (as PX4's multicopter position controller).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalTarget {
    /// Position per NED axis, m (`None` = not given on that axis).
    pub pos_ned_m: [Option<f64>; 3],
    /// Velocity (feed-forward when a position is given), NED, m/s.
    pub vel_ned_mps: [Option<f64>; 3],
    /// Heading, rad (`None` = keep or follow `yaw_rate_radps`).
    pub yaw_rad: Option<f64>,
    pub yaw_rate_radps: Option<f64>,
}

/// What an offboard setpoint asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffboardTarget {
    /// SET_ATTITUDE_TARGET: flown by the inner loop directly.
    Attitude(AttitudeTarget),
    /// SET_POSITION_TARGET_LOCAL_NED: flown by the position controller.
    Local(LocalTarget),
}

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
    /// ALTCTL: flown like POSCTL (there are no sticks to follow).
    Altitude,
    /// MANUAL (1), ACRO (5) or STABILIZED (7), by PX4 main mode: selectable
    /// only while disarmed, like PX4 without RC, and never armable.
    Manual(u8),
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
            Mode::Altitude => (MAIN_ALTCTL, 0),
            Mode::Manual(main) => (main, 0),
            Mode::AutoTakeoff => (MAIN_AUTO, SUB_TAKEOFF),
            Mode::AutoLoiter => (MAIN_AUTO, SUB_LOITER),
            Mode::AutoLand => (MAIN_AUTO, SUB_LAND),
            Mode::Offboard => (MAIN_OFFBOARD, 0),
        };
        (main as u32) << 16 | (sub as u32) << 24
    }

    /// HEARTBEAT base_mode while disarmed, as measured on PX4 SITL:
    /// CUSTOM_MODE_ENABLED (1) plus STABILIZE (16), AUTO (4) and GUIDED (8)
    /// in the AUTO modes, MANUAL_INPUT (64) in POSCTL. Armed adds SAFETY_ARMED (128).
    pub fn base_mode(self) -> u8 {
        match self {
            Mode::Position | Mode::Altitude => 1 | 16 | 64,
            Mode::Manual(5) => 1 | 64,
            Mode::Manual(_) => 1 | 16 | 64,
            Mode::AutoTakeoff | Mode::AutoLoiter | Mode::AutoLand => 1 | 4 | 8 | 16,
            Mode::Offboard => 1 | 16,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Mode::Position => "POSCTL",
            Mode::Altitude => "ALTCTL",
            Mode::Manual(1) => "MANUAL",
            Mode::Manual(5) => "ACRO",
            Mode::Manual(_) => "STABILIZED",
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
    /// COM_FAIL_ACT_T: stored; as measured on PX4 it does not delay the
    /// offboard-loss action, the only failsafe simulated here.
    pub com_fail_act_t_s: f64,
}

/// A STATUSTEXT to publish.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusText {
    /// MAV_SEVERITY: 2 critical, 4 warning, 6 info.
    pub severity: u8,
    pub text: String,
}

/// AUTO.TAKEOFF hands over to AUTO.LOITER this close to the take-off
/// altitude (PX4's NAV_MC_ALT_RAD; measured: LOITER reported at 1.7 of 2.5 m).
const TAKEOFF_ACCEPT_M: f64 = 0.8;
/// Period of the SITL's position controller, us (250 Hz).
const POS_CTL_PERIOD_US: u64 = 4_000;

/// The PX4 side of the simulated vehicle.
#[derive(Debug, Clone)]
pub struct Vehicle {
    pub params: Px4Params,
    mode: Mode,
    failsafe: bool,
    hold: PositionSetpoint,
    pos_ctl: PositionController,
    /// Time of the last offboard setpoint (proof of life), us.
    last_setpoint_us: Option<u64>,
    last_offboard_target: Option<OffboardTarget>,
    /// PX4's user mode intention: the mode it returns to after disarming
    /// (the last commanded mode other than take-off and land).
    mode_after_disarm: Mode,
    armed_at_us: u64,
    flown_since_arm: bool,
    landed_since_us: Option<u64>,
    texts: Vec<StatusText>,
    cfg: crate::scenario::PositionControlConfig,
    vehicle_cfg: crate::scenario::VehicleConfig,
    gravity_mps2: f64,
}

impl Vehicle {
    /// The vehicle as the scenario starts it, in AUTO.LOITER as PX4 SITL
    /// boots: airborne -> armed holding the start position; else disarmed on
    /// the ground.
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
                com_fail_act_t_s: 5.0,
            },
            mode: Mode::AutoLoiter,
            failsafe: false,
            hold: PositionSetpoint::hold(Vector3::from(m.pos_ned_m), yaw),
            pos_ctl: PositionController::default(),
            last_setpoint_us: None,
            last_offboard_target: None,
            mode_after_disarm: Mode::AutoLoiter,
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

    /// What the position controller tracks (POSITION_TARGET_LOCAL_NED).
    pub fn position_setpoint(&self) -> &PositionSetpoint {
        &self.hold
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

    /// PX4's offboard signal: a setpoint arrived within COM_OF_LOSS_T (one
    /// fresh setpoint is enough, as measured on PX4).
    pub fn offboard_signal_ok(&self, now_us: u64) -> bool {
        let loss_us = (self.params.com_of_loss_t_s * 1e6) as u64;
        self.last_setpoint_us
            .is_some_and(|l| now_us.saturating_sub(l) <= loss_us)
    }

    /// Arming would be allowed now (else PX4 clears the prearm health bit and
    /// reports MAV_STATE_UNINIT): OFFBOARD needs its signal, and the modes
    /// that follow sticks (POSCTL, ALTCTL, manual) need RC, which SITL lacks.
    pub fn prearm_ok(&self, now_us: u64) -> bool {
        match self.mode {
            Mode::Offboard => self.offboard_signal_ok(now_us),
            Mode::Position | Mode::Altitude | Mode::Manual(_) => false,
            _ => true,
        }
    }

    /// A SET_ATTITUDE_TARGET arrived (already validated). Counts as offboard
    /// proof of life; flown only in OFFBOARD.
    pub fn on_setpoint(&mut self, now_us: u64, target: AttitudeTarget, sim: &mut Sim) {
        self.on_offboard_target(now_us, OffboardTarget::Attitude(target), sim);
    }

    /// Any offboard setpoint (already validated): proof of life in every mode,
    /// flown only in OFFBOARD.
    pub fn on_offboard_target(&mut self, now_us: u64, target: OffboardTarget, sim: &mut Sim) {
        self.last_setpoint_us = Some(now_us);
        let previous = self.last_offboard_target.replace(target);
        if self.mode == Mode::Offboard {
            self.apply_offboard(previous, sim);
        }
    }

    /// Fly the latest offboard target. A position/velocity target becomes the
    /// position controller's setpoint (axes without a position hold where the
    /// vehicle is, as PX4 does for velocity control).
    fn apply_offboard(&mut self, previous: Option<OffboardTarget>, sim: &mut Sim) {
        match self.last_offboard_target {
            Some(OffboardTarget::Attitude(t)) => sim.set_attitude_target(t),
            Some(OffboardTarget::Local(t)) => {
                let m = sim.truth();
                let fresh = !matches!(previous, Some(OffboardTarget::Local(_)));
                if fresh {
                    self.hold_here(sim);
                }
                for i in 0..3 {
                    match t.pos_ned_m[i] {
                        Some(p) => self.hold.pos_ned_m[i] = p,
                        None => self.hold.pos_ned_m[i] = m.pos_ned_m[i],
                    }
                    self.hold.track_pos[i] = t.pos_ned_m[i].is_some();
                    self.hold.vel_ff_ned_mps[i] = t.vel_ned_mps[i].unwrap_or(0.0);
                }
                self.hold.descend_mps = None;
                if let Some(y) = t.yaw_rad {
                    self.hold.yaw_rad = y;
                }
                self.hold.yaw_rate_radps = if t.yaw_rad.is_none() {
                    t.yaw_rate_radps.unwrap_or(0.0)
                } else {
                    0.0
                };
            }
            None => {}
        }
    }

    fn offboard_flies_position(&self) -> bool {
        self.mode == Mode::Offboard
            && matches!(self.last_offboard_target, Some(OffboardTarget::Local(_)))
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM.
    pub fn command_arm(&mut self, now_us: u64, arm: bool, force: bool, sim: &mut Sim) -> CmdResult {
        if arm {
            if sim.armed() {
                return CmdResult::Accepted;
            }
            if !self.prearm_ok(now_us) {
                let why = if self.mode == Mode::Offboard {
                    "Arming denied: no offboard signal"
                } else {
                    "Arming denied: no RC for this mode"
                };
                self.say(4, why);
                return CmdResult::TemporarilyRejected;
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
        if self.mode == Mode::AutoTakeoff {
            // take-off commanded while disarmed: climb now
            self.hold.pos_ned_m.z = -self.params.mis_takeoff_alt_m;
        }
        if self.mode == Mode::Offboard {
            self.apply_offboard(None, sim);
        }
        self.say(6, "Armed by external command");
    }

    /// Disarm; like PX4, return to the user's intended mode (not take-off or land).
    fn disarm(&mut self, sim: &mut Sim, why: &str) {
        sim.set_armed(false);
        self.pos_ctl.reset();
        self.mode = self.mode_after_disarm;
        self.hold_here(sim);
        self.say(6, why.to_string());
    }

    fn hold_here(&mut self, sim: &Sim) {
        let m = sim.truth();
        self.hold = PositionSetpoint::hold(Vector3::from(m.pos_ned_m), yaw_of(m.q_ned_frd));
    }

    /// A mode request by PX4 main / sub mode (DO_SET_MODE, SET_MODE).
    pub fn command_mode(&mut self, now_us: u64, main: u8, sub: u8, sim: &mut Sim) -> CmdResult {
        let mode = match (main, sub) {
            (MAIN_POSCTL, _) => Mode::Position,
            (MAIN_ALTCTL, _) => Mode::Altitude,
            (MAIN_AUTO, SUB_TAKEOFF) => Mode::AutoTakeoff,
            (MAIN_AUTO, SUB_LOITER) => Mode::AutoLoiter,
            (MAIN_AUTO, SUB_LAND) | (MAIN_AUTO, SUB_RTL) => Mode::AutoLand,
            (MAIN_OFFBOARD, _) => Mode::Offboard,
            (1 | 5 | 7, _) if !sim.armed() => Mode::Manual(main),
            (1 | 5 | 7, _) => {
                self.say(
                    4,
                    "Switching to manual modes is currently not available: no RC",
                );
                return CmdResult::TemporarilyRejected;
            }
            _ => return CmdResult::Unsupported,
        };
        self.set_mode(now_us, mode, sim)
    }

    fn set_mode(&mut self, now_us: u64, mode: Mode, sim: &mut Sim) -> CmdResult {
        match mode {
            Mode::Offboard => {
                // PX4 allows any mode change while disarmed (arming is then
                // refused until the signal is there).
                if sim.armed() && !self.offboard_signal_ok(now_us) {
                    self.say(4, "Switching to Offboard is currently not available");
                    return CmdResult::TemporarilyRejected;
                }
                self.mode = Mode::Offboard;
                self.apply_offboard(None, sim);
            }
            Mode::AutoTakeoff => {
                self.hold_here(sim);
                self.hold.pos_ned_m.z = -self.params.mis_takeoff_alt_m;
            }
            Mode::AutoLand => {
                self.hold_here(sim);
                self.hold.descend_mps = Some(self.params.mpc_land_speed_mps);
            }
            Mode::Position | Mode::Altitude | Mode::AutoLoiter | Mode::Manual(_) => {
                if !matches!(
                    self.mode,
                    Mode::Position | Mode::Altitude | Mode::AutoLoiter
                ) {
                    self.hold_here(sim);
                }
            }
        }
        tracing::info!(to = mode.name(), "mode change");
        if !matches!(mode, Mode::AutoTakeoff | Mode::AutoLand) {
            self.mode_after_disarm = mode;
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
        if !sim.armed() || (self.mode == Mode::Offboard && !self.offboard_flies_position()) {
            return;
        }
        // The position loop runs at POS_CTL_PERIOD_US (like PX4's, at the rate of
        // its local position estimate); the attitude loop at every physics step.
        let period = POS_CTL_PERIOD_US.max(sim.dt_us());
        if now_us % period >= sim.dt_us() {
            return;
        }
        let truth = sim.truth();
        if self.hold.yaw_rate_radps != 0.0 {
            self.hold.yaw_rad += self.hold.yaw_rate_radps * period as f64 * 1e-6;
        }
        if self.mode == Mode::AutoTakeoff
            && (truth.pos_ned_m[2] - self.hold.pos_ned_m.z).abs() < TAKEOFF_ACCEPT_M
        {
            self.say(6, "Takeoff complete, loitering");
            self.mode = Mode::AutoLoiter;
        }
        let wants_up = if self.hold.track_pos[2] {
            self.hold.pos_ned_m.z < -0.3
        } else {
            self.hold.vel_ff_ned_mps[2] < -0.1
        };
        let on_ground_idle = truth.landed && (self.mode == Mode::AutoLand || !wants_up);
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
        if self.mode == Mode::Offboard && !self.offboard_signal_ok(now_us) {
            self.offboard_lost(now_us, sim);
        }
        // Land detector and auto-disarm.
        if landed {
            let since = *self.landed_since_us.get_or_insert(now_us);
            let landed_for = now_us.saturating_sub(since) as f64 * 1e-6;
            let armed_for = now_us.saturating_sub(self.armed_at_us) as f64 * 1e-6;
            if self.flown_since_arm && landed_for >= self.params.com_disarm_land_s {
                self.disarm(sim, "Disarmed by landing");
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
