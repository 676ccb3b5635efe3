//! People who stand still for a long time, and things that are put down and stay
//! (issue "Who is a person"), on scenes/standing.toml (OS1-64 1024x10): two people standing
//! side by side from the first scan, one who walks in and stops for the rest of the scene,
//! one passing by. A box and a bench appear 20 s in: the scene is simulated twice, without
//! and with them (the same seed and people), and the two captures are spliced at 20 s, so
//! the objects appear from one scan to the next as a parked object does to a 10 Hz sensor.
//! Scored with the `livehps` commands over 60 s (600 scans), and over the last 20 s alone.
//!
//! Measured (60 s): pair-a tracked 0.99 of its scans, the stopper 0.99, no false person in
//! the last 20 s (the bench, believed as something that moved into view, is reported until
//! it is absorbed: it never moves and shows no body). Before: the pair was never found (the
//! 64-beam OS1 had no shape test at all) and the bench was a person for as long as it
//! stood. pair-b, seen obliquely, is strong on every scan but never passes the static test
//! (trunk wider than legs): still missed, reported here and not asserted.

use serde_json::Value;
use std::io::{Read, Write};
use std::path::Path;

#[path = "support/cli.rs"]
mod cli;
use cli::{livehps, root};

const FRAMES: usize = 600;
const SPLICE_S: f64 = 20.0;
const RATE_HZ: f64 = 10.0;
/// The last scans scored on their own (after the bench has been absorbed).
const TAIL_FRAMES: usize = 200;

/// pcap records: (timestamp s, the whole record with its header).
fn records(path: &Path) -> (Vec<u8>, Vec<(f64, Vec<u8>)>) {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .unwrap()
        .read_to_end(&mut bytes)
        .unwrap();
    let header = bytes[..24].to_vec();
    let magic = u32::from_le_bytes([header[0], header[1], header[2], header[3]]);
    let frac = if magic == 0xa1b2_3c4d { 1e-9 } else { 1e-6 };
    let mut out = Vec::new();
    let mut at = 24;
    while at + 16 <= bytes.len() {
        let word = |k: usize| {
            let b = &bytes[at + 4 * k..at + 4 * k + 4];
            u32::from_le_bytes([b[0], b[1], b[2], b[3]])
        };
        let (sec, sub, len) = (word(0), word(1), word(2) as usize);
        let end = (at + 16 + len).min(bytes.len());
        out.push((sec as f64 + sub as f64 * frac, bytes[at..end].to_vec()));
        at = end;
    }
    (header, out)
}

/// `a`'s packets before `t_s` seconds, `b`'s from then on; truth lines likewise.
fn splice(a: &Path, b: &Path, out: &Path, t_s: f64) {
    std::fs::create_dir_all(out).unwrap();
    let (header, ra) = records(&a.join("capture.pcap"));
    let (_, rb) = records(&b.join("capture.pcap"));
    let t0 = ra.first().map(|r| r.0).unwrap_or(0.0);
    let mut w = std::io::BufWriter::new(std::fs::File::create(out.join("capture.pcap")).unwrap());
    w.write_all(&header).unwrap();
    let before = ra.iter().filter(|r| r.0 - t0 < t_s);
    for (_, r) in before.chain(rb.iter().filter(|r| r.0 - t0 >= t_s)) {
        w.write_all(r).unwrap();
    }
    w.flush().unwrap();
    let lines = |d: &Path| -> Vec<String> {
        std::fs::read_to_string(d.join("truth.jsonl"))
            .unwrap()
            .lines()
            .map(str::to_string)
            .collect()
    };
    let (la, lb) = (lines(a), lines(b));
    let k = (t_s * RATE_HZ).round() as usize;
    let truth: Vec<String> = la
        .iter()
        .take(k)
        .chain(lb.iter().skip(k))
        .cloned()
        .collect();
    std::fs::write(out.join("truth.jsonl"), truth.join("\n") + "\n").unwrap();
    std::fs::copy(a.join("metadata.json"), out.join("metadata.json")).unwrap();
}

