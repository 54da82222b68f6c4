//! irl-pilot: an outer-loop position controller for multirotors that learns
//! its own optimal policy online by integral reinforcement learning, and the
//! async MAVLink shell that flies it beside PX4 or ArduPilot.
//!
//! # Layout
//!
//! The crate is a pure, clock-free core wrapped by a thin async shell. The
//! core takes decoded vehicle state (time is in the state) and returns an
//! attitude + thrust setpoint; the shell owns sockets, clocks and files.
//! The module list and the data flow are documented in `docs/interfaces.md`
//! and kept current below as modules land.

pub mod change_detect;
pub mod mass;

pub mod config;
pub mod controller;
pub mod disturbance;
pub mod frames;
pub mod irl;
pub mod lqr;
pub mod observer;
pub mod outer_loop;
pub mod reference;
pub mod state;
pub mod supervisor;

// The daemon shell (MAVLink, tasks, records).
pub mod bench;
pub mod daemon;
pub mod demo;
pub mod failsafe;
pub mod link;
pub mod plots;
pub mod record;
pub mod compare;
pub mod px4_cascade;
