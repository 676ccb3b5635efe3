//! Ctrl-C and SIGTERM end every long-running command cleanly: it exits 0 within 1 s, prints
//! no error, and leaves nothing half-done behind. The consumers `livehps echo` (which waits
//! forever by default) and `livehps status` (which waits up to --timeout), and `replay`, which
//! publishes, remove their iceoryx2 node (iceoryx2's default root, /tmp/iceoryx2/nodes/<id>,
//! whose iox2_node.details names the process); killed by the default signal action they
//! exited 130 and left the node's files behind. `segment` and `simulate --scene` keep a
//! complete output up to the last scan or frame; `simulate --dataset` writes no manifest, so
//! a partial dataset is never loaded as the one asked for. (`run` and `emulate`: daemon tests.)

use std::path::{Path, PathBuf};

#[path = "support/nodes.rs"]
mod nodes;
use nodes::{node_dirs_of, start};
use std::time::{Duration, Instant};

use livehps::capture::pcap::PcapReader;
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::sensors::{SensorEvent, SensorSet};

/// What an interrupted command left: its output and how long it took to exit.
struct Stopped {
    stdout: String,
    stderr: String,
    took: Duration,
}

/// Starts the command, waits until `ready(pid)` (it is inside its main loop), sends `sig`,
/// and checks that it exits 0 within 1 s with no error printed.
fn interrupt(args: &[&str], sig: libc::c_int, ready: impl FnMut(u32) -> bool) -> Stopped {
    interrupt_within(args, sig, ready, Duration::from_secs(1))
}

