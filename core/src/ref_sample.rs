//! One instant of a reference: p_d and its first two derivatives (ENU),
//! what every reference (configured, shaped) gives the controller. A module
//! of its own so that the reference and its shaper both use it.

use nalgebra::Vector3;

/// Reference position, velocity and acceleration at one instant (ENU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefSample {
    /// p_d, m.
    pub pos_enu_m: Vector3<f64>,
    /// p_d', m/s.
    pub vel_enu_mps: Vector3<f64>,
    /// p_d'', m/s^2.
    pub acc_enu_mps2: Vector3<f64>,
}
