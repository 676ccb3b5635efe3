//! `livehps emulate (--scene SCENE.toml | --pcap FILE --meta JSON) --dest HOST:PORT [--http ADDR]`:
//! acts as a sensor (UDP packets at the real rate, HTTP metadata and config API).

use super::CliError;
use crate::ouster::metadata::SensorInfo;
use crate::sim::emulate::{EmuOptions, EmuSource, Emulator};
use crate::sim::scene::SceneSpec;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct EmulateArgs {
    /// Simulate this scene live.
    #[arg(long, conflicts_with = "pcap")]
    pub scene: Option<PathBuf>,
    /// Replay this capture's lidar and IMU packets.
    #[arg(long)]
    pub pcap: Option<PathBuf>,
    /// Metadata of the capture (default: the capture's path with .json, or metadata.json
    /// beside it).
    #[arg(long)]
    pub meta: Option<PathBuf>,
    /// Destination of the lidar packets (host:port).
    #[arg(long)]
    pub dest: String,
    /// IMU port on the destination host (default: the lidar port + 1).
    #[arg(long)]
    pub imu_port: Option<u16>,
    /// Serve the sensor's HTTP API here (e.g. 127.0.0.1:8080).
    #[arg(long)]
    pub http: Option<SocketAddr>,
    /// Speed factor (1 = the sensor's real rate).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Start over at the end, until interrupted.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Body model used when the scene names none.
    #[arg(long, default_value = "models/body/open-body.npz")]
    pub body_model: PathBuf,
}

pub fn run(args: EmulateArgs) -> Result<(), CliError> {
    let dest = args
        .dest
        .to_socket_addrs()
        .map_err(|e| CliError(format!("--dest {}: {e}", args.dest)))?
        .next()
        .ok_or_else(|| CliError(format!("--dest {}: no address", args.dest)))?;
    if !(args.speed > 0.0 && args.speed <= 100.0) {
        return Err(CliError(format!("--speed {}: must be in (0, 100]", args.speed)));
    }
    let source = match (&args.scene, &args.pcap) {
        (Some(s), None) => EmuSource::Scene { spec: SceneSpec::load(s)?, default_body: args.body_model.clone() },
        (None, Some(p)) => {
            let meta = match &args.meta {
                Some(m) => m.clone(),
                None => {
                    let beside = p.with_file_name("metadata.json");
                    let same = p.with_extension("json");
                    if same.exists() { same } else { beside }
                }
            };
            if !meta.exists() {
                return Err(CliError(format!("{}: metadata file not found (pass --meta FILE.json)", meta.display())));
            }
            EmuSource::Pcap { path: p.clone(), info: SensorInfo::from_file(&meta)? }
        }
        _ => return Err(CliError("emulate: pass --scene SCENE.toml or --pcap FILE".into())),
    };
    let imu_port = args.imu_port.unwrap_or(dest.port().wrapping_add(1));
    let opts = EmuOptions { dest, imu_port, speed: args.speed, repeat: args.repeat };
    let emu = Emulator::start(source, opts, args.http)?;
    if let Some(a) = emu.http_addr {
        eprintln!("emulate: HTTP API on http://{a}/api/v1/sensor/metadata");
    }
    eprintln!("emulate: sending lidar to {dest}, IMU to port {imu_port}");
    while !emu.finished() {
        std::thread::sleep(Duration::from_millis(200));
    }
    let s = &emu.stats;
    let line = format!(
        "emulate: {} frames, {} lidar + {} IMU packets, {} late, {} send errors",
        s.frames.load(Ordering::Relaxed),
        s.lidar_packets.load(Ordering::Relaxed),
        s.imu_packets.load(Ordering::Relaxed),
        s.late.load(Ordering::Relaxed),
        s.send_errors.load(Ordering::Relaxed)
    );
    emu.stop()?;
    println!("{line}");
    Ok(())
}
