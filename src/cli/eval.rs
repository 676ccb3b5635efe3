//! `livehps eval --truth truth.jsonl (--seg seg.jsonl | --results results.jsonl)
//!  [--labels labels.npy] [--match-dist M] [--min-points N] [--seg-range M] [--json]`
//!
//! Tracking (MOTA, MOTP, ID switches, mostly tracked) and, when per-pixel truth exists,
//! per-person point precision/recall. People are matched per frame by ground-plane distance
//! between the reported centroid (seg) or translation (results) and the true pelvis. Scans
//! where the segmenter says it looked for nobody (`stats.detecting` false) are left out and
//! counted: with the perception stage's defaults that is the first scan after a start or a
//! relearn, which alone cannot tell a fixed sensor from a moving one (people are reported
//! from the second scan on), and every scan of a learning period run with
//! `detect_while_learning` off.
//! The report is one JSON object with a section per metric family, so pose metrics can be
//! added beside `tracking` without changing it.

use super::CliError;
use crate::perception::metrics::{
    EvalOptions, HypPerson, MotAccumulator, TrackingReport, TruthPerson,
};
use serde_json::Value;
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// The simulator's truth.jsonl.
    #[arg(long)]
    pub truth: PathBuf,
    /// `livehps segment` output.
    #[arg(long, conflicts_with = "results")]
    pub seg: Option<PathBuf>,
    /// Pipeline results (persons with track_id and translation).
    #[arg(long)]
    pub results: Option<PathBuf>,
    /// Per-pixel object labels (frames x H x W int32, staggered). Default: labels.npy beside
    /// the truth, if there is one.
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// The true mount (mount.json of `simulate --random-scene`: `mount.sensor_to_world`).
    /// Default: mount.json beside the truth, if there is one. Scans whose hypotheses are in
    /// a world frame (the segmenter's `stats.mount.source` other than "level") are scored
    /// against the truth moved into the true world frame (docs/frames.md); the truth is in
    /// the sensor frame.
    #[arg(long)]
    pub mount: Option<PathBuf>,
    /// Largest ground-plane distance (m) for a match.
    #[arg(long, default_value_t = 1.0)]
    pub match_dist: f32,
    /// True people with fewer points are don't-care.
    #[arg(long, default_value_t = 10)]
    pub min_points: u32,
    /// Point precision/recall covers people within this range (m).
    #[arg(long, default_value_t = 25.0)]
    pub seg_range: f32,
    /// Print the full report as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Body model for the pose metrics (results only).
    #[arg(long, default_value = "models/body/open-body.npz")]
    pub body_model: PathBuf,
    /// Frame rate of the capture, for jitter (m/s^3).
    #[arg(long, default_value_t = 10.0)]
    pub fps: f64,
}

/// The simulator's person label range in labels.npy (see `sim::frame`): label
/// `PERSON_BASE + i` is the person with track_id `i + 1`.
const PERSON_BASE: i32 = 1000;
const CARRIED_BASE: i32 = 2000;

#[derive(Debug, serde::Serialize)]
pub struct EvalReport {
    pub truth: String,
    pub hypotheses: String,
    pub frames_evaluated: u64,
    pub frames_learning_skipped: u64,
    pub options: EvalOptions,
    pub tracking: TrackingReport,
    /// The paper's pose metrics, when the hypotheses are pipeline results.
    pub pose: Option<crate::eval::pose::PoseReport>,
}

fn open_lines(
    p: &Path,
) -> Result<impl Iterator<Item = (usize, Result<String, std::io::Error>)>, CliError> {
    let f = std::fs::File::open(p).map_err(|e| CliError(format!("{}: {e}", p.display())))?;
    Ok(BufReader::new(f).lines().enumerate())
}

fn parse_line(
    p: &Path,
    n: usize,
    line: Result<String, std::io::Error>,
) -> Result<Option<Value>, CliError> {
    let line = line.map_err(|e| CliError(format!("{}: {e}", p.display())))?;
    if line.trim().is_empty() {
        return Ok(None);
    }
    serde_json::from_str(&line)
        .map(Some)
        .map_err(|e| CliError(format!("{}: line {}: {e}", p.display(), n + 1)))
}

fn xy(v: &Value) -> Option<[f32; 2]> {
    Some([v.get(0)?.as_f64()? as f32, v.get(1)?.as_f64()? as f32])
}

