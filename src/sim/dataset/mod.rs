//! `simulate --dataset`: per-person training sequences in npz shards with a manifest
//! (format "livehps-seq-v2", documented in .notes/dataset-format.md and scenes/README.md).
//! Clips are retargeted mocap; train, val and test are split by subject so that test
//! subjects are never seen in training.

pub mod nearest;
pub mod sequence;

use crate::body::BodyModel;
use crate::body::npz::NpzWriter;
use crate::mocap::Motion;
use crate::ouster::metadata::{SensorInfo, synthetic_sensor};
use crate::ouster::packet::LidarProfile;
use crate::sim::caster::RayTable;
use crate::sim::rng::Rng;
use crate::sim::sensor::{RangeCode, SensorModel};
use sequence::{Augment, Sequence, Setup, Workspace};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// v2: everything in the gravity-aligned world frame (docs/frames.md) instead of the sensor
/// frame, and each sequence's sensor pose (`sensor_to_world`).
pub const FORMAT: &str = "livehps-seq-v2";

#[derive(Debug, Clone, serde::Serialize)]
pub struct DatasetOptions {
    pub out: PathBuf,
    pub sequences: usize,
    pub frames: usize,
    pub fps: f64,
    pub max_points: usize,
    pub seed: u64,
    /// Subjects held out: (val, test). Empty: the default split.
    pub val_subjects: Vec<String>,
    pub test_subjects: Vec<String>,
    pub mocap_dir: PathBuf,
    pub body_model: PathBuf,
    pub prod_line: String,
    pub beams: usize,
    pub mode: String,
    pub per_shard: usize,
    pub augment: Augment,
    pub sensor: SensorModel,
    /// Playback speeds: every clip is retargeted at each (time-warp augmentation).
    pub speeds: Vec<f64>,
}

#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct DatasetError(pub String);

fn err(msg: impl Into<String>) -> DatasetError {
    DatasetError(msg.into())
}

/// A retargeted clip and who performed it.
pub struct Clip {
    pub name: String,
    pub subject: String,
    pub motion: Motion,
}

/// The subject of each clip file: MANIFEST.tsv's `subject` column where present, else the
/// part of the name before the first underscore (CMU's "NN_MM").
fn subjects_from_manifest(dir: &Path) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    let Ok(text) = std::fs::read_to_string(dir.join("MANIFEST.tsv")) else {
        return map;
    };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split('\t').collect();
    let (Some(fi), Some(si)) = (
        header.iter().position(|h| *h == "file"),
        header.iter().position(|h| *h == "subject"),
    ) else {
        return map;
    };
    for l in lines {
        let cols: Vec<&str> = l.split('\t').collect();
        if let (Some(f), Some(s)) = (cols.get(fi), cols.get(si)) {
            map.insert(f.to_string(), s.to_string());
        }
    }
    map
}

/// Loads and retargets every .bvh in `dir` (sorted by name) at `fps`, once per playback speed
/// in `speeds` (a clip at speed s is sampled every s / fps seconds of its own time and played
/// at fps: the time-warp augmentation). Clips shorter than `min_frames` at a speed are
/// skipped at that speed, and clips that fail to retarget or fail the retargeting checks
/// ([`crate::mocap::check::problem`]) are skipped with a stderr line naming the file and
/// the reason; both are counted and reported.
pub fn load_clips(
    dir: &Path,
    model: &BodyModel,
    fps: f64,
    min_frames: usize,
    speeds: &[f64],
    stop: &std::sync::atomic::AtomicBool,
) -> Result<Vec<Clip>, DatasetError> {
    let rd = std::fs::read_dir(dir).map_err(|e| err(format!("{}: {e}", dir.display())))?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bvh"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(err(format!("{}: no .bvh files", dir.display())));
    }
    let manifest = subjects_from_manifest(dir);
    let mut clips = Vec::new();
    let mut short = Vec::new();
    let mut failed = Vec::new();
    for f in files {
        // Retargeting all clips takes tens of seconds: a signal ends it between files (the
        // caller sees `stop` and returns without using the partial list).
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            break;
        }
        let file = f
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let name = file.trim_end_matches(".bvh").to_string();
        let subject = manifest
            .get(&file)
            .cloned()
            .unwrap_or_else(|| name.split('_').next().unwrap_or(&name).to_string());
        for &speed in speeds {
            let motion = match crate::mocap::retarget_file(&f, model, fps / speed) {
                Ok(m) => m,
                Err(e) => {
                    eprintln!("dataset: {}: skipped: {e}", f.display());
                    failed.push(name.clone());
                    break;
                }
            };
            // The retargeting checks (bone directions, feet, flips, twist) once per clip:
            // what they catch does not depend on the speed.
            if speed == speeds[0] {
                let c = crate::mocap::check::check(model, &motion);
                if let Some(why) = crate::mocap::check::problem(&motion, &c) {
                    eprintln!(
                        "dataset: {}: skipped: fails the retargeting checks: {why}",
                        f.display()
                    );
                    failed.push(name.clone());
                    break;
                }
            }
            let label = if speed == 1.0 {
                name.clone()
            } else {
                format!("{name}@{speed}x")
            };
            if motion.frames.len() < min_frames {
                short.push(label);
                continue;
            }
            clips.push(Clip {
                name: label,
                subject: subject.clone(),
                motion,
            });
        }
    }
    if !short.is_empty() {
        eprintln!(
            "dataset: {} clip speeds shorter than {min_frames} frames skipped: {}",
            short.len(),
            short.join(" ")
        );
    }
    if !failed.is_empty() {
        eprintln!(
            "dataset: {} clips that do not retarget or fail the checks skipped: {}",
            failed.len(),
            failed.join(" ")
        );
    }
    Ok(clips)
}

