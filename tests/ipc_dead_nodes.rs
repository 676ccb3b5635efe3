//! A participant killed with SIGKILL leaves its iceoryx2 node behind; the next publisher to
//! start (the daemon's and `replay`'s are the same code, `ipc::HumanPublisher`) removes it
//! and logs it, and a subscriber that attaches afterwards works. Its own test binary: any
//! publisher removes dead nodes, so a replay running in a parallel test would take the work
//! (and the log line) away from this one.

use std::path::Path;
use std::time::{Duration, Instant};

#[path = "support/nodes.rs"]
mod nodes;
use nodes::{node_dirs_of, start};

#[test]
fn killed_participants_are_cleaned_up_when_a_publisher_starts() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/inference-ref/model.onnx");
    if !model.exists() {
        assert!(
            std::env::var_os("LIVEHPS_REQUIRE_REFERENCE").is_none(),
            "{}: missing (training/tools/inference_reference.py makes it)",
            model.display()
        );
        eprintln!("skipping: no model at {}", model.display());
        return;
    }
    let sensor = format!("sigtest-dead-{}", std::process::id());
    let mut doomed = start(&["echo", "--sensor", &sensor]);
    let pid = doomed.id();
    let deadline = Instant::now() + Duration::from_secs(20);
    while node_dirs_of(pid).is_empty() {
        assert!(Instant::now() < deadline, "echo: no node in 20 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    // The details file appears first while iceoryx2 creates the node; the node is listed
    // (and so can be found dead) once its monitor exists: kill it inside its wait loop.
    std::thread::sleep(Duration::from_millis(1000));
    doomed.kill().expect("SIGKILL");
    let _ = doomed.wait();
    assert!(
        !node_dirs_of(pid).is_empty(),
        "a SIGKILLed participant leaves its node (what this test is about)"
    );
    let replay = |speed: &str| {
        let args = [
            "replay",
            "--speed",
            speed,
            "--sensor",
            &sensor,
            "--model",
            model.to_str().unwrap(),
        ];
        let out = start(&args).wait_with_output().expect("replay");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "replay: {err}");
        err
    };
    let err = replay("max");
    assert!(
        err.contains("removed the shared-memory resources of a dead iceoryx2 node (livehps"),
        "{err}"
    );
    assert!(node_dirs_of(pid).is_empty(), "the dead node is gone");
    // A subscriber attaching now works: it receives the next replay's frames.
    let sub = start(&["echo", "--sensor", &sensor, "--json", "--idle-timeout", "3"]);
    let sub_pid = sub.id();
    let deadline = Instant::now() + Duration::from_secs(20);
    while node_dirs_of(sub_pid).is_empty() {
        assert!(Instant::now() < deadline, "echo: no node in 20 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    // Its output is read as it comes: a full pipe would stall it, and a stalled subscriber
    // loses frames by design.
    let sub = std::thread::spawn(move || sub.wait_with_output().expect("echo"));
    // Its subscriber port comes after the node (as in tests/e2e_subscribers.rs).
    std::thread::sleep(Duration::from_millis(2500));
    let err = replay("2");
    assert!(
        !err.contains("dead iceoryx2 node"),
        "nothing left to clean: {err}"
    );
    let out = sub.join().expect("echo");
    assert!(out.status.success());
    let frames = String::from_utf8_lossy(&out.stdout).lines().count();
    assert!(
        frames >= 40,
        "the late subscriber got {frames} of the demo's 42 frames"
    );
}
