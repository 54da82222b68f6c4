//! Shared by the SITL tests that drive a Python client or a real stack:
//! irl-testkit's `prereq` (included by path: irl-testkit depends on irl-pilot, which depends on irl-sitl) (found, or skipped loudly; required in CI).
#![allow(dead_code, unused_imports)] // each test file uses a part

#[path = "../../../testkit/src/prereq.rs"]
pub mod prereq;

pub use prereq::{peer, python};
