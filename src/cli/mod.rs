//! Subcommands of the `livehps` binary, one file each. Every command reports bad input as one
//! clear line naming the file and what was wrong, and exits non-zero.

pub mod decode;
#[cfg(feature = "ipc")]
pub mod echo;
pub mod emulate;
pub mod eval;
pub mod mocap;
#[cfg(all(feature = "ipc", feature = "inference"))]
pub mod replay;
#[cfg(all(feature = "ipc", feature = "inference"))]
pub mod run;
pub mod segment;
pub mod sensor;
pub mod simulate;
#[cfg(feature = "ipc")]
pub mod status;
#[cfg(feature = "ipc")]
pub mod view;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "livehps",
    version,
    about = "Real-time 3D humans from Ouster LiDAR"
)]
pub struct Cli {
    /// Log filter (error, warn, info, debug, trace, or a tracing EnvFilter directive).
    #[arg(long, global = true, default_value = "warn")]
    pub log: String,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Decode a capture: per-scan completeness, packet and drop totals, optional XYZ dump.
    Decode(decode::DecodeArgs),
    /// Run the full pipeline over a capture (default: the bundled demo), publishing like the daemon.
    #[cfg(all(feature = "ipc", feature = "inference"))]
    Replay(replay::ReplayArgs),
    /// The daemon: live sensor in, humans out over shared memory (config: /etc/livehps/livehps.toml).
    #[cfg(all(feature = "ipc", feature = "inference"))]
    Run(run::RunArgs),
    /// Print the running daemon's latest counters and stage latencies (its stats service).
    #[cfg(feature = "ipc")]
    Status(status::StatusArgs),
    /// Sensor setup over its HTTP API: fetch metadata, apply a firmware-config preset.
    Sensor(sensor::SensorArgs),
    /// Subscribe to the daemon's shared-memory services and print each frame's persons.
    #[cfg(feature = "ipc")]
    Echo(echo::EchoArgs),
    /// Show the daemon's people live in Rerun (skeletons, points, paths, mount, stats), or
    /// record them to an .rrd file.
    #[cfg(feature = "ipc")]
    View(view::ViewArgs),
    /// Retarget BVH mocap clips onto the body model: contact sheets, SMPL pose sequences, checks.
    Mocap(mocap::MocapArgs),
    /// Simulate a scene (capture, metadata and truth) or a training dataset.
    Simulate(simulate::SimulateArgs),
    /// Act as a sensor: a scene's or a capture's packets over UDP at the real rate, plus the HTTP API.
    Emulate(emulate::EmulateArgs),
    /// Segment and track people in a capture: per-scan tracks (ids, points, centroids) as
    /// JSON lines, optionally a top-view PNG of the tracks.
    Segment(segment::SegmentArgs),
    /// Score segmentation and tracking (MOTA, ID switches, point precision/recall) against
    /// the simulator's truth.
    Eval(eval::EvalArgs),
}

/// A command's failure: one line for the user, exit code 1.
#[derive(Debug)]
pub struct CliError(pub String);

impl<E: std::fmt::Display> From<E> for CliError {
    fn from(e: E) -> Self {
        CliError(e.to_string())
    }
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    // `run` installs its own logger, whose level the config sets and SIGHUP changes.
    #[cfg(all(feature = "ipc", feature = "inference"))]
    let own_logger = matches!(cli.command, Command::Run(_));
    #[cfg(not(all(feature = "ipc", feature = "inference")))]
    let own_logger = false;
    if !own_logger {
        // A filter that does not parse is the user's typo: say so rather than log at another
        // level than asked.
        let Ok(filter) = tracing_subscriber::EnvFilter::try_new(&cli.log) else {
            eprintln!(
                "livehps: --log {:?}: expected error, warn, info, debug, trace or a tracing filter directive",
                cli.log
            );
            return ExitCode::FAILURE;
        };
        tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .init();
    }
    let result = match cli.command {
        Command::Decode(args) => decode::run(args),
        #[cfg(feature = "ipc")]
        Command::Echo(args) => echo::run(args),
        #[cfg(feature = "ipc")]
        Command::View(args) => view::run(args),
        #[cfg(all(feature = "ipc", feature = "inference"))]
        Command::Replay(args) => replay::run(args),
        #[cfg(all(feature = "ipc", feature = "inference"))]
        Command::Run(args) => run::run(args),
        #[cfg(feature = "ipc")]
        Command::Status(args) => status::run(args),
        Command::Sensor(args) => sensor::run(args),
        Command::Mocap(args) => mocap::run(args),
        Command::Simulate(args) => simulate::run(args),
        Command::Emulate(args) => emulate::run(args),
        Command::Segment(args) => segment::run(args),
        Command::Eval(args) => eval::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(CliError(msg)) => {
            eprintln!("livehps: {msg}");
            ExitCode::FAILURE
        }
    }
}
