//! The daemon beside the real flight stacks of `../shared/peers`, in one
//! test binary so that `cargo test` flies them side by side (the harness's
//! threads) instead of one binary after the other: PX4 SIH (instance 2),
//! ArduCopter (instance 2) and the signing checks against ArduCopter
//! (instance 4), each on ports of its own instance. The flights are the
//! files `real_px4.rs`, `real_ardupilot.rs` and `real_ardupilot_signing.rs`,
//! which stay test targets of their own for running one alone
//! (`cargo test --release --test real_ardupilot`; `test = false` in
//! Cargo.toml keeps them out of the default run, which has them here).
//! Without the peers each skips, saying so (`IRL_REQUIRE_PEERS=1`: fails).

#[path = "real_px4.rs"]
mod real_px4;

#[path = "real_ardupilot.rs"]
mod real_ardupilot;

#[path = "real_ardupilot_signing.rs"]
mod real_ardupilot_signing;
