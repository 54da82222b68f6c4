//! irl-sitl: a simulated PX4 quadrotor that speaks MAVLink.
//!
//! # Layout
//! - [`scenario`]: YAML scenario files (vehicle, motors, air, noise, events), validated.
//! - [`plant`]: the rigid body (1)-(4) with quaternion kinematics (8) in NED/FRD, RK4.
//! - [`attitude`]: the paper's attitude controller (46)-(51), the vehicle's inner loop.
//! - [`sim`]: [`Sim`], the steppable vehicle (plant + motors + inner loop + wind +
//!   noise + ground + events), no I/O and no clock.
//!
//! Data flow: a command ([`AttitudeTarget`]) is held (zero-order hold) while
//! [`Sim::step`] advances the physics by one fixed step; [`Sim::measure`] and
//! [`Sim::truth`] sample the state as a [`Measurement`].
//!
//! This crate is an independent implementation of "a PX4 vehicle": it shares
//! no frame or dynamics code with the daemon.

pub mod attitude;
pub mod plant;
pub mod scenario;
pub mod sim;

pub use scenario::{Scenario, ScenarioError};
pub use sim::{AttitudeTarget, LinkFaultChange, Measurement, Sim};
