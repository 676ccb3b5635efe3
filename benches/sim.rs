//! Simulator speed and fidelity, on one core:
//! - frames per second for the bundled `court` (7 people) and `crowd` (17 people) scenes at
//!   OS1-128 2048x10: the simulation alone (ray casting + sensor model) and with packet
//!   emission (what `simulate` and `emulate` do per frame, minus file/socket I/O);
//! - training sequences per minute (`simulate --dataset` defaults: T = 32, P = 512);
//! - point density on a person against distance (OS1-128 2048x10, no ground, mean over
//!   headings), to compare with the paper's table.
//!
//! Run: cargo bench --bench sim   (needs ../shared/data/cmu-mocap for the court's dribbler and
//! the dataset part; the dataset part is skipped without it)

use livehps::sim::dataset::sequence::Augment;
use livehps::sim::dataset::{DatasetOptions, generate};
use livehps::sim::frame::SceneSim;
use livehps::sim::packets::PacketGen;
use livehps::sim::scene::SceneSpec;
use livehps::sim::sensor::SensorModel;
use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn pin_to_one_cpu() {
    // SAFETY: a zeroed cpu_set_t is valid; CPU_SET and sched_setaffinity only touch it and
    // this thread's affinity.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(0, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

fn scene_fps(name: &str, frames: usize) {
    let path = root().join(format!("scenes/{name}.toml"));
    let spec = match SceneSpec::load(&path) {
        Ok(s) => s,
        Err(e) => return println!("{name}: skipped ({e})"),
    };
    let body = root().join("models/body/open-body.npz");
    let mut sim = match SceneSim::new(&spec, &body) {
        Ok(s) => s,
        Err(e) => return println!("{name}: skipped ({e})"),
    };
    let n = frames.min(sim.frames);
    sim.step(0);
    let t = Instant::now();
    let mut points = 0usize;
    for k in 0..n {
        let truth = sim.step(k);
        points += truth
            .persons
            .iter()
            .map(|p| p.num_points as usize)
            .sum::<usize>();
    }
    let sim_s = t.elapsed().as_secs_f64();
    let mut packets = PacketGen::new(&sim, true);
    let mut bytes = 0usize;
    let t = Instant::now();
    for k in 0..n {
        packets.frame(&mut sim, k, |_, _, b| bytes += black_box(b.len()));
    }
    let all_s = t.elapsed().as_secs_f64();
    println!(
        "{name:>8}: {} people, {n} frames: simulate {:.1} frames/s ({:.1} ms/frame); with packets {:.1} frames/s; {:.0} person points/frame, {:.1} MB/frame",
        spec.people.len(),
        n as f64 / sim_s,
        1e3 * sim_s / n as f64,
        n as f64 / all_s,
        points as f64 / n as f64,
        bytes as f64 / n as f64 / 1e6
    );
}

fn dataset_rate(n: usize) {
    let mocap = root().join("../shared/data/cmu-mocap");
    if !mocap.exists() {
        return println!("dataset: skipped ({} missing)", mocap.display());
    }
    let out = std::env::temp_dir().join(format!("livehps-bench-ds-{}", std::process::id()));
    let o = DatasetOptions {
        out: out.clone(),
        sequences: n,
        frames: 32,
        fps: 10.0,
        max_points: 512,
        seed: 1,
        val_subjects: Vec::new(),
        test_subjects: Vec::new(),
        mocap_dir: mocap,
        body_model: root().join("models/body/open-body.npz"),
        prod_line: "OS-1-128".into(),
        beams: 128,
        mode: "2048x10".into(),
        per_shard: 256,
        augment: Augment::default(),
        sensor: SensorModel::default(),
        speeds: vec![1.0],
    };
    match generate(&o) {
        Ok(s) => println!(
            " dataset: {n} sequences x 32 frames: {:.0} sequences/min (generation {:.1} s; {:.1} s in all with clip retargeting and shard writing)",
            n as f64 * 60.0 / s.generate_seconds,
            s.generate_seconds,
            s.seconds
        ),
        Err(e) => println!(" dataset: failed: {e}"),
    }
    let _ = std::fs::remove_dir_all(&out);
}

fn density() {
    println!(
        "\npoints on a standing person (betas 0, 1.74 m) vs distance, OS1-128 2048x10, sensor 2 m up:"
    );
    println!("| distance (m) | points (mean over 8 headings) | min | max |");
    println!("|---|---|---|---|");
    let body = root().join("models/body/open-body.npz");
    for d in [2.0f32, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0] {
        let mut counts = Vec::new();
        for h in 0..8 {
            let text = format!(
                "duration_s = 0.1\n[ground]\nenabled = false\n[sensor]\nposition = [0, 0, 2]\nnoise = {{ dropout = 0.0 }}\n\
                 [[people]]\nmotion = \"stand\"\npath = [[{d}, 0.0]]\nheading_deg = {}\n",
                h * 45
            );
            let spec = match SceneSpec::parse(&text, Path::new("density.toml")) {
                Ok(s) => s,
                Err(e) => return println!("density: {e}"),
            };
            let Ok(mut sim) = SceneSim::new(&spec, &body) else {
                return println!("density: no body model");
            };
            counts.push(sim.step(0).persons.first().map_or(0, |p| p.num_points));
        }
        let mean = counts.iter().sum::<u32>() as f64 / counts.len() as f64;
        println!(
            "| {d:.0} | {mean:.0} | {} | {} |",
            counts.iter().min().unwrap_or(&0),
            counts.iter().max().unwrap_or(&0)
        );
    }
}

fn main() {
    pin_to_one_cpu();
    scene_fps("court", 30);
    scene_fps("crowd", 30);
    dataset_rate(200);
    density();
}
