//! `livehps replay [CAPTURE] [--meta JSON] [--speed X|max] [--out results.jsonl] [--png DIR]
//! [--rerun FILE.rrd]`: the full pipeline over a capture, publishing like the daemon. With no
//! capture it runs the bundled demo with the shipped model. `--png` and `--rerun` show what
//! it saw (src/viz).

use super::CliError;
use crate::capture::pcap::PcapReader;
use crate::capture::{DatagramSource, Next};
use crate::ipc::HumanPublisher;
use crate::ipc::json::frame_json;
use crate::ouster::decoder::DecodeOptions;
use crate::ouster::scan::{Fields, LidarScan};
use crate::ouster::sensors::{SensorEvent, SensorSet};
use crate::pipeline::{Pipeline, PipelineConfig};
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// The bundled demo: a simulated walkway with people (see data/demo/README.md).
pub const DEMO_CAPTURE: &str = "data/demo/walkway/capture.pcap";

#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// A pcap or pcapng capture (default: the bundled demo).
    pub capture: Option<PathBuf>,
    /// Sensor metadata (default: the capture's path with .json, or metadata.json beside it).
    #[arg(long)]
    pub meta: Option<PathBuf>,
    /// Replay speed: a factor of real time, or `max` to go as fast as possible.
    #[arg(long, default_value = "max")]
    pub speed: String,
    /// Write one JSON line per scan (the results.jsonl format) here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The ONNX network.
    #[arg(long, default_value = "models/livehps-edge-f32.onnx")]
    pub model: PathBuf,
    /// The SMPL-layout body model.
    #[arg(long, default_value = "models/body/open-body.npz")]
    pub body_model: PathBuf,
    /// Sensor name in the service names (`livehps/<sensor>/humans`).
    #[arg(long, default_value = "default")]
    pub sensor: String,
    /// Do not publish over shared memory.
    #[arg(long)]
    pub no_publish: bool,
    /// Write a picture every --png-every scans (and of the last) into this folder: the scan from above over
    /// the same ground from the side, people's points and skeletons in their track's colour.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Scans between pictures.
    #[arg(long, default_value_t = 50)]
    pub png_every: u64,
    /// Write a Rerun recording of every scan (points, people, skeletons, paths, the mount,
    /// stats); open it with `rerun FILE` (`pip install rerun-sdk==0.36.3`).
    #[arg(long)]
    pub rerun: Option<PathBuf>,
    /// With --rerun: each person's body mesh too (13k vertices a person a scan).
    #[arg(long)]
    pub rerun_meshes: bool,
}

/// Background and ground points kept per scan for pictures and recordings (people's points
/// are all kept): enough to see the scene, small enough for a long recording.
const VIEW_BACKGROUND_POINTS: usize = 20_000;

/// The `--rerun` recording, where the build has the viewer's crate.
#[cfg(feature = "rerun")]
fn open_rerun(args: &ReplayArgs) -> Result<Option<crate::viz::rerun::RerunLog>, CliError> {
    let Some(path) = args.rerun.as_deref() else {
        return Ok(None);
    };
    let meshes = args.rerun_meshes.then_some(args.body_model.as_path());
    crate::viz::rerun::RerunLog::new(crate::viz::rerun::Sink::File(path), meshes)
        .map(Some)
        .map_err(CliError)
}

#[cfg(not(feature = "rerun"))]
fn open_rerun(args: &ReplayArgs) -> Result<Option<std::convert::Infallible>, CliError> {
    match args.rerun {
        Some(_) => Err(CliError(
            "--rerun: this livehps was built without Rerun support; build it with \
             `cargo build --release --features rerun`"
                .into(),
        )),
        None => Ok(None),
    }
}

