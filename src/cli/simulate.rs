//! `livehps simulate --scene SCENE.toml --out DIR`: a simulated capture with ground truth.
//! `livehps simulate --random-scene SEED --out DIR [--duration S]`: a random scene (sensor,
//! mount, people, clutter; `sim::random_scene`), written as DIR/scene.toml beside its capture,
//! with the true mount in DIR/mount.json.
//! `livehps simulate --dataset --out DIR ...`: per-person training sequences (npz shards).

use super::CliError;
use crate::sim::frame::SceneSim;
use crate::sim::random_scene::{RandomScene, RandomSceneOptions, random_scene};
use crate::sim::record::record_until;
use crate::sim::scene::SceneSpec;
use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// Scene file (TOML; see scenes/README.md).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// A random scene from this seed instead of a scene file: written as OUT/scene.toml
    /// (rerun it with --scene), the true mount in OUT/mount.json.
    #[arg(long, value_name = "SEED")]
    pub random_scene: Option<u64>,
    /// Random scene: its duration (s).
    #[arg(long, default_value_t = 8.0)]
    pub duration: f32,
    /// Output directory: capture.pcap, metadata.json, truth.jsonl (and labels.npy).
    #[arg(long)]
    pub out: PathBuf,
    /// Scene: simulate at most this many frames (default: the scene's duration). Dataset:
    /// frames per sequence (default 32).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Body model used when the scene names none.
    #[arg(long, default_value = "models/body/open-body.npz")]
    pub body_model: PathBuf,
    /// Also write labels.npy (per-pixel object ids), whatever the scene says.
    #[arg(long)]
    pub labels: bool,
    /// Also render frame --png-frame as PREFIX-top.png (from above) and PREFIX-view.png (the
    /// sensor's range image), points coloured by person.
    #[arg(long)]
    pub png: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    pub png_frame: usize,
    /// Area drawn from above: xmin,xmax,ymin,ymax (world metres).
    #[arg(
        long,
        default_value = "-16,16,-11,9",
        value_delimiter = ',',
        allow_hyphen_values = true
    )]
    pub png_extent: Vec<f32>,
    /// Write a training dataset instead of a scene capture.
    #[arg(long)]
    pub dataset: bool,
    /// Dataset: sequences in all (80 % train, 10 % val, 10 % test).
    #[arg(long, default_value_t = 1000)]
    pub sequences: usize,
    /// Dataset: frame rate of the sequences (Hz).
    #[arg(long, default_value_t = 10.0)]
    pub fps: f64,
    /// Dataset: points stored per frame at most.
    #[arg(long, default_value_t = 512)]
    pub max_points: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Dataset: held-out subjects, e.g. "val=7;test=9,10" (default: chosen from the clip
    /// counts, printed).
    #[arg(long)]
    pub split: Option<String>,
    /// Dataset: directory of BVH clips (with MANIFEST.tsv naming subjects). Random scene:
    /// where its in-place clips are (people who would play one stand without it).
    #[arg(long, default_value = "../shared/data/cmu-mocap")]
    pub mocap_dir: PathBuf,
    /// Dataset: sensor of the sequences.
    #[arg(long, default_value = "OS-1-128")]
    pub prod_line: String,
    #[arg(long, default_value_t = 128)]
    pub beams: usize,
    #[arg(long, default_value = "2048x10")]
    pub mode: String,
    #[arg(long, default_value_t = 256)]
    pub shard_size: usize,
    #[arg(long, default_value_t = 2.0)]
    pub min_distance: f32,
    #[arg(long, default_value_t = 35.0)]
    pub max_distance: f32,
    /// Dataset: probability of the paper's occlusion crop per sequence.
    #[arg(long, default_value_t = 0.3)]
    pub crop_prob: f32,
    /// Dataset: probability of an occluding box between sensor and person.
    #[arg(long, default_value_t = 0.25)]
    pub occluder_prob: f32,
    /// Dataset: probability of stray noise points around the person.
    #[arg(long, default_value_t = 0.3)]
    pub noise_prob: f32,
    /// Dataset: sensor height above the ground, min,max (metres).
    #[arg(long, value_delimiter = ',', default_value = "1,6")]
    pub sensor_height: Vec<f32>,
    /// Dataset: sensor pitch down, min,max (degrees).
    #[arg(long, value_delimiter = ',', default_value = "0,20")]
    pub pitch_down: Vec<f32>,
    /// Dataset: sensor roll, drawn from +-this (degrees).
    #[arg(long, default_value_t = 5.0)]
    pub roll: f32,
    /// Dataset: playback speeds; every clip is used at each (time-warp augmentation: a clip
    /// too short for one sequence at speed 1 may fit at a slower one).
    #[arg(long, value_delimiter = ',', default_value = "0.8,1,1.25")]
    pub speeds: Vec<f64>,
}

/// A `min,max` option with 0 <= min <= max <= limit.
fn range_arg(name: &str, v: &[f32], limit: f32) -> Result<[f32; 2], CliError> {
    match v {
        [lo, hi] if 0.0 <= *lo && lo <= hi && *hi <= limit => Ok([*lo, *hi]),
        _ => Err(CliError(format!(
            "{name}: {v:?} is not MIN,MAX with 0 <= MIN <= MAX <= {limit}"
        ))),
    }
}

