//! iceoryx2's node directories (its default root, /tmp/iceoryx2/nodes/<id>, whose
//! iox2_node.details names the process), for tests of what participants leave behind.
#![allow(dead_code)]

use std::path::PathBuf;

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
