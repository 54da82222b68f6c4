//! Shared by the SITL tests that drive a Python client or a real stack:
//! the workspace's `tests/prereq` (found, or skipped loudly; required in CI).
#![allow(dead_code, unused_imports)] // each test file uses a part

#[path = "../../../tests/prereq/mod.rs"]
pub mod prereq;

pub use prereq::{peer, python};
