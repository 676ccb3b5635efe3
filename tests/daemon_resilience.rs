//! The daemon against a misbehaving sensor, on loopback with the sensor emulator
//! (`livehps emulate`) standing in for it:
//! - a sensor restart mid-stream (the emulator stopped, silence, then a new emulator with a
//!   new `--init-id` whose HTTP metadata reports it, frame ids from the capture's start
//!   again): the daemon notices, re-reads the metadata, says so, and publishes again, without
//!   exiting;
//! - 10% packet loss (`--drop-rate`) plus a flood of foreign datagrams (`--foreign-flood`
//!   from 127.0.0.2), 10 minutes of sensor time sent at 10x: it keeps publishing, every
//!   datagram the emulator sent is accounted for by reason, and its resident memory stays
//!   flat.
#![cfg(all(feature = "ipc", feature = "inference"))]

mod daemon_support;

use daemon_support::emu::Emulator;
use daemon_support::proc::Proc;
use daemon_support::*;
use livehps::ouster::metadata::SensorInfo;
use std::time::{Duration, Instant};

#[test]
fn sensor_restart_with_a_new_init_id_is_followed() {
    let model = model();
    let (pcap, meta) = capture();
    let (lp, ip) = free_port_pair();
    let name = unique_name("restart");
    let mut emu = Emulator::start(
        &pcap,
        &meta,
        lp,
        ip,
        Some("127.0.0.1:0"),
        &["--loop", "--init-id", "111"],
    );
    let http = emu
        .http
        .clone()
        .expect("the emulator printed its HTTP address");
    let mut edits = base_edits(lp, ip, &model, &name);
    edits.push(("sensor.host", format!("{http:?}")));
    edits.push(("sensor.metadata", "\"http\"".into()));
    let cfg = config_from_example(&work_dir().join(&name), "livehps.toml", &edits);
    let mut d = Proc::daemon(&cfg);
    d.wait_for("first scan processed", 1, Duration::from_secs(180));
    wait_counter(&d, "published", 5, Duration::from_secs(20));

    // The sensor reboots: the emulator goes away (its SIGTERM exit is clean and counted),
    // the daemon hears nothing, then a new one comes up on the same HTTP address with a new
    // init_id in its packets and its metadata.
    let first = emu.stop();
    assert!(
        first["lidar_sent"] > 0 && first["send_errors"] == 0,
        "{first:?}"
    );
    d.wait_for("no data from the sensor", 1, Duration::from_secs(10));
    std::thread::sleep(Duration::from_secs(1));
    let mut emu = Emulator::start(
        &pcap,
        &meta,
        lp,
        ip,
        Some(&http),
        &["--loop", "--init-id", "222"],
    );
    let served = SensorInfo::fetch(&http, Duration::from_secs(2))
        .expect("metadata from the restarted emulator");
    assert_eq!(
        served.init_id, 222,
        "the HTTP metadata reports the new init_id"
    );
    d.wait_for(
        "sensor restarted: init_id 111 -> 222",
        1,
        Duration::from_secs(15),
    );
    // Counter lines come once a second, and a loaded daemon may still be publishing the old
    // stream's backlog: count publications from the first line that shows the resync.
    wait_counter(&d, "resyncs", 1, Duration::from_secs(10));
    let resumed = d
        .counters("published=")
        .get("published")
        .copied()
        .unwrap_or(0);
    wait_counter(&d, "published", resumed + 10, Duration::from_secs(20));
    let c = d.counters("published=");
    assert!(
        c["init_id"] > 0 && c["resyncs"] == 1 && c["silences"] >= 1,
        "counted by reason: {c:?}"
    );
    assert!(matches!(d.child.try_wait(), Ok(None)), "the daemon exited");
    emu.stop();
    d.signal(libc::SIGTERM);
    let (st, _) = d.wait_exit(Duration::from_secs(5));
    assert!(st.is_some_and(|s| s.success()));
}

