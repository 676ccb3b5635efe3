//! `livehps run` on loopback against the sensor emulator (`livehps emulate`, replaying a
//! simulated capture with its HTTP API): start, first frames published, SIGHUP reload (a live
//! change applied, a bad file rejected while publishing goes on), SIGTERM (and, in its own test, SIGINT:
//! Ctrl-C) exit 0 in under 2 s with the shared memory released.
#![cfg(all(feature = "ipc", feature = "inference"))]

mod daemon_support;

use daemon_support::emu::Emulator;
use daemon_support::proc::Proc;
use daemon_support::*;
use livehps::ipc::HumanSubscriber;
use std::time::{Duration, Instant};

/// Frames (and stats samples) received within `timeout`.
fn receive(sub: &HumanSubscriber, timeout: Duration) -> (u64, Option<livehps::ipc::Stats>) {
    let (mut frames, mut stats) = (0, None);
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        sub.wait(
            Duration::from_millis(100),
            |_| frames += 1,
            |s| stats = Some(*s),
        )
        .expect("subscriber");
    }
    (frames, stats)
}

/// A looping sensor emulator with its HTTP API and a daemon configured from the example
/// config to read it.
struct Setup {
    emu: Emulator,
    d: Proc,
    /// The sensor name (service names).
    name: String,
    /// The config file, its folder, and the edits of the example config that made it.
    cfg: std::path::PathBuf,
    dir: std::path::PathBuf,
    edits: Vec<(&'static str, String)>,
}

fn emulator_and_daemon(tag: &str) -> Setup {
    let model = model();
    let (pcap, meta) = capture();
    let (lp, ip) = free_port_pair();
    let name = unique_name(tag);
    let dir = work_dir().join(&name);
    let emu = Emulator::start(&pcap, &meta, lp, ip, Some("127.0.0.1:0"), &["--loop"]);
    let http = emu
        .http
        .clone()
        .expect("the emulator printed its HTTP address");
    let q = |s: &str| format!("{s:?}");
    let mut edits = base_edits(lp, ip, &model, &name);
    edits.push(("sensor.host", q(&http)));
    edits.push(("sensor.metadata", q("http")));
    let cfg = config_from_example(&dir, "livehps.toml", &edits);
    let d = Proc::daemon(&cfg);
    Setup {
        emu,
        d,
        name,
        cfg,
        dir,
        edits,
    }
}

/// Sends `signal` and checks the clean stop: exit 0 within 2 s (debug builds on a loaded CI
/// box are slower than release), and, once `sub` (a subscriber attached during the stop) is
/// dropped, no service left in shared memory.
fn stops_cleanly_on(d: &mut Proc, signal: i32, sub: Option<HumanSubscriber>, name: &str) {
    d.signal(signal);
    let (status, took) = d.wait_exit(Duration::from_secs(10));
    let status = status.expect("daemon still running 10 s after the signal");
    eprintln!(
        "signal {signal} -> exit in {:.0} ms",
        took.as_secs_f64() * 1e3
    );
    assert!(
        status.success(),
        "exit status {status}:\n{}",
        d.lines().join("\n")
    );
    assert!(took < Duration::from_secs(2), "took {took:?}");
    drop(sub);
    for svc in ["humans", "points", "stats"] {
        let n = format!("livehps/{name}/{svc}");
        assert!(!service_exists(&n), "{n} still in shared memory after exit");
    }
}

#[test]
fn daemon_starts_publishes_reloads_and_stops_cleanly() {
    let Setup {
        mut emu,
        mut d,
        name,
        cfg,
        dir,
        mut edits,
    } = emulator_and_daemon("run");
    // Debug builds load the network in seconds; the first scan comes after that.
    d.wait_for("first scan processed", 1, Duration::from_secs(180));
    let sub = HumanSubscriber::new(&name).expect("subscribe");
    let (frames, stats) = receive(&sub, Duration::from_secs(3));
    assert!(
        frames >= 5,
        "only {frames} frames in 3 s at 10 Hz:\n{}",
        d.lines().join("\n")
    );
    let s = stats.expect("a stats sample within 3 s");
    assert!(
        s.lidar_packets > 0 && s.frames_published > 0 && s.scans_complete > 0,
        "{s:?}"
    );
    // The mount perception uses: a known source and a filled sensor_to_world.
    assert_eq!(s.layout_version, livehps::ipc::LAYOUT_VERSION);
    assert!(s.mount_source < 5, "{s:?}");
    assert_eq!(s.mount_sensor_to_world[15], 1.0, "{s:?}");
    // `livehps status` reads the same service.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_livehps"))
        .args(["status", "--sensor", &name])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success()
            && text.contains("frames published")
            && text.contains("p99 ms")
            && text.contains("mount        "),
        "{text}"
    );
    assert!(!text.contains("frames published 0"), "{text}");

    // SIGHUP with live changes: the log level and a perception threshold.
    edits.push(("log.level", format!("{:?}", "debug")));
    edits.push(("pipeline.perception.gate_m", "1.5".into()));
    config_from_example(&dir, "livehps.toml", &edits);
    d.signal(libc::SIGHUP);
    d.wait_for("applied log.level = \"debug\"", 1, Duration::from_secs(10));
    // A threshold goes into the running pipeline: its background and tracks are kept.
    d.wait_for(
        "pipeline.perception (in place: background and tracks kept)",
        1,
        Duration::from_secs(10),
    );
    let (frames, _) = receive(&sub, Duration::from_secs(2));
    assert!(
        frames >= 3,
        "publishing stopped after the reload: {frames} frames in 2 s"
    );

    // SIGHUP with a bad file: rejected, the running config kept, publishing goes on.
    std::fs::write(&cfg, "[input]\nlidar_prot = 7502\n").unwrap();
    d.signal(libc::SIGHUP);
    d.wait_for(
        "config rejected, keeping the running one",
        1,
        Duration::from_secs(10),
    );
    assert!(
        d.lines().iter().any(|l| l.contains("lidar_prot")),
        "the rejection names the bad key"
    );
    let (frames, _) = receive(&sub, Duration::from_secs(2));
    assert!(
        frames >= 3,
        "publishing stopped after a rejected reload: {frames} frames in 2 s"
    );
    drop(sub);

    // SIGTERM: exit 0 within 2 s, our services gone from shared memory.
    stops_cleanly_on(&mut d, libc::SIGTERM, None, &name);
    let sent = emu.stop();
    assert!(
        sent["lidar_sent"] > 0 && sent["send_errors"] == 0,
        "{sent:?}"
    );
}

/// Ctrl-C on a daemon run in a terminal: the same clean stop as SIGTERM (exit 0, shared
/// memory released), with a subscriber still attached.
#[test]
fn daemon_stops_cleanly_on_ctrl_c() {
    let Setup {
        mut emu,
        mut d,
        name,
        ..
    } = emulator_and_daemon("run-int");
    d.wait_for("first scan processed", 1, Duration::from_secs(180));
    let sub = HumanSubscriber::new(&name).expect("subscribe");
    let (frames, _) = receive(&sub, Duration::from_secs(2));
    assert!(frames >= 3, "only {frames} frames in 2 s at 10 Hz");
    stops_cleanly_on(&mut d, libc::SIGINT, Some(sub), &name);
    emu.stop();
}