/// One reported frame: who, where, which pixels; and whether the segmenter was blind
/// (`learning`: it looked for nobody this scan).
struct HypFrame {
    learning: bool,
    /// The positions are in a world frame (a mount in use), not the sensor frame.
    world: bool,
    persons: Vec<HypPerson>,
}

/// Whether a hypothesis line's positions are in a world frame: a segmenter line whose
/// mount's source is given and is not the level assumption, or a results line (ipc layout 3,
/// `ipc::json::frame_json`) whose `frame` is "world".
pub fn hyp_in_world_frame(line: &Value) -> bool {
    line["stats"]["mount"]["source"]
        .as_str()
        .is_some_and(|s| s != "level")
        || line["frame"].as_str() == Some("world")
}

/// The true `sensor_to_world` (row-major 4x4) of a mount.json (`mount.sensor_to_world`, or
/// `sensor_to_world` at the top level).
pub fn load_true_mount(p: &Path) -> Result<[f32; 16], CliError> {
    let err = |m: String| CliError(format!("{}: {m}", p.display()));
    let text = std::fs::read_to_string(p).map_err(|e| err(e.to_string()))?;
    let v: Value = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
    let m = v["mount"]["sensor_to_world"]
        .as_array()
        .or_else(|| v["sensor_to_world"].as_array())
        .ok_or_else(|| err("no mount.sensor_to_world".into()))?;
    let vals: Vec<f32> = m
        .iter()
        .filter_map(|x| x.as_f64())
        .map(|x| x as f32)
        .collect();
    let out: [f32; 16] = vals
        .try_into()
        .map_err(|_| err("sensor_to_world: expected 16 numbers".into()))?;
    if out.iter().any(|x| !x.is_finite()) {
        return Err(err("sensor_to_world: not finite".into()));
    }
    Ok(out)
}

/// `m` (row-major 4x4) applied to a point.
pub fn apply4(m: &[f32; 16], p: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|r| {
        m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3]
    })
}

pub fn xyz(v: &Value) -> Option<[f32; 3]> {
    Some([
        v.get(0)?.as_f64()? as f32,
        v.get(1)?.as_f64()? as f32,
        v.get(2)?.as_f64()? as f32,
    ])
}

fn read_hyps(p: &Path) -> Result<HashMap<u32, HypFrame>, CliError> {
    let mut out = HashMap::new();
    for (n, line) in open_lines(p)? {
        let Some(v) = parse_line(p, n, line)? else {
            continue;
        };
        let bad = |what: &str| CliError(format!("{}: line {}: {what}", p.display(), n + 1));
        let frame = v["frame_id"].as_u64().ok_or_else(|| bad("no frame_id"))? as u32;
        // Scans where the segmenter did not look for people (a relearn, or a learning
        // period spent only learning) are skipped. Older outputs have no `detecting` and
        // detected nothing while learning.
        let stats = &v["stats"];
        let learning = match stats["detecting"].as_bool() {
            Some(detecting) => !detecting,
            None => stats["learning"].as_bool().unwrap_or(false),
        };
        let world = hyp_in_world_frame(&v);
        let mut persons = Vec::new();
        for q in v["persons"].as_array().map(|a| a.as_slice()).unwrap_or(&[]) {
            // Coasting tracks (no points this scan) are predictions, not detections.
            if q["num_points"].as_u64() == Some(0) {
                continue;
            }
            let id = q["track_id"]
                .as_u64()
                .ok_or_else(|| bad("person without track_id"))? as u32;
            let pos = xy(&q["centroid"])
                .or_else(|| xy(&q["translation"]))
                .ok_or_else(|| bad("person without centroid or translation"))?;
            let mut pixels = pixel_ids(&q["pixels"]);
            pixels.sort_unstable();
            persons.push(HypPerson { id, pos, pixels });
        }
        out.insert(
            frame,
            HypFrame {
                learning,
                world,
                persons,
            },
        );
    }
    Ok(out)
}

/// A person's `pixels` list (staggered pixel indices) from a results or truth line; an absent
/// list is empty.
pub fn pixel_ids(v: &Value) -> Vec<u32> {
    v.as_array()
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_u64())
                .map(|x| x as u32)
                .collect()
        })
        .unwrap_or_default()
}

