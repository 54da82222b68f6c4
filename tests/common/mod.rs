//! Shared by the daemon tests that drive a Python client.

use std::process::Command;

/// Fails with the install command when python3 or pymavlink is missing
/// (these tests must not pass by skipping).
pub fn python_with_pymavlink() {
    let out = Command::new("python3")
        .args(["-c", "import pymavlink"])
        .output();
    match out {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "pymavlink is missing: run `pip install pymavlink==2.4.50` ({})",
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => panic!("python3 is missing ({e}); install it, then `pip install pymavlink`"),
    }
}
