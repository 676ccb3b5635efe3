//! The perception stage on a pitched and rolled mount: a copy of the bundled walkway scene
//! with the sensor 4 m up, pitched 6 degrees down and rolled 2, simulated (IMU packets
//! included), segmented and scored with the `livehps` commands like
//! tests/perception_scenes.rs. The mount is estimated from the ground and the IMU
//! (`perception::mount`), or taken from the config's `[sensor] mount`; either way the people
//! are found and tracked in the world frame. Measured on this scene: the mount to 0.001
//! degrees and 0.1 mm, MOTA 0.889 (0.556 with the level assumption, as before mounts were
//! estimated), one id switch; the third walker is in view for 9 scans only (7 tracked), and
//! near the sensor 4 m up the beams see the upper body only.

use serde_json::Value;

#[path = "support/cli.rs"]
mod cli;
use cli::{f, found, livehps, root};

/// The walkway scene with the sensor at 4 m, pitched and rolled; relative paths made
/// absolute (the copy lives elsewhere).
fn pitched_walkway() -> String {
    let text = std::fs::read_to_string(root().join("scenes/walkway.toml")).unwrap();
    let scenes = root().join("scenes");
    let text = text.replace("\"../", &format!("\"{}/../", scenes.display()));
    let from = "position = [0.0, -2.0, 2.2]";
    assert!(text.contains(from), "scenes/walkway.toml's sensor moved");
    text.replace(
        from,
        "position = [0.0, -2.0, 4.0]\npitch_deg = 6.0\nroll_deg = 2.0",
    )
}

fn last_mount(seg: &str) -> Value {
    let text = std::fs::read_to_string(seg).unwrap();
    let last = text.lines().last().unwrap();
    let v: Value = serde_json::from_str(last).unwrap();
    v["stats"]["mount"].clone()
}

fn tracking(truth: &str, seg: &str) -> Value {
    let out = livehps(&["eval", "--truth", truth, "--seg", seg, "--json"]);
    let report: Value = serde_json::from_slice(&out).unwrap();
    report["tracking"].clone()
}

#[test]
fn pitched_walkway_mount_estimated_and_people_tracked() {
    let dir = std::env::temp_dir().join(format!("livehps-mount-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let d = dir.to_str().unwrap();
    let scene = format!("{d}/walkway-pitched.toml");
    std::fs::write(&scene, pitched_walkway()).unwrap();
    livehps(&["simulate", "--scene", &scene, "--out", d]);
    let (pcap, truth) = (format!("{d}/capture.pcap"), format!("{d}/truth.jsonl"));

    // Estimated.
    let seg = format!("{d}/seg.jsonl");
    livehps(&["segment", &pcap, "--out", &seg]);
    let m = last_mount(&seg);
    eprintln!("estimated mount: {m}");
    assert_eq!(m["source"], "imu+ground", "{m}");
    assert_eq!(m["confidence"]["confident"], true, "{m}");
    assert!((f(&m, "pitch_deg") - 6.0).abs() < 0.5, "{m}");
    assert!((f(&m, "roll_deg") - 2.0).abs() < 0.5, "{m}");
    assert!((f(&m, "height_m") - 4.0).abs() < 0.05, "{m}");
    assert!(f(&m["confidence"], "imu_ground_deg") < 0.5, "{m}");
    let t = tracking(&truth, &seg);
    eprintln!("estimated: {t}");
    assert!(f(&t, "mota") >= 0.85, "MOTA {}", t["mota"]);
    assert_eq!(f(&t, "false_positives"), 0.0);
    assert!(f(&t, "mostly_tracked") >= 2.0, "{t}");
    assert_eq!(found(&t), 3, "{t}");

    // Configured: the site's measured mount, nothing estimated.
    let cfg = format!("{d}/perception.toml");
    std::fs::write(
        &cfg,
        "[sensor]\nmount = { height_m = 4.0, pitch_deg = 6.0, roll_deg = 2.0 }\n",
    )
    .unwrap();
    let seg_cfg = format!("{d}/seg-configured.jsonl");
    livehps(&["segment", &pcap, "--config", &cfg, "--out", &seg_cfg]);
    let m = last_mount(&seg_cfg);
    assert_eq!(m["source"], "configured", "{m}");
    assert_eq!(f(&m, "pitch_deg"), 6.0);
    let t = tracking(&truth, &seg_cfg);
    eprintln!("configured: {t}");
    assert!(f(&t, "mota") >= 0.85, "MOTA {}", t["mota"]);
    assert_eq!(found(&t), 3, "{t}");
    let _ = std::fs::remove_dir_all(&dir);
}
