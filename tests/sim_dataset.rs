//! The training dataset: manifest and shard layout as the loader expects them, the split by
//! subject, truth that the body model reproduces, nearest vertices that are the mesh's
//! nearest, and determinism from the seed.

use livehps::body::BodyModel;
use livehps::body::npz::Npz;
use livehps::body::rotation::axis_angle_to_matrix;
use livehps::sim::dataset::sequence::Augment;
use livehps::sim::dataset::{DatasetOptions, generate};
use livehps::sim::sensor::SensorModel;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Three clips of three subjects, long enough for T = 8 at 10 Hz.
fn mocap_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("livehps-sim-mocap-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let src = root().join("../shared/data/cmu-mocap");
    for f in ["05_01.bvh", "06_01.bvh", "10_04.bvh", "MANIFEST.tsv"] {
        std::fs::copy(src.join(f), d.join(f)).unwrap();
    }
    d
}

fn options(out: &Path, mocap: &Path) -> DatasetOptions {
    DatasetOptions {
        out: out.to_path_buf(),
        sequences: 20,
        frames: 8,
        fps: 10.0,
        max_points: 64,
        seed: 11,
        val_subjects: vec!["6".into()],
        test_subjects: vec!["10".into()],
        mocap_dir: mocap.to_path_buf(),
        body_model: root().join("models/body/open-body.npz"),
        prod_line: "OS-1-64".into(),
        beams: 64,
        mode: "1024x10".into(),
        per_shard: 8,
        augment: Augment {
            max_distance_m: 12.0,
            noise_prob: 0.5,
            crop_prob: 0.5,
            ..Augment::default()
        },
        sensor: SensorModel::default(),
        speeds: vec![1.0],
    }
}

fn f32s(z: &mut Npz, k: &str) -> (Vec<usize>, Vec<f32>) {
    let a = z.array(k).unwrap();
    (
        a.shape.clone(),
        a.to_f64().into_iter().map(|x| x as f32).collect(),
    )
}

fn i64s(z: &mut Npz, k: &str) -> (Vec<usize>, Vec<i64>) {
    let a = z.array(k).unwrap();
    (a.shape.clone(), a.to_i64().unwrap())
}

