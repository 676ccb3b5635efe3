//! `livehps decode CAPTURE [--meta JSON]... [--json] [--xyz-out FILE.npy]`

use super::CliError;
use crate::capture::DatagramSource;
use crate::capture::pcap::PcapReader;
use crate::npy;
use crate::ouster::decoder::DecodeOptions;
use crate::ouster::lut::XyzLut;
use crate::ouster::metadata::SensorInfo;
use crate::ouster::sensors::{SensorEvent, SensorSet};
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct DecodeArgs {
    /// A pcap or pcapng capture.
    pub capture: PathBuf,
    /// Sensor metadata JSON (repeat for several sensors sharing the capture). Default: the
    /// capture's path with a .json extension, or metadata.json beside it.
    #[arg(long = "meta")]
    pub meta: Vec<PathBuf>,
    /// One JSON object per scan and a final totals object, instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write every scan's points (S x H x W x 3 float32, metres, sensor frame, staggered) of
    /// the first sensor to this .npy file.
    #[arg(long)]
    pub xyz_out: Option<PathBuf>,
    /// Accept packets whose CRC does not match (they are still counted).
    #[arg(long)]
    pub no_crc_check: bool,
}

/// The metadata of a capture when no `--meta` is given: `x.pcap` -> `x.json`, or else the
/// simulator's layout, `metadata.json` beside the capture. Every command that reads a capture
/// takes its default from here, so they agree.
pub fn default_meta_path(capture: &Path) -> PathBuf {
    let same = capture.with_extension("json");
    let beside = capture.with_file_name("metadata.json");
    if !same.exists() && beside.exists() {
        beside
    } else {
        same
    }
}

/// Checks that a metadata file exists and reads it; the error names the file and the flag.
pub fn load_meta(p: &Path) -> Result<SensorInfo, CliError> {
    if !p.exists() {
        return Err(CliError(format!(
            "{}: metadata file not found (pass --meta FILE.json)",
            p.display()
        )));
    }
    Ok(SensorInfo::from_file(p)?)
}

pub fn load_metas(capture: &Path, metas: &[PathBuf]) -> Result<Vec<SensorInfo>, CliError> {
    let paths = if metas.is_empty() {
        vec![default_meta_path(capture)]
    } else {
        metas.to_vec()
    };
    paths.iter().map(|p| load_meta(p)).collect()
}

struct XyzWriter {
    file: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
    lut: XyzLut,
    points: Vec<[f32; 3]>,
    scans: usize,
}

impl XyzWriter {
    fn create(path: &Path, info: &SensorInfo) -> Result<XyzWriter, CliError> {
        let f = std::fs::File::create(path)
            .map_err(|e| CliError(format!("{}: {e}", path.display())))?;
        let mut file = std::io::BufWriter::new(f);
        let (h, w) = (info.pixels_per_column, info.columns_per_frame);
        npy::write_header_fixed(&mut file, npy::Dtype::F32, &[0, h, w, 3])
            .map_err(|e| CliError(format!("{}: {e}", path.display())))?;
        Ok(XyzWriter {
            file,
            path: path.to_path_buf(),
            lut: XyzLut::new(info, false),
            points: vec![[0.0; 3]; w * h],
            scans: 0,
        })
    }

    fn write(&mut self, range: &[u32]) -> std::io::Result<()> {
        self.lut.project(range, &mut self.points);
        for p in &self.points {
            for c in p {
                self.file.write_all(&c.to_le_bytes())?;
            }
        }
        self.scans += 1;
        Ok(())
    }

    fn finish(mut self) -> Result<(), CliError> {
        let err = |e: std::io::Error| CliError(format!("{}: {e}", self.path.display()));
        self.file.flush().map_err(err)?;
        let mut f = self
            .file
            .into_inner()
            .map_err(|e| CliError(format!("{}: {e}", self.path.display())))?;
        f.seek(SeekFrom::Start(0))
            .map_err(|e| CliError(format!("{}: {e}", self.path.display())))?;
        npy::write_header_fixed(
            &mut f,
            npy::Dtype::F32,
            &[self.scans, self.lut.h, self.lut.w, 3],
        )
        .map_err(|e| CliError(format!("{}: {e}", self.path.display())))?;
        Ok(())
    }
}

pub fn run(args: DecodeArgs) -> Result<(), CliError> {
    let infos = load_metas(&args.capture, &args.meta)?;
    let mut xyz = match &args.xyz_out {
        Some(p) => Some(XyzWriter::create(p, &infos[0])?),
        None => None,
    };
    let options = DecodeOptions {
        check_crc: !args.no_crc_check,
        ..DecodeOptions::default()
    };
    let mut sensors = SensorSet::new(infos, options)?;
    let mut reader = PcapReader::open(&args.capture)?;
    let mut out = std::io::stdout().lock();
    let mut scan_index = 0usize;
    let mut io_error: Option<std::io::Error> = None;
    if !args.json {
        let _ = writeln!(
            out,
            "{:>6} {:>6} {:>10} {:>9} {:>8} {:>10}",
            "sensor", "scan", "frame_id", "complete", "columns", "points"
        );
    }
    let mut on_event = |sensor: usize, ev: SensorEvent<'_>| {
        let SensorEvent::Scan(s) = ev else { return };
        let points = s.valid_points();
        let line = if args.json {
            serde_json::json!({
                "sensor": sensor, "scan": scan_index, "frame_id": s.frame_id,
                "complete": s.complete, "valid_columns": s.valid_columns,
                "window_columns": s.window_columns, "valid_points": points,
                "packets": s.packets,
            })
            .to_string()
        } else {
            format!(
                "{sensor:>6} {scan_index:>6} {:>10} {:>9} {:>8} {points:>10}",
                s.frame_id,
                if s.complete { "yes" } else { "PARTIAL" },
                format!("{}/{}", s.valid_columns, s.window_columns),
            )
        };
        scan_index += 1;
        let mut r = writeln!(out, "{line}");
        if sensor == 0 {
            if let Some(x) = xyz.as_mut() {
                r = r.and(x.write(&s.range));
            }
        }
        if let Err(e) = r {
            io_error.get_or_insert(e);
        }
    };
    sensors.run_to_end(&mut reader, &mut on_event)?;
    drop(on_event);
    if let Some(e) = io_error {
        return Err(CliError(format!("writing output: {e}")));
    }
    if let Some(x) = xyz {
        x.finish()?;
    }
    let totals = serde_json::json!({
        "capture": args.capture.display().to_string(),
        "source": reader.stats(),
        "routing": sensors.route_stats(),
        "sensors": (0..sensors.len()).map(|i| serde_json::json!({
            "metadata": sensors.decoder(i).info().source_name,
            "profile": sensors.decoder(i).info().profile.name(),
            "stats": sensors.stats(i),
        })).collect::<Vec<_>>(),
    });
    if args.json {
        let _ = writeln!(out, "{}", serde_json::json!({ "totals": totals }));
    } else {
        let _ = writeln!(
            out,
            "totals: {}",
            serde_json::to_string_pretty(&totals).unwrap_or_default()
        );
    }
    Ok(())
}
