//! What the README's test command installs for the end-to-end tests: the small exported
//! network (training/tools/inference_reference.py) and a Python with given modules. Each is
//! skipped with a note when missing, and a failure when `LIVEHPS_REQUIRE_REFERENCE` is set
//! (the test command sets it), so CI never passes by skipping.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn missing<T>(what: String) -> Option<T> {
    if std::env::var_os("LIVEHPS_REQUIRE_REFERENCE").is_some() {
        panic!("{what}");
    }
    eprintln!("skipping: {what}");
    None
}

/// target/inference-ref/model.onnx: small, so fast in debug builds.
pub fn model() -> Option<PathBuf> {
    let m = root().join("target/inference-ref/model.onnx");
    if m.exists() {
        Some(m)
    } else {
        missing(format!(
            "{}: missing (training/tools/inference_reference.py makes it)",
            m.display()
        ))
    }
}

/// `LIVEHPS_PYTHON` (default .venv/bin/python) if it imports `module`.
pub fn python_with(module: &str) -> Option<PathBuf> {
    let p = std::env::var_os("LIVEHPS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"));
    let ok = p.exists()
        && Command::new(&p)
            .args(["-c", &format!("import {module}")])
            .status()
            .map(|s| s.success())
            .unwrap_or(false);
    if ok {
        Some(p)
    } else {
        missing(format!(
            "{}: no Python with {module} (the README's test command installs it)",
            p.display()
        ))
    }
}
