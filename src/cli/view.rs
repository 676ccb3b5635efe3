//! `livehps view [--sensor NAME] [--save FILE.rrd | --connect URL] [--meshes]`: a consumer of
//! the daemon's services (like `echo`) that shows them in Rerun: each person's skeleton, id
//! and path (and body mesh with --meshes), their points when the daemon publishes them
//! (`ipc.points = true`), the sensor's mount, the ground, and the stats as time series. With
//! neither --save nor --connect it starts the viewer (`rerun`, from
//! `pip install rerun-sdk==0.36.3`).

use super::CliError;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct ViewArgs {
    /// The sensor name in the service names (`livehps/<sensor>/humans`).
    #[arg(long, default_value = "default")]
    pub sensor: String,
    /// Write the recording to this .rrd file instead of showing it.
    #[arg(long, conflicts_with = "connect")]
    pub save: Option<PathBuf>,
    /// Send to a running viewer at this gRPC URL (e.g. rerun+http://127.0.0.1:9876/proxy).
    #[arg(long)]
    pub connect: Option<String>,
    /// Body meshes too (13k vertices a person a frame).
    #[arg(long)]
    pub meshes: bool,
    /// The body model for --meshes.
    #[arg(long, default_value = "models/body/open-body.npz")]
    pub body_model: PathBuf,
    /// Exit after this many frames.
    #[arg(long)]
    pub count: Option<u64>,
    /// Exit when nothing arrives for this many seconds after the first frame (default: never).
    #[arg(long)]
    pub idle_timeout: Option<f64>,
}

#[cfg(not(feature = "rerun"))]
pub fn run(_args: ViewArgs) -> Result<(), CliError> {
    Err(CliError(
        "view: this livehps was built without Rerun support; build it with \
         `cargo build --release --features rerun`"
            .into(),
    ))
}

#[cfg(feature = "rerun")]
pub fn run(args: ViewArgs) -> Result<(), CliError> {
    use crate::ipc::types::STAGES;
    use crate::ipc::{HumanFrame, HumanSubscriber, Stats};
    use crate::viz::rerun::{RerunLog, Sink};
    use std::sync::atomic::Ordering;
    use std::time::{Duration, Instant};

    if let Some(t) = args.idle_timeout.filter(|t| !(*t > 0.0 && t.is_finite())) {
        return Err(CliError(format!(
            "--idle-timeout {t}: expected a positive number of seconds"
        )));
    }
    let stop = crate::shutdown::stop_flag()
        .map_err(|e| CliError(format!("view: cannot handle SIGTERM/SIGINT: {e}")))?;
    let sink = match (&args.save, &args.connect) {
        (Some(p), _) => Sink::File(p),
        (None, Some(url)) => Sink::Connect(url),
        (None, None) => Sink::Spawn,
    };
    let meshes = args.meshes.then_some(args.body_model.as_path());
    let mut log = RerunLog::new(sink, meshes).map_err(CliError)?;
    let sub = HumanSubscriber::with_points(&args.sensor)?;
    let (mut frames, mut last) = (0u64, Instant::now());
    let mut failure: Option<String> = None;
    let stats = |log: &RerunLog, s: &Stats| -> Result<(), String> {
        log.scalar("stats/lidar_packets", s.lidar_packets as f64)?;
        log.scalar("stats/dropped_datagrams", s.dropped_datagrams() as f64)?;
        log.scalar("stats/scans_partial", s.scans_partial as f64)?;
        for (k, name) in STAGES.iter().enumerate() {
            log.scalar(
                &format!("stats/latency_p99_ms/{name}"),
                s.latency_p99_us[k] as f64 / 1e3,
            )?;
        }
        Ok(())
    };
    // Frames and stats are copied out of the wait's callbacks and logged after it: the
    // recording is borrowed by one thing at a time. A frame is ~50 kB; a handful a wait.
    let (mut got_frames, mut got_stats): (Vec<HumanFrame>, Vec<Stats>) = (Vec::new(), Vec::new());
    while !stop.load(Ordering::Relaxed) {
        got_frames.clear();
        got_stats.clear();
        let waited = sub.wait(
            Duration::from_millis(200),
            |f| got_frames.push(*f),
            |s| got_stats.push(*s),
        );
        match waited {
            Err(_) if stop.load(Ordering::Relaxed) => break,
            r => r?,
        }
        for f in &got_frames {
            frames += 1;
            last = Instant::now();
            log.time(frames, f.timestamp_ns);
            log.persons(f.persons(), &f.sensor_to_world)
                .map_err(CliError)?;
            log.scalar("stats/people", f.n_persons as f64)
                .map_err(CliError)?;
            log.scalar("stats/latency_ms", f.latency_ns as f64 / 1e6)
                .map_err(CliError)?;
        }
        for s in &got_stats {
            stats(&log, s).map_err(CliError)?;
        }
        sub.take_points(|pts| {
            if failure.is_none() {
                if let Err(e) = log.service_points(pts) {
                    failure = Some(e);
                }
            }
        })?;
        if let Some(e) = failure.take() {
            return Err(CliError(e));
        }
        if args.count.is_some_and(|n| frames >= n) {
            break;
        }
        if frames > 0
            && args
                .idle_timeout
                .is_some_and(|t| last.elapsed().as_secs_f64() > t)
        {
            break;
        }
    }
    log.flush().map_err(CliError)?;
    Ok(())
}