pub fn run(args: ReplayArgs) -> Result<(), CliError> {
    // First, so that a signal while the model loads also ends in a clean return.
    let stop = crate::shutdown::stop_flag()
        .map_err(|e| CliError(format!("installing signal handlers: {e}")))?;
    let capture = args
        .capture
        .clone()
        .unwrap_or_else(|| PathBuf::from(DEMO_CAPTURE));
    let speed: Option<f64> = match args.speed.as_str() {
        "max" => None,
        s => match s.parse::<f64>() {
            Ok(v) if v > 0.0 && v.is_finite() => Some(v),
            _ => {
                return Err(CliError(format!(
                    "--speed {s:?}: expected a positive number or max"
                )));
            }
        },
    };
    let infos = super::decode::load_metas(&capture, args.meta.as_slice())?;
    let info = infos[0].clone();
    let cfg = PipelineConfig {
        model: args.model.clone(),
        body_model: args.body_model.clone(),
        ..PipelineConfig::default()
    };
    let mut pipeline = Pipeline::new(&info, &cfg)?;
    // The pipeline reads range only; the other channels would double the decode time.
    let options = DecodeOptions {
        fields: Fields::Range,
        ..DecodeOptions::default()
    };
    let mut sensors = SensorSet::new(infos, options)?;
    let mut reader = PcapReader::open(&capture)?;
    let mut publisher = if args.no_publish {
        None
    } else {
        Some(HumanPublisher::new(&args.sensor, false)?)
    };
    let mut out = match &args.out {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(|e| CliError(format!("{}: {e}", p.display())))?,
        )),
        None => None,
    };

    let mut pictures = match &args.png {
        Some(dir) => {
            Some(crate::viz::pictures::ScanPictures::new(dir, args.png_every).map_err(CliError)?)
        }
        None => None,
    };
    #[allow(unused_mut)]
    let mut recording = open_rerun(&args)?;
    let mut view = crate::viz::scene::SceneView::new();
    let viewing = pictures.is_some() || recording.is_some();

    let mut interrupted = false;
    let started = Instant::now();
    let mut first_ts: Option<u64> = None;
    let mut scans = 0u64;
    let mut published = 0u64;
    let mut people_max = 0u32;
    let mut track_ids = std::collections::BTreeSet::new();
    let mut failure: Option<CliError> = None;
    let mut scan_started = Instant::now();
    let mut handle =
        |s: &LidarScan, decode_started: Instant, pipeline: &mut Pipeline| -> Result<(), CliError> {
            let t0 = Instant::now();
            pipeline
                .latency
                .decode
                .record((t0 - decode_started).as_nanos() as u64);
            let mut frame = *pipeline.process(s)?;
            let t1 = Instant::now();
            frame.latency_ns = (t1 - decode_started).as_nanos() as u64;
            if let Some(p) = publisher.as_mut() {
                if p.publish_humans(&frame) {
                    published += 1;
                }
            }
            if let Some(o) = out.as_mut() {
                writeln!(o, "{}", frame_json(&frame))
                    .map_err(|e| CliError(format!("writing results: {e}")))?;
            }
            let t2 = Instant::now();
            pipeline.latency.publish.record((t2 - t1).as_nanos() as u64);
            pipeline
                .latency
                .total
                .record((t2 - decode_started).as_nanos() as u64);
            scans += 1;
            // Pictures and recordings are drawn outside the timed stages.
            if viewing {
                view.capture(pipeline.perception(), &frame, VIEW_BACKGROUND_POINTS);
                if let Some(p) = pictures.as_mut() {
                    p.scan(&view).map_err(CliError)?;
                }
                #[cfg(feature = "rerun")]
                if let Some(r) = recording.as_mut() {
                    r.scene(&view).map_err(CliError)?;
                    r.scalar("stats/latency_ms", frame.latency_ns as f64 / 1e6)
                        .map_err(CliError)?;
                }
            }
            people_max = people_max.max(frame.n_persons);
            for p in frame.persons() {
                track_ids.insert(p.track_id);
            }
            Ok(())
        };
    loop {
        if stop.load(Ordering::Relaxed) {
            interrupted = true;
            break;
        }
        let next = reader.next()?;
        let d = match next {
            Next::Datagram(d) => d,
            Next::Idle => continue,
            Next::End => break,
        };
        if let Some(speed) = speed {
            let first = *first_ts.get_or_insert(d.timestamp_ns);
            let due = Duration::from_nanos(
                ((d.timestamp_ns.saturating_sub(first)) as f64 / speed) as u64,
            );
            // In slices, so that a signal during a long gap of the capture (or a slow
            // --speed) is seen within 50 ms.
            while let Some(wait) = due.checked_sub(started.elapsed()) {
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                std::thread::sleep(wait.min(Duration::from_millis(50)));
            }
        }
        sensors.push(&d, |_, ev| {
            if let SensorEvent::Imu(s) = ev {
                pipeline.imu(s);
            } else if let SensorEvent::Scan(s) = ev {
                if failure.is_none() {
                    if let Err(e) = handle(s, scan_started, &mut pipeline) {
                        failure = Some(e);
                    }
                }
                scan_started = Instant::now();
            }
        });
        if let Some(e) = failure.take() {
            return Err(e);
        }
    }
    // Interrupted: the partial scan is dropped, not run (one more inference would delay
    // the exit by a scan's latency).
    if !interrupted {
        sensors.flush(|_, ev| {
            if let SensorEvent::Scan(s) = ev {
                if failure.is_none() {
                    if let Err(e) = handle(s, scan_started, &mut pipeline) {
                        failure = Some(e);
                    }
                }
            }
        });
    }
    if let Some(e) = failure {
        return Err(e);
    }
    drop(handle);
    if let Some(p) = pictures.as_mut() {
        p.finish(&view).map_err(CliError)?;
    }
    #[cfg(feature = "rerun")]
    if let Some(r) = &recording {
        r.flush().map_err(CliError)?;
    }
    if let Some(mut o) = out {
        o.flush()
            .map_err(|e| CliError(format!("writing results: {e}")))?;
    }
    let wall = started.elapsed().as_secs_f64();
    let l = &pipeline.latency;
    let ms = |h: &crate::pipeline::latency::Histogram, q: f64| h.quantile_ns(q) / 1e6;
    println!(
        "capture: {}{}",
        capture.display(),
        if interrupted {
            " (interrupted by a signal: the numbers cover the scans up to then)"
        } else {
            ""
        }
    );
    println!(
        "scans: {scans} in {wall:.2} s ({:.1} scans/s); people: up to {people_max} at once, {} tracks; frames published: {published}",
        scans as f64 / wall.max(1e-9),
        track_ids.len()
    );
    println!("{:<11} {:>9} {:>9}", "stage", "p50 ms", "p99 ms");
    for (name, h) in [
        ("decode", &l.decode),
        ("perception", &l.perception),
        ("infer", &l.infer),
        ("body", &l.body),
        ("publish", &l.publish),
        ("total", &l.total),
    ] {
        println!("{name:<11} {:>9.2} {:>9.2}", ms(h, 0.5), ms(h, 0.99));
    }
    if let Some(p) = &pictures {
        match (p.written.first(), p.written.last()) {
            (Some(a), Some(b)) => println!(
                "pictures: {} ({} to {})",
                p.written.len(),
                a.display(),
                b.display()
            ),
            _ => println!("pictures: none (no scan)"),
        }
    }
    if let Some(path) = &args.rerun {
        println!(
            "rerun recording: {} (open with `rerun {}`)",
            path.display(),
            path.display()
        );
    }
    let st = sensors.stats(0);
    println!(
        "packets: {} lidar, {} imu; dropped {}; scans complete {}, partial {}",
        st.accepted_lidar,
        st.accepted_imu,
        st.dropped(),
        st.assembly.scans_complete,
        st.assembly.scans_partial
    );
    Ok(())
}
