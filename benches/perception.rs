//! Segmentation + tracking time per scan, on one core.
//!
//! - synthetic crowd: 17 walking people (cylinders) in a walled 24 x 20 m square around an
//!   OS1-128 at 2048x10, ray-cast analytically (`perception::synth`); the same scans for
//!   every run.
//! - a real capture, when `LIVEHPS_BENCH_CAPTURE=DIR` names a simulator output directory
//!   (`DIR/capture.pcap` + `DIR/metadata.json`, e.g. `livehps simulate --scene
//!   scenes/crowd.toml --out DIR`): its decoded scans, replayed through the stage.
//!
//! - random scenes (`livehps simulate --random-scene SEED`, `sim::random_scene`): any
//!   sensor, mode and mount, 1-25 people, clutter; each simulated, segmented and scored as
//!   `livehps simulate`, `segment` and `eval --seg` do (the same library functions), one
//!   table row per seed, then the median and 10th percentile of MOTA over the scenes with
//!   ground truth: a scene where no person ever shows a point (gt 0) has no MOTA (its row
//!   shows "-"; MOTA is undefined without truth, and 0 or 1 would be made up) and is left
//!   out of the median and percentile, the summary saying how many were. `LIVEHPS_SEEDS`
//!   (30; 0: none), `LIVEHPS_SEED0` (first seed, 1), `LIVEHPS_DURATION` (scene seconds, 6),
//!   `LIVEHPS_RANDOM_DIR` (where the scenes are written, target/random-scenes),
//!   `LIVEHPS_PERCEPTION_CONFIG` (a perception TOML as `segment --config` takes).
//!   "missed" counts people within 20 m with at least 30 points not tracked within 1 s of
//!   coming into view (`eval::missed`); "mount" is the segmenter's mount at the last scan
//!   against the truth (mount.json): its source, height error (m), pitch and roll errors
//!   (degrees).
//!
//! Only `Perception::process` is timed (thread CPU time), after the background learning
//! scans (random scenes: every scan).
//! Run: cargo bench --bench perception

use livehps::capture::pcap::PcapReader;
use livehps::capture::{DatagramSource, Next};
use livehps::cli::eval::{EvalArgs, evaluate};
use livehps::cli::segment::{SegmentArgs, segment};
use livehps::cli::simulate::write_random_scene;
use livehps::eval::missed::{MissedOptions, missed_people};
use livehps::ouster::decoder::DecodeOptions;
use livehps::ouster::lut::XyzLut;
use livehps::ouster::metadata::{SensorInfo, synthetic_sensor};
use livehps::ouster::packet::LidarProfile;
use livehps::ouster::scan::LidarScan;
use livehps::ouster::sensors::{SensorEvent, SensorSet};
use livehps::perception::synth::{SynthPerson, SynthScene};
use livehps::perception::{Perception, PerceptionConfig};
use livehps::sim::frame::SceneSim;
use livehps::sim::random_scene::RandomSceneOptions;
use livehps::sim::record::record;
use std::path::{Path, PathBuf};

/// CPU time of this thread (ms): the box is shared, so wall time measures the neighbours.
fn thread_cpu_ms() -> f64 {
    livehps::cputime::thread_cpu_s() * 1e3
}

fn pin_to_one_cpu() -> Option<usize> {
    // SAFETY: plain libc calls on a zeroed cpu_set_t owned by this frame.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let cpu = libc::sched_getcpu();
        if cpu < 0 {
            return None;
        }
        libc::CPU_SET(cpu as usize, &mut set);
        (libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0)
            .then_some(cpu as usize)
    }
}

