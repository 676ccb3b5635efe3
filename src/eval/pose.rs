//! The paper's pose metrics on results.jsonl against truth.jsonl, with the same definitions as
//! training/livehps_train/metrics.py:
//! - J/V Err (P / PS / PST), mm: mean distance per joint / vertex between the body model's
//!   output for predicted and true parameters; P = predicted pose with true shape and
//!   translation, PS = predicted pose and shape with true translation, PST = all predicted.
//! - Ang Err, degrees: mean geodesic angle between predicted and true GLOBAL joint rotations.
//! - Jitter, m/s^3: mean norm of the third finite difference of predicted global joints of a
//!   track over consecutive frames, times fps^3.
//!
//! SUCD needs the input points, which results.jsonl does not carry; the Python evaluation
//! (`python -m livehps_train evaluate`) reports it on the test set.
//! Predicted persons are matched to true persons per frame by ground-plane distance of the
//! translations (greedy, nearest first, within `match_dist`).

use crate::body::rotation::{Mat3, angle_between, axis_angle_to_matrix};
use crate::body::{BodyModel, NUM_BETAS, NUM_JOINTS};
use serde_json::Value;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct PoseReport {
    pub frames: usize,
    pub matched: usize,
    pub unmatched_predictions: usize,
    pub missed_people: usize,
    pub j_err_p_mm: f64,
    pub j_err_ps_mm: f64,
    pub j_err_pst_mm: f64,
    pub v_err_p_mm: f64,
    pub v_err_ps_mm: f64,
    pub v_err_pst_mm: f64,
    pub ang_err_deg: f64,
    pub jitter_m_s3: f64,
}

#[derive(Debug, Clone)]
struct Body {
    track_id: u64,
    pose: [Mat3; NUM_JOINTS],
    betas: [f32; NUM_BETAS],
    trans: [f32; 3],
    joints: [[f32; 3]; NUM_JOINTS],
}

/// The `n` numbers of a flat or once-nested array; anything else (a string, a null, a deeper
/// array) is an error rather than a value silently left out.
fn floats(v: &Value, n: usize, what: &str) -> Result<Vec<f32>, String> {
    let a = v
        .as_array()
        .ok_or_else(|| format!("{what} is not an array"))?;
    let mut flat = Vec::with_capacity(n);
    for x in a {
        let items = match x {
            Value::Array(inner) => inner.as_slice(),
            other => std::slice::from_ref(other),
        };
        for item in items {
            let f = item
                .as_f64()
                .ok_or_else(|| format!("{what}: {item} is not a number"))?;
            flat.push(f as f32);
        }
    }
    if flat.len() != n {
        return Err(format!("{what} has {} numbers, expected {n}", flat.len()));
    }
    Ok(flat)
}

fn parse_person(p: &Value) -> Result<Body, String> {
    let aa = floats(&p["pose_aa"], 72, "pose_aa")?;
    let betas = floats(&p["betas"], 10, "betas")?;
    let trans = floats(&p["translation"], 3, "translation")?;
    let joints = floats(&p["joints"], 72, "joints")?;
    // Jitter is per track: a person without one would be merged with others.
    let track_id = p["track_id"].as_u64().ok_or("person without a track_id")?;
    let mut pose = [[[0.0; 3]; 3]; NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        pose[j] = axis_angle_to_matrix([aa[3 * j], aa[3 * j + 1], aa[3 * j + 2]]);
    }
    Ok(Body {
        track_id,
        pose,
        betas: std::array::from_fn(|k| betas[k]),
        trans: [trans[0], trans[1], trans[2]],
        joints: std::array::from_fn(|j| [joints[3 * j], joints[3 * j + 1], joints[3 * j + 2]]),
    })
}

/// The frames of a jsonl file (frame_id -> persons), with the file's name for errors.
#[derive(Debug, Clone, Default)]
pub struct Frames {
    pub name: String,
    pub frames: BTreeMap<u64, Vec<Value>>,
    /// Frames published in the world frame (`"frame": "world"`, ipc layout 3): their
    /// `sensor_to_world` (row-major 4x4). The truth is in the sensor frame, so these
    /// persons are moved back into it before they are compared.
    pub to_world: BTreeMap<u64, [f32; 16]>,
}