/// `interrupt` with another bound on the time from the signal to the exit.
fn interrupt_within(
    args: &[&str],
    sig: libc::c_int,
    mut ready: impl FnMut(u32) -> bool,
    bound: Duration,
) -> Stopped {
    let mut child = start(args);
    let pid = child.id();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !ready(pid) {
        if let Ok(Some(st)) = child.try_wait() {
            let out = child.wait_with_output().expect("output");
            panic!(
                "{args:?} exited before it was ready: {st} ({})",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        assert!(Instant::now() < deadline, "{args:?}: not ready in 60 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300)); // well inside its loop
    assert!(
        child.try_wait().expect("wait").is_none(),
        "{args:?} finished before the signal: the test needs a longer input"
    );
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
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        out.status.success(),
        "{args:?} after signal {sig}: {} ({stderr})",
        out.status
    );
    assert!(took < bound, "{args:?}: {took:?} to stop");
    assert!(!stderr.contains("rror"), "{args:?}: {stderr}");
    Stopped {
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr,
        took,
    }
}

/// A command with an iceoryx2 node: interrupted once the node exists; the node must be gone.
fn stops_cleanly(args: &[&str], sig: libc::c_int) -> Stopped {
    let mut node_pid = 0;
    let s = interrupt(args, sig, |pid| {
        node_pid = pid;
        !node_dirs_of(pid).is_empty()
    });
    assert!(
        node_dirs_of(node_pid).is_empty(),
        "{args:?}: node files left behind"
    );
    s
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("livehps-sig-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn lines_in(p: &Path) -> usize {
    std::fs::read(p)
        .map(|b| b.iter().filter(|&&c| c == b'\n').count())
        .unwrap_or(0)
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

#[test]
fn replay_stops_on_sigint_and_sigterm() {
    let sensor = format!("sigtest-replay-{}", std::process::id());
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // The bundled demo (4.2 s of capture) at half speed: still replaying at the signal.
        let s = stops_cleanly(&["replay", "--speed", "0.5", "--sensor", &sensor], sig);
        assert!(s.stdout.contains("interrupted"), "{}", s.stdout);
        assert!(
            s.stdout.contains("scans: "),
            "the summary is printed: {}",
            s.stdout
        );
    }
}

/// The demo capture's records repeated `times` times, each copy later by the capture's span
/// + 1 s (a sensor that restarts its frame ids), with its metadata beside it.
fn long_capture(dir: &Path, times: u32) -> PathBuf {
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/demo/walkway");
    let b = std::fs::read(demo.join("capture.pcap")).expect("demo capture");
    let (head, body) = b.split_at(24);
    let magic = u32::from_le_bytes(head[..4].try_into().unwrap());
    assert!(
        [0xa1b2c3d4, 0xa1b23c4d].contains(&magic),
        "a little-endian pcap: {magic:#x}"
    );
    let u32_at = |i: usize| u32::from_le_bytes(body[i..i + 4].try_into().unwrap());
    let mut records = Vec::new();
    let mut i = 0;
    while i + 16 <= body.len() {
        let len = u32_at(i + 8) as usize;
        records.push(i..i + 16 + len);
        i += 16 + len;
    }
    let (first, last) = (
        u32_at(records[0].start),
        u32_at(records[records.len() - 1].start),
    );
    let mut out = head.to_vec();
    for k in 0..times {
        for r in &records {
            let mut rec = body[r.clone()].to_vec();
            let ts = u32::from_le_bytes(rec[..4].try_into().unwrap()) + k * (last - first + 1);
            rec[..4].copy_from_slice(&ts.to_le_bytes());
            out.extend_from_slice(&rec);
        }
    }
    let p = dir.join("capture.pcap");
    std::fs::write(&p, out).expect("write capture");
    std::fs::copy(demo.join("metadata.json"), dir.join("metadata.json")).expect("metadata");
    p
}

#[test]
fn segment_stops_on_sigint_and_sigterm_with_its_output_complete() {
    let dir = tmp("segment");
    let capture = long_capture(&dir, 12);
    for sig in [libc::SIGINT, libc::SIGTERM] {
        let out = dir.join(format!("seg-{sig}.jsonl"));
        let args = [
            "segment",
            capture.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--no-pixels",
        ];
        let s = interrupt(&args, sig, |_| lines_in(&out) > 0);
        assert!(s.stderr.contains("interrupted"), "{}", s.stderr);
        let text = std::fs::read_to_string(&out).expect("output");
        assert!(text.ends_with('\n'), "the last line is whole");
        let n = text.lines().count();
        for (i, line) in text.lines().enumerate() {
            let v: serde_json::Value = serde_json::from_str(line)
                .unwrap_or_else(|e| panic!("line {}: {e}: {line}", i + 1));
            assert!(v["frame_id"].is_u64(), "line {}: {line}", i + 1);
        }
        assert!(
            n > 0 && n < 12 * 42,
            "{n} scans: stopped early, output kept"
        );
        assert!(
            s.stderr.contains(&format!("segment: {n} scans")),
            "{}",
            s.stderr
        );
    }
}

#[test]
fn simulate_scene_stops_with_files_complete_up_to_the_last_frame() {
    let dir = tmp("simulate");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("scenes/test-small.toml")).expect("scene");
    let body = root.join("models/body/open-body.npz");
    let text = text
        .replace("duration_s = 0.5", "duration_s = 120.0")
        .replace(
            "\"../models/body/open-body.npz\"",
            &format!("{:?}", body.to_str().unwrap()),
        );
    let scene = dir.join("long.toml");
    std::fs::write(&scene, text).expect("write scene");
    for sig in [libc::SIGINT, libc::SIGTERM] {
        let out = dir.join(format!("out-{sig}"));
        let args = [
            "simulate",
            "--scene",
            scene.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--labels",
        ];
        let pcap = out.join("capture.pcap");
        let s = interrupt(&args, sig, |_| {
            std::fs::metadata(&pcap)
                .map(|m| m.len() > 0)
                .unwrap_or(false)
        });
        assert!(s.stdout.contains("interrupted"), "{}", s.stdout);
        let frames = lines_in(&out.join("truth.jsonl"));
        assert!(frames > 0 && frames < 1200, "{frames} frames of truth");
        assert!(
            s.stdout
                .contains(&format!(": {frames} frames (interrupted")),
            "{}",
            s.stdout
        );
        // labels.npy: a valid array of exactly the frames written.
        let labels = std::fs::read(out.join("labels.npy")).expect("labels");
        let header = String::from_utf8_lossy(&labels[10..128]);
        assert!(
            header.contains(&format!("'shape': ({frames}, 32, 512)")),
            "{header}"
        );
        assert_eq!(labels.len(), 128 + frames * 32 * 512 * 4);
        // The capture decodes to that many complete scans.
        let info = SensorInfo::from_file(&out.join("metadata.json")).expect("metadata");
        let mut set = SensorSet::new(vec![info], DecodeOptions::default()).expect("decoder");
        let mut reader = PcapReader::open(&pcap).expect("pcap");
        let mut scans = 0;
        set.run_to_end(&mut reader, |_, ev| {
            if let SensorEvent::Scan(_) = ev {
                scans += 1;
            }
        })
        .expect("the capture reads to its end");
        assert_eq!(scans, frames, "scans in the capture");
        assert!(s.took < Duration::from_secs(1));
    }
}

#[test]
fn simulate_dataset_stops_without_a_manifest() {
    let dir = tmp("dataset");
    let mocap = dir.join("mocap");
    std::fs::create_dir_all(&mocap).expect("mocap dir");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/cmu-mocap");
    for f in ["05_01.bvh", "06_01.bvh", "10_04.bvh", "MANIFEST.tsv"] {
        std::fs::copy(src.join(f), mocap.join(f)).expect("copy a clip");
    }
    for sig in [libc::SIGINT, libc::SIGTERM] {
        let out = dir.join(format!("ds-{sig}"));
        let args = [
            "simulate",
            "--dataset",
            "--out",
            out.to_str().unwrap(),
            "--mocap-dir",
            mocap.to_str().unwrap(),
            "--split",
            "val=6;test=10",
            "--sequences",
            "1000000",
            // No shard is finished before the signal; short sequences, a small sensor.
            "--shard-size",
            "1000",
            "--frames",
            "4",
            // The smallest sensor and few points: cheap sequences.
            "--prod-line",
            "OS-1-16",
            "--beams",
            "16",
            "--mode",
            "512x10",
            "--max-points",
            "64",
            "--max-distance",
            "12",
        ];
        // The output folder is made once the clips are loaded, as generation starts. The
        // stop is seen between frames of a sequence. 8-frame sequences of this sensor took 0.05 s
        // each in a release build and 0.68 s in a debug build (the test suite's; measured on this
        // 2-core box under load), so a frame's work can pass 1 s there: the bound is 3 s.
        let bound = Duration::from_secs(if cfg!(debug_assertions) { 3 } else { 1 });
        let s = interrupt_within(&args, sig, |_| out.exists(), bound);
        assert!(s.stdout.contains("interrupted"), "{}", s.stdout);
        assert!(
            !out.join("manifest.json").exists(),
            "an interrupted dataset must not look complete"
        );
    }
}
