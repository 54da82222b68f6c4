//! irl-core: the learning outer loop of irl-pilot, pure and clock-free.
//!
//! Time is an argument (the vehicle's clock, in each state), nothing here
//! reads a clock or touches a socket or a file, and nothing depends on
//! tokio or MAVLink: the daemon (crate `irl-pilot`), the demo, `compare` and
//! the tests all drive this same code.
//!
//! # Layout
//! State in -> setpoint out (see `docs/learning.md`):
//! - [`state`]: `VehicleState` (NED/FRD in) and `AttitudeSetpoint` (NED/FRD out).
//! - [`config`]: the `controller:` section, typed and validated, and the
//!   `ConfigError` every section of the application's file reports with;
//!   [`limits`]: the upper bound of every configured quantity.
//! - [`frames`]: ENU/FLU <-> NED/FRD, quaternion helpers (the only place).
//! - [`geo`]: latitude, longitude and altitude <-> local NED (the autopilot's projection).
//! - [`mod@reference`]: p_d, p_d', p_d'' (figure-8 (52), hover, circle, waypoints).
//! - [`velocity_offset`]: the velocity estimate made consistent with the
//!   position estimate (PX4's EKF2 disagrees by up to 0.4 m/s).
//! - [`outer_loop`], [`observer`], [`disturbance`]: u_c -> thrust (12) and
//!   attitude (13)/(41), the high-gain observer (42)-(45), the external-force
//!   observer.
//! - [`irl`]: bases (54)-(57), cost (15), sample buffer, per-axis least-squares
//!   policy iteration, the gradient law (39), the offline smoother.
//! - [`lqr`]: the closed-form optimum (test oracle).
//! - [`supervisor`]: behaviour+probing -> gate -> learned -> fallback / re-learning.
//! - [`controller`]: composes the above into one control step.
//! - [`learner`]: the façade every caller flies: the controller, the
//!   payload monitor, the thrusts sent and the learning gate, with
//!   `control(&state) -> setpoint` and `after() -> events`.
//! - [`thrust`]: the one thrust-response model (delay, first-order lag).
//! - [`mass`], [`change_detect`], [`payload`]: online mass estimate, change
//!   detection and re-learning after a payload change (Remark 4).
//! - [`px4_cascade`]: PX4's default position cascade, the `compare` baseline.
//!
//! Data flow: VehicleState -> frames -> error state vs reference -> supervisor
//! policy -> outer loop -> frames -> AttitudeSetpoint; samples -> buffer ->
//! SolveRequest (off the control path) -> SolveResult -> supervisor.

pub mod change_detect;
pub mod config;
pub mod controller;
pub mod disturbance;
pub mod frames;
pub mod geo;
pub mod irl;
pub mod learner;
pub mod limits;
pub mod lqr;
pub mod mass;
pub mod observer;
pub mod outer_loop;
pub mod payload;
pub mod px4_cascade;
pub mod ref_sample;
pub mod reference;
pub mod shaper;
pub mod state;
pub mod supervisor;
pub mod thrust;
pub mod velocity_offset;
