//! The rigid body of equations (1)-(4), written in NED / FRD, with the
//! actuator (motor) states, integrated by a fixed-step RK4.
//!
//! The paper's inertial frame is z-up with thrust along body +z; here the
//! inertial frame is NED and the body frame FRD, so (2) reads
//! `m dv/dt = -T R(q) e3 + m g e3 + F_drag` (thrust along body -z, gravity
//! along +down). (3) is the quaternion kinematics (8), `dq/dt = q ⊗ (0, ω) / 2`,
//! and (4) is `J dω/dt = (J ω) × ω + τ`, i.e. `S(Jω) ω + u_τ` as in the paper.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Physical constants of the body and its surroundings, fixed over one step.
#[derive(Debug, Clone)]
pub struct BodyParams {
    /// Current true mass, kg.
    pub mass_kg: f64,
    /// Inertia in FRD, kg m^2.
    pub inertia_kgm2: Matrix3<f64>,
    pub inertia_inv: Matrix3<f64>,
    /// g, m/s^2, along +down.
    pub gravity_mps2: f64,
    /// Linear drag, N per m/s of air-relative velocity.
    pub drag_n_per_mps: f64,
    /// Angular damping, N m per rad/s.
    pub angular_damping_nm_per_radps: f64,
    /// Motor lag time constant, s; `None` = ideal actuators.
    pub motor_tau_s: Option<f64>,
    /// Total rotor disc area, m^2, for the thrust lost to air flowing into
    /// the discs ([`inflow_thrust_factor`]); 0 = no inflow effect.
    pub prop_disc_area_m2: f64,
}

/// Sea-level air density, kg/m^3.
pub const AIR_DENSITY_KGPM3: f64 = 1.225;

/// The fraction of its static thrust a rotor disc gives with air flowing
/// into it at `inflow_mps` along the thrust axis (climbing through the air,
/// or a downdraft): momentum theory's hover induced velocity
/// `v_h = sqrt(T / (2 rho A))`, and a thrust that falls linearly to zero at
/// `2 v_h`, as ArduPilot's SITL motor model has it (`SIM_Motor`
/// `calc_thrust`). Air flowing out of the disc (an updraft, a descent) gives
/// no gain: the effect is one-sided, so turbulence costs thrust on average
/// and a gust looks, to an accelerometer, like mass.
pub fn inflow_thrust_factor(thrust_n: f64, inflow_mps: f64, prop_disc_area_m2: f64) -> f64 {
    if prop_disc_area_m2 <= 0.0 || thrust_n <= 0.0 || inflow_mps <= 0.0 {
        return 1.0;
    }
    let v_hover_mps = (thrust_n / (2.0 * AIR_DENSITY_KGPM3 * prop_disc_area_m2)).sqrt();
    (1.0 - inflow_mps / (2.0 * v_hover_mps)).clamp(0.0, 1.0)
}

/// Inputs held constant over a step (zero-order hold).
#[derive(Debug, Clone, Copy)]
pub struct StepInput {
    /// Commanded collective thrust, N (>= 0).
    pub thrust_cmd_n: f64,
    /// Commanded body torque, FRD, N m.
    pub torque_cmd_frd_nm: Vector3<f64>,
    /// Air velocity, NED, m/s.
    pub wind_ned_mps: Vector3<f64>,
}

/// The integrated state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    /// Attitude FRD -> NED (w, x, y, z). Kept unit by renormalising after each step.
    pub q_ned_frd: Quaternion<f64>,
    pub omega_frd_radps: Vector3<f64>,
    /// Actual collective thrust produced by the rotors, N.
    pub thrust_n: f64,
    /// Actual body torque produced by the rotors, FRD, N m.
    pub torque_frd_nm: Vector3<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Deriv {
    dpos: Vector3<f64>,
    dvel: Vector3<f64>,
    dq: Quaternion<f64>,
    domega: Vector3<f64>,
    dthrust: f64,
    dtorque: Vector3<f64>,
}

impl BodyState {
    /// At rest at `pos`, level with heading `yaw_rad`, rotors producing `thrust_n`.
    pub fn at_rest(pos_ned_m: Vector3<f64>, yaw_rad: f64, thrust_n: f64) -> Self {
        BodyState {
            pos_ned_m,
            vel_ned_mps: Vector3::zeros(),
            q_ned_frd: *UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad).quaternion(),
            omega_frd_radps: Vector3::zeros(),
            thrust_n,
            torque_frd_nm: Vector3::zeros(),
        }
    }

    /// Unit attitude.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::new_normalize(self.q_ned_frd)
    }

    fn add(&self, d: &Deriv, h: f64) -> BodyState {
        BodyState {
            pos_ned_m: self.pos_ned_m + d.dpos * h,
            vel_ned_mps: self.vel_ned_mps + d.dvel * h,
            q_ned_frd: self.q_ned_frd + d.dq * h,
            omega_frd_radps: self.omega_frd_radps + d.domega * h,
            thrust_n: self.thrust_n + d.dthrust * h,
            torque_frd_nm: self.torque_frd_nm + d.dtorque * h,
        }
    }
}

