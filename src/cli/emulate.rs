//! `livehps emulate (--scene SCENE.toml | --pcap FILE --meta JSON) --dest HOST:PORT [--http ADDR]`:
//! acts as a sensor (UDP packets at the real rate, HTTP metadata and config API), optionally
//! a misbehaving one (`--init-id`, `--drop-rate`, `--foreign-flood`) and faster than real
//! time. Stdout carries what a script needs: `http: ADDR` once bound, and one summary line
//! of key=value counts on exit (end of the source, or SIGTERM/SIGINT, both exit 0).

use super::CliError;
use crate::sim::emulate::{EmuOptions, EmuSource, Emulator, StreamOptions};
use crate::sim::scene::SceneSpec;
use std::net::{IpAddr, SocketAddr, ToSocketAddrs};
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
    /// Serve the sensor's HTTP API here (e.g. 127.0.0.1:8080; port 0 picks a free one, printed
    /// on stdout as `http: ADDR`).
    #[arg(long)]
    pub http: Option<SocketAddr>,
    /// Speed factor (1 = the sensor's real rate), up to 100.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Start over at the end, until interrupted; frame ids and timestamps carry on across
    /// passes, so a receiver sees one long stream.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Stop after this many frames (counted across --loop passes).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Stop after this many seconds of sensor time (at --speed 10, 60 s take 6 s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// init_id written into lidar packet headers and the served metadata (a sensor restart is
    /// a new emulator with a new --init-id).
    #[arg(long)]
    pub init_id: Option<u32>,
    /// Fraction of lidar packets not sent (0..1), chosen by --seed; counted in the summary.
    #[arg(long, default_value_t = 0.0)]
    pub drop_rate: f64,
    /// Seed of the drop choices and the foreign flood (the same seed drops the same packets).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also send this many garbage datagrams (random sizes, 1 to 4096 bytes) per second of
    /// sensor time to the lidar port, from --foreign-src.
    #[arg(long, default_value_t = 0.0)]
    pub foreign_flood: f64,
    /// Source address of the foreign flood (must be local: 127.0.0.2 works on Linux
    /// loopback).
    #[arg(long, default_value = "127.0.0.2")]
    pub foreign_src: IpAddr,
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
        return Err(CliError(format!(
            "--speed {}: must be in (0, 100]",
            args.speed
        )));
    }
    if !(0.0..=1.0).contains(&args.drop_rate) {
        return Err(CliError(format!(
            "--drop-rate {}: must be in [0, 1]",
            args.drop_rate
        )));
    }
    if !(args.foreign_flood >= 0.0 && args.foreign_flood.is_finite()) {
        return Err(CliError(format!(
            "--foreign-flood {}: must be a rate >= 0 (datagrams per second)",
            args.foreign_flood
        )));
    }
    if args.duration.is_some_and(|d| !(d > 0.0 && d.is_finite())) {
        return Err(CliError(
            "--duration: must be a number of seconds > 0".into(),
        ));
    }
    let source = match (&args.scene, &args.pcap) {
        (Some(s), None) => EmuSource::Scene {
            spec: SceneSpec::load(s)?,
            default_body: args.body_model.clone(),
        },
        (None, Some(p)) => {
            let meta = match &args.meta {
                Some(m) => m.clone(),
                None => super::decode::default_meta_path(p),
            };
            EmuSource::Pcap {
                path: p.clone(),
                info: super::decode::load_meta(&meta)?,
            }
        }
        _ => {
            return Err(CliError(
                "emulate: pass --scene SCENE.toml or --pcap FILE".into(),
            ));
        }
    };
    let imu_port = args.imu_port.unwrap_or(dest.port().wrapping_add(1));
    let opts = EmuOptions {
        dest,
        imu_port,
        speed: args.speed,
        repeat: args.repeat,
    };
    let stream = StreamOptions {
        init_id: args.init_id,
        drop_rate: args.drop_rate,
        seed: args.seed,
        foreign_rate: args.foreign_flood,
        foreign_src: Some(args.foreign_src),
        frames: args.frames,
        duration_s: args.duration,
    };
    // Registered before anything is sent, so a SIGTERM at any point still gets the summary.
    // A second signal while stopping kills the process (the operator insists).
    let term = crate::shutdown::stop_flag()
        .map_err(|e| CliError(format!("emulate: cannot handle SIGTERM/SIGINT: {e}")))?;
    let emu = Emulator::start_with(source, opts, stream, args.http)?;
    if let Some(a) = emu.http_addr {
        println!("http: {a}");
        eprintln!("emulate: HTTP API on http://{a}/api/v1/sensor/metadata");
    }
    eprintln!("emulate: sending lidar to {dest}, IMU to port {imu_port}");
    while !emu.finished() && !term.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let stats = emu.stats.clone();
    let result = emu.stop();
    let s = &stats;
    let n = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    // Read after the sender stopped, so the counts are final.
    println!(
        "emulate: frames={} lidar_sent={} imu_sent={} dropped={} foreign_sent={} late={} send_errors={}",
        n(&s.frames),
        n(&s.lidar_packets),
        n(&s.imu_packets),
        n(&s.lidar_dropped),
        n(&s.foreign_packets),
        n(&s.late),
        n(&s.send_errors)
    );
    result.map_err(CliError)
}