/// A body given in the world frame, moved into the sensor frame of `m` (p_world = R p + t):
/// joints p -> R^T (p - t), the global orientation G0 -> R^T G0, and SMPL's translation so
/// that the shaped rest pelvis j0 + trans moves like a point.
fn body_to_sensor(b: &mut Body, m: &[f32; 16], model: &BodyModel) {
    let r = [[m[0], m[1], m[2]], [m[4], m[5], m[6]], [m[8], m[9], m[10]]];
    let t = [m[3], m[7], m[11]];
    let back = |p: [f32; 3]| -> [f32; 3] {
        let d = [p[0] - t[0], p[1] - t[1], p[2] - t[2]];
        std::array::from_fn(|i| r[0][i] * d[0] + r[1][i] * d[1] + r[2][i] * d[2])
    };
    for j in b.joints.iter_mut() {
        *j = back(*j);
    }
    let j0 = model.rest_joints(&b.betas)[0];
    let root = back([j0[0] + b.trans[0], j0[1] + b.trans[1], j0[2] + b.trans[2]]);
    b.trans = [root[0] - j0[0], root[1] - j0[1], root[2] - j0[2]];
    let g = b.pose[0];
    b.pose[0] =
        std::array::from_fn(|i| std::array::from_fn(|k| (0..3).map(|q| r[q][i] * g[q][k]).sum()));
}

impl Frames {
    /// Parses every person of frame `fid` that `keep` selects; an error names the file and
    /// the frame.
    fn bodies(&self, fid: u64, keep: impl Fn(&Value) -> bool) -> Result<Vec<Body>, String> {
        let persons = self.frames.get(&fid).map(Vec::as_slice).unwrap_or(&[]);
        persons
            .iter()
            .filter(|p| keep(p))
            .map(|p| parse_person(p).map_err(|e| format!("{}: frame {fid}: {e}", self.name)))
            .collect()
    }
}

/// Frames of a jsonl file: frame_id -> persons.
pub fn read_frames(path: &std::path::Path) -> Result<Frames, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = BTreeMap::new();
    let mut to_world = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: Value =
            serde_json::from_str(line).map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))?;
        let id = v["frame_id"]
            .as_u64()
            .ok_or_else(|| format!("{}:{}: no frame_id", path.display(), i + 1))?;
        if v["frame"].as_str() == Some("world") {
            let m = floats(&v["sensor_to_world"], 16, "sensor_to_world")
                .map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))?;
            to_world.insert(id, std::array::from_fn(|k| m[k]));
        }
        let persons = v["persons"].as_array().cloned().unwrap_or_default();
        out.insert(id, persons);
    }
    Ok(Frames {
        name: path.display().to_string(),
        frames: out,
        to_world,
    })
}

fn mean_dist_mm(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
    let s: f64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| {
            (((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)) as f64).sqrt()
        })
        .sum();
    s / a.len().max(1) as f64 * 1000.0
}