fn crowd_scans(info: &SensorInfo, n: u32) -> Vec<LidarScan> {
    let lut = XyzLut::new(info, false);
    let mut scene = SynthScene::yard(14.0);
    // 17 people on crossing straight paths through the square, 1.0-1.6 m/s.
    for i in 0..17u32 {
        let a = i as f32 * 2.399; // golden angle: spread headings
        let r = 3.0 + (i % 5) as f32 * 2.0;
        let pos = [r * a.cos(), r * a.sin()];
        let speed = 1.0 + (i % 4) as f32 * 0.2;
        let vel = [-(a + 0.7).cos() * speed, -(a + 0.7).sin() * speed];
        scene.people.push(SynthPerson {
            id: i + 1,
            pos,
            vel,
            radius: 0.24,
            height: 1.6 + (i % 5) as f32 * 0.07,
        });
    }
    let mut labels = vec![0u32; lut.w * lut.h];
    let mut s = LidarScan::new(lut.w, lut.h, LidarProfile::Legacy);
    // Only the range image of each scan is kept (the rest is the same every scan).
    (0..n)
        .map(|k| {
            // Walkers bounce back inside the square: time runs forward then backward.
            let t = (k % 60) as f32 * 0.1;
            let t = if (k / 60) % 2 == 0 { t } else { 6.0 - t };
            scene.render(&lut, t, k, &mut s, &mut labels);
            let mut one = LidarScan::new(0, 0, LidarProfile::Legacy);
            one.range = s.range.clone();
            one.timestamp = s.timestamp.clone();
            one.received = s.received.clone();
            one.frame_id = k;
            (one.w, one.h) = (lut.w, lut.h);
            one
        })
        .collect()
}

fn capture_scans(dir: &Path) -> Result<(SensorInfo, Vec<LidarScan>), String> {
    let info = SensorInfo::from_file(&dir.join("metadata.json")).map_err(|e| e.to_string())?;
    let mut set =
        SensorSet::new(vec![info.clone()], DecodeOptions::default()).map_err(|e| e.to_string())?;
    let mut reader = PcapReader::open(&dir.join("capture.pcap")).map_err(|e| e.to_string())?;
    let mut scans = Vec::new();
    loop {
        match reader.next().map_err(|e| e.to_string())? {
            Next::Datagram(d) => set.push(&d, |_, ev| {
                if let SensorEvent::Scan(s) = ev {
                    scans.push(s.clone())
                }
            }),
            Next::Idle => {}
            Next::End => break,
        }
    }
    set.flush(|_, ev| {
        if let SensorEvent::Scan(s) = ev {
            scans.push(s.clone())
        }
    });
    Ok((info, scans))
}

