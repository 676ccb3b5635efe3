//! Running the `livehps` binary from end-to-end tests and reading its eval reports (shared by
//! the perception scene tests).
#![allow(dead_code)]

use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The `livehps` binary: this build's, or `LIVEHPS_BIN` (a target directory shared between
/// checkouts may hold another checkout's build under the same name).
pub fn bin() -> PathBuf {
    std::env::var_os("LIVEHPS_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_livehps")))
}

/// Runs `livehps ARGS` in the repository root; panics with its stderr if it fails; stdout.
pub fn livehps(args: &[&str]) -> Vec<u8> {
    let out = Command::new(bin())
        .current_dir(root())
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "livehps {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// A number of an eval report's `tracking` object.
pub fn f(t: &Value, key: &str) -> f64 {
    t[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {t}"))
}

/// People tracked in at least one scan.
pub fn found(t: &Value) -> usize {
    t["per_person"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["tracked_frames"].as_u64().unwrap_or(0) > 0)
        .count()
}
