//! irl-sitl: a simulated PX4 quadrotor that speaks MAVLink.
//!
//! # Layout
//! - [`scenario`]: YAML scenario files (vehicle, motors, air, noise, events), validated.
//! - [`dryden`]: Dryden turbulence (MIL-F-8785C low altitude), exactly discretised.
//! - [`plant`]: the rigid body (1)-(4) with quaternion kinematics (8) in NED/FRD, RK4.
//! - [`attitude`]: the paper's attitude controller (46)-(51), the vehicle's inner loop.
//! - [`sim`]: [`Sim`], the steppable vehicle (plant + motors + inner loop + wind +
//!   noise + ground + events), no I/O and no clock.
//! - [`position`]: the SITL's own position controller (hold, take-off, land, failsafe).
//! - [`vehicle`]: PX4 behaviour: arming, modes, offboard entry and loss failsafe, auto-disarm.
//! - [`params`]: the PX4 parameters a companion can read and set.
//! - [`endpoint`]: the onboard-link protocol, sans-IO: messages in, streams and replies out.
//! - [`link`]: link URLs, MAVLink 2 framing with bad-frame counting, fault injection.
//! - [`server`]: sockets, the clock (speed factor or lockstep), [`server::spawn`].
//!
//! Data flow: a command ([`AttitudeTarget`]) is held (zero-order hold) while
//! [`Sim::step`] advances the physics by one fixed step; [`Sim::measure`] and
//! [`Sim::truth`] sample the state as a [`Measurement`].
//!
//! This crate is an independent implementation of "a PX4 vehicle": it shares
//! no frame or dynamics code with the daemon.

pub mod attitude;
pub mod dryden;
pub mod endpoint;
pub mod link;
pub mod params;
pub mod plant;
pub mod position;
pub mod scenario;
pub mod server;
pub mod sim;
pub mod vehicle;

pub use scenario::{Scenario, ScenarioError};
pub use sim::{AttitudeTarget, LinkFaultChange, Measurement, Sim};