fn time_scans(name: &str, info: &SensorInfo, scans: &[LidarScan]) {
    let cfg = PerceptionConfig::default();
    let learn = cfg.bg_learn_scans as usize;
    let mut p = match Perception::new(info, cfg) {
        Ok(p) => p,
        Err(e) => return eprintln!("{name}: {e}"),
    };
    let mut times = Vec::new();
    let mut people = 0usize;
    for (k, s) in scans.iter().enumerate() {
        let t0 = thread_cpu_ms();
        p.process(s);
        let dt = thread_cpu_ms() - t0;
        if k >= learn {
            times.push(dt);
            people = people.max(p.people().count());
        }
    }
    if times.is_empty() {
        return eprintln!("{name}: only {} scans, all learning", scans.len());
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    times.sort_by(f64::total_cmp);
    let q = |f: f64| times[((times.len() - 1) as f64 * f) as usize];
    println!(
        "{name:<28} {}x{}  {:>4} scans  mean {mean:>6.2} ms  p50 {:>6.2}  p99 {:>6.2}  max {:>6.2}  (max {people} people)",
        info.columns_per_frame,
        info.pixels_per_column,
        times.len(),
        q(0.5),
        q(0.99),
        q(1.0)
    );
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    match std::env::var(name) {
        Ok(v) => match v.trim().parse() {
            Ok(x) => x,
            Err(_) => {
                eprintln!("{name}={v:?} is not a valid value: using the default");
                default
            }
        },
        Err(_) => default,
    }
}

/// The segmenter's mount at its last scan: source, height, pitch, roll.
fn last_mount(seg: &Path) -> Option<(String, f32, f32, f32)> {
    let text = std::fs::read_to_string(seg).ok()?;
    let v: serde_json::Value = serde_json::from_str(text.lines().last()?).ok()?;
    let m = &v["stats"]["mount"];
    let f = |k: &str| m[k].as_f64().map(|x| x as f32);
    Some((
        m["source"].as_str()?.to_string(),
        f("height_m")?,
        f("pitch_deg")?,
        f("roll_deg")?,
    ))
}

struct Row {
    mota: Option<f64>,
    missed: usize,
    eligible: usize,
}

/// One random scene: simulate, segment, evaluate; prints its row.
fn random_seed(
    seed: u64,
    dir: &Path,
    opts: &RandomSceneOptions,
    config: &Option<PathBuf>,
) -> Result<Row, String> {
    let out = dir.join(format!("seed-{seed}"));
    let (scene, spec) = write_random_scene(seed, &out, opts).map_err(|e| e.0)?;
    let body = Path::new("models/body/open-body.npz");
    let t0 = thread_cpu_ms();
    let mut sim = SceneSim::new(&spec, body).map_err(|e| format!("seed {seed}: {e}"))?;
    let ip = |s: &str| {
        s.parse::<std::net::IpAddr>()
            .map_err(|e| format!("seed {seed}: {e}"))
    };
    let (src, dst) = (ip(&spec.sensor.ip)?, ip(&spec.sensor.dest_ip)?);
    let fps = sim.info.fps as f64;
    record(&mut sim, &out, None, false, src, dst, spec.sensor.imu).map_err(|e| e.to_string())?;
    let sim_s = (thread_cpu_ms() - t0) * 1e-3;
    drop(sim);
    let seg_path = out.join("seg.jsonl");
    let seg = segment(&SegmentArgs {
        capture: out.join("capture.pcap"),
        meta: None,
        config: config.clone(),
        out: Some(seg_path.clone()),
        png: None,
        no_pixels: false,
    })
    .map_err(|e| e.0)?;
    let truth = out.join("truth.jsonl");
    let r = evaluate(&EvalArgs {
        truth: truth.clone(),
        seg: Some(seg_path.clone()),
        results: None,
        labels: None,
        mount: None,
        match_dist: 1.0,
        min_points: 10,
        seg_range: 25.0,
        json: false,
        body_model: body.to_path_buf(),
        fps,
    })
    .map_err(|e| e.0)?;
    let missed = missed_people(
        &truth,
        &seg_path,
        Some(&scene.mount.sensor_to_world),
        MissedOptions::default(),
    )?;
    let t = &r.tracking;
    let mount_err = last_mount(&seg_path)
        .map(|(src, h, p, r)| {
            let m = &scene.mount;
            format!(
                "{src:<10} {:>5.2} {:>5.2} {:>5.2}",
                h - m.height_m,
                p - m.pitch_deg,
                r - m.roll_deg
            )
        })
        .unwrap_or_else(|| "-".into());
    let ms = seg.process_ms.iter().sum::<f64>() / seg.process_ms.len().max(1) as f64;
    let m = &scene.mount;
    let mota = (t.gt > 0).then_some(t.mota);
    let opt = |x: Option<f64>| x.map_or("   -  ".into(), |v| format!("{v:6.3}"));
    println!(
        "{seed:>5} {:<9} {:<7} {:>4.1} {:>5.1} {:>5.1} {:>3} {:>5} {} {:>4} {} {} {:>6.2} {:>3}/{:<3} {:>5.1}  {mount_err}",
        scene.prod_line,
        scene.mode,
        m.height_m,
        m.pitch_deg,
        m.roll_deg,
        scene.roles.len(),
        t.gt,
        opt(mota),
        t.id_switches,
        opt(t.point_precision),
        opt(t.point_recall),
        ms,
        missed.missed,
        missed.eligible,
        sim_s
    );
    Ok(Row {
        mota,
        missed: missed.missed,
        eligible: missed.eligible,
    })
}

fn random_scenes() {
    let seeds: u64 = env_or("LIVEHPS_SEEDS", 30);
    if seeds == 0 {
        return;
    }
    let seed0: u64 = env_or("LIVEHPS_SEED0", 1);
    let duration: f32 = env_or("LIVEHPS_DURATION", 6.0);
    let dir = PathBuf::from(env_or(
        "LIVEHPS_RANDOM_DIR",
        "target/random-scenes".to_string(),
    ));
    let config = std::env::var_os("LIVEHPS_PERCEPTION_CONFIG").map(PathBuf::from);
    let opts = RandomSceneOptions {
        duration_s: duration,
        mocap_dir: Some(PathBuf::from("../shared/data/cmu-mocap")),
    };
    println!(
        "\nrandom scenes {seed0}..{} ({duration} s each, {}; config {}): MOTA, id switches, point precision/recall within 25 m, perception ms/scan (all scans), missed = people within 20 m with >= 30 points not tracked within 1 s of coming into view / such people, simulation CPU s",
        seed0 + seeds - 1,
        dir.display(),
        config
            .as_ref()
            .map_or("default".into(), |c| c.display().to_string())
    );
    println!(
        "{:>5} {:<9} {:<7} {:>4} {:>5} {:>5} {:>3} {:>5} {:>6} {:>4} {:>6} {:>6} {:>6} {:>7} {:>5}",
        "seed",
        "sensor",
        "mode",
        "h_m",
        "pitch",
        "roll",
        "ppl",
        "gt",
        "MOTA",
        "idsw",
        "prec",
        "rec",
        "ms",
        "missed",
        "sim_s"
    );
    println!(
        "{:>96}  mount at the last scan: source, dh_m, dpitch, droll (deg)",
        ""
    );
    let mut rows = Vec::new();
    for seed in seed0..seed0 + seeds {
        match random_seed(seed, &dir, &opts, &config) {
            Ok(r) => rows.push(r),
            Err(e) => println!("{seed:>5} failed: {e}"),
        }
    }
    let mut motas: Vec<f64> = rows.iter().filter_map(|r| r.mota).collect();
    motas.sort_by(f64::total_cmp);
    let (missed, eligible) = rows
        .iter()
        .fold((0, 0), |(m, e), r| (m + r.missed, e + r.eligible));
    if motas.is_empty() {
        return println!("no scene had a visible person");
    }
    let q = |f: f64| motas[((motas.len() - 1) as f64 * f).round() as usize];
    let without_truth = rows.len() - motas.len();
    println!(
        "MOTA over {} scenes ({without_truth} without a visible person left out): median {:.3}  p10 {:.3}  min {:.3}  mean {:.3};  missed > 1 s: {missed} of {eligible} people ({} scenes with any)",
        motas.len(),
        q(0.5),
        q(0.1),
        motas[0],
        motas.iter().sum::<f64>() / motas.len() as f64,
        rows.iter().filter(|r| r.missed > 0).count()
    );
}

fn main() {
    let cpu = pin_to_one_cpu();
    println!("perception per scan (thread CPU time), pinned to cpu {cpu:?}");
    let info = match synthetic_sensor("OS-1-128", 128, "2048x10", LidarProfile::Legacy) {
        Ok(i) => i,
        Err(e) => return eprintln!("{e}"),
    };
    let scans = crowd_scans(&info, 140);
    time_scans("synthetic crowd (17 people)", &info, &scans);
    drop(scans);
    if let Some(dir) = std::env::var_os("LIVEHPS_BENCH_CAPTURE") {
        let dir = Path::new(&dir);
        match capture_scans(dir) {
            Ok((info, scans)) => time_scans(&dir.display().to_string(), &info, &scans),
            Err(e) => eprintln!("{}: {e}", dir.display()),
        }
    }
    random_scenes();
}
