//! The network in tract gives what onnxruntime gives (the reference runtime of the training
//! side) on the same preprocessed windows, and preprocessing in Rust matches training's.
//! The model and reference outputs come from training/tools/inference_reference.py, which the
//! README's test command runs; set LIVEHPS_REQUIRE_REFERENCE=1 to fail when they are missing.
#![cfg(feature = "inference")]

use livehps::inference::fps::{FpsScratch, NUM_FPS, sample_window};
use livehps::inference::model::{Network, TrackEstimate};
use livehps::npy::NpyArray;
use std::path::PathBuf;

fn dir() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/inference-ref");
    if d.join("model.onnx").exists() {
        Some(d)
    } else if std::env::var_os("LIVEHPS_REQUIRE_REFERENCE").is_some() {
        panic!(
            "{}: no inference reference (run training/tools/inference_reference.py)",
            d.display()
        );
    } else {
        eprintln!("skipping: no inference reference at {}", d.display());
        None
    }
}

fn load(d: &PathBuf, name: &str) -> NpyArray {
    let p = d.join(format!("{name}.npy"));
    NpyArray::parse(&std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

#[test]
fn tract_matches_onnxruntime_and_preprocessing_matches_training() {
    let Some(d) = dir() else { return };
    // Raw windows (B, T, P, 3) with per-frame counts (B, T), as the dataset stores them.
    let raw = load(&d, "raw_points");
    let counts = load(&d, "num_points").to_i64().unwrap();
    let (b, t, p) = (raw.shape[0], raw.shape[1], raw.shape[2]);
    let raw = raw.to_f32();
    let mut scratch = FpsScratch::new(p);
    let mut pts = vec![[0f32; 3]; b * t * NUM_FPS];
    let mut loc = vec![[0f32; 3]; b * t];
    for w in 0..b {
        let frames: Vec<Vec<[f32; 3]>> = (0..t)
            .map(|f| {
                let n = counts[w * t + f] as usize;
                (0..n)
                    .map(|i| {
                        let o = ((w * t + f) * p + i) * 3;
                        [raw[o], raw[o + 1], raw[o + 2]]
                    })
                    .collect()
            })
            .collect();
        sample_window(
            frames.iter().map(|f| f.as_slice()),
            &mut scratch,
            &mut pts[w * t * NUM_FPS..(w + 1) * t * NUM_FPS],
            &mut loc[w * t..(w + 1) * t],
        );
    }
    // Same sampled, centred points and means as the Python preprocessing.
    let want_pts = load(&d, "points").to_f32();
    let want_loc = load(&d, "loc").to_f32();
    let flat: Vec<f32> = pts.iter().flatten().copied().collect();
    let bad = flat.iter().zip(&want_pts).filter(|(a, b)| a != b).count();
    assert_eq!(
        bad,
        0,
        "{bad} of {} preprocessed coordinates differ from training's",
        flat.len()
    );
    let flat_loc: Vec<f32> = loc.iter().flatten().copied().collect();
    assert_eq!(flat_loc, want_loc);

    let mut net = Network::load(&d.join("model.onnx"), 4).unwrap();
    assert_eq!(net.window(), t);
    let mut out = vec![TrackEstimate::ZERO; b];
    net.run(&pts, b, &mut out).unwrap();
    let joints = load(&d, "joints").to_f32();
    let pose6d = load(&d, "pose6d").to_f32();
    let betas = load(&d, "betas").to_f32();
    let bias = load(&d, "trans_bias").to_f32();
    let mut worst = 0f32;
    for w in 0..b {
        let last = w * t + t - 1;
        for j in 0..24 {
            for c in 0..3 {
                worst = worst.max((out[w].joints[j][c] - joints[(last * 24 + j) * 3 + c]).abs());
            }
            for c in 0..6 {
                worst = worst.max((out[w].pose6d[j][c] - pose6d[(last * 24 + j) * 6 + c]).abs());
            }
        }
        for k in 0..10 {
            worst = worst.max((out[w].betas[k] - betas[w * 10 + k]).abs());
        }
        for c in 0..3 {
            worst = worst.max((out[w].trans_bias[c] - bias[last * 3 + c]).abs());
        }
    }
    assert!(
        worst <= 1e-4,
        "tract and onnxruntime differ by up to {worst}"
    );
    eprintln!("tract vs onnxruntime: max abs difference {worst:.2e} over {b} windows");
}

#[test]
fn a_missing_or_wrong_model_is_a_clear_error() {
    let e = Network::load(std::path::Path::new("/nonexistent/model.onnx"), 1)
        .err()
        .unwrap();
    assert!(
        e.to_string().contains("/nonexistent/model.onnx") && e.to_string().contains("not found"),
        "{e}"
    );
    let junk = std::env::temp_dir().join(format!("livehps-junk-{}.onnx", std::process::id()));
    std::fs::write(&junk, b"not onnx").unwrap();
    let e = Network::load(&junk, 1).err().unwrap();
    assert!(e.to_string().contains("not a loadable ONNX model"), "{e}");
    let _ = std::fs::remove_file(junk);
}

/// The streaming pair (encoder per frame, newest-frame head) in tract gives the one-file
/// model's onnxruntime outputs for each window's newest frame.
#[test]
fn split_pair_in_tract_matches_the_one_file_model_on_the_newest_frame() {
    use livehps::inference::split::SplitNetwork;
    let Some(d) = dir() else { return };
    let (enc, head) = (d.join("model.encoder.onnx"), d.join("model.head.onnx"));
    assert!(
        enc.exists() && head.exists(),
        "{}: inference_reference.py writes the split pair too",
        d.display()
    );
    let pts = load(&d, "points");
    let (b, t) = (pts.shape[0], pts.shape[1]);
    let pts: Vec<[f32; 3]> = pts
        .to_f32()
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    let pose = d.join("model.posehead.onnx");
    // Encoder batches of at most 4 frames: the windows' frames run in several batches.
    let mut net = SplitNetwork::load(&enc, &head, Some(&pose), 4, 2).unwrap();
    assert!(net.has_pose_head());
    assert_eq!(net.window(), t);
    let (c, k) = (net.feature_dim(), net.token_dim());
    let mut feat = vec![0f32; b * t * c];
    let mut tok = vec![0f32; b * t * NUM_FPS * k];
    net.encode(&pts, b * t, &mut feat, &mut tok).unwrap();
    // The head takes each window's newest frame's tokens only.
    let newest: Vec<f32> = (0..b)
        .flat_map(|w| {
            let f = w * t + t - 1;
            tok[f * NUM_FPS * k..(f + 1) * NUM_FPS * k].to_vec()
        })
        .collect();
    let mut out = vec![TrackEstimate::ZERO; b];
    net.head(&feat, &newest, b, true, &mut out).unwrap();
    assert!(out.iter().all(|e| e.betas_fresh));
    // The pose head gives the same pose and translation and leaves the betas alone.
    let mut pose_only = out.clone();
    pose_only.iter_mut().for_each(|e| e.betas = [7.0; 10]);
    net.head(&feat, &newest, b, false, &mut pose_only).unwrap();
    for (p, o) in pose_only.iter().zip(&out) {
        assert!(!p.betas_fresh && p.betas == [7.0; 10]);
        let d = p
            .joints
            .iter()
            .flatten()
            .zip(o.joints.iter().flatten())
            .chain(p.pose6d.iter().flatten().zip(o.pose6d.iter().flatten()))
            .chain(p.trans_bias.iter().zip(&o.trans_bias))
            .map(|(x, y)| (x - y).abs())
            .fold(0f32, f32::max);
        assert!(d <= 1e-5, "pose head and full head differ by {d}");
    }
    let joints = load(&d, "joints").to_f32();
    let pose6d = load(&d, "pose6d").to_f32();
    let betas = load(&d, "betas").to_f32();
    let bias = load(&d, "trans_bias").to_f32();
    let mut worst = 0f32;
    for w in 0..b {
        let last = w * t + t - 1;
        for j in 0..24 {
            for x in 0..3 {
                worst = worst.max((out[w].joints[j][x] - joints[(last * 24 + j) * 3 + x]).abs());
            }
            for x in 0..6 {
                worst = worst.max((out[w].pose6d[j][x] - pose6d[(last * 24 + j) * 6 + x]).abs());
            }
        }
        for x in 0..10 {
            worst = worst.max((out[w].betas[x] - betas[w * 10 + x]).abs());
        }
        for x in 0..3 {
            worst = worst.max((out[w].trans_bias[x] - bias[last * 3 + x]).abs());
        }
    }
    assert!(
        worst <= 1e-4,
        "split pair in tract and the one-file model differ by {worst}"
    );
    eprintln!("split pair vs one-file onnxruntime: max abs difference {worst:.2e}");
}
