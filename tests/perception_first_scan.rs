//! People in view from the first scan, with no background evidence behind them (issue 16,
//! "Who is a person"), and things of a person's size that never move.
//!
//! - Random scene 9 of the perception bench (`livehps simulate --random-scene 9`: an OS1-128
//!   at 2048x10 on a 4.1 m pole pitched 16 degrees down, 15 people, five of them standing
//!   still from the first scan 10-13 m out, two 11-14 m out playing in-place mocap clips
//!   (and a third too far out to be judged)): five of the seven people who stand or move in
//!   place from the first scan are tracked within 1 s of coming into view. Before
//!   micro-motion, the resolved strong shape and the windowed static count, none of the
//!   five standing people was ever tracked, and the clip people were found after 1.2-1.3 s.
//! - A level OS1-64 at 1024x10 with a box, a post and a bollard of a person's size, a pole
//!   and a bench, in view from the first scan, and one person walking past: nothing but the
//!   walker is ever reported.

use livehps::eval::missed::{MissedOptions, missed_people};
use serde_json::Value;
use std::path::Path;

#[path = "support/cli.rs"]
mod cli;
use cli::{livehps, root};

fn tmp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("livehps-first-scan-{name}-{}", std::process::id()))
}

fn segment(dir: &Path) -> std::path::PathBuf {
    let seg = dir.join("seg.jsonl");
    livehps(&[
        "segment",
        dir.join("capture.pcap").to_str().unwrap(),
        "--out",
        seg.to_str().unwrap(),
    ]);
    seg
}

fn eval(dir: &Path, seg: &Path) -> Value {
    let out = livehps(&[
        "eval",
        "--truth",
        dir.join("truth.jsonl").to_str().unwrap(),
        "--seg",
        seg.to_str().unwrap(),
        "--json",
    ]);
    let report: Value = serde_json::from_slice(&out).unwrap();
    report["tracking"].clone()
}

#[test]
fn people_in_view_from_the_first_scan_are_tracked_within_a_second() {
    let dir = tmp("random-9");
    let mocap = root().join("../shared/data/cmu-mocap");
    livehps(&[
        "simulate",
        "--random-scene",
        "9",
        "--duration",
        "6",
        "--mocap-dir",
        mocap.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let seg = segment(&dir);
    let mount: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("mount.json")).unwrap()).unwrap();
    let m: Vec<f32> = mount["sensor_to_world"]
        .as_array()
        .or_else(|| mount["mount"]["sensor_to_world"].as_array())
        .expect("mount.json: sensor_to_world")
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    let m: [f32; 16] = m.try_into().unwrap();
    let report = missed_people(
        &dir.join("truth.jsonl"),
        &seg,
        Some(&m),
        MissedOptions::default(),
    )
    .unwrap();
    let scene = std::fs::read_to_string(dir.join("scene.toml")).unwrap();
    let names: Vec<&str> = scene
        .lines()
        .filter_map(|l| l.strip_prefix("name = \""))
        .map(|l| l.trim_end_matches('"'))
        // The people's names (p01-walker, ...), not the scene's.
        .filter(|l| l.starts_with('p') && l[1..].starts_with(|c: char| c.is_ascii_digit()))
        .collect();
    let tracking = eval(&dir, &seg);
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("random scene 9: {tracking}");
    // Standing still (three facing the sensor or obliquely, two of them with a bag) or
    // playing a clip in place, 10-14 m out. p04 (13.2 m) and p10 (10.4 m, side-on) pass the
    // static test on a third of the scans only and are found late or not at all: reported,
    // not asserted.
    let within_1s = [
        "p02-clip",
        "p08-standing",
        "p09-standing",
        "p11-standing",
        "p13-clip",
    ];
    let mut checked = 0;
    for p in &report.people {
        let name = names.get(p.id as usize - 1).copied().unwrap_or("?");
        eprintln!("{name}: {p:?}");
        // Without the clip folder (../shared/data) the clip people stand instead.
        let clips = mocap.is_dir() || !name.ends_with("-clip");
        if within_1s.contains(&name) && clips {
            assert_eq!(p.entered_frame, 1, "{name} in view from the start: {p:?}");
            assert!(
                p.delay_s <= 1.0,
                "{name} first tracked {:.1} s after coming into view: {p:?}",
                p.delay_s
            );
            checked += 1;
        }
    }
    let expected = if mocap.is_dir() { 5 } else { 3 };
    assert_eq!(checked, expected, "people judged: {:?}", report.people);
    assert_eq!(
        tracking["false_positives"].as_f64(),
        Some(0.0),
        "{tracking}"
    );
}

#[test]
fn person_sized_things_that_never_move_are_not_people() {
    let dir = tmp("clutter");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = format!(
        "name = \"person-sized-clutter\"\nseed = 5\nduration_s = 8.0\nbody_model = \"{}/models/body/open-body.npz\"\n\n\
         [sensor]\nbeams = 64\nmode = \"1024x10\"\nposition = [0.0, 0.0, 2.0]\n\n\
         [[objects]]\nkind = \"box\"\ncenter = [6.0, 2.0, 0.85]\nsize = [0.5, 0.4, 1.7]\n\n\
         [[objects]]\nkind = \"box\"\ncenter = [9.0, -3.0, 0.9]\nsize = [0.3, 0.3, 1.8]\nyaw_deg = 30\n\n\
         [[objects]]\nkind = \"pole\"\nat = [5.0, -4.0]\nradius = 0.2\nheight = 1.7\n\n\
         [[objects]]\nkind = \"pole\"\nat = [-6.0, 3.0]\nradius = 0.1\nheight = 4.0\n\n\
         [[objects]]\nkind = \"bench\"\nat = [-5.0, -5.0]\n\n\
         [[people]]\nname = \"walker\"\npath = [[-10.0, 8.0], [10.0, 8.0]]\nstart_s = 0.5\nend = \"leave\"\nstyle = 3\n",
        root().display()
    );
    let path = dir.join("clutter.toml");
    std::fs::write(&path, scene).unwrap();
    livehps(&[
        "simulate",
        "--scene",
        path.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let seg = segment(&dir);
    let tracking = eval(&dir, &seg);
    // Every reported person of every scan, with its place: none may be at the clutter.
    let text = std::fs::read_to_string(&seg).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("person-sized clutter: {tracking}");
    let clutter = [
        [6.0, 2.0],
        [9.0, -3.0],
        [5.0, -4.0],
        [-6.0, 3.0],
        [-5.0, -5.0],
    ];
    for line in text.lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        for q in v["persons"].as_array().map(|a| a.as_slice()).unwrap_or(&[]) {
            let c = &q["centroid"];
            let (x, y) = (c[0].as_f64().unwrap(), c[1].as_f64().unwrap());
            for o in &clutter {
                assert!(
                    (x - o[0]).hypot(y - o[1]) > 1.0,
                    "frame {}: a person at {o:?}: {q}",
                    v["frame_id"]
                );
            }
        }
    }
    assert_eq!(
        tracking["false_positives"].as_f64(),
        Some(0.0),
        "{tracking}"
    );
}