/// Computes the report. `min_points`: true people with fewer points are not scored.
pub fn evaluate(
    results: &Frames,
    truth: &Frames,
    body: &BodyModel,
    match_dist: f32,
    min_points: u64,
    fps: f64,
) -> Result<PoseReport, String> {
    let mut r = PoseReport::default();
    let mut sums = [0f64; 7];
    let (mut out_a, mut out_b) = (body.new_output(true), body.new_output(true));
    let mut tracks: BTreeMap<u64, Vec<(u64, [[f32; 3]; NUM_JOINTS])>> = BTreeMap::new();
    for &fid in truth.frames.keys() {
        r.frames += 1;
        let truth_bodies =
            truth.bodies(fid, |p| p["num_points"].as_u64().unwrap_or(0) >= min_points)?;
        let mut preds = results.bodies(fid, |_| true)?;
        if let Some(m) = results.to_world.get(&fid) {
            for p in preds.iter_mut() {
                body_to_sensor(p, m, body);
            }
        }
        for p in &preds {
            tracks.entry(p.track_id).or_default().push((fid, p.joints));
        }
        // Greedy matching on the ground plane, nearest pairs first.
        let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
        for (i, p) in preds.iter().enumerate() {
            for (k, t) in truth_bodies.iter().enumerate() {
                let d =
                    ((p.trans[0] - t.trans[0]).powi(2) + (p.trans[1] - t.trans[1]).powi(2)).sqrt();
                if d <= match_dist {
                    pairs.push((d, i, k));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (mut used_p, mut used_t) = (vec![false; preds.len()], vec![false; truth_bodies.len()]);
        for (_, i, k) in pairs {
            if used_p[i] || used_t[k] {
                continue;
            }
            used_p[i] = true;
            used_t[k] = true;
            let (p, t) = (&preds[i], &truth_bodies[k]);
            body.forward(&t.pose, &t.betas, t.trans, &mut out_b);
            let true_rot = out_b.rotations;
            let true_j = out_b.joints;
            let true_v = out_b.vertices.clone();
            for (slot, (betas, trans)) in [
                (0usize, (t.betas, t.trans)),
                (1, (p.betas, t.trans)),
                (2, (p.betas, p.trans)),
            ] {
                body.forward(&p.pose, &betas, trans, &mut out_a);
                sums[slot] += mean_dist_mm(&out_a.joints, &true_j);
                sums[3 + slot] += mean_dist_mm(&out_a.vertices, &true_v);
                if slot == 2 {
                    let ang: f64 = (0..NUM_JOINTS)
                        .map(|j| {
                            angle_between(&out_a.rotations[j], &true_rot[j]).to_degrees() as f64
                        })
                        .sum();
                    sums[6] += ang / NUM_JOINTS as f64;
                }
            }
            r.matched += 1;
        }
        r.unmatched_predictions += used_p.iter().filter(|u| !**u).count();
        r.missed_people += used_t.iter().filter(|u| !**u).count();
    }
    let n = r.matched.max(1) as f64;
    r.j_err_p_mm = sums[0] / n;
    r.j_err_ps_mm = sums[1] / n;
    r.j_err_pst_mm = sums[2] / n;
    r.v_err_p_mm = sums[3] / n;
    r.v_err_ps_mm = sums[4] / n;
    r.v_err_pst_mm = sums[5] / n;
    r.ang_err_deg = sums[6] / n;
    // Jitter over runs of consecutive frames of each predicted track.
    let (mut jsum, mut jn) = (0f64, 0usize);
    for seq in tracks.values() {
        for w in seq.windows(4) {
            if w[3].0 != w[0].0 + 3 {
                continue;
            }
            for j in 0..NUM_JOINTS {
                let d: f64 = (0..3)
                    .map(|c| {
                        let x = |k: usize| w[k].1[j][c] as f64;
                        let third = x(3) - 3.0 * x(2) + 3.0 * x(1) - x(0);
                        third * third
                    })
                    .sum::<f64>()
                    .sqrt();
                jsum += d * fps.powi(3);
                jn += 1;
            }
        }
    }
    r.jitter_m_s3 = if jn > 0 { jsum / jn as f64 } else { 0.0 };
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rotation::IDENTITY;

    fn person(track: u64, aa0: [f32; 3], trans: [f32; 3], body: &BodyModel) -> Value {
        let mut pose = [IDENTITY; NUM_JOINTS];
        pose[0] = axis_angle_to_matrix(aa0);
        let betas = [0.0; NUM_BETAS];
        let mut out = body.new_output(false);
        body.forward(&pose, &betas, trans, &mut out);
        let mut aa = vec![0.0f32; 72];
        aa[..3].copy_from_slice(&aa0);
        serde_json::json!({
            "track_id": track, "num_points": 500, "pose_aa": aa, "betas": betas,
            "translation": trans, "joints": out.joints,
        })
    }

    #[test]
    fn known_offsets_and_rotations_give_known_errors() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/body/open-body.npz");
        let body = BodyModel::load(&path).unwrap();
        let mut truth = Frames::default();
        let mut res = Frames::default();
        for f in 0..5u64 {
            truth
                .frames
                .insert(f, vec![person(1, [0.0, 0.0, 0.0], [1.0, 2.0, 0.0], &body)]);
            // Same pose, translated by 3 cm: P and PS are exact, PST is 30 mm everywhere.
            res.frames
                .insert(f, vec![person(7, [0.0, 0.0, 0.0], [1.03, 2.0, 0.0], &body)]);
        }
        let r = evaluate(&res, &truth, &body, 1.0, 10, 10.0).unwrap();
        assert_eq!(r.matched, 5);
        assert!(r.j_err_p_mm < 1e-3 && r.j_err_ps_mm < 1e-3, "{r:?}");
        assert!(
            (r.j_err_pst_mm - 30.0).abs() < 0.01 && (r.v_err_pst_mm - 30.0).abs() < 0.01,
            "{r:?}"
        );
        assert!(r.ang_err_deg < 1e-3);
        assert!(r.jitter_m_s3 < 1e-6, "a still body has no jitter");
        // A 90 degree turn of the whole body: every global rotation is 90 degrees off.
        for f in 0..5u64 {
            res.frames.insert(
                f,
                vec![person(
                    7,
                    [0.0, 0.0, std::f32::consts::FRAC_PI_2],
                    [1.0, 2.0, 0.0],
                    &body,
                )],
            );
        }
        let r = evaluate(&res, &truth, &body, 1.0, 10, 10.0).unwrap();
        assert!((r.ang_err_deg - 90.0).abs() < 0.01, "{r:?}");
        // Too far away to match: counted, not scored.
        res.frames
            .insert(0, vec![person(7, [0.0; 3], [5.0, 5.0, 0.0], &body)]);
        let r = evaluate(&res, &truth, &body, 1.0, 10, 10.0).unwrap();
        assert_eq!(
            (r.matched, r.unmatched_predictions, r.missed_people),
            (4, 1, 1)
        );
    }

    #[test]
    fn world_frame_results_are_scored_in_the_sensor_frame() {
        // The daemon publishes in the world frame of a pitched, rolled mount 4 m up; the
        // truth is in the sensor frame. The same bodies must score (almost) zero error.
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/body/open-body.npz");
        let body = BodyModel::load(&path).unwrap();
        let s2w = crate::sim::geom::Rigid::from_ypr([0.0, 0.0, 4.0], 0.0, 0.12, -0.04);
        let m = s2w.to_matrix4();
        let (mut truth, mut res) = (Frames::default(), Frames::default());
        let aa_s = [0.3f32, -0.2, 1.0];
        let trans_s = [6.0f32, -1.0, -3.0];
        truth
            .frames
            .insert(0, vec![person(1, aa_s, trans_s, &body)]);
        // The same person in the world frame: G0 -> R G0, j0 + trans moves as a point.
        let betas = [0.0; NUM_BETAS];
        let j0 = body.rest_joints(&betas)[0];
        let root = s2w.apply([j0[0] + trans_s[0], j0[1] + trans_s[1], j0[2] + trans_s[2]]);
        let trans_w = [root[0] - j0[0], root[1] - j0[1], root[2] - j0[2]];
        let g_w = crate::body::rotation::mat_mul(&s2w.r, &axis_angle_to_matrix(aa_s));
        let aa_w = crate::body::rotation::matrix_to_axis_angle(&g_w);
        let mut p = person(2, aa_w, trans_w, &body);
        let j: Vec<[f32; 3]> = serde_json::from_value(p["joints"].clone()).unwrap();
        let want: Vec<[f32; 3]> =
            serde_json::from_value(truth.frames[&0][0]["joints"].clone()).unwrap();
        assert!(
            (s2w.apply(want[15])[2] - j[15][2]).abs() < 1e-4,
            "the world copy is consistent"
        );
        p["joints"] = serde_json::json!(j);
        res.frames.insert(0, vec![p]);
        // Scored as if in the sensor frame it is far off (4 m of height alone) ...
        let r = evaluate(&res, &truth, &body, 10.0, 10, 10.0).unwrap();
        assert!(r.matched == 0 || r.j_err_pst_mm > 500.0, "{r:?}");
        // ... and with its transform it is the truth.
        res.to_world.insert(0, m);
        let r = evaluate(&res, &truth, &body, 1.0, 10, 10.0).unwrap();
        assert_eq!(r.matched, 1);
        assert!(r.j_err_pst_mm < 0.5 && r.ang_err_deg < 0.05, "{r:?}");
    }

    #[test]
    fn malformed_persons_are_errors_naming_file_frame_and_field() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/body/open-body.npz");
        let body = BodyModel::load(&path).unwrap();
        let good = person(1, [0.0; 3], [1.0, 2.0, 0.0], &body);
        let truth = Frames {
            name: "truth.jsonl".into(),
            frames: BTreeMap::from([(4, vec![good.clone()])]),
            ..Frames::default()
        };
        let mut bad_number = good.clone();
        bad_number["betas"][3] = Value::String("x".into());
        let mut short = good.clone();
        short["translation"] = serde_json::json!([1.0, 2.0]);
        let mut no_track = good.clone();
        no_track.as_object_mut().unwrap().remove("track_id");
        for (p, want) in [
            (bad_number, "betas: \"x\" is not a number"),
            (short, "translation has 2 numbers, expected 3"),
            (no_track, "without a track_id"),
        ] {
            let res = Frames {
                name: "results.jsonl".into(),
                frames: BTreeMap::from([(4, vec![p])]),
                ..Frames::default()
            };
            let e = evaluate(&res, &truth, &body, 1.0, 10, 10.0).unwrap_err();
            assert!(
                e.starts_with("results.jsonl: frame 4: ") && e.contains(want),
                "{e}"
            );
        }
    }
}
