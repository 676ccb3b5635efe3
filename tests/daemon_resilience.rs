//! The daemon against a misbehaving sensor, on loopback with the test feeder
//! (tests/daemon_support/feeder.rs) standing in for it:
//! - a sensor restart mid-stream (silence, then packets with a new init_id and frame ids from
//!   0, and the HTTP metadata reporting the new init_id): the daemon notices, re-reads the
//!   metadata, says so, and publishes again, without exiting;
//! - 10% packet loss plus a flood of foreign datagrams, 10 minutes of sensor time sent faster
//!   than real time: it keeps publishing, every datagram is accounted for by reason, and its
//!   resident memory stays flat.
#![cfg(all(feature = "ipc", feature = "inference"))]

mod daemon_support;

use daemon_support::feeder::{FeedOptions, Feeder, MetaServer};
use daemon_support::proc::Proc;
use daemon_support::*;
use livehps::ouster::metadata::SensorInfo;
use std::time::{Duration, Instant};

fn meta_json(meta: &std::path::Path, init_id: u32) -> String {
    let mut info = SensorInfo::from_file(meta).expect("metadata");
    info.init_id = init_id;
    info.to_json()
}

fn base_edits(lp: u16, ip: u16, model: &std::path::Path, name: &str) -> Vec<(&'static str, String)> {
    let q = |s: &str| format!("{s:?}");
    vec![
        ("input.bind", q("127.0.0.1")),
        ("input.lidar_port", lp.to_string()),
        ("input.imu_port", ip.to_string()),
        ("pipeline.model", q(model.to_str().unwrap())),
        ("pipeline.body_model", q(root().join("models/body/open-body.npz").to_str().unwrap())),
        ("ipc.sensor_name", q(name)),
        ("health.log_interval_s", "1.0".into()),
        ("pipeline.perception.bg_learn_scans", "5".into()),
    ]
}