/// Parses "val=7;test=9,10".
fn parse_split(s: &str) -> Result<(Vec<String>, Vec<String>), CliError> {
    let (mut val, mut test) = (Vec::new(), Vec::new());
    for part in s.split(';').map(str::trim).filter(|p| !p.is_empty()) {
        let Some((k, v)) = part.split_once('=') else {
            return Err(CliError(format!(
                "--split: {part:?} is not name=SUBJECTS (e.g. \"val=7;test=9\")"
            )));
        };
        let list: Vec<String> = v
            .split(',')
            .map(|x| x.trim().to_string())
            .filter(|x| !x.is_empty())
            .collect();
        match k.trim() {
            "val" => val = list,
            "test" => test = list,
            other => {
                return Err(CliError(format!(
                    "--split: unknown split {other:?} (val or test)"
                )));
            }
        }
    }
    Ok((val, test))
}

fn run_dataset(args: &SimulateArgs, stop: &AtomicBool) -> Result<(), CliError> {
    use crate::sim::dataset::{DatasetOptions, generate_until, sequence::Augment};
    let (val_subjects, test_subjects) = match &args.split {
        Some(s) => parse_split(s)?,
        None => (Vec::new(), Vec::new()),
    };
    for (name, p) in [
        ("--crop-prob", args.crop_prob),
        ("--occluder-prob", args.occluder_prob),
        ("--noise-prob", args.noise_prob),
    ] {
        if !(0.0..=1.0).contains(&p) {
            return Err(CliError(format!("{name}: {p} is not a probability")));
        }
    }
    if !(args.min_distance > 0.5 && args.max_distance >= args.min_distance) {
        return Err(CliError(
            "--min-distance must be > 0.5 and <= --max-distance".into(),
        ));
    }
    let sensor_height_m = range_arg("--sensor-height", &args.sensor_height, 50.0)?;
    let pitch_down_deg = range_arg("--pitch-down", &args.pitch_down, 60.0)?;
    if sensor_height_m[0] < 0.2 {
        return Err(CliError(
            "--sensor-height: the minimum must be >= 0.2 m".into(),
        ));
    }
    if !(0.0..=30.0).contains(&args.roll) {
        return Err(CliError(format!(
            "--roll: {} is not in 0..=30 degrees",
            args.roll
        )));
    }
    if args.speeds.is_empty() || args.speeds.iter().any(|s| !(0.25..=4.0).contains(s)) {
        return Err(CliError(format!(
            "--speeds: {:?} must be playback speeds in 0.25..=4",
            args.speeds
        )));
    }
    let o = DatasetOptions {
        out: args.out.clone(),
        sequences: args.sequences,
        frames: args.frames.unwrap_or(32),
        fps: args.fps,
        max_points: args.max_points,
        seed: args.seed,
        val_subjects,
        test_subjects,
        mocap_dir: args.mocap_dir.clone(),
        body_model: args.body_model.clone(),
        prod_line: args.prod_line.clone(),
        beams: args.beams,
        mode: args.mode.clone(),
        per_shard: args.shard_size,
        augment: Augment {
            min_distance_m: args.min_distance,
            max_distance_m: args.max_distance,
            crop_prob: args.crop_prob,
            occluder_prob: args.occluder_prob,
            noise_prob: args.noise_prob,
            sensor_height_m,
            pitch_down_deg,
            roll_deg: args.roll,
            ..Augment::default()
        },
        speeds: args.speeds.clone(),
        sensor: crate::sim::sensor::SensorModel::default(),
    };
    let s = generate_until(&o, stop)?;
    if s.interrupted {
        println!(
            "{}: interrupted after {} sequences in finished shards ({:.1} s); no manifest.json \
             written, so nothing will load it as a complete dataset: run the command again",
            args.out.display(),
            s.counts[0],
            s.seconds
        );
        return Ok(());
    }
    let n: usize = s.counts.iter().sum();
    println!(
        "{}: {} sequences (train {}, val {}, test {}; val subjects {:?}, test subjects {:?}) in {:.1} s; \
         generation {:.1} s = {:.0} sequences/min",
        args.out.display(),
        n,
        s.counts[0],
        s.counts[1],
        s.counts[2],
        s.val,
        s.test,
        s.seconds,
        s.generate_seconds,
        n as f64 * 60.0 / s.generate_seconds.max(1e-9)
    );
    Ok(())
}

