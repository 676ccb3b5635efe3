//! Simulate -> pcap -> decode: the decoded ranges are exactly the simulated ones, the decoded
//! XYZ lies within 1 mm of the rays' true hits (the profile's own resolution for the 8 mm
//! profiles), and truth.jsonl's point counts are the pixels that hit each person.

use livehps::body::rotation::axis_angle_to_matrix;
use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::npy::NpyArray;
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::lut::XyzLut;
use livehps::ouster::metadata::SensorInfo;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::sim::frame::{PERSON_BASE, SceneSim};
use livehps::sim::record::record;
use livehps::sim::scene::SceneSpec;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("livehps-sim-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The small test scene with `[sensor]` keys overridden.
fn spec(extra_sensor: &str) -> SceneSpec {
    let path = root().join("scenes/test-small.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text.replace("[sensor]\n", &format!("[sensor]\n{extra_sensor}\n"));
    let text = text.replace("profile = \"RNG19_RFL8_SIG16_NIR16\"\n", "");
    SceneSpec::parse(&text, &path).unwrap()
}

struct Decoded {
    info: SensorInfo,
    ranges: Vec<Vec<u32>>,
    complete: Vec<bool>,
}

fn decode(dir: &Path) -> Decoded {
    let info = SensorInfo::from_file(&dir.join("metadata.json")).unwrap();
    let mut set = SensorSet::new(vec![info.clone()], DecodeOptions::default()).unwrap();
    let mut reader = PcapReader::open(dir.join("capture.pcap")).unwrap();
    let (mut ranges, mut complete) = (Vec::new(), Vec::new());
    let mut on = |_: usize, ev: SensorEvent<'_>| {
        if let SensorEvent::Scan(s) = ev {
            ranges.push(s.range.to_vec());
            complete.push(s.complete);
        }
    };
    loop {
        match reader.next().unwrap() {
            Next::Datagram(d) => set.push(&d, &mut on),
            Next::Idle => continue,
            Next::End => break,
        }
    }
    set.flush(&mut on);
    assert_eq!(
        set.stats(0).dropped(),
        0,
        "no packet may be rejected: {:?}",
        set.stats(0)
    );
    Decoded {
        info,
        ranges,
        complete,
    }
}

fn round_trip(profile: &str, window: Option<[usize; 2]>, xyz_tol_m: f32) {
    let mut extra = format!("profile = \"{profile}\"\nnoise = {{ range_noise_m = 0.0 }}\n");
    if let Some([a, b]) = window {
        extra += &format!("column_window = [{a}, {b}]\n");
    }
    let spec = spec(&extra);
    let dir = tmp(profile);
    let body = root().join("models/body/open-body.npz");
    let mut sim = SceneSim::new(&spec, &body).unwrap();
    let ip = "127.0.0.1".parse().unwrap();
    let summary = record(&mut sim, &dir, None, false, ip, ip, true).unwrap();
    assert!(summary.imu_packets > 0);
    let dec = decode(&dir);
    assert_eq!(
        dec.ranges.len(),
        sim.frames,
        "{profile}: one scan per frame"
    );
    assert!(
        dec.complete.iter().all(|c| *c),
        "{profile}: every scan complete"
    );
    let lut = XyzLut::new(&dec.info, false);
    let mut sim2 = SceneSim::new(&spec, &body).unwrap();
    let (w, h) = (sim2.info.columns_per_frame, sim2.info.pixels_per_column);
    let mut returns = 0usize;
    for (k, got) in dec.ranges.iter().enumerate() {
        sim2.step(k);
        for p in 0..w * h {
            let (row, col) = (p / w, p % w);
            let want = if sim2.info.in_window(col) {
                sim2.returns.pixels[p].range
            } else {
                0
            };
            assert_eq!(got[p], want, "{profile} frame {k} pixel ({row}, {col})");
            if want == 0 {
                continue;
            }
            returns += 1;
            let t = sim2.hits().t[p];
            let (o, d) = (sim2.rays.origin[p], sim2.rays.dir[p]);
            let hit = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
            let q = lut.point(row, col, got[p]);
            let err = (0..3).map(|i| (q[i] - hit[i]).powi(2)).sum::<f32>().sqrt();
            assert!(
                err <= xyz_tol_m,
                "{profile} frame {k} pixel ({row}, {col}): xyz off by {err} m"
            );
        }
    }
    assert!(
        returns > 1000 * sim.frames / 2,
        "{profile}: the scene must produce returns ({returns})"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rng19_ranges_exact_and_xyz_within_1mm() {
    round_trip("RNG19_RFL8_SIG16_NIR16", None, 1e-3);
}

#[test]
fn legacy_ranges_exact_and_xyz_within_1mm() {
    round_trip("LEGACY", None, 1e-3);
}

#[test]
fn low_rate_profile_ranges_exact_and_xyz_within_its_8mm_step() {
    round_trip("RNG15_RFL8_NIR8", None, 4.5e-3);
}

#[test]
fn column_window_sends_only_its_columns() {
    round_trip("RNG19_RFL8_SIG16_NIR16", Some([100, 300]), 1e-3);
}

/// truth.jsonl's num_points equals the pixels labelled with that person, those pixels have
/// returns in the decoded capture, their points lie on the person's mesh, and the truth's
/// joints are what the body model gives for the truth's pose, shape and translation.
#[test]
fn truth_point_counts_and_bodies_agree_with_the_capture() {
    let spec = spec("noise = { range_noise_m = 0.0 }\n");
    let dir = tmp("truth");
    let body = root().join("models/body/open-body.npz");
    let mut sim = SceneSim::new(&spec, &body).unwrap();
    let ip = "127.0.0.1".parse().unwrap();
    record(&mut sim, &dir, None, true, ip, ip, false).unwrap();
    let dec = decode(&dir);
    let labels = NpyArray::parse(&std::fs::read(dir.join("labels.npy")).unwrap()).unwrap();
    let (w, h) = (dec.info.columns_per_frame, dec.info.pixels_per_column);
    assert_eq!(labels.shape, vec![sim.frames, h, w]);
    let labels = labels.to_i64().unwrap();
    let truth: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("truth.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(truth.len(), sim.frames);
    let lut = XyzLut::new(&dec.info, false);
    let mut sim2 = SceneSim::new(&spec, &body).unwrap();
    let model = livehps::body::BodyModel::load(&body).unwrap();
    let mut out = model.new_output(false);
    for (k, t) in truth.iter().enumerate() {
        sim2.step(k);
        let persons = t["persons"].as_array().unwrap();
        assert_eq!(persons.len(), 2);
        for p in persons {
            let id = p["track_id"].as_u64().unwrap() as i64;
            let n = p["num_points"].as_u64().unwrap() as usize;
            let label = PERSON_BASE as i64 + id - 1;
            let frame = &labels[k * w * h..(k + 1) * w * h];
            let pixels: Vec<usize> = (0..w * h).filter(|&i| frame[i] == label).collect();
            assert_eq!(pixels.len(), n, "frame {k} person {id}");
            let listed: Vec<usize> = p["pixels"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as usize)
                .collect();
            assert_eq!(
                listed, pixels,
                "frame {k} person {id}: truth pixels are the labelled ones, sorted"
            );
            assert!(
                n > 20,
                "frame {k} person {id}: the test needs points on the person ({n})"
            );
            let verts = &sim2.people[id as usize - 1].vertices;
            for &i in &pixels {
                assert_ne!(dec.ranges[k][i], 0, "a person pixel must have a return");
                let q = lut.point(i / w, i % w, dec.ranges[k][i]);
                let d = verts
                    .iter()
                    .map(|v| (0..3).map(|c| (v[c] - q[c]).powi(2)).sum::<f32>())
                    .fold(f32::MAX, f32::min);
                assert!(
                    d.sqrt() < 0.04,
                    "frame {k} person {id}: point {q:?} is {} m from the mesh",
                    d.sqrt()
                );
            }
            // Joints = FK(pose, betas) + trans, sensor frame.
            let aa: Vec<f32> = p["pose_aa"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect();
            let pose = std::array::from_fn(|j| {
                axis_angle_to_matrix([aa[3 * j], aa[3 * j + 1], aa[3 * j + 2]])
            });
            let betas: [f32; 10] = std::array::from_fn(|b| p["betas"][b].as_f64().unwrap() as f32);
            let tr: [f32; 3] =
                std::array::from_fn(|c| p["translation"][c].as_f64().unwrap() as f32);
            model.forward(&pose, &betas, tr, &mut out);
            for j in 0..24 {
                for c in 0..3 {
                    let want = p["joints"][j][c].as_f64().unwrap() as f32;
                    assert!(
                        (out.joints[j][c] - want).abs() < 1e-3,
                        "frame {k} person {id} joint {j}"
                    );
                }
            }
        }
        // Every person-labelled pixel belongs to a person in the truth.
        let frame = &labels[k * w * h..(k + 1) * w * h];
        let labelled = frame
            .iter()
            .filter(|&&l| (PERSON_BASE as i64..2000).contains(&l))
            .count();
        let total: u64 = persons
            .iter()
            .map(|p| p["num_points"].as_u64().unwrap())
            .sum();
        assert_eq!(labelled as u64, total, "frame {k}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
