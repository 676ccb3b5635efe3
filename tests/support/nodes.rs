//! iceoryx2's node directories (its default root, /tmp/iceoryx2/nodes/<id>, whose
//! iox2_node.details names the process), for tests of what participants leave behind.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

/// Starts `livehps ARGS` in the repository root with its output piped.
pub fn start(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_livehps"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn livehps")
}

/// Node directories whose details name process `pid`.
pub fn node_dirs_of(pid: u32) -> Vec<PathBuf> {
    let Ok(dir) = std::fs::read_dir("/tmp/iceoryx2/nodes") else {
        return Vec::new();
    };
    let want = format!("process = {pid}\n");
    dir.flatten()
        .map(|e| e.path())
        .filter(|p| {
            std::fs::read(p.join("iox2_node.details"))
                .map(|b| String::from_utf8_lossy(&b).contains(&want))
                .unwrap_or(false)
        })
        .collect()
}
