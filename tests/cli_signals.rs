//! Ctrl-C and SIGTERM end the consumer commands cleanly: `livehps echo` (which waits forever
//! by default) and `livehps status` (which waits up to --timeout) exit 0 within 1 s, print no
//! error, and remove their iceoryx2 node (iceoryx2's default root, /tmp/iceoryx2/nodes/<id>,
//! whose iox2_node.details names the process). Killed by the default signal action they
//! exited 130 and left the node's files behind.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Node directories whose details name process `pid`.
fn node_dirs_of(pid: u32) -> Vec<PathBuf> {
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

fn start(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_livehps"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn livehps")
}

/// Starts the command, waits until its node exists, sends `sig`, and checks the exit.
fn stops_cleanly(args: &[&str], sig: libc::c_int) {
    let mut child = start(args);
    let pid = child.id();
    let deadline = Instant::now() + Duration::from_secs(20);
    while node_dirs_of(pid).is_empty() {
        if let Ok(Some(st)) = child.try_wait() {
            panic!("{args:?} exited before its node appeared: {st}");
        }
        assert!(
            Instant::now() < deadline,
            "{args:?}: no iceoryx2 node in 20 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300)); // inside its wait loop
    let t = Instant::now();
    // SAFETY: plain kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(pid as libc::pid_t, sig) }, 0);
    let out = loop {
        if child.try_wait().expect("wait").is_some() {
            break child.wait_with_output().expect("output");
        }
        if t.elapsed() > Duration::from_secs(5) {
            let _ = child.kill();
            panic!("{args:?} still running 5 s after signal {sig}");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let took = t.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{args:?} after signal {sig}: {} ({err})",
        out.status
    );
    assert!(took < Duration::from_secs(1), "{args:?}: {took:?} to stop");
    assert!(!err.contains("rror"), "{args:?}: {err}");
    assert!(
        node_dirs_of(pid).is_empty(),
        "{args:?}: node files left behind"
    );
}

#[test]
fn echo_stops_on_sigint_and_sigterm() {
    let sensor = format!("sigtest-echo-{}", std::process::id());
    for sig in [libc::SIGINT, libc::SIGTERM] {
        stops_cleanly(&["echo", "--sensor", &sensor], sig);
    }
}

#[test]
fn status_stops_on_sigint_and_sigterm() {
    let sensor = format!("sigtest-status-{}", std::process::id());
    for sig in [libc::SIGINT, libc::SIGTERM] {
        stops_cleanly(&["status", "--sensor", &sensor, "--timeout", "30"], sig);
    }
}