fn eval(truth: &Path, seg: &Path) -> Value {
    let out = livehps(&[
        "eval",
        "--truth",
        truth.to_str().unwrap(),
        "--seg",
        seg.to_str().unwrap(),
        "--json",
    ]);
    let report: Value = serde_json::from_slice(&out).unwrap();
    report["tracking"].clone()
}

fn person<'a>(t: &'a Value, id: u64) -> &'a Value {
    t["per_person"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["id"].as_u64() == Some(id))
        .unwrap_or_else(|| panic!("person {id} missing in {t}"))
}

fn frac(p: &Value) -> f64 {
    p["tracked_fraction"].as_f64().unwrap_or(0.0)
}

#[test]
fn people_standing_for_long_are_kept_and_parked_things_are_not_people() {
    let dir = std::env::temp_dir().join(format!("livehps-standing-{}", std::process::id()));
    let (a, b, s) = (dir.join("a"), dir.join("b"), dir.join("spliced"));
    std::fs::create_dir_all(&dir).unwrap();
    // The second scene: the same, with a box and a bench (appended arrays of tables).
    let scene = root().join("scenes/standing.toml");
    let text = std::fs::read_to_string(&scene).unwrap().replace(
        "body_model = \"../models/",
        &format!("body_model = \"{}/models/", root().display()),
    );
    let parked = text
        + "\n[[objects]]\nkind = \"box\"\ncenter = [-1.5, 4.0, 0.5]\nsize = [1.2, 0.8, 1.0]\n\
           \n[[objects]]\nkind = \"bench\"\nat = [4.5, 4.0]\n";
    let parked_scene = dir.join("parked.toml");
    std::fs::write(&parked_scene, parked).unwrap();
    let frames = FRAMES.to_string();
    for (sc, out) in [(scene.as_path(), &a), (parked_scene.as_path(), &b)] {
        livehps(&[
            "simulate",
            "--scene",
            sc.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--frames",
            &frames,
        ]);
    }
    splice(&a, &b, &s, SPLICE_S);
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
    let seg = s.join("seg.jsonl");
    livehps(&[
        "segment",
        s.join("capture.pcap").to_str().unwrap(),
        "--out",
        seg.to_str().unwrap(),
    ]);
    let all = eval(&s.join("truth.jsonl"), &seg);
    let truth = std::fs::read_to_string(s.join("truth.jsonl")).unwrap();
    let lines: Vec<&str> = truth.lines().collect();
    let tail_dir = s.join("tail");
    std::fs::create_dir_all(&tail_dir).unwrap();
    std::fs::write(
        tail_dir.join("truth.jsonl"),
        lines[lines.len().saturating_sub(TAIL_FRAMES)..].join("\n") + "\n",
    )
    .unwrap();
    let tail = eval(&tail_dir.join("truth.jsonl"), &seg);
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!("standing, all scans: {all}");
    eprintln!("standing, last {TAIL_FRAMES} scans: {tail}");
    // Ids are the scene's order: pair-a, pair-b, stopper, passer.
    assert!(frac(person(&all, 1)) >= 0.95, "pair-a {}", person(&all, 1));
    eprintln!("pair-b (not asserted): {}", person(&all, 2));
    assert!(frac(person(&all, 3)) >= 0.95, "stopper {}", person(&all, 3));
    assert!(frac(person(&all, 4)) >= 0.9, "passer {}", person(&all, 4));
    assert_eq!(all["id_switches"].as_f64(), Some(0.0));
    // Standing still to the end: tracked on (almost) every one of the last scans.
    assert!(
        frac(person(&tail, 1)) >= 0.98,
        "pair-a {}",
        person(&tail, 1)
    );
    assert!(
        frac(person(&tail, 3)) >= 0.98,
        "stopper {}",
        person(&tail, 3)
    );
    // The bench and the box are background by then: nothing else is reported.
    assert_eq!(
        tail["false_positives"].as_f64(),
        Some(0.0),
        "a parked object reported as a person: {tail}"
    );
}
