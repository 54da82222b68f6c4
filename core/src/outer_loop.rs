//! From the virtual control u_c to thrust and attitude, in the paper's z-up
//! frame (ENU inertial, FLU body, thrust along body +z):
//!
//! - error state xi = [p - p_d; v - p_d'] (10)
//! - u_c saturated at ||u_c|| <= kappa
//! - thrust (12): u_f = ||m g e3 + m p_d'' + u_c||
//! - desired thrust axis (13): nu = Omega_d e3 = (m g e3 + m p_d'' + u_c) / u_f
//! - desired angles (41): phi_d = atan2(-nu_y, nu_z), theta_d = asin(nu_x), psi_d free
//! - the high-gain observer (42)-(45) for the Euler rates, converted to body
//!   rates for feed-forward.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::frames;
use crate::observer::{body_rates_from_euler_xyz, HighGainObserver};
use crate::reference::RefSample;

/// xi = [p~; v~] from position and velocity (ENU) and the reference.
pub fn error_state(
    pos_enu_m: &Vector3<f64>,
    vel_enu_mps: &Vector3<f64>,
    r: &RefSample,
) -> [f64; 6] {
    let p = pos_enu_m - r.pos_enu_m;
    let v = vel_enu_mps - r.vel_enu_mps;
    [p.x, p.y, p.z, v.x, v.y, v.z]
}

/// Clamp the norm of u_c to kappa (the constraint ||u_c|| <= kappa under (13)).
pub fn saturate(u: &Vector3<f64>, kappa: f64) -> Vector3<f64> {
    let n = u.norm();
    if n > kappa {
        u * (kappa / n)
    } else {
        *u
    }
}

/// Smallest upward component of the thrust vector, as a fraction of m g.
///
/// `cost.kappa_n < m g` is checked for the configured mass only; the mass
/// estimate (or a descending reference's p_d'') can bring m (g + p_d''_z)
/// below kappa in flight, and then a downward u_c would make f_z <= 0: a
/// thrust axis pointing down, i.e. an inverted attitude target (phi ~ 180
/// deg). A quadrotor's thrust cannot point down, so (12)-(13) keep at least
/// this much of m g upward and the applied control differs from u_c there
/// (the learner measures the applied control, it does not assume u_c).
pub const MIN_UPWARD_THRUST_FRACTION: f64 = 0.2;

/// Thrust (12) and desired thrust axis (13). Returns (u_f in N, nu unit vector).
/// The vertical component of the thrust vector is kept at or above
/// [`MIN_UPWARD_THRUST_FRACTION`] m g, so nu_z > 0 (upright) for any u_c.
pub fn thrust_and_axis(
    u_c: &Vector3<f64>,
    acc_d: &Vector3<f64>,
    mass_kg: f64,
    g: f64,
) -> (f64, Vector3<f64>) {
    let mut f = mass_kg * (Vector3::new(0.0, 0.0, g) + acc_d) + u_c;
    f.z = f.z.max(MIN_UPWARD_THRUST_FRACTION * mass_kg * g);
    let uf = f.norm();
    (uf, f / uf)
}

/// Desired roll and pitch (41) of the paper's x-y-z Euler angles from the
/// thrust axis nu (unit, nu_z > 0).
pub fn tilt_from_axis(nu: &Vector3<f64>) -> (f64, f64) {
    ((-nu.y).atan2(nu.z), nu.x.clamp(-1.0, 1.0).asin())
}

/// The paper's psi of an attitude FLU -> ENU in x-y-z Euler angles
/// (Omega = Rx Ry Rz: `Omega[0][1] = -cos th sin psi`, `Omega[0][0] = cos th cos psi`).
pub fn psi_xyz(q_enu_flu: &UnitQuaternion<f64>) -> f64 {
    let m = q_enu_flu.to_rotation_matrix();
    (-m[(0, 1)]).atan2(m[(0, 0)])
}

