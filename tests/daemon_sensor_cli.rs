//! `livehps sensor metadata` and `livehps sensor configure` against the emulator's HTTP API,
//! and `livehps status` when no daemon runs.
#![cfg(all(feature = "ipc", feature = "inference"))]

mod daemon_support;

use daemon_support::emu::Emulator;
use daemon_support::*;
use std::process::Command;

fn livehps(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_livehps"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("run livehps");
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr),
    )
}

/// `livehps sensor configure HOST --preset PRESET [extra]`.
fn configure(http: &str, preset: &std::path::Path, extra: &[&str]) -> (bool, String) {
    let preset = preset.to_str().expect("utf-8 path");
    let mut args = vec!["sensor", "configure", http, "--preset", preset];
    args.extend_from_slice(extra);
    livehps(&args)
}

#[test]
fn sensor_metadata_and_configure_against_the_emulator() {
    let (pcap, meta) = capture();
    let (lp, ip) = free_port_pair();
    let mut emu = Emulator::start(&pcap, &meta, lp, ip, Some("127.0.0.1:0"), &["--loop"]);
    let http = emu
        .http
        .clone()
        .expect("the emulator printed its HTTP address");
    let dir = work_dir().join(unique_name("sensorcli"));
    std::fs::create_dir_all(&dir).unwrap();

    // metadata: a summary, and a file the daemon can read.
    let out = dir.join("sensor.json");
    let (ok, text) = livehps(&["sensor", "metadata", &http, "-o", out.to_str().unwrap()]);
    assert!(ok, "{text}");
    assert!(
        text.contains("OS-1-32") && text.contains("512x10"),
        "{text}"
    );
    let info =
        livehps::ouster::metadata::SensorInfo::from_file(&out).expect("written metadata parses");
    assert_eq!(info.udp_port_lidar, lp);

    // configure: the difference is shown, applied, and the sensor is RUNNING again.
    let preset = dir.join("preset.json");
    std::fs::write(
        &preset,
        r#"{"timestamp_mode": "TIME_FROM_PTP_1588", "operating_mode": "NORMAL"}"#,
    )
    .unwrap();
    let (ok, text) = configure(&http, &preset, &["--dry-run"]);
    assert!(
        ok && text.contains("timestamp_mode: \"TIME_FROM_INTERNAL_OSC\" -> \"TIME_FROM_PTP_1588\"")
            && text.contains("nothing applied"),
        "{text}"
    );
    assert!(
        !text.contains("operating_mode"),
        "unchanged keys are not listed: {text}"
    );
    let (ok, text) = configure(&http, &preset, &[]);
    assert!(
        ok && text.contains("1 change(s) applied, RUNNING"),
        "{text}"
    );
    let (ok, text) = configure(&http, &preset, &[]);
    assert!(ok && text.contains("already configured"), "{text}");

    // A preset the sensor refuses: one line naming the key, non-zero exit.
    std::fs::write(&preset, r#"{"lidar_mode": "9999x1"}"#).unwrap();
    let (ok, text) = configure(&http, &preset, &[]);
    assert!(
        !ok && text.contains("lidar_mode") && text.contains("400"),
        "{text}"
    );
    // The emulator kept sending through all of it, and stops cleanly.
    let sent = emu.stop();
    assert!(
        sent["lidar_sent"] > 0 && sent["send_errors"] == 0,
        "{sent:?}"
    );
}

#[test]
fn status_without_a_daemon_says_so() {
    let (ok, text) = livehps(&[
        "status",
        "--sensor",
        &unique_name("nobody"),
        "--timeout",
        "0.5",
    ]);
    assert!(!ok && text.contains("no stats on livehps/"), "{text}");
}
