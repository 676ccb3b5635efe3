//! The perception stage on the simulator's bundled scenes (issue 5's "must show"): each
//! scene is simulated, segmented and scored with the `livehps` commands, every scan counted
//! (the background's learning period included) except the first: one scan alone cannot
//! tell a fixed sensor from a moving one, so the stage reports nobody in it and says so
//! (`stats.detecting` false), and `livehps eval` leaves it out and counts it. The bounds are
//! what the stage reaches (measured: walkway MOTA 0.973, precision 0.987, recall 0.979, worst
//! person precision 0.970 and recall 0.974; court MOTA 0.990, precision 0.998, recall 0.987,
//! worst person 0.950; crowd all 17 people found and mostly tracked, MOTA 0.938), a little
//! under, so that a regression fails. The court scene plays a CMU clip from ../shared;
//! without it the test skips court.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

#[path = "support/cli.rs"]
mod cli;
use cli::{bin, f, found, livehps, root};

/// Simulates, segments and evaluates a scene; returns the eval report's `tracking`.
fn score(scene: &str) -> Value {
    let dir =
        std::env::temp_dir().join(format!("livehps-perception-{}-{scene}", std::process::id()));
    let d = dir.to_str().unwrap();
    livehps(&[
        "simulate",
        "--scene",
        &format!("scenes/{scene}.toml"),
        "--out",
        d,
    ]);
    let (pcap, seg, truth) = (
        format!("{d}/capture.pcap"),
        format!("{d}/seg.jsonl"),
        format!("{d}/truth.jsonl"),
    );
    livehps(&["segment", &pcap, "--out", &seg]);
    let out = Command::new(bin())
        .current_dir(root())
        .args(["eval", "--truth", &truth, "--seg", &seg, "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{scene}: {}", report["tracking"]);
    report["tracking"].clone()
}

#[test]
fn walkway_people_and_their_points() {
    let t = score("walkway");
    assert!(f(&t, "mota") >= 0.965, "MOTA {}", t["mota"]);
    assert_eq!(f(&t, "id_switches"), 0.0);
    assert_eq!(f(&t, "false_positives"), 0.0);
    assert_eq!(f(&t, "mostly_tracked"), 3.0);
    assert!(f(&t, "point_recall") >= 0.975, "{}", t["point_recall"]);
    assert!(
        f(&t, "min_person_recall") >= 0.97,
        "{}",
        t["min_person_recall"]
    );
    // The commuter's bag (about 15% of their points when joined to them: it touches the
    // hand and the thigh within 1-6 cm in 3D) is split off as a carried object
    // (`perception::carried`; measured: their precision 0.848 without, 0.970 with).
    assert!(f(&t, "point_precision") >= 0.98, "{}", t["point_precision"]);
    assert!(
        f(&t, "min_person_precision") >= 0.96,
        "{}",
        t["min_person_precision"]
    );
}

#[test]
fn court_mota_and_id_switches() {
    if !Path::new(&root().join("../shared/data/cmu-mocap/06_10.bvh")).exists() {
        eprintln!("skipped: the court scene's clip ../shared/data/cmu-mocap/06_10.bvh is missing");
        return;
    }
    let t = score("court");
    assert!(f(&t, "mota") >= 0.98, "MOTA {}", t["mota"]);
    assert!(f(&t, "id_switches_per_100_track_frames") <= 1.0);
    assert_eq!(f(&t, "false_positives"), 0.0);
    // The coach stands still from the first scan: found by shape alone.
    assert_eq!(f(&t, "mostly_tracked"), 7.0);
    assert!(f(&t, "point_precision") >= 0.99, "{}", t["point_precision"]);
    assert!(f(&t, "point_recall") >= 0.98, "{}", t["point_recall"]);
    assert!(
        f(&t, "min_person_precision") >= 0.98,
        "{}",
        t["min_person_precision"]
    );
    // Everyone is in view from the first scan and reported from the second (runner-a,
    // 12 m out, from the third: on the second its shape is strong but not trusted, and only
    // 0.49 of its pixels had moved into view).
    assert!(
        f(&t, "min_person_recall") >= 0.94,
        "{}",
        t["min_person_recall"]
    );
}

#[test]
fn crowd_people_found_and_tracked() {
    let t = score("crowd");
    // p01 stands still from the first scan 14.6 m out, side-on, too coarsely sampled for
    // the trusted shape test and with no background evidence: found by the static test
    // (whole body, trunk wider than legs, head narrower than trunk) held for a second, its
    // pixels kept out of the background meanwhile. p03, standing still behind a bench, is
    // found by the upper body over it.
    assert_eq!(found(&t), 17, "found {}", found(&t));
    assert_eq!(f(&t, "mostly_tracked"), 17.0, "{}", t["mostly_tracked"]);
    assert!(f(&t, "mota") >= 0.93, "MOTA {}", t["mota"]);
    assert_eq!(f(&t, "false_positives"), 0.0);
    assert_eq!(f(&t, "id_switches"), 0.0);
}
