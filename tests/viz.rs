//! `livehps replay --png` and `--rerun` on the bundled demo, and `livehps view` subscribed to
//! a replay: every picture shows every person the scan published, and the Rerun recordings,
//! read back by the rerun-sdk Python package, hold every scan's points and every published
//! person's joints.

#![cfg(all(feature = "ipc", feature = "inference"))]

#[path = "support/cli.rs"]
mod cli;
#[path = "support/reference.rs"]
mod reference;
use reference::model;

use cli::{bin, root};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// `livehps replay` of the demo with `extra` options; its results.jsonl. It publishes only
/// when `extra` names a sensor (the view test's).
fn replay(extra: &[&str], dir: &Path, model: &Path) -> Vec<Value> {
    let results = dir.join("results.jsonl");
    let publish = extra.contains(&"--sensor");
    let out = Command::new(bin())
        .current_dir(root())
        .arg("replay")
        .args((!publish).then_some("--no-publish"))
        .arg("--model")
        .arg(model)
        .arg("--out")
        .arg(&results)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "replay {extra:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read_to_string(&results)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn scratch(name: &str) -> PathBuf {
    let d = root().join(format!("target/viz-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Same hues as src/viz/canvas.rs's track_colour (the test reads pictures as a user would:
/// by the colours in the legend of the docs).
fn track_colour(id: u64) -> [u8; 3] {
    livehps::viz::canvas::track_colour(id as u32)
}

#[test]
fn replay_pictures_show_every_published_person() {
    let Some(model) = model() else { return };
    let dir = scratch("png");
    let pics = dir.join("pictures");
    let frames = replay(
        &["--png", pics.to_str().unwrap(), "--png-every", "20"],
        &dir,
        &model,
    );
    assert!(frames.len() >= 40, "the demo has {} scans", frames.len());
    let mut people_drawn = 0;
    for k in (20..=frames.len()).step_by(20) {
        let path = pics.join(format!("scan-{k:06}.png"));
        let dec = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
        ));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size().unwrap()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(info.width, 900);
        let rgb = &buf[..info.buffer_size()];
        for p in frames[k - 1]["persons"].as_array().unwrap() {
            let c = track_colour(p["track_id"].as_u64().unwrap());
            let n = rgb.chunks(3).filter(|px| *px == c).count();
            // A skeleton is 23 bones 3 px wide in two views: hundreds of pixels.
            assert!(
                n >= 100,
                "{}: person {} has {n} pixels of its colour",
                path.display(),
                p["track_id"]
            );
            people_drawn += 1;
        }
    }
    assert!(people_drawn > 0, "no person in any picture");
    assert!(
        !pics
            .join(format!("scan-{:06}.png", frames.len() / 20 * 20 + 20))
            .exists()
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[cfg(feature = "rerun")]
fn python_with_rerun() -> Option<PathBuf> {
    reference::python_with("rerun.experimental")
}

#[cfg(feature = "rerun")]
fn read_rrd(py: &Path, rrd: &Path) -> Value {
    let out = Command::new(py)
        .arg(root().join("tests/support/read_rrd.py"))
        .arg(rrd)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "read_rrd.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The recording's joints of person `p` (a results.jsonl person) at `scan` are its joints.
#[cfg(feature = "rerun")]
fn same_joints(rec: &Value, scan: usize, p: &Value) {
    let id = p["track_id"].as_u64().unwrap();
    let path = format!("/world/people/{id}/joints");
    let got = &rec["joints"][&path][scan.to_string()];
    let got = got
        .as_array()
        .unwrap_or_else(|| panic!("scan {scan}: {path} missing"));
    assert_eq!(got.len(), 24);
    for (j, (a, b)) in got.iter().zip(p["joints"].as_array().unwrap()).enumerate() {
        for c in 0..3 {
            let (a, b) = (a[c].as_f64().unwrap(), b[c].as_f64().unwrap());
            assert!(
                (a - b).abs() < 1e-5,
                "scan {scan} person {id} joint {j}: {a} vs {b}"
            );
        }
    }
}

#[cfg(feature = "rerun")]
#[test]
fn replay_rerun_recording_holds_every_scan_and_person() {
    let (Some(model), Some(py)) = (model(), python_with_rerun()) else {
        return;
    };
    let dir = scratch("rrd");
    let rrd = dir.join("demo.rrd");
    let frames = replay(
        &["--rerun", rrd.to_str().unwrap(), "--rerun-meshes"],
        &dir,
        &model,
    );
    let vertices = livehps::body::BodyModel::load(root().join("models/body/open-body.npz"))
        .unwrap()
        .num_vertices() as u64;
    let rec = read_rrd(&py, &rrd);
    let counts = &rec["counts"];
    let n = |path: &str, scan: usize| counts[path][scan.to_string()].as_u64();
    let mut persons = 0;
    for (k, f) in frames.iter().enumerate() {
        let scan = k + 1;
        let scene: u64 = ["background", "ground", "foreground"]
            .iter()
            .filter_map(|e| n(&format!("/world/scan/{e}"), scan))
            .sum();
        assert!(scene > 0, "scan {scan}: no scene points in the recording");
        for p in f["persons"].as_array().unwrap() {
            let id = p["track_id"].as_u64().unwrap();
            same_joints(&rec, scan, p);
            let mesh = n(&format!("/world/people/{id}/mesh"), scan);
            assert_eq!(
                mesh,
                Some(vertices),
                "scan {scan} person {id}: mesh vertices"
            );
            if p["num_points"].as_u64().unwrap() > 0 {
                let pts = n(&format!("/world/people/{id}/points"), scan);
                assert!(pts.unwrap_or(0) > 0, "scan {scan} person {id}: no points");
            }
            persons += 1;
        }
    }
    assert!(persons > 0, "the demo published no person");
    // A track that ends is cleared, so the viewer does not keep its last skeleton.
    let ids = |f: &Value| -> Vec<u64> {
        f["persons"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["track_id"].as_u64().unwrap())
            .collect()
    };
    for k in 1..frames.len() {
        for id in ids(&frames[k - 1]) {
            if !ids(&frames[k]).contains(&id) {
                let c = rec["cleared"][format!("/world/people/{id}")].as_array();
                let scan = (k + 1) as u64;
                assert!(
                    c.is_some_and(|c| c.iter().any(|s| s.as_u64() == Some(scan))),
                    "person {id} ended at scan {scan} but was not cleared"
                );
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[cfg(feature = "rerun")]
#[test]
fn view_records_what_the_daemon_publishes() {
    let (Some(model), Some(py)) = (model(), python_with_rerun()) else {
        return;
    };
    let dir = scratch("view");
    let rrd = dir.join("view.rrd");
    let sensor = format!("viz-view-{}", std::process::id());
    let mut view = Command::new(bin())
        .current_dir(root())
        .args(["view", "--sensor", &sensor, "--idle-timeout", "4", "--save"])
        .arg(&rrd)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Let it subscribe before the first frame.
    std::thread::sleep(std::time::Duration::from_millis(2500));
    let frames = replay(&["--speed", "2", "--sensor", &sensor], &dir, &model);
    let status = view.wait().unwrap();
    assert!(status.success(), "view exited with {status}");
    let rec = read_rrd(&py, &rrd);
    let mut persons = 0;
    for (k, f) in frames.iter().enumerate() {
        for p in f["persons"].as_array().unwrap() {
            same_joints(&rec, k + 1, p);
            persons += 1;
        }
    }
    assert!(persons > 0, "the demo published no person");
    std::fs::remove_dir_all(&dir).ok();
}