/// Translational acceleration, NED, m/s^2, of a state under an input.
pub fn accel_ned(p: &BodyParams, s: &BodyState, u: &StepInput) -> Vector3<f64> {
    // R(q/|q|) (0, 0, -T): the third column of the rotation matrix (7) of the
    // normalised quaternion, in closed form (R(q) of a non-unit q is |q|^2 R(q/|q|)).
    let q = &s.q_ned_frd;
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let n2 = w * w + x * x + y * y + z * z;
    // Body z (down) in NED, of the normalised attitude.
    let z_body_ned = Vector3::new(
        2.0 * (x * z + w * y),
        2.0 * (y * z - w * x),
        w * w - x * x - y * y + z * z,
    ) / n2;
    let air_ned = s.vel_ned_mps - u.wind_ned_mps;
    // Air into the discs: the body moving up (-z body) through the air.
    let inflow_mps = -air_ned.dot(&z_body_ned);
    let thrust_n = s.thrust_n.max(0.0);
    let thrust_n = thrust_n * inflow_thrust_factor(thrust_n, inflow_mps, p.prop_disc_area_m2);
    let thrust_ned = -z_body_ned * thrust_n;
    let drag_ned = -air_ned * p.drag_n_per_mps;
    (thrust_ned + drag_ned) / p.mass_kg + Vector3::new(0.0, 0.0, p.gravity_mps2)
}

fn deriv(p: &BodyParams, s: &BodyState, u: &StepInput) -> Deriv {
    let w = s.omega_frd_radps;
    // (8): dq/dt = 1/2 q ⊗ (0, ω)
    let dq = s.q_ned_frd * Quaternion::new(0.0, w.x, w.y, w.z) * 0.5;
    // (4): J dω/dt = (Jω) × ω + τ, plus aerodynamic rate damping
    let jw = p.inertia_kgm2 * w;
    let tau = s.torque_frd_nm - w * p.angular_damping_nm_per_radps;
    let domega = p.inertia_inv * (jw.cross(&w) + tau);
    let (dthrust, dtorque) = match p.motor_tau_s {
        Some(tau_s) => (
            (u.thrust_cmd_n - s.thrust_n) / tau_s,
            (u.torque_cmd_frd_nm - s.torque_frd_nm) / tau_s,
        ),
        None => (0.0, Vector3::zeros()),
    };
    Deriv {
        dpos: s.vel_ned_mps,
        dvel: accel_ned(p, s, u),
        dq,
        domega,
        dthrust,
        dtorque,
    }
}

/// One classical RK4 step of length `dt_s` with the input held (zero-order hold).
/// With ideal actuators the produced thrust and torque are the command.
/// The quaternion is renormalised afterwards (RK4 drifts off the unit sphere by
/// O(dt^5) per step; the conservation tests measure that drift).
pub fn rk4_step(p: &BodyParams, s: &BodyState, u: &StepInput, dt_s: f64) -> BodyState {
    let mut s0 = *s;
    if p.motor_tau_s.is_none() {
        s0.thrust_n = u.thrust_cmd_n;
        s0.torque_frd_nm = u.torque_cmd_frd_nm;
    }
    let k1 = deriv(p, &s0, u);
    let k2 = deriv(p, &s0.add(&k1, dt_s / 2.0), u);
    let k3 = deriv(p, &s0.add(&k2, dt_s / 2.0), u);
    let k4 = deriv(p, &s0.add(&k3, dt_s), u);
    let sum = Deriv {
        dpos: k1.dpos + (k2.dpos + k3.dpos) * 2.0 + k4.dpos,
        dvel: k1.dvel + (k2.dvel + k3.dvel) * 2.0 + k4.dvel,
        dq: k1.dq + (k2.dq + k3.dq) * 2.0 + k4.dq,
        domega: k1.domega + (k2.domega + k3.domega) * 2.0 + k4.domega,
        dthrust: k1.dthrust + (k2.dthrust + k3.dthrust) * 2.0 + k4.dthrust,
        dtorque: k1.dtorque + (k2.dtorque + k3.dtorque) * 2.0 + k4.dtorque,
    };
    s0.add(&sum, dt_s / 6.0)
}

/// Unnormalised RK4 result and its quaternion norm, for the drift test.
pub fn rk4_quat_norm_after_step(p: &BodyParams, s: &BodyState, u: &StepInput, dt_s: f64) -> f64 {
    rk4_step(p, s, u, dt_s).q_ned_frd.norm()
}

/// Renormalise the attitude quaternion in place.
pub fn normalise(s: &mut BodyState) {
    s.q_ned_frd = *UnitQuaternion::new_normalize(s.q_ned_frd).quaternion();
}

/// The heading-only attitude of `q` (what the ground leaves of it).
pub fn level_with_yaw(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let (_, _, yaw) = q.euler_angles();
    UnitQuaternion::from_euler_angles(0.0, 0.0, yaw)
}