#[test]
fn dataset_layout_split_truth_and_determinism() {
    let mocap = mocap_dir();
    let out = std::env::temp_dir().join(format!("livehps-sim-ds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let o = options(&out, &mocap);
    let s = generate(&o).unwrap();
    assert_eq!(s.counts, [16, 2, 2]);
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["format"], "livehps-seq-v2");
    assert_eq!(m["T"], 8);
    assert_eq!(m["max_points"], 64);
    assert_eq!(m["subjects"]["test"], serde_json::json!(["10"]));
    assert_eq!(m["counts"]["train"], 16);
    let names: Vec<String> = m["subject_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap().to_string())
        .collect();
    let shards = m["shards"].as_array().unwrap();
    let total: u64 = shards.iter().map(|s| s["n"].as_u64().unwrap()).sum();
    assert_eq!(total, 20);
    assert_eq!(shards[0]["file"], "train-00000.npz");
    let model = BodyModel::load(root().join("models/body/open-body.npz")).unwrap();
    let mut out_body = model.new_output(true);
    let (t, p) = (8usize, 64usize);
    let mut points_seen = 0usize;
    for sh in shards {
        let split = sh["split"].as_str().unwrap();
        let n = sh["n"].as_u64().unwrap() as usize;
        let mut z = Npz::open(&out.join(sh["file"].as_str().unwrap())).unwrap();
        let (shape, pts) = f32s(&mut z, "points");
        assert_eq!(shape, vec![n, t, p, 3]);
        let (_, nv) = f32s(&mut z, "nearest_vertex");
        let (shape, num) = i64s(&mut z, "num_points");
        assert_eq!(shape, vec![n, t]);
        let (_, tru) = i64s(&mut z, "true_points");
        let (_, noise) = i64s(&mut z, "is_noise");
        let (shape, pose) = f32s(&mut z, "pose");
        assert_eq!(shape, vec![n, t, 24, 3]);
        let (_, betas) = f32s(&mut z, "betas");
        let (_, trans) = f32s(&mut z, "trans");
        let (_, joints) = f32s(&mut z, "joints");
        let (_, subj) = i64s(&mut z, "subject");
        let (_, dist) = f32s(&mut z, "distance");
        let (shape, s2w) = f32s(&mut z, "sensor_to_world");
        assert_eq!(shape, vec![n, 4, 4]);
        assert_eq!(i64s(&mut z, "clip").1.len(), n);
        assert_eq!(i64s(&mut z, "start_frame").1.len(), n);
        for i in 0..n {
            let sname = &names[subj[i] as usize];
            match split {
                "test" => assert_eq!(sname, "10"),
                "val" => assert_eq!(sname, "6"),
                _ => assert_eq!(sname, "5", "train holds only the remaining subject"),
            }
            assert!((1.0..14.0).contains(&dist[i]), "distance {}", dist[i]);
            // The mount drawn from the defaults: 1-6 m high, pitched 0-20 deg down, rolled
            // +-5 deg; the world frame is gravity-aligned (z up), so the sensor's z axis
            // (third column) is tilted from the world's by at most those two angles.
            let m = &s2w[i * 16..(i + 1) * 16];
            assert!((1.0..=6.0).contains(&m[11]), "sensor height {}", m[11]);
            let tilt = m[10].clamp(-1.0, 1.0).acos().to_degrees();
            assert!(tilt <= 20.7, "sensor tilt {tilt} deg");
            // Pitched down: the sensor's +x points at or below the horizon.
            assert!(m[8] <= 1e-6, "x axis z component {}", m[8]);
            let b: [f32; 10] = std::array::from_fn(|k| betas[i * 10 + k]);
            for f in 0..t {
                let fi = i * t + f;
                let k = num[fi] as usize;
                assert!(
                    k <= p && k as i64 <= tru[fi] + (tru[fi] / 10 + 2),
                    "stored {k} true {}",
                    tru[fi]
                );
                let pose_m = std::array::from_fn(|j| {
                    let o = (fi * 24 + j) * 3;
                    axis_angle_to_matrix([pose[o], pose[o + 1], pose[o + 2]])
                });
                let tr = [trans[fi * 3], trans[fi * 3 + 1], trans[fi * 3 + 2]];
                model.forward(&pose_m, &b, tr, &mut out_body);
                for j in 0..24 {
                    for c in 0..3 {
                        let d = (out_body.joints[j][c] - joints[(fi * 24 + j) * 3 + c]).abs();
                        assert!(d < 1e-3, "joints = FK(pose, betas) + trans: off by {d}");
                    }
                }
                for q in 0..p {
                    let o = (fi * p + q) * 3;
                    let (pt, v) = (
                        [pts[o], pts[o + 1], pts[o + 2]],
                        [nv[o], nv[o + 1], nv[o + 2]],
                    );
                    if q >= k {
                        assert!(pt == [0.0; 3] && v == [0.0; 3], "padding is zero");
                        continue;
                    }
                    points_seen += 1;
                    // The stored nearest vertex is the posed mesh's nearest one.
                    let d2 = |a: [f32; 3]| (0..3).map(|c| (a[c] - pt[c]).powi(2)).sum::<f32>();
                    let best = out_body
                        .vertices
                        .iter()
                        .map(|v| d2(*v))
                        .fold(f32::MAX, f32::min);
                    assert!(
                        (d2(v) - best).abs() < 1e-5,
                        "nearest vertex {} vs brute {}",
                        d2(v),
                        best
                    );
                    if noise[fi * p + q] == 0 {
                        assert!(
                            best.sqrt() < 0.06,
                            "a person point lies on the body ({} m off)",
                            best.sqrt()
                        );
                    }
                }
            }
        }
    }
    assert!(
        points_seen > 1000,
        "the test must see points ({points_seen})"
    );
    // Same seed, same bytes.
    let out2 = out.with_extension("again");
    let _ = std::fs::remove_dir_all(&out2);
    generate(&options(&out2, &mocap)).unwrap();
    for f in ["train-00000.npz", "test-00000.npz"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(out2.join(f)).unwrap(),
            "{f}"
        );
    }
    for d in [&out, &out2, &mocap] {
        let _ = std::fs::remove_dir_all(d);
    }
}
