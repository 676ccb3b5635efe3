//! `livehps segment CAPTURE [--meta JSON] [--config TOML] [--out seg.jsonl] [--png top.png]`
//!
//! Runs background removal, clustering and tracking over a capture's first sensor and writes
//! per scan the people with their ids, point counts, centroids and pixels; `--png` draws the
//! tracks over time seen from above.

use super::CliError;
use super::decode::load_metas;
use crate::capture::pcap::PcapReader;
use crate::ouster::decoder::DecodeOptions;
use crate::ouster::sensors::{SensorEvent, SensorSet};
use crate::perception::{Perception, PerceptionConfig, TrackState};
use std::io::Write;
use std::path::PathBuf;

mod topview;

#[derive(clap::Args, Debug)]
pub struct SegmentArgs {
    /// A pcap or pcapng capture.
    pub capture: PathBuf,
    /// Sensor metadata JSON. Default: the capture's path with a .json extension, or
    /// metadata.json beside it (the simulator's layout).
    #[arg(long)]
    pub meta: Option<PathBuf>,
    /// Perception settings (TOML; fields of the perception config, all optional).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where to write one JSON object per scan (default: stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Draw a top view of the tracks over time into this PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Leave out the per-person pixel lists (smaller output; eval then skips point metrics).
    #[arg(long)]
    pub no_pixels: bool,
}

fn load_config(path: &Option<PathBuf>) -> Result<PerceptionConfig, CliError> {
    let Some(p) = path else {
        return Ok(PerceptionConfig::default());
    };
    let text = std::fs::read_to_string(p).map_err(|e| CliError(format!("{}: {e}", p.display())))?;
    let cfg: PerceptionConfig =
        parse_config(&text).map_err(|e| CliError(format!("{}: {e}", p.display())))?;
    cfg.validate()
        .map_err(|e| CliError(format!("{}: {e}", p.display())))?;
    Ok(cfg)
}

/// The config as TOML: the perception fields at the top level, or under `[perception]`
/// or `[pipeline.perception]` (the daemon's config layout); `[sensor] mount` as in the
/// daemon's config (other `[sensor]` keys are the daemon's and ignored here).
fn parse_config(text: &str) -> Result<PerceptionConfig, String> {
    let mut v: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
    let sensor = v.remove("sensor");
    let pipeline = match v.get("pipeline") {
        Some(toml::Value::Table(p)) => p.get("perception").cloned(),
        _ => None,
    };
    let v = match (v.get("perception"), pipeline) {
        (Some(toml::Value::Table(t)), _) => t.clone(),
        (_, Some(toml::Value::Table(t))) => t,
        _ => v,
    };
    let mut cfg: PerceptionConfig = v.try_into().map_err(|e: toml::de::Error| e.to_string())?;
    if let Some(m) = sensor.as_ref().and_then(|s| s.get("mount")) {
        let spec: crate::perception::MountSpec = m
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| format!("sensor.mount: {e}"))?;
        spec.validate()?;
        cfg.mount = Some(spec);
    }
    Ok(cfg)
}

/// What a segmentation run did.
#[derive(Debug, Clone, Default)]
pub struct SegmentSummary {
    pub scans: u64,
    pub max_people: usize,
    /// Thread CPU time of the perception stage (`Perception::process`) per scan (ms).
    pub process_ms: Vec<f64>,
    /// Stopped by SIGINT/SIGTERM before the capture's end (the output holds the scans so far).
    pub interrupted: bool,
}

pub fn run(args: SegmentArgs) -> Result<(), CliError> {
    let stop = crate::shutdown::stop_flag()
        .map_err(|e| CliError(format!("installing signal handlers: {e}")))?;
    let s = segment_until(&args, &stop)?;
    eprintln!(
        "segment: {} scans, at most {} people at once{}",
        s.scans,
        s.max_people,
        if s.interrupted {
            " (interrupted: the output ends at that scan)"
        } else {
            ""
        }
    );
    Ok(())
}

/// Segments `args.capture` into `args.out` (stdout without), as `livehps segment` does.
pub fn segment(args: &SegmentArgs) -> Result<SegmentSummary, CliError> {
    segment_until(args, &std::sync::atomic::AtomicBool::new(false))
}

