//! Random scenes (`livehps simulate --random-scene`): the same seed gives the same files and
//! capture bytes, and a small scene goes through segment and eval end to end.

use livehps::cli::eval::{EvalArgs, evaluate};
use livehps::cli::segment::{SegmentArgs, segment};
use livehps::cli::simulate::write_random_scene;
use livehps::eval::missed::{MissedOptions, missed_people};
use livehps::sim::frame::SceneSim;
use livehps::sim::random_scene::{RandomSceneOptions, random_scene};
use livehps::sim::record::{RecordSummary, record};
use std::path::{Path, PathBuf};

const BODY: &str = "models/body/open-body.npz";

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("livehps-random-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn simulate(seed: u64, out: &Path, opts: &RandomSceneOptions) -> RecordSummary {
    let (_, spec) = write_random_scene(seed, out, opts).unwrap();
    let mut sim = SceneSim::new(&spec, Path::new(BODY)).unwrap();
    let ip = |s: &str| s.parse().unwrap();
    record(
        &mut sim,
        out,
        None,
        false,
        ip(&spec.sensor.ip),
        ip(&spec.sensor.dest_ip),
        spec.sensor.imu,
    )
    .unwrap()
}

#[test]
fn same_seed_same_scene_file_and_capture_bytes() {
    let opts = RandomSceneOptions {
        duration_s: 0.3,
        mocap_dir: None,
    };
    // A cheap sensor among the first seeds, so that the test stays quick.
    let seed = (1..100u64)
        .find(|&s| {
            let r = random_scene(s, &opts);
            r.beams * r.mode.split('x').next().unwrap().parse::<usize>().unwrap() <= 32 * 1024
        })
        .unwrap();
    let (a, b) = (tmp("det-a"), tmp("det-b"));
    simulate(seed, &a, &opts);
    simulate(seed, &b, &opts);
    for f in [
        "scene.toml",
        "mount.json",
        "capture.pcap",
        "truth.jsonl",
        "metadata.json",
    ] {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(!x.is_empty(), "{f}");
        assert!(x == y, "seed {seed}: {f} differs between two runs");
    }
    // The scene file written is the scene simulated: --scene DIR/scene.toml gives the same.
    let spec = livehps::sim::scene::SceneSpec::load(&a.join("scene.toml")).unwrap();
    let mut sim = SceneSim::new(&spec, Path::new(BODY)).unwrap();
    let c = tmp("det-c");
    let ip = |s: &str| s.parse().unwrap();
    record(
        &mut sim,
        &c,
        None,
        false,
        ip(&spec.sensor.ip),
        ip(&spec.sensor.dest_ip),
        true,
    )
    .unwrap();
    assert!(
        std::fs::read(a.join("capture.pcap")).unwrap()
            == std::fs::read(c.join("capture.pcap")).unwrap()
    );
    // Another seed, another scene.
    assert_ne!(
        random_scene(seed, &opts).toml,
        random_scene(seed + 1, &opts).toml
    );
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_small_random_scene_segments_and_evaluates() {
    let opts = RandomSceneOptions {
        duration_s: 3.0,
        mocap_dir: None,
    };
    // A few people, a modest sensor at 10 Hz.
    let seed = (1..500u64)
        .find(|&s| {
            let r = random_scene(s, &opts);
            r.roles.len() <= 4
                && matches!(r.mode.as_str(), "512x10" | "1024x10")
                && r.beams >= 32
                && r.beams * r.mode.split('x').next().unwrap().parse::<usize>().unwrap()
                    <= 64 * 1024
                && !r.prod_line.starts_with("OS-2")
        })
        .unwrap();
    let out = tmp("e2e");
    let summary = simulate(seed, &out, &opts);
    assert_eq!(summary.frames, 30);
    let seg_path = out.join("seg.jsonl");
    let seg = segment(&SegmentArgs {
        capture: out.join("capture.pcap"),
        meta: None,
        config: None,
        out: Some(seg_path.clone()),
        png: None,
        no_pixels: false,
    })
    .unwrap();
    assert_eq!(seg.scans, 30);
    assert_eq!(seg.process_ms.len(), 30);
    let r = evaluate(&EvalArgs {
        truth: out.join("truth.jsonl"),
        seg: Some(seg_path.clone()),
        results: None,
        labels: None,
        mount: None,
        match_dist: 1.0,
        min_points: 10,
        seg_range: 25.0,
        json: false,
        body_model: BODY.into(),
        fps: 10.0,
    })
    .unwrap();
    assert!(r.frames_evaluated >= 28, "{r:?}");
    assert!(r.tracking.mota.is_finite() && r.tracking.mota <= 1.0);
    let mount: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("mount.json")).unwrap()).unwrap();
    let h = mount["mount"]["height_m"].as_f64().unwrap();
    assert!((1.0..=6.0).contains(&h));
    let m = livehps::cli::eval::load_true_mount(&out.join("mount.json")).unwrap();
    assert_eq!(m[11] as f64, h);
    let missed = missed_people(
        &out.join("truth.jsonl"),
        &seg_path,
        Some(&m),
        MissedOptions::default(),
    )
    .unwrap();
    assert!(missed.missed <= missed.eligible);
    let seen = summary.person_points_max.iter().any(|&n| n >= 30);
    if seen {
        assert!(r.tracking.gt > 0, "seed {seed}: {r:?}");
    }
    eprintln!(
        "seed {seed}: MOTA {:.3} gt {} matches {} missed {}/{}",
        r.tracking.mota, r.tracking.gt, r.tracking.matches, missed.missed, missed.eligible
    );
    let _ = std::fs::remove_dir_all(&out);
}
