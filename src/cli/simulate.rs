//! `livehps simulate --scene SCENE.toml --out DIR`: a simulated capture with ground truth.

use super::CliError;
use crate::sim::frame::SceneSim;
use crate::sim::record::record;
use crate::sim::scene::SceneSpec;
use std::net::IpAddr;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// Scene file (TOML; see scenes/README.md).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Output directory: capture.pcap, metadata.json, truth.jsonl (and labels.npy).
    #[arg(long)]
    pub out: PathBuf,
    /// Simulate at most this many frames (default: the scene's duration).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Body model used when the scene names none.
    #[arg(long, default_value = "models/body/open-body.npz")]
    pub body_model: PathBuf,
    /// Also write labels.npy (per-pixel object ids), whatever the scene says.
    #[arg(long)]
    pub labels: bool,
}

pub fn run(args: SimulateArgs) -> Result<(), CliError> {
    let Some(scene) = &args.scene else {
        return Err(CliError("simulate: pass --scene SCENE.toml".into()));
    };
    let spec = SceneSpec::load(scene)?;
    let mut sim = SceneSim::new(&spec, &args.body_model).map_err(|e| CliError(format!("{}: {e}", scene.display())))?;
    let ip = |s: &str| s.parse::<IpAddr>().map_err(|e| CliError(format!("{}: {e}", scene.display())));
    let (src, dst) = (ip(&spec.sensor.ip)?, ip(&spec.sensor.dest_ip)?);
    let started = std::time::Instant::now();
    let summary = record(&mut sim, &args.out, args.frames, args.labels || spec.labels, src, dst, spec.sensor.imu)?;
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{}: {} frames ({} x {}, {}) in {:.1} s ({:.1} frames/s), {} lidar + {} IMU packets -> {}",
        scene.display(),
        summary.frames,
        sim.info.columns_per_frame,
        sim.info.pixels_per_column,
        sim.info.profile.name(),
        secs,
        summary.frames as f64 / secs.max(1e-9),
        summary.lidar_packets,
        summary.imu_packets,
        args.out.display()
    );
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
