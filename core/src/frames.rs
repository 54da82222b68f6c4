//! Frame conversions between the paper's z-up frames (inertial ENU, body FLU,
//! thrust along body +z) and MAVLink's (inertial NED, body FRD), and the
//! quaternion helpers the outer loop needs. Every conversion in the daemon
//! lives here, so one sign convention is tested in one place.
//!
//! `T = [[0,1,0],[1,0,0],[0,0,-1]]` maps ENU <-> NED (its own inverse, a proper
//! rotation: 180 deg about (1,1,0)/sqrt2); F = diag(1,-1,-1) maps FLU <-> FRD
//! (180 deg about x). R_ned<-frd = T R_enu<-flu F.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// ENU vector -> NED vector: (n, e, d) = (y, x, -z).
#[inline]
pub fn ned_from_enu(v_enu: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_enu.y, v_enu.x, -v_enu.z)
}

/// NED vector -> ENU vector: (e, n, u) = (y, x, -z).
#[inline]
pub fn enu_from_ned(v_ned: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_ned.y, v_ned.x, -v_ned.z)
}

/// FLU body vector -> FRD body vector: (x, -y, -z).
#[inline]
pub fn frd_from_flu(v_flu: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_flu.x, -v_flu.y, -v_flu.z)
}

/// FRD body vector -> FLU body vector: (x, -y, -z).
#[inline]
pub fn flu_from_frd(v_frd: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v_frd.x, -v_frd.y, -v_frd.z)
}

/// The map shared by both attitude conversions: (w, x, y, z) ->
/// (1/sqrt2)(w+z, x+y, x-y, w-z). It equals q_T (x) q (x) q_F with q_T the
/// ENU<->NED rotation and q_F the FLU<->FRD rotation, and is an involution.
#[inline]
fn swap_attitude(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let c = q.coords; // nalgebra stores (i, j, k, w)
    let (x, y, z, w) = (c[0], c[1], c[2], c[3]);
    let s = std::f64::consts::FRAC_1_SQRT_2;
    UnitQuaternion::new_unchecked(Quaternion::new(
        s * (w + z),
        s * (x + y),
        s * (x - y),
        s * (w - z),
    ))
}

/// Attitude FLU body -> ENU  to  attitude FRD body -> NED.
#[inline]
pub fn q_ned_frd_from_enu_flu(q_enu_flu: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    swap_attitude(q_enu_flu)
}

/// Attitude FRD body -> NED  to  attitude FLU body -> ENU.
#[inline]
pub fn q_enu_flu_from_ned_frd(q_ned_frd: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    swap_attitude(q_ned_frd)
}

/// Quaternion of the paper's rotation (6), Omega = Rx(phi) Ry(theta) Rz(psi)
/// ("x-y-z" convention), angles in radians. Maps body FLU -> ENU.
#[inline]
pub fn q_from_euler_xyz(phi_rad: f64, theta_rad: f64, psi_rad: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), phi_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), theta_rad)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi_rad)
}

/// Body z axis expressed in the inertial frame, Omega(q) e3 (the thrust
/// direction in the paper's frame when q is FLU -> ENU).
#[inline]
pub fn body_z_in_world(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    // Third column of the rotation matrix (7), without forming the matrix.
    let c = q.coords;
    let (x, y, z, w) = (c[0], c[1], c[2], c[3]);
    Vector3::new(
        2.0 * (x * z + w * y),
        2.0 * (y * z - w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Rotation3};

    fn t_enu_ned() -> Matrix3<f64> {
        Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
    }
    fn f_flu_frd() -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
    }

    #[test]
    fn vectors_map_with_hand_values() {
        // 1 m east, 2 m north, 3 m up  ->  n = 2, e = 1, d = -3.
        let v = ned_from_enu(&Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(v, Vector3::new(2.0, 1.0, -3.0));
        assert_eq!(enu_from_ned(&v), Vector3::new(1.0, 2.0, 3.0));
        // Roll rate same sign, pitch and yaw rate flip.
        let w = frd_from_flu(&Vector3::new(0.1, 0.2, 0.3));
        assert_eq!(w, Vector3::new(0.1, -0.2, -0.3));
        assert_eq!(flu_from_frd(&w), Vector3::new(0.1, 0.2, 0.3));
    }

    #[test]
    fn attitude_conversion_matches_matrix_formula() {
        let t = t_enu_ned();
        let f = f_flu_frd();
        for &(r, p, y) in &[
            (0.0, 0.0, 0.0),
            (0.3, -0.2, 1.1),
            (-1.0, 0.4, -2.5),
            (2.0, 1.2, 3.0),
        ] {
            let q_enu_flu = UnitQuaternion::from_euler_angles(r, p, y);
            let q_ned_frd = q_ned_frd_from_enu_flu(&q_enu_flu);
            let expected = t * q_enu_flu.to_rotation_matrix().matrix() * f;
            let got = q_ned_frd.to_rotation_matrix();
            assert!(
                (got.matrix() - expected).norm() < 1e-12,
                "mismatch for {r} {p} {y}"
            );
            assert!((q_ned_frd.norm() - 1.0).abs() < 1e-12);
            let back = q_enu_flu_from_ned_frd(&q_ned_frd);
            assert!(back.angle_to(&q_enu_flu) < 1e-12);
        }
    }

    #[test]
    fn identity_enu_flu_is_nose_east_in_ned() {
        // FLU x = east; in NED that is yaw +90 deg (psi_ned = pi/2 - psi_enu).
        let q = q_ned_frd_from_enu_flu(&UnitQuaternion::identity());
        let (roll, pitch, yaw) = q.euler_angles();
        assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12);
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Body forward (FRD x) points east in NED.
        let fwd = q * Vector3::x();
        assert!((fwd - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        // Thrust (body -z FRD) points up (-d).
        let up = q * Vector3::new(0.0, 0.0, -1.0);
        assert!((up - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn tilt_direction_survives_conversion() {
        // Pitch the FLU body nose-down about +y (theta > 0 in Ry tilts +z
        // toward +x): thrust tilts east. In NED the thrust must tilt east (+e).
        let q_enu_flu = q_from_euler_xyz(0.0, 0.2, 0.0);
        let thrust_enu = body_z_in_world(&q_enu_flu);
        assert!(thrust_enu.x > 0.19);
        let q_ned = q_ned_frd_from_enu_flu(&q_enu_flu);
        let thrust_ned = q_ned * Vector3::new(0.0, 0.0, -1.0);
        assert!((thrust_ned - ned_from_enu(&thrust_enu)).norm() < 1e-12);
        assert!(thrust_ned.y > 0.19, "thrust must tilt east in NED");
    }

    #[test]
    fn euler_xyz_is_rx_ry_rz_and_body_z_is_third_column() {
        let (phi, theta, psi) = (0.3, -0.4, 0.9);
        let q = q_from_euler_xyz(phi, theta, psi);
        let r = Rotation3::from_axis_angle(&Vector3::x_axis(), phi)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), theta)
            * Rotation3::from_axis_angle(&Vector3::z_axis(), psi);
        assert!((q.to_rotation_matrix().matrix() - r.matrix()).norm() < 1e-12);
        // (6), third column: [sin th, -cos th sin phi, cos phi cos th].
        let b3 = body_z_in_world(&q);
        let hand = Vector3::new(
            theta.sin(),
            -theta.cos() * phi.sin(),
            phi.cos() * theta.cos(),
        );
        assert!((b3 - hand).norm() < 1e-12);
    }
}