/// Waits until the daemon's counter line shows `key` >= `min`; returns the value.
fn wait_counter(d: &Proc, key: &str, min: u64, timeout: Duration) -> u64 {
    let t0 = Instant::now();
    loop {
        let v = d.counters("published=").get(key).copied().unwrap_or(0);
        if v >= min {
            return v;
        }
        assert!(t0.elapsed() < timeout, "{key} stayed below {min}:\n{}", d.lines().join("\n"));
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn sensor_restart_with_a_new_init_id_is_followed() {
    let Some(model) = model() else {
        eprintln!("skipped: no ONNX model and no torch to export one (see tests/daemon_support/mod.rs)");
        return;
    };
    let (pcap, meta) = capture();
    let (lp, ip) = free_port_pair();
    let name = unique_name("restart");
    let server = MetaServer::start(meta_json(&meta, 111));
    let mut edits = base_edits(lp, ip, &model, &name);
    edits.push(("sensor.host", format!("{:?}", server.addr)));
    edits.push(("sensor.metadata", "\"http\"".into()));
    let cfg = config_from_example(&work_dir().join(&name), "livehps.toml", &edits);
    let opts = FeedOptions { lidar_port: lp, imu_port: ip, init_id: 111, drop_rate: 0.0, flood_per_packet: 0, speed: 1.0, frames: None, first_frame: 0 };
    let mut feed = Feeder::start(&pcap, &meta, opts.clone());
    let mut d = Proc::daemon(&cfg);
    d.wait_for("first scan processed", 1, Duration::from_secs(180));
    let before = wait_counter(&d, "published", 5, Duration::from_secs(20));

    // The sensor reboots: 3 s of silence, then a new init_id (and the API says so).
    feed.stop();
    *server.body.lock().unwrap() = meta_json(&meta, 222);
    d.wait_for("no data from the sensor", 1, Duration::from_secs(10));
    std::thread::sleep(Duration::from_secs(1));
    let mut feed = Feeder::start(&pcap, &meta, FeedOptions { init_id: 222, ..opts });
    d.wait_for("sensor restarted: init_id 111 -> 222", 1, Duration::from_secs(15));
    wait_counter(&d, "published", before + 10, Duration::from_secs(20));
    let c = d.counters("published=");
    assert!(c["init_id"] > 0 && c["resyncs"] == 1 && c["silences"] >= 1, "counted by reason: {c:?}");
    assert!(matches!(d.child.try_wait(), Ok(None)), "the daemon exited");
    feed.stop();
    d.signal(libc::SIGTERM);
    let (st, _) = d.wait_exit(Duration::from_secs(5));
    assert!(st.is_some_and(|s| s.success()));
}

#[test]
fn loss_and_foreign_flood_are_counted_and_memory_stays_flat() {
    let Some(model) = model() else {
        eprintln!("skipped: no ONNX model and no torch to export one (see tests/daemon_support/mod.rs)");
        return;
    };
    let (pcap, meta) = capture();
    let (lp, ip) = free_port_pair();
    let name = unique_name("soak");
    let q = |s: &str| format!("{s:?}");
    let mut edits = base_edits(lp, ip, &model, &name);
    edits.push(("sensor.metadata", q("file")));
    edits.push(("sensor.metadata_file", q(meta.to_str().unwrap())));
    // The sensor is 127.0.0.1; the flood comes from 127.0.0.2.
    edits.push(("sensor.host", q("127.0.0.1")));
    edits.push(("sensor.source_filter", "true".into()));
    let cfg = config_from_example(&work_dir().join(&name), "livehps.toml", &edits);
    let mut d = Proc::daemon(&cfg);
    d.wait_for("sensor OS-1-32", 1, Duration::from_secs(60));
    // 10 minutes of sensor time (6000 scans at 10 Hz), sent at 5x.
    let frames: u64 = std::env::var("LIVEHPS_SOAK_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(6000);
    let init_id = SensorInfo::from_file(&meta).expect("metadata").init_id;
    let opts = FeedOptions { lidar_port: lp, imu_port: ip, init_id, drop_rate: 0.10, flood_per_packet: 1, speed: 5.0, frames: Some(frames), first_frame: 0 };
    let mut feed = Feeder::start(&pcap, &meta, opts);
    d.wait_for("first scan processed", 1, Duration::from_secs(180));
    let mut samples: Vec<(u64, u64, u64)> = Vec::new(); // (frames sent, rss KiB, published)
    while !feed.finished() {
        std::thread::sleep(Duration::from_secs(2));
        let sent = feed.counts.frames.load(std::sync::atomic::Ordering::Relaxed);
        let published = d.counters("published=").get("published").copied().unwrap_or(0);
        samples.push((sent, d.rss_kib().unwrap_or(0), published));
    }
    feed.stop();
    std::thread::sleep(Duration::from_millis(500));
    d.signal(libc::SIGTERM);
    let (st, took) = d.wait_exit(Duration::from_secs(5));
    assert!(st.is_some_and(|s| s.success()), "{}", d.lines().join("\n"));
    let c = d.counters("stopping after");
    let fc = &feed.counts;
    let ld = |a: &std::sync::atomic::AtomicU64| a.load(std::sync::atomic::Ordering::Relaxed);
    let sent = ld(&fc.lidar_sent) + ld(&fc.imu_sent) + ld(&fc.foreign_sent);
    eprintln!("feeder: {fc:?}");
    eprintln!("daemon: {c:?}; exit after SIGTERM in {took:?}");
    eprintln!("samples (frames sent, VmRSS KiB, published): {samples:?}");

    // Every datagram sent is read or counted as a kernel drop, and every one read is counted
    // once: foreign, queue overflow, decoded (lidar/imu), or dropped while resyncing.
    assert_eq!(c["datagrams"] + c["kernel"], sent, "sent vs received + kernel drops");
    assert_eq!(c["datagrams"], c["foreign"] + c["queue"] + c["lidar"] + c["imu"] + c["resync"], "{c:?}");
    assert!(c["foreign"] <= ld(&fc.foreign_sent) && c["foreign"] + c["kernel"] >= ld(&fc.foreign_sent), "{c:?}");
    // Lost packets show as partial scans; nothing from the flood reached the decoder.
    assert!(c["partial"] > 0, "{c:?}");
    assert_eq!(c["wrong_size"] + c["bad_crc"] + c["unknown_type"] + c["init_id"] + c["serial"], 0, "{c:?}");
    assert_eq!(c["resyncs"], 0, "{c:?}");

    // Publishing went on through the whole run: every sample after the first shows progress.
    let tail: Vec<_> = samples.iter().skip(1).collect();
    for w in tail.windows(2) {
        assert!(w[1].2 > w[0].2, "no frames published between samples {w:?}");
    }
    // Memory: after the first quarter (warm-up: pools, histograms, tract's arenas), VmRSS stays
    // within 2 MiB.
    let warm: Vec<u64> = samples.iter().skip(samples.len() / 4).map(|s| s.1).collect();
    let (lo, hi) = (warm.iter().min().copied().unwrap_or(0), warm.iter().max().copied().unwrap_or(0));
    eprintln!("VmRSS after warm-up: {lo}..{hi} KiB");
    assert!(hi - lo <= 2048, "VmRSS grew from {lo} to {hi} KiB");
}