#[test]
fn loss_and_foreign_flood_are_counted_and_memory_stays_flat() {
    let model = model();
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
    // 10 minutes of sensor time (6000 scans at 10 Hz) at 10x; the flood is about three
    // garbage datagrams per lidar packet (320 packets/s of sensor time).
    let frames = std::env::var("LIVEHPS_SOAK_FRAMES").unwrap_or_else(|_| "6000".into());
    let mut emu = Emulator::start(
        &pcap,
        &meta,
        lp,
        ip,
        None,
        &[
            "--loop",
            "--frames",
            &frames,
            "--speed",
            "10",
            "--drop-rate",
            "0.10",
            "--seed",
            "7",
            "--foreign-flood",
            "1000",
            "--foreign-src",
            "127.0.0.2",
        ],
    );
    d.wait_for("first scan processed", 1, Duration::from_secs(180));
    let mut samples: Vec<(u64, u64, u64)> = Vec::new(); // (lidar packets, VmRSS KiB, published)
    while matches!(emu.proc.child.try_wait(), Ok(None)) {
        std::thread::sleep(Duration::from_secs(2));
        let c = d.counters("published=");
        let at = |k: &str| c.get(k).copied().unwrap_or(0);
        samples.push((at("lidar"), d.rss_kib().unwrap_or(0), at("published")));
    }
    let e = emu.wait_summary(Duration::from_secs(5));
    let sent = e["lidar_sent"] + e["imu_sent"] + e["foreign_sent"];
    // A debug build on shared cores does not keep up with 10x: it sheds load at its queue
    // (counted) and may still hold a backlog. Its shutdown drain is bounded, so let it catch
    // up first: until its counters account for every datagram sent (the assertions below
    // say what is missing if that never happens).
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(60) {
        let c = d.counters("published=");
        let at = |k: &str| c.get(k).copied().unwrap_or(0);
        let read = at("datagrams");
        if read + at("kernel") == sent
            && ["foreign", "queue", "lidar", "imu", "resync"]
                .iter()
                .map(|k| at(k))
                .sum::<u64>()
                == read
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    d.signal(libc::SIGTERM);
    let (st, took) = d.wait_exit(Duration::from_secs(5));
    assert!(st.is_some_and(|s| s.success()), "{}", d.lines().join("\n"));
    let c = d.counters("stopping after");
    eprintln!("emulator: {e:?}");
    eprintln!("daemon: {c:?}; exit after SIGTERM in {took:?}");
    eprintln!("samples (lidar packets, VmRSS KiB, published): {samples:?}");

    // The emulator did what was asked: every frame, 10% of lidar packets held back.
    assert_eq!(e["frames"].to_string(), frames, "{e:?}");
    assert_eq!(e["send_errors"], 0, "{e:?}");
    let lidar_total = (e["lidar_sent"] + e["dropped"]) as f64;
    let loss = e["dropped"] as f64 / lidar_total;
    assert!(
        (loss - 0.10).abs() < 0.01,
        "drop rate {loss:.4} of {lidar_total} lidar packets"
    );
    // Every datagram sent is read or counted as a kernel drop, and every one read is counted
    // once: foreign, queue overflow, decoded (lidar/imu), or dropped while resyncing.
    assert_eq!(
        c["datagrams"] + c["kernel"],
        sent,
        "sent vs received + kernel drops"
    );
    assert_eq!(
        c["datagrams"],
        c["foreign"] + c["queue"] + c["lidar"] + c["imu"] + c["resync"],
        "{c:?}"
    );
    assert!(
        c["foreign"] <= e["foreign_sent"] && c["foreign"] + c["kernel"] >= e["foreign_sent"],
        "{c:?}"
    );
    // Sensor datagrams that arrive while the first pipeline is still loading are counted as
    // resync drops (lidar and IMU alike), so they close the balance with the emulator's count.
    let lost_on_the_way = c["kernel"] + c["queue"] + c["resync"];
    assert!(
        c["lidar"] <= e["lidar_sent"] && c["imu"] <= e["imu_sent"],
        "{c:?} vs {e:?}"
    );
    assert!(
        c["lidar"] + c["imu"] + lost_on_the_way >= e["lidar_sent"] + e["imu_sent"],
        "{c:?} vs {e:?}"
    );
    if lost_on_the_way == 0 {
        // Nothing lost between the sockets: the counts match the emulator's exactly.
        assert_eq!(
            (c["lidar"], c["imu"], c["foreign"]),
            (e["lidar_sent"], e["imu_sent"], e["foreign_sent"])
        );
    }
    // Lost packets show as partial scans (at 10% loss of 32 packets a scan, nearly all);
    // nothing from the flood reached the decoder.
    assert!(c["partial"] > c["complete"], "{c:?}");
    assert_eq!(
        c["wrong_size"] + c["bad_crc"] + c["unknown_type"] + c["init_id"] + c["serial"],
        0,
        "{c:?}"
    );
    // Frame ids and timestamps went on across the capture's loops: one stream, no resync;
    // and neither loss nor queue shedding looked like a mode change (no metadata re-read).
    assert_eq!(c["resyncs"], 0, "{c:?}");
    assert_eq!((c["metadata_reloads"], c["mode_changes"]), (0, 0), "{c:?}");
    assert_eq!(c["late"], 0, "{c:?}");

    // Publishing went on through the whole run: every sample after the first shows progress.
    let tail: Vec<_> = samples.iter().skip(1).collect();
    for w in tail.windows(2) {
        assert!(w[1].2 > w[0].2, "no frames published between samples {w:?}");
    }
    // Memory: after the first quarter (warm-up: pools, histograms, tract's arenas), VmRSS stays
    // within 2 MiB.
    let warm: Vec<u64> = samples
        .iter()
        .skip(samples.len() / 4)
        .map(|s| s.1)
        .collect();
    let (lo, hi) = (
        warm.iter().min().copied().unwrap_or(0),
        warm.iter().max().copied().unwrap_or(0),
    );
    eprintln!(
        "VmRSS after warm-up: {lo}..{hi} KiB over {} samples",
        warm.len()
    );
    assert!(hi - lo <= 2048, "VmRSS grew from {lo} to {hi} KiB");
}

/// The latest stats sample on `livehps/<name>/stats` that satisfies `ok`, within `timeout`.
fn stats_until(
    sub: &livehps::ipc::HumanSubscriber,
    timeout: Duration,
    ok: impl Fn(&livehps::ipc::Stats) -> bool,
) -> livehps::ipc::Stats {
    let t0 = Instant::now();
    let mut last = None;
    while t0.elapsed() < timeout {
        sub.wait(Duration::from_millis(100), |_| {}, |s| last = Some(*s))
            .expect("subscriber");
        if let Some(s) = last.filter(|s| ok(s)) {
            return s;
        }
    }
    panic!("no matching stats sample within {timeout:?}; last: {last:?}");
}

#[test]
fn sensor_mode_change_mid_stream_is_followed() {
    let model = model();
    // The same scene with the sensor at 512x10 and at 1024x10: the same profile and beam
    // count, so the packets have the same size, and the same init_id in both (the hard case:
    // only the columns give the change away, nothing the decoder rejects). Then a profile
    // change, whose packets are of another size (all rejected until the resync).
    let (pcap_512, meta_512) = capture();
    let (pcap_1024, meta_1024) = capture_in_mode("1024x10");
    let (pcap_low, meta_low) = capture_variant("512x10", "RNG15_RFL8_NIR8");
    let (lp, ip) = free_port_pair();
    let name = unique_name("mode");
    let args = ["--loop", "--init-id", "333"];
    let mut emu = Emulator::start(&pcap_512, &meta_512, lp, ip, Some("127.0.0.1:0"), &args);
    let http = emu
        .http
        .clone()
        .expect("the emulator printed its HTTP address");
    let mut edits = base_edits(lp, ip, &model, &name);
    edits.push(("sensor.host", format!("{http:?}")));
    edits.push(("sensor.metadata", "\"http\"".into()));
    let cfg = config_from_example(&work_dir().join(&name), "livehps.toml", &edits);
    let mut d = Proc::daemon(&cfg);
    d.wait_for("first scan processed", 1, Duration::from_secs(180));
    let sub = livehps::ipc::HumanSubscriber::new(&name).expect("subscribe");
    let s = stats_until(&sub, Duration::from_secs(10), |s| s.frames_published > 0);
    assert_eq!(
        (s.columns_per_frame, s.pixels_per_column, s.frames_per_s),
        (512, 32, 10)
    );

    // Each change: the sensor is reconfigured (the emulator comes back on the same HTTP
    // address in the other mode); the daemon must re-read the metadata, rebuild for the new
    // geometry and publish again, and the stats say so.
    let (single, low) = ("RNG19_RFL8_SIG16_NIR16", "RNG15_RFL8_NIR8");
    for (k, (pcap, meta, from, to)) in [
        (
            &pcap_1024,
            &meta_1024,
            ("512x10", single),
            ("1024x10", single),
        ),
        (
            &pcap_512,
            &meta_512,
            ("1024x10", single),
            ("512x10", single),
        ),
        (&pcap_low, &meta_low, ("512x10", single), ("512x10", low)),
    ]
    .into_iter()
    .enumerate()
    {
        let n = k as u64 + 1;
        let before = emu.stop();
        assert!(before["send_errors"] == 0, "{before:?}");
        emu = Emulator::start(pcap, meta, lp, ip, Some(&http), &args);
        let t0 = Instant::now();
        d.wait_for("sensor changed mode: ", n as usize, Duration::from_secs(30));
        let line = d
            .lines()
            .into_iter()
            .filter(|l| l.contains("sensor changed mode: "))
            .nth(k)
            .unwrap_or_default();
        let (old, new) = line.split_once(" -> ").unwrap_or_default();
        let label = |(mode, profile): (&str, &str)| format!(" {mode} {profile} ");
        assert!(
            old.contains(&label(from)) && new.contains(&label(to)),
            "{line}"
        );
        let width: u32 = to.0.split('x').next().and_then(|w| w.parse().ok()).unwrap();
        let at_change = wait_counter(&d, "mode_changes", n, Duration::from_secs(60));
        assert_eq!(at_change, n, "one mode change counted per change");
        let resumed = d.counters("published=")["published"];
        wait_counter(&d, "published", resumed + 10, Duration::from_secs(60));
        eprintln!(
            "{from:?} -> {to:?}: noticed and rebuilt, publishing again {:.1} s after the emulator restarted",
            t0.elapsed().as_secs_f64()
        );
        let s = stats_until(&sub, Duration::from_secs(10), |s| {
            s.mode_changes == n && s.columns_per_frame == width
        });
        assert_eq!(s.init_id, 333, "{s:?}");
        assert!(s.resyncs >= n && s.metadata_reloads >= n, "{s:?}");
        assert!(matches!(d.child.try_wait(), Ok(None)), "the daemon exited");
    }
    // What the 512-wide decoder saw of the 1024-wide sensor: packets of frames already
    // complete (late) or columns past its width; then packets of the new profile's size.
    // All counted, none fatal.
    let c = d.counters("published=");
    assert!(c["late"] + c["bad_column_ids"] > 0, "{c:?}");
    assert!(c["wrong_size"] > 0, "{c:?}");
    // `livehps status` shows the mode and the events.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_livehps"))
        .args(["status", "--sensor", &name])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}");
    assert!(
        text.contains("mode         512x10 (32 beams), init_id 333"),
        "{text}"
    );
    assert!(text.contains("mode_changes 3"), "{text}");
    drop(sub);
    emu.stop();
    d.signal(libc::SIGTERM);
    let (st, _) = d.wait_exit(Duration::from_secs(5));
    assert!(st.is_some_and(|s| s.success()), "{}", d.lines().join("\n"));
}