/// `segment` that stops at the next datagram once `stop` is set, with its output complete
/// up to that scan (flushed, the PNG written).
pub fn segment_until(
    args: &SegmentArgs,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<SegmentSummary, CliError> {
    let infos = load_metas(&args.capture, args.meta.as_slice())?;
    let cfg = load_config(&args.config)?;
    let info = infos[0].clone();
    let mut perception = Perception::new(&info, cfg).map_err(|e| CliError(e.to_string()))?;
    let mut sensors = SensorSet::new(infos, DecodeOptions::default())?;
    let mut reader = PcapReader::open(&args.capture)?;
    let mut out: Box<dyn Write> = match &args.out {
        Some(p) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(|e| CliError(format!("{}: {e}", p.display())))?,
        )),
        None => Box::new(std::io::stdout().lock()),
    };
    let mut top = args.png.as_ref().map(|_| topview::TopView::default());
    let mut io_error: Option<std::io::Error> = None;
    let (mut scans, mut max_people) = (0u64, 0usize);
    let mut pixels: Vec<u32> = Vec::new();
    let mut process_ms = Vec::new();
    let mut on_event = |sensor: usize, ev: SensorEvent<'_>| {
        if sensor != 0 {
            return;
        }
        let s = match ev {
            SensorEvent::Scan(s) => s,
            SensorEvent::Imu(s) => {
                perception.imu(s);
                return;
            }
        };
        let t0 = crate::cputime::thread_cpu_s();
        perception.process(s);
        process_ms.push((crate::cputime::thread_cpu_s() - t0) * 1e3);
        scans += 1;
        let mut persons = Vec::new();
        for t in perception
            .tracks()
            .iter()
            .filter(|t| t.state == TrackState::Confirmed)
        {
            let mut p = serde_json::json!({
                "track_id": t.id,
                "num_points": t.num_points,
                "centroid": t.centroid,
                "velocity": t.kf.vel,
                "height": t.height,
                "coasting": t.detection.is_none(),
            });
            if !args.no_pixels && t.num_points > 0 {
                pixels.clear();
                pixels.extend(perception.track_pixels(t));
                pixels.sort_unstable();
                p["pixels"] = serde_json::json!(pixels);
            }
            if let Some(tv) = top.as_mut() {
                if t.num_points > 0 {
                    tv.add(t.id, [t.centroid[0], t.centroid[1]]);
                }
            }
            persons.push(p);
        }
        max_people = max_people.max(persons.len());
        let line = serde_json::json!({
            "frame_id": s.frame_id,
            "timestamp_ns": perception.stats().timestamp_ns,
            "stats": perception.stats(),
            "persons": persons,
        });
        if let Err(e) = writeln!(out, "{line}") {
            io_error.get_or_insert(e);
        }
    };
    let interrupted = sensors.run_until(&mut reader, stop, &mut on_event)?;
    drop(on_event);
    if let Some(e) = io_error {
        return Err(CliError(format!("writing output: {e}")));
    }
    out.flush()
        .map_err(|e| CliError(format!("writing output: {e}")))?;
    if let (Some(tv), Some(p)) = (top, &args.png) {
        tv.write(p)?;
    }
    Ok(SegmentSummary {
        scans,
        max_people,
        process_ms,
        interrupted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_toml_sets_fields_and_rejects_typos() {
        let c = parse_config("# tuned\nwindow_frames = 16\ngate_m = 1.5 # wider\n").unwrap();
        assert_eq!((c.window_frames, c.gate_m), (16, 1.5));
        let c = parse_config("[perception]\nbirth_hits = 5\n").unwrap();
        assert_eq!(c.birth_hits, 5);
        assert!(parse_config("window_frame = 16").is_err());
        assert!(parse_config("gate_m 1.5").is_err());
        let c = parse_config(
            "[sensor]\nmount = { height_m = 4.0, pitch_deg = 6.0 }\n[perception]\ngate_m = 1.5\n",
        )
        .unwrap();
        let m = c.mount.unwrap();
        assert_eq!(
            (m.height_m, m.pitch_deg, m.roll_deg),
            (Some(4.0), Some(6.0), None)
        );
        assert_eq!(c.gate_m, 1.5);
        let e = parse_config("[sensor]\nmount = { pitch_deg = 6.0 }\n").unwrap_err();
        assert!(e.contains("needs height_m"), "{e}");
        let e = parse_config("[sensor]\nmount = { height_m = 4, pitch = 6.0 }\n").unwrap_err();
        assert!(e.contains("sensor.mount") && e.contains("pitch"), "{e}");
    }
}