/// The applied virtual control reconstructed from the thrust and the measured
/// thrust axis: u = u_f Omega(q) e3 - m g e3 - m p_d''.
pub fn applied_control(
    thrust_n: f64,
    body_z_enu: &Vector3<f64>,
    acc_d: &Vector3<f64>,
    mass_kg: f64,
    g: f64,
) -> Vector3<f64> {
    body_z_enu * thrust_n - mass_kg * (Vector3::new(0.0, 0.0, g) + acc_d)
}

/// One outer-loop output in the paper's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OuterOutput {
    /// u_f of (12), N.
    pub thrust_n: f64,
    /// Desired Euler angles gamma_d = (phi_d, theta_d, psi_d), rad.
    pub gamma_d_rad: Vector3<f64>,
    /// The attitude sent: FLU -> ENU.
    pub q_enu_flu: UnitQuaternion<f64>,
    /// Body-rate feed-forward, FLU, rad/s.
    pub body_rates_flu_radps: Vector3<f64>,
}

/// The stateful part of the outer loop: the observer.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OuterLoop {
    observer: HighGainObserver,
    feed_forward: bool,
}

impl OuterLoop {
    /// A new outer loop with observer time scale `delta_s` and `lambda1`.
    pub fn new(delta_s: f64, lambda1: f64, feed_forward: bool) -> Self {
        Self {
            observer: HighGainObserver::new(delta_s, lambda1),
            feed_forward,
        }
    }

