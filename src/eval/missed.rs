//! People found late or never: for each true person who comes within `range_m` of the sensor
//! with at least `min_points` returns (in view), how long after first coming into view
//! (standing there from the first scan included) a reported track first matched them. A
//! person not matched within `grace_s` is *missed*; one who came into view less than
//! `grace_s` before the end and was never matched is not counted either way.
//!
//! Scans where the segmenter looked for nobody (`stats.detecting` false) are left out, as
//! `livehps eval` does; matching is by ground-plane distance from the true pelvis, in the
//! hypotheses' frame (see `cli::eval::hyp_in_world_frame`).

use crate::cli::eval::{apply4, hyp_in_world_frame, xyz};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::io::BufRead;
use std::path::Path;

#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct MissedOptions {
    pub range_m: f32,
    pub min_points: u32,
    pub grace_s: f64,
    pub match_dist_m: f32,
}

impl Default for MissedOptions {
    fn default() -> Self {
        MissedOptions {
            range_m: 20.0,
            min_points: 30,
            grace_s: 1.0,
            match_dist_m: 1.0,
        }
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct MissedPerson {
    pub id: u32,
    /// First scored frame in view.
    pub entered_frame: u32,
    pub first_tracked_frame: Option<u32>,
    /// Seconds from coming into view to the first match (to the end when never matched).
    pub delay_s: f64,
    pub missed: bool,
}

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct MissedReport {
    /// People who came into view and could be judged.
    pub eligible: usize,
    pub missed: usize,
    pub people: Vec<MissedPerson>,
}

fn lines(p: &Path) -> Result<Vec<Value>, String> {
    let f = std::fs::File::open(p).map_err(|e| format!("{}: {e}", p.display()))?;
    let mut out = Vec::new();
    for (n, line) in std::io::BufReader::new(f).lines().enumerate() {
        let line = line.map_err(|e| format!("{}: {e}", p.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        out.push(
            serde_json::from_str(&line)
                .map_err(|e| format!("{}: line {}: {e}", p.display(), n + 1))?,
        );
    }
    Ok(out)
}

/// Scores `seg` (segmenter output) against `truth` (simulator truth, sensor frame);
/// `true_mount` (sensor_to_world) moves the truth into the world frame for scans reported
/// in one.
pub fn missed_people(
    truth: &Path,
    seg: &Path,
    true_mount: Option<&[f32; 16]>,
    opts: MissedOptions,
) -> Result<MissedReport, String> {
    // Per frame: whether it is scored, its hypotheses' frame and positions.
    let mut hyps: HashMap<u64, (bool, bool, Vec<[f32; 2]>)> = HashMap::new();
    for v in lines(seg)? {
        let Some(frame) = v["frame_id"].as_u64() else {
            return Err(format!("{}: a line without frame_id", seg.display()));
        };
        let detecting = v["stats"]["detecting"].as_bool().unwrap_or(true);
        let pos: Vec<[f32; 2]> = v["persons"]
            .as_array()
            .map(|a| a.as_slice())
            .unwrap_or(&[])
            .iter()
            .filter(|q| q["num_points"].as_u64() != Some(0))
            .filter_map(|q| xyz(&q["centroid"]).map(|c| [c[0], c[1]]))
            .collect();
        hyps.insert(frame, (detecting, hyp_in_world_frame(&v), pos));
    }
    struct Acc {
        entered: Option<(u32, u64)>,
        tracked: Option<(u32, u64)>,
    }
    let mut people: BTreeMap<u32, Acc> = BTreeMap::new();
    let mut last_ns = 0u64;
    for v in lines(truth)? {
        let (Some(frame), Some(ns)) = (v["frame_id"].as_u64(), v["timestamp_ns"].as_u64()) else {
            return Err(format!(
                "{}: a line without frame_id or timestamp_ns",
                truth.display()
            ));
        };
        let Some((true, world, pos)) = hyps.get(&frame) else {
            continue;
        };
        last_ns = ns;
        for q in v["persons"].as_array().map(|a| a.as_slice()).unwrap_or(&[]) {
            let (Some(id), Some(p)) = (q["track_id"].as_u64(), xyz(&q["joints"][0])) else {
                continue;
            };
            let n = q["num_points"].as_u64().unwrap_or(0);
            let range = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            let acc = people.entry(id as u32).or_insert(Acc {
                entered: None,
                tracked: None,
            });
            if acc.entered.is_none() && n >= opts.min_points as u64 && range <= opts.range_m {
                acc.entered = Some((frame as u32, ns));
            }
            if acc.entered.is_some() && acc.tracked.is_none() {
                let p = match (true_mount, *world) {
                    (Some(m), true) => apply4(m, p),
                    _ => p,
                };
                let near = pos.iter().any(|h| {
                    ((h[0] - p[0]).powi(2) + (h[1] - p[1]).powi(2)).sqrt() <= opts.match_dist_m
                });
                if near {
                    acc.tracked = Some((frame as u32, ns));
                }
            }
        }
    }
    let mut report = MissedReport::default();
    for (id, a) in people {
        let Some((f0, t0)) = a.entered else {
            continue;
        };
        let (delay_s, missed) = match a.tracked {
            Some((_, t1)) => {
                let d = (t1 - t0) as f64 * 1e-9;
                (d, d > opts.grace_s)
            }
            None => {
                let d = last_ns.saturating_sub(t0) as f64 * 1e-9;
                if d < opts.grace_s {
                    continue; // came into view at the very end: cannot tell
                }
                (d, true)
            }
        };
        report.eligible += 1;
        report.missed += missed as usize;
        report.people.push(MissedPerson {
            id,
            entered_frame: f0,
            first_tracked_frame: a.tracked.map(|t| t.0),
            delay_s,
            missed,
        });
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn late_and_never_matched_people_are_missed() {
        let dir = std::env::temp_dir().join(format!("livehps-missed-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (truth, seg) = (dir.join("truth.jsonl"), dir.join("seg.jsonl"));
        let mut t = String::new();
        let mut s = String::new();
        // 10 Hz, 30 frames. Person 1 at (5, 0) found at frame 3; person 2 at (8, 0) found at
        // frame 20 (1.9 s late); person 3 at (0, 6) never; person 4 too far; person 5 too
        // few points; person 6 comes into view at frame 25 and is never found (too late to
        // judge). Frame 0 is a learning scan.
        for k in 0..30u64 {
            let mut persons = vec![
                serde_json::json!({"track_id": 1, "num_points": 100, "joints": [[5.0, 0.0, -1.0]]}),
                serde_json::json!({"track_id": 2, "num_points": 100, "joints": [[8.0, 0.0, -1.0]]}),
                serde_json::json!({"track_id": 3, "num_points": 100, "joints": [[0.0, 6.0, -1.0]]}),
                serde_json::json!({"track_id": 4, "num_points": 100, "joints": [[25.0, 0.0, -1.0]]}),
                serde_json::json!({"track_id": 5, "num_points": 10, "joints": [[3.0, 3.0, -1.0]]}),
            ];
            if k >= 25 {
                persons.push(serde_json::json!({"track_id": 6, "num_points": 100, "joints": [[-4.0, 0.0, -1.0]]}));
            }
            t += &format!(
                "{}\n",
                serde_json::json!({"frame_id": k, "timestamp_ns": k * 100_000_000, "persons": persons})
            );
            let mut hyp = Vec::new();
            if k >= 3 {
                hyp.push(serde_json::json!({"num_points": 50, "centroid": [5.2, 0.1, -1.0]}));
            }
            if k >= 20 {
                hyp.push(serde_json::json!({"num_points": 50, "centroid": [8.0, 0.5, -1.0]}));
            }
            hyp.push(serde_json::json!({"num_points": 0, "centroid": [0.0, 6.0, -1.0]}));
            s += &format!(
                "{}\n",
                serde_json::json!({"frame_id": k, "stats": {"detecting": k > 0}, "persons": hyp})
            );
        }
        std::fs::write(&truth, t).unwrap();
        std::fs::write(&seg, s).unwrap();
        let r = missed_people(&truth, &seg, None, MissedOptions::default()).unwrap();
        let ids: Vec<(u32, bool)> = r.people.iter().map(|p| (p.id, p.missed)).collect();
        assert_eq!(ids, vec![(1, false), (2, true), (3, true)], "{r:?}");
        assert_eq!((r.eligible, r.missed), (3, 2));
        assert_eq!(r.people[0].entered_frame, 1);
        assert!((r.people[0].delay_s - 0.2).abs() < 1e-9);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