/// Streams frames of a labels.npy (int32, frames x H x W).
struct Labels {
    reader: BufReader<std::fs::File>,
    path: PathBuf,
    pixels: usize,
    frames: usize,
    buf: Vec<u8>,
}

impl Labels {
    fn open(path: &Path) -> Result<Labels, CliError> {
        let err = |m: String| CliError(format!("{}: {m}", path.display()));
        let f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
        let file_len = f.metadata().map_err(|e| err(e.to_string()))?.len();
        let mut reader = BufReader::new(f);
        let (dtype, shape, size) =
            crate::npy::read_header(&mut reader).map_err(|e| err(e.to_string()))?;
        if dtype != crate::npy::Dtype::I32 {
            return Err(err(format!("expected int32 labels, got {dtype:?}")));
        }
        let &[frames, h, w] = shape.as_slice() else {
            return Err(err(format!("expected frames x H x W, shape {shape:?}")));
        };
        // The header is checked against the file before a frame buffer is sized from it.
        if size as u64 > file_len {
            return Err(err(format!(
                "shape {shape:?} needs {size} bytes of labels, the file has {file_len} in all"
            )));
        }
        let pixels = if frames == 0 { 0 } else { h * w };
        Ok(Labels {
            reader,
            path: path.to_path_buf(),
            pixels,
            frames,
            buf: vec![0; pixels * 4],
        })
    }

    /// The next frame's person pixels by truth track id.
    fn next(&mut self) -> Result<HashMap<u32, Vec<u32>>, CliError> {
        self.reader
            .read_exact(&mut self.buf)
            .map_err(|e| CliError(format!("{}: {e}", self.path.display())))?;
        let mut by_person: HashMap<u32, Vec<u32>> = HashMap::new();
        for i in 0..self.pixels {
            let b = &self.buf[i * 4..i * 4 + 4];
            let l = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            if (PERSON_BASE..CARRIED_BASE).contains(&l) {
                by_person
                    .entry((l - PERSON_BASE + 1) as u32)
                    .or_default()
                    .push(i as u32);
            }
        }
        Ok(by_person)
    }
}

pub fn evaluate(args: &EvalArgs) -> Result<EvalReport, CliError> {
    let hyp_path =
        args.seg.as_ref().or(args.results.as_ref()).ok_or_else(|| {
            CliError("eval: pass --seg seg.jsonl or --results results.jsonl".into())
        })?;
    let hyps = read_hyps(hyp_path)?;
    let label_path = args.labels.clone().or_else(|| {
        let p = args.truth.with_file_name("labels.npy");
        p.exists().then_some(p)
    });
    let mut labels = label_path.as_deref().map(Labels::open).transpose()?;
    let mount_path = args.mount.clone().or_else(|| {
        let p = args.truth.with_file_name("mount.json");
        p.exists().then_some(p)
    });
    let true_mount = mount_path.as_deref().map(load_true_mount).transpose()?;
    let options = EvalOptions {
        match_dist_m: args.match_dist,
        min_points: args.min_points,
        seg_max_range_m: args.seg_range,
    };
    let mut mot = MotAccumulator::new(options);
    let (mut evaluated, mut skipped, mut k) = (0u64, 0u64, 0usize);
    let empty = HypFrame {
        learning: false,
        world: false,
        persons: Vec::new(),
    };
    for (n, line) in open_lines(&args.truth)? {
        let Some(v) = parse_line(&args.truth, n, line)? else {
            continue;
        };
        let bad =
            |what: &str| CliError(format!("{}: line {}: {what}", args.truth.display(), n + 1));
        let frame = v["frame_id"].as_u64().ok_or_else(|| bad("no frame_id"))? as u32;
        let frame_labels = match labels.as_mut() {
            Some(l) if k < l.frames => Some(l.next()?),
            _ => None,
        };
        k += 1;
        let hyp = hyps.get(&frame).unwrap_or(&empty);
        if hyp.learning {
            skipped += 1;
            continue;
        }
        let mut truth = Vec::new();
        for q in v["persons"].as_array().map(|a| a.as_slice()).unwrap_or(&[]) {
            let id = q["track_id"]
                .as_u64()
                .ok_or_else(|| bad("person without track_id"))? as u32;
            let pos = match (true_mount.as_ref(), hyp.world) {
                (Some(m), true) => {
                    xyz(&q["joints"][0])
                        .or_else(|| xyz(&q["translation"]))
                        .map(|p| {
                            let w = apply4(m, p);
                            [w[0], w[1]]
                        })
                }
                _ => xy(&q["joints"][0]).or_else(|| xy(&q["translation"])),
            }
            .ok_or_else(|| bad("person without joints or translation"))?;
            let pixels = match (&frame_labels, q["pixels"].as_array()) {
                (Some(l), _) => Some(l.get(&id).cloned().unwrap_or_default()),
                (None, Some(a)) => {
                    let mut px: Vec<u32> = a
                        .iter()
                        .filter_map(|x| x.as_u64())
                        .map(|x| x as u32)
                        .collect();
                    px.sort_unstable();
                    Some(px)
                }
                (None, None) => None,
            };
            let num_points = q["num_points"]
                .as_u64()
                .map(|x| x as u32)
                .or(pixels.as_ref().map(|p| p.len() as u32))
                .unwrap_or(0);
            truth.push(TruthPerson {
                id,
                pos,
                num_points,
                pixels,
            });
        }
        mot.frame(&truth, &hyp.persons);
        evaluated += 1;
    }
    let pose = match &args.results {
        Some(res) => {
            let body = crate::body::BodyModel::load(&args.body_model)?;
            let results = crate::eval::pose::read_frames(res).map_err(CliError)?;
            let truth = crate::eval::pose::read_frames(&args.truth).map_err(CliError)?;
            let r = crate::eval::pose::evaluate(
                &results,
                &truth,
                &body,
                args.match_dist,
                args.min_points as u64,
                args.fps,
            )
            .map_err(CliError)?;
            Some(r)
        }
        None => None,
    };
    Ok(EvalReport {
        pose,
        truth: args.truth.display().to_string(),
        hypotheses: hyp_path.display().to_string(),
        frames_evaluated: evaluated,
        frames_learning_skipped: skipped,
        options,
        tracking: mot.report(),
    })
}