    /// Compute thrust, attitude and rate feed-forward for u_c (already
    /// saturated), advancing the observer by `dt_s`.
    pub fn compute(
        &mut self,
        u_c: &Vector3<f64>,
        acc_d: &Vector3<f64>,
        psi_d: f64,
        mass_kg: f64,
        g: f64,
        dt_s: f64,
    ) -> OuterOutput {
        let (uf, nu) = thrust_and_axis(u_c, acc_d, mass_kg, g);
        let (phi, theta) = tilt_from_axis(&nu);
        let gamma = Vector3::new(phi, theta, psi_d);
        self.observer.step(&gamma, dt_s);
        let rates = if self.feed_forward {
            body_rates_from_euler_xyz(
                &self.observer.angles_rad(),
                &self.observer.euler_rates_radps(),
            )
        } else {
            Vector3::zeros()
        };
        OuterOutput {
            thrust_n: uf,
            gamma_d_rad: gamma,
            q_enu_flu: frames::q_from_euler_xyz(phi, theta, psi_d),
            body_rates_flu_radps: rates,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::body_z_in_world;

    #[test]
    fn hover_thrust_is_mg_and_level() {
        let (uf, nu) = thrust_and_axis(&Vector3::zeros(), &Vector3::zeros(), 1.121, 9.8);
        assert!((uf - 10.9858).abs() < 1e-9);
        assert_eq!(nu, Vector3::z());
        assert_eq!(tilt_from_axis(&nu), (0.0, 0.0));
    }

    #[test]
    fn thrust_and_tilt_hand_values() {
        // u_c = (3, 0, 0) at m g = 10: u_f = sqrt(9 + 100), theta = asin(3/sqrt(109)).
        let (uf, nu) = thrust_and_axis(&Vector3::new(3.0, 0.0, 0.0), &Vector3::zeros(), 1.0, 10.0);
        assert!((uf - 109f64.sqrt()).abs() < 1e-12);
        let (phi, theta) = tilt_from_axis(&nu);
        assert!(phi.abs() < 1e-15);
        assert!((theta - (3.0 / 109f64.sqrt()).asin()).abs() < 1e-12);
        assert!(theta > 0.0, "push east = pitch toward +x");
        // u_c = (0, 4, 0): tilt toward +y means phi < 0 (Rx(phi) e3 = [0, -sin phi, cos phi]).
        let (_, nu) = thrust_and_axis(&Vector3::new(0.0, 4.0, 0.0), &Vector3::zeros(), 1.0, 10.0);
        let (phi, theta) = tilt_from_axis(&nu);
        assert!((phi + (4.0f64).atan2(10.0)).abs() < 1e-12 && theta.abs() < 1e-15);
        // Feed-forward acceleration adds m p_d''.
        let (uf, _) = thrust_and_axis(&Vector3::zeros(), &Vector3::new(0.0, 0.0, 2.0), 1.5, 9.8);
        assert!((uf - 1.5 * 11.8).abs() < 1e-12);
    }

    #[test]
    fn attitude_realises_the_desired_axis_for_any_yaw() {
        let mut ol = OuterLoop::new(0.05, 2.0, true);
        for &psi in &[0.0, 1.0, -2.5] {
            let u = Vector3::new(2.0, -1.5, 0.7);
            let acc = Vector3::new(0.1, 0.2, -0.3);
            let out = ol.compute(&u, &acc, psi, 1.121, 9.8, 0.02);
            let (uf, nu) = thrust_and_axis(&u, &acc, 1.121, 9.8);
            assert!((body_z_in_world(&out.q_enu_flu) - nu).norm() < 1e-12);
            assert!((psi_xyz(&out.q_enu_flu) - psi).abs() < 1e-12);
            // And the applied control reconstructed from that attitude is u_c.
            let back = applied_control(uf, &body_z_in_world(&out.q_enu_flu), &acc, 1.121, 9.8);
            assert!((back - u).norm() < 1e-12);
        }
    }

    /// The mass estimate at 0.7 x nominal puts m g below
    /// kappa = 10 N; a full downward u_c must still give an upright thrust
    /// axis and a positive thrust, not an inverted attitude target.
    #[test]
    fn light_mass_estimate_keeps_the_attitude_upright() {
        let m = 0.7 * 1.121;
        let g = 9.8;
        let u = saturate(&Vector3::new(0.0, 0.0, -30.0), 10.0);
        assert!(m * g < 10.0, "the case under test: m g < kappa");
        let mut ol = OuterLoop::new(0.05, 2.0, true);
        for u in [
            u,
            Vector3::new(3.0, -4.0, -8.0),
            Vector3::new(0.0, 0.0, -10.0),
        ] {
            for acc in [Vector3::zeros(), Vector3::new(0.0, 0.0, -2.0)] {
                let (uf, nu) = thrust_and_axis(&u, &acc, m, g);
                assert!(uf > 0.0 && nu.z > 0.0, "u {u:?}: uf {uf}, nu {nu:?}");
                assert!(nu.z * uf >= MIN_UPWARD_THRUST_FRACTION * m * g - 1e-12);
                let out = ol.compute(&u, &acc, 0.3, m, g, 0.01);
                let b3 = body_z_in_world(&out.q_enu_flu);
                let tilt_deg = b3.z.clamp(-1.0, 1.0).acos().to_degrees();
                assert!(tilt_deg < 90.0, "tilt {tilt_deg} deg for u {u:?}");
                assert!(out.gamma_d_rad.x.abs() < std::f64::consts::FRAC_PI_2);
                assert!(out.thrust_n > 0.0);
            }
        }
        // Above the floor nothing changes: (12) exactly.
        let (uf, nu) = thrust_and_axis(&Vector3::new(0.0, 0.0, -5.0), &Vector3::zeros(), 1.121, g);
        assert!((uf - (1.121 * g - 5.0)).abs() < 1e-12 && nu == Vector3::z());
    }

    #[test]
    fn saturation_clamps_the_norm() {
        let u = saturate(&Vector3::new(30.0, 40.0, 0.0), 10.0);
        assert!((u.norm() - 10.0).abs() < 1e-12 && (u.x / u.y - 0.75).abs() < 1e-12);
        assert_eq!(
            saturate(&Vector3::new(1.0, 2.0, 3.0), 10.0),
            Vector3::new(1.0, 2.0, 3.0)
        );
    }
}