/// The default held-out subjects: for val, the subject whose usable frames are closest to
/// 10 % of all; for test, of the rest, closest to 15 % (ties by name). Deterministic.
pub fn default_split(clips: &[Clip], t: usize) -> (Vec<String>, Vec<String>) {
    let mut frames: BTreeMap<&str, usize> = BTreeMap::new();
    for c in clips {
        *frames.entry(&c.subject).or_default() += c.motion.frames.len() + 1 - t;
    }
    let total: usize = frames.values().sum();
    let pick = |share: f64, skip: Option<&str>| -> Option<String> {
        frames
            .iter()
            .filter(|(s, _)| Some(**s) != skip)
            .min_by(|a, b| {
                let da = (*a.1 as f64 - share * total as f64).abs();
                let db = (*b.1 as f64 - share * total as f64).abs();
                da.total_cmp(&db)
            })
            .map(|(s, _)| s.to_string())
    };
    let val = pick(0.10, None);
    let test = pick(0.15, val.as_deref());
    (val.into_iter().collect(), test.into_iter().collect())
}

/// Shard arrays for up to `per_shard` sequences.
#[derive(Default)]
struct Shard {
    n: usize,
    points: Vec<f32>,
    is_noise: Vec<u8>,
    num_points: Vec<i32>,
    true_points: Vec<i32>,
    nearest: Vec<f32>,
    pose: Vec<f32>,
    betas: Vec<f32>,
    trans: Vec<f32>,
    joints: Vec<f32>,
    subject: Vec<i32>,
    clip: Vec<i32>,
    start: Vec<i32>,
    distance: Vec<f32>,
    sensor_to_world: Vec<f32>,
}

impl Shard {
    fn push(&mut self, s: &Sequence, subject: i32, clip: i32, start: i32) {
        self.n += 1;
        self.points.extend(s.points.iter().flatten());
        self.is_noise.extend(&s.is_noise);
        self.num_points.extend(&s.num_points);
        self.true_points.extend(&s.true_points);
        self.nearest.extend(s.nearest_vertex.iter().flatten());
        self.pose.extend(s.pose.iter().flatten());
        self.betas.extend(s.betas);
        self.trans.extend(s.trans.iter().flatten());
        self.joints.extend(s.joints.iter().flatten());
        self.subject.push(subject);
        self.clip.push(clip);
        self.start.push(start);
        self.distance.push(s.distance);
        self.sensor_to_world.extend(s.sensor_to_world);
    }

    fn write(&self, path: &Path, t: usize, p: usize) -> std::io::Result<()> {
        let n = self.n;
        let mut z = NpzWriter::create(path)?;
        z.add("points", &[n, t, p, 3], &self.points)?;
        z.add("num_points", &[n, t], &self.num_points)?;
        z.add("true_points", &[n, t], &self.true_points)?;
        z.add("is_noise", &[n, t, p], &self.is_noise)?;
        z.add("nearest_vertex", &[n, t, p, 3], &self.nearest)?;
        z.add("pose", &[n, t, 24, 3], &self.pose)?;
        z.add("betas", &[n, 10], &self.betas)?;
        z.add("trans", &[n, t, 3], &self.trans)?;
        z.add("joints", &[n, t, 24, 3], &self.joints)?;
        z.add("subject", &[n], &self.subject)?;
        z.add("clip", &[n], &self.clip)?;
        z.add("start_frame", &[n], &self.start)?;
        z.add("distance", &[n], &self.distance)?;
        z.add("sensor_to_world", &[n, 4, 4], &self.sensor_to_world)?;
        z.finish()?;
        Ok(())
    }
}