pub fn run(args: EvalArgs) -> Result<(), CliError> {
    let r = evaluate(&args)?;
    let text = if args.json {
        Some(serde_json::to_string_pretty(&r).map_err(|e| CliError(e.to_string()))?)
    } else {
        None
    };
    let mut out = std::io::stdout().lock();
    written(write_report(&mut out, &r, text.as_deref()).and_then(|()| out.flush()))
}

/// The outcome of writing the report: a reader that stopped reading (`eval ... | head`) is
/// not an error of the eval.
fn written(res: std::io::Result<()>) -> Result<(), CliError> {
    match res {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(CliError(format!("writing the report: {e}"))),
    }
}

/// The report as a table, or `json` when given, into `out`.
fn write_report(out: &mut impl Write, r: &EvalReport, json: Option<&str>) -> std::io::Result<()> {
    if let Some(j) = json {
        writeln!(out, "{j}")?;
    } else {
        let t = &r.tracking;
        let opt = |x: Option<f64>| x.map_or("n/a".to_string(), |v| format!("{v:.4}"));
        writeln!(
            out,
            "frames {} (skipped {}: scans where the segmenter reports nobody by design, the first of learning or a relearn)",
            r.frames_evaluated, r.frames_learning_skipped
        )?;
        writeln!(
            out,
            "MOTA {:.4}  MOTP {:.3} m  id switches {} ({:.2} per 100 track-frames)  FP {}  misses {}  of {} person-frames",
            t.mota,
            t.motp_m,
            t.id_switches,
            t.id_switches_per_100_track_frames,
            t.false_positives,
            t.misses,
            t.gt
        )?;
        writeln!(
            out,
            "people {}  mostly tracked (>= 80%) {}",
            t.people, t.mostly_tracked
        )?;
        writeln!(
            out,
            "points within {} m: precision {}  recall {}  (worst person: precision {}  recall {})",
            r.options.seg_max_range_m,
            opt(t.point_precision),
            opt(t.point_recall),
            opt(t.min_person_precision),
            opt(t.min_person_recall)
        )?;
        writeln!(
            out,
            "{:>6} {:>8} {:>8} {:>7} {:>4} {:>9} {:>9}",
            "person", "visible", "tracked", "frac", "ids", "precision", "recall"
        )?;
        for p in &t.per_person {
            writeln!(
                out,
                "{:>6} {:>8} {:>8} {:>7.3} {:>4} {:>9} {:>9}",
                p.id,
                p.visible_frames,
                p.tracked_frames,
                p.tracked_fraction,
                p.track_ids,
                opt(p.precision),
                opt(p.recall)
            )?;
        }
        if let Some(p) = &r.pose {
            writeln!(
                out,
                "pose ({} matched person-frames): J Err P/PS/PST {:.1} / {:.1} / {:.1} mm  V Err P/PS/PST {:.1} / {:.1} / {:.1} mm  Ang Err {:.1} deg  jitter {:.1} m/s^3",
                p.matched,
                p.j_err_p_mm,
                p.j_err_ps_mm,
                p.j_err_pst_mm,
                p.v_err_p_mm,
                p.v_err_ps_mm,
                p.v_err_pst_mm,
                p.ang_err_deg,
                p.jitter_m_s3
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pipe whose reader has gone after `left` bytes.
    struct ClosedPipe {
        left: usize,
    }

    impl Write for ClosedPipe {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.left == 0 {
                return Err(std::io::Error::from(std::io::ErrorKind::BrokenPipe));
            }
            let n = buf.len().min(self.left);
            self.left -= n;
            Ok(n)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_closed_output_pipe_ends_the_report_cleanly() {
        let mut tracking = TrackingReport::default();
        tracking.per_person = vec![Default::default(); 3];
        let r = EvalReport {
            truth: "truth.jsonl".into(),
            hypotheses: "seg.jsonl".into(),
            frames_evaluated: 10,
            frames_learning_skipped: 0,
            options: EvalOptions::default(),
            tracking,
            pose: None,
        };
        // The reader takes the first line only (`| head -1`): writing stops with an
        // error, which is a clean end, not a failure (println! panicked here).
        let res = write_report(&mut ClosedPipe { left: 40 }, &r, None);
        assert_eq!(
            res.as_ref().map_err(|e| e.kind()),
            Err(std::io::ErrorKind::BrokenPipe)
        );
        assert!(written(res).is_ok());
        let full = write_report(&mut ClosedPipe { left: 0 }, &r, Some("{}"));
        assert!(written(full).is_ok());
        // Other write errors still fail the command.
        assert!(written(Err(std::io::Error::other("disk full"))).is_err());
    }

    #[test]
    fn labels_give_each_frames_person_pixels_and_bad_files_are_named() {
        let dir = std::env::temp_dir().join(format!("livehps-eval-labels-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Two frames of 2 x 3: person 1 (label 1000) and person 3 (1002); a carried object
        // (2000) and the background (0, 7) are nobody.
        let data: [i32; 12] = [0, 1000, 1000, 2000, 7, 1002, 1002, 0, 0, 0, 0, 1000];
        let good = dir.join("labels.npy");
        let mut f = std::fs::File::create(&good).unwrap();
        crate::npy::write_array(&mut f, &[2, 2, 3], &data).unwrap();
        drop(f);
        let mut l = Labels::open(&good).unwrap();
        assert_eq!((l.frames, l.pixels), (2, 6));
        let f0 = l.next().unwrap();
        assert_eq!(f0.len(), 2, "{f0:?}");
        assert_eq!(f0[&1], vec![1, 2]);
        assert_eq!(f0[&3], vec![5]);
        assert_eq!(l.next().unwrap()[&1], vec![5]);
        assert!(l.next().is_err(), "no third frame");

        // A header that claims more frames than the file holds, the wrong dtype, the wrong
        // rank: each an error naming the file, none a panic or a huge allocation.
        let mut big = Vec::new();
        crate::npy::write_header(
            &mut big,
            crate::npy::Dtype::I32,
            &[1 << 20, 1 << 20, 1 << 10],
        )
        .unwrap();
        let mut f32s = Vec::new();
        crate::npy::write_array(&mut f32s, &[1, 1, 1], &[1.0f32]).unwrap();
        let mut flat = Vec::new();
        crate::npy::write_array(&mut flat, &[2], &[1i32, 2]).unwrap();
        let cases = [
            ("big.npy", big, "needs"),
            ("f32.npy", f32s, "int32"),
            ("flat.npy", flat, "frames x H x W"),
        ];
        for (name, bytes, want) in cases {
            let p = dir.join(name);
            std::fs::write(&p, bytes).unwrap();
            let e = Labels::open(&p).err().expect(name).0;
            assert!(e.contains(name) && e.contains(want), "{e}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