/// Writes the random scene of `seed` into `out` (scene.toml, mount.json) and returns it with
/// the spec parsed from that file.
pub fn write_random_scene(
    seed: u64,
    out: &Path,
    opts: &RandomSceneOptions,
) -> Result<(RandomScene, SceneSpec), CliError> {
    if !(opts.duration_s.is_finite() && opts.duration_s > 0.0 && opts.duration_s <= 3600.0) {
        return Err(CliError(format!(
            "--duration {}: must be in (0, 3600] s",
            opts.duration_s
        )));
    }
    let scene = random_scene(seed, opts);
    std::fs::create_dir_all(out).map_err(|e| CliError(format!("{}: {e}", out.display())))?;
    let path = out.join("scene.toml");
    std::fs::write(&path, &scene.toml).map_err(|e| CliError(format!("{}: {e}", path.display())))?;
    let mount = out.join("mount.json");
    std::fs::write(&mount, scene.mount_json())
        .map_err(|e| CliError(format!("{}: {e}", mount.display())))?;
    let spec = SceneSpec::load(&path)?;
    Ok((scene, spec))
}

pub fn run(args: SimulateArgs) -> Result<(), CliError> {
    let stop = crate::shutdown::stop_flag()
        .map_err(|e| CliError(format!("installing signal handlers: {e}")))?;
    let sources = [
        args.dataset,
        args.scene.is_some(),
        args.random_scene.is_some(),
    ];
    if sources.iter().filter(|x| **x).count() > 1 {
        return Err(CliError(
            "simulate: --scene, --random-scene and --dataset are exclusive".into(),
        ));
    }
    if args.dataset {
        return run_dataset(&args, &stop);
    }
    let (spec, scene) = match (&args.scene, args.random_scene) {
        (Some(scene), _) => (SceneSpec::load(scene)?, scene.clone()),
        (None, Some(seed)) => {
            let opts = RandomSceneOptions {
                duration_s: args.duration,
                mocap_dir: Some(args.mocap_dir.clone()),
            };
            let (r, spec) = write_random_scene(seed, &args.out, &opts)?;
            let m = &r.mount;
            println!(
                "random scene {seed}: {} {} {}, mount {:.2} m pitch {:.1} roll {:.1} yaw {:.1} deg, {} people, {} objects -> {}",
                r.prod_line,
                r.mode,
                r.profile,
                m.height_m,
                m.pitch_deg,
                m.roll_deg,
                m.yaw_deg,
                r.roles.len(),
                r.objects,
                args.out.join("scene.toml").display()
            );
            (spec, args.out.join("scene.toml"))
        }
        (None, None) => {
            return Err(CliError(
                "simulate: pass --scene SCENE.toml, --random-scene SEED or --dataset".into(),
            ));
        }
    };
    let scene = &scene;
    let mut sim = SceneSim::new(&spec, &args.body_model)
        .map_err(|e| CliError(format!("{}: {e}", scene.display())))?;
    let ip = |s: &str| {
        s.parse::<IpAddr>()
            .map_err(|e| CliError(format!("{}: {e}", scene.display())))
    };
    let (src, dst) = (ip(&spec.sensor.ip)?, ip(&spec.sensor.dest_ip)?);
    // The picture's options are checked before the capture is written, not after.
    let e = &args.png_extent;
    let &[x0, x1, y0, y1] = e.as_slice() else {
        return Err(CliError(
            "--png-extent: give four numbers xmin,xmax,ymin,ymax".into(),
        ));
    };
    let extent = [x0, x1, y0, y1];
    if !(x1 > x0 && y1 > y0) {
        return Err(CliError(
            "--png-extent: need xmin < xmax and ymin < ymax".into(),
        ));
    }
    if args.png.is_some() && args.png_frame >= sim.frames {
        return Err(CliError(format!(
            "--png-frame {}: the scene has {} frames (0..={})",
            args.png_frame,
            sim.frames,
            sim.frames.saturating_sub(1)
        )));
    }
    let started = std::time::Instant::now();
    let summary = record_until(
        &mut sim,
        &args.out,
        args.frames,
        args.labels || spec.labels,
        src,
        dst,
        spec.sensor.imu,
        &stop,
    )?;
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{}: {} frames{} ({} x {}, {}) in {:.1} s ({:.1} frames/s), {} lidar + {} IMU packets -> {}",
        scene.display(),
        summary.frames,
        if stop.load(Ordering::Relaxed) {
            " (interrupted: the files are complete up to that frame)"
        } else {
            ""
        },
        sim.info.columns_per_frame,
        sim.info.pixels_per_column,
        sim.info.profile.name(),
        secs,
        summary.frames as f64 / secs.max(1e-9),
        summary.lidar_packets,
        summary.imu_packets,
        args.out.display()
    );
    if let Some(prefix) = args.png.as_ref().filter(|_| !stop.load(Ordering::Relaxed)) {
        sim.step(args.png_frame);
        let name = |suffix: &str| PathBuf::from(format!("{}-{suffix}.png", prefix.display()));
        crate::sim::render::render_frame(&sim, &name("top"), &name("view"), extent, 30.0, 3)
            .map_err(CliError)?;
    }
    for (i, p) in sim.people.iter().enumerate() {
        println!(
            "  person {} {:<12} points/frame: max {:>5}, mean {:>7.1}",
            i + 1,
            p.name,
            summary.person_points_max[i],
            summary.person_points_total[i] as f64 / summary.frames.max(1) as f64
        );
    }
    Ok(())
}