pub struct DatasetSummary {
    pub counts: [usize; 3],
    pub seconds: f64,
    pub generate_seconds: f64,
    pub val: Vec<String>,
    pub test: Vec<String>,
    /// Stopped by a signal: no manifest was written; `counts[0]` is the sequences in the
    /// shards written so far (all splits).
    pub interrupted: bool,
}

/// The sensor of every sequence.
pub fn dataset_sensor(o: &DatasetOptions) -> Result<SensorInfo, DatasetError> {
    synthetic_sensor(
        &o.prod_line,
        o.beams,
        &o.mode,
        LidarProfile::RNG19_RFL8_SIG16_NIR16,
    )
    .map_err(|e| err(format!("sensor `{}`: {}", e.field, e.problem)))
}

/// Generates the whole dataset.
pub fn generate(o: &DatasetOptions) -> Result<DatasetSummary, DatasetError> {
    generate_until(o, &std::sync::atomic::AtomicBool::new(false))
}

/// `generate` that stops after the sequence in progress once `stop` is set (a signal). An
/// interrupted dataset gets no manifest.json (the loader then refuses it by name), so a
/// partial set is never mistaken for the one asked for; `DatasetSummary::interrupted` says so.
pub fn generate_until(
    o: &DatasetOptions,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<DatasetSummary, DatasetError> {
    let started = std::time::Instant::now();
    if o.frames == 0 || o.max_points == 0 || o.per_shard == 0 {
        return Err(err("--frames, --max-points and the shard size must be > 0"));
    }
    let model = BodyModel::load(&o.body_model).map_err(|e| err(e.to_string()))?;
    let info = dataset_sensor(o)?;
    let rays = RayTable::new(&info);
    let clips = load_clips(&o.mocap_dir, &model, o.fps, o.frames, &o.speeds, stop)?;
    if stop.load(std::sync::atomic::Ordering::Relaxed) {
        return Ok(DatasetSummary {
            counts: [0; 3],
            seconds: started.elapsed().as_secs_f64(),
            generate_seconds: 0.0,
            val: Vec::new(),
            test: Vec::new(),
            interrupted: true,
        });
    }
    if clips.is_empty() {
        return Err(err(format!(
            "{}: no clip has {} frames at {} Hz",
            o.mocap_dir.display(),
            o.frames,
            o.fps
        )));
    }
    let subjects: Vec<String> = {
        let mut s: Vec<String> = clips.iter().map(|c| c.subject.clone()).collect();
        s.sort();
        s.dedup();
        s
    };
    let (mut val, mut test) = (o.val_subjects.clone(), o.test_subjects.clone());
    if val.is_empty() && test.is_empty() {
        (val, test) = default_split(&clips, o.frames);
    }
    for s in val.iter().chain(&test) {
        if !subjects.contains(s) {
            return Err(err(format!(
                "--split: unknown subject {s:?} (subjects: {})",
                subjects.join(", ")
            )));
        }
    }
    if val.iter().any(|s| test.contains(s)) {
        return Err(err("--split: a subject cannot be in both val and test"));
    }
    let split_of = |s: &str| {
        if test.iter().any(|x| x == s) {
            2
        } else if val.iter().any(|x| x == s) {
            1
        } else {
            0
        }
    };
    let names = ["train", "val", "test"];
    let mut by_split: [Vec<usize>; 3] = Default::default();
    for (i, c) in clips.iter().enumerate() {
        by_split[split_of(&c.subject)].push(i);
    }
    for (k, list) in by_split.iter().enumerate() {
        if list.is_empty() {
            return Err(err(format!("split {}: no clips (check --split)", names[k])));
        }
    }
    let n_val = if o.sequences >= 10 {
        o.sequences / 10
    } else {
        0
    };
    let counts = [o.sequences - 2 * n_val, n_val, n_val];
    std::fs::create_dir_all(&o.out).map_err(|e| err(format!("{}: {e}", o.out.display())))?;
    eprintln!(
        "dataset: split by subject: train {:?}, val {val:?}, test {test:?}",
        subjects
            .iter()
            .filter(|s| split_of(s) == 0)
            .collect::<Vec<_>>()
    );
    let setup = Setup {
        model: &model,
        rays: &rays,
        code: RangeCode::of(info.profile),
        sensor: o.sensor,
        aug: o.augment,
        t: o.frames,
        max_points: o.max_points,
        stop,
    };
    let mut ws = Workspace::new(&model, &rays, o.frames);
    let mut shards = Vec::new();
    let gen_started = std::time::Instant::now();
    let mut index = 0u64;
    let mut interrupted = false;
    'splits: for (k, list) in by_split.iter().enumerate() {
        // Clips weighted by their usable start frames, so every moment of motion is as likely.
        let weights: Vec<usize> = list
            .iter()
            .map(|&c| clips[c].motion.frames.len() + 1 - o.frames)
            .collect();
        let total: usize = weights.iter().sum();
        let mut shard = Shard::default();
        let mut shard_no = 0usize;
        for i in 0..counts[k] {
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                interrupted = true;
                break 'splits;
            }
            let mut rng = Rng::derive(o.seed, index);
            index += 1;
            let mut pick = rng.below(total);
            let mut ci = 0;
            while pick >= weights[ci] {
                pick -= weights[ci];
                ci += 1;
            }
            let clip = &clips[list[ci]];
            let start = pick;
            let seq = sequence::generate(&setup, &mut ws, &clip.motion, start, &mut rng);
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                interrupted = true; // `seq` may be unfinished: not written
                break 'splits;
            }
            let subject = subjects
                .iter()
                .position(|s| *s == clip.subject)
                .unwrap_or(0) as i32;
            shard.push(&seq, subject, list[ci] as i32, start as i32);
            if shard.n == o.per_shard || i + 1 == counts[k] {
                let file = format!("{}-{shard_no:05}.npz", names[k]);
                let path = o.out.join(&file);
                shard
                    .write(&path, o.frames, o.max_points)
                    .map_err(|e| err(format!("{}: {e}", path.display())))?;
                shards.push(serde_json::json!({ "file": file, "split": names[k], "n": shard.n }));
                shard = Shard::default();
                shard_no += 1;
            }
        }
    }
    let generate_seconds = gen_started.elapsed().as_secs_f64();
    if interrupted {
        let done: usize = shards.iter().filter_map(|s| s["n"].as_u64()).sum::<u64>() as usize;
        return Ok(DatasetSummary {
            counts: [done, 0, 0],
            seconds: started.elapsed().as_secs_f64(),
            generate_seconds,
            val,
            test,
            interrupted: true,
        });
    }
    let subj_list = |k: usize| {
        subjects
            .iter()
            .filter(|s| split_of(s) == k)
            .cloned()
            .collect::<Vec<_>>()
    };
    let manifest = serde_json::json!({
        "format": FORMAT,
        "seed": o.seed,
        "options": o,
        "T": o.frames,
        "fps": o.fps,
        "max_points": o.max_points,
        "clips": clips.iter().map(|c| &c.name).collect::<Vec<_>>(),
        "clip_subjects": clips.iter().map(|c| &c.subject).collect::<Vec<_>>(),
        "subject_names": subjects,
        "subjects": { "train": subj_list(0), "val": subj_list(1), "test": subj_list(2) },
        "counts": { "train": counts[0], "val": counts[1], "test": counts[2] },
        "shards": shards,
        "sensor": { "prod_line": o.prod_line, "beams": o.beams, "mode": o.mode, "profile": info.profile.name() },
        "frame": "world frame (docs/frames.md): gravity-aligned, z up, ground at z = 0, origin under the sensor, x the sensor's x turned level; metres; points as measured, moved by sensor_to_world; pose = SMPL local axis-angle (joint 0 = global orientation in the world frame); joints = FK(pose, betas) + trans",
        "body_model": o.body_model,
    });
    let mpath = o.out.join("manifest.json");
    let text = serde_json::to_string_pretty(&manifest).map_err(|e| err(e.to_string()))?;
    std::fs::write(&mpath, text).map_err(|e| err(format!("{}: {e}", mpath.display())))?;
    Ok(DatasetSummary {
        counts,
        seconds: started.elapsed().as_secs_f64(),
        generate_seconds,
        val,
        test,
        interrupted: false,
    })
}
