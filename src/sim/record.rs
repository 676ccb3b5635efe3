//! `simulate --scene`: writes a scene's capture (pcap with IPv4 fragmentation, as a real
//! capture has), its metadata, the truth per frame, and optionally per-pixel object labels.

use super::frame::{NONE_LABEL, SceneSim};
use super::packets::{PacketGen, Port};
use crate::capture::pcap_write::{PcapWriter, WriterOptions};
use std::io::{Seek, SeekFrom, Write};
use std::net::{IpAddr, SocketAddr};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecordSummary {
    pub frames: usize,
    pub lidar_packets: u64,
    pub imu_packets: u64,
    pub pcap_records: u64,
    /// Per person (track id order): points in the frame with the most, and in total.
    pub person_points_max: Vec<u32>,
    pub person_points_total: Vec<u64>,
}

#[derive(Debug, thiserror::Error)]
#[error("{path}: {msg}")]
pub struct RecordError {
    pub path: String,
    pub msg: String,
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> RecordError + '_ {
    move |e| RecordError {
        path: path.display().to_string(),
        msg: e.to_string(),
    }
}

/// Writes `out/capture.pcap`, `out/metadata.json`, `out/truth.jsonl` and, with `labels`,
/// `out/labels.npy` (frames x H x W int32, staggered: the object id of each pixel's return,
/// -1 where there is none; ids in `sim::frame`). `frames` limits the number of frames.
pub fn record(
    sim: &mut SceneSim,
    out: &Path,
    frames: Option<usize>,
    labels: bool,
    src_ip: IpAddr,
    dst_ip: IpAddr,
    imu: bool,
) -> Result<RecordSummary, RecordError> {
    let never = AtomicBool::new(false);
    record_until(sim, out, frames, labels, src_ip, dst_ip, imu, &never)
}

/// `record` that ends after the frame in progress once `stop` is set (a signal): the files
/// then hold the frames so far and are complete (pcap finished, labels.npy's header rewritten
/// to that frame count); `RecordSummary::frames` says how many.
#[allow(clippy::too_many_arguments)]
pub fn record_until(
    sim: &mut SceneSim,
    out: &Path,
    frames: Option<usize>,
    labels: bool,
    src_ip: IpAddr,
    dst_ip: IpAddr,
    imu: bool,
    stop: &AtomicBool,
) -> Result<RecordSummary, RecordError> {
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    let meta_path = out.join("metadata.json");
    std::fs::write(&meta_path, sim.info.to_json()).map_err(io_err(&meta_path))?;
    let pcap_path = out.join("capture.pcap");
    let mut pcap =
        PcapWriter::create(&pcap_path, WriterOptions::default()).map_err(|e| RecordError {
            path: pcap_path.display().to_string(),
            msg: e.to_string(),
        })?;
    let truth_path = out.join("truth.jsonl");
    let mut truth =
        std::io::BufWriter::new(std::fs::File::create(&truth_path).map_err(io_err(&truth_path))?);
    let labels_path = out.join("labels.npy");
    let (w, h) = (sim.info.columns_per_frame, sim.info.pixels_per_column);
    let n_frames = frames.unwrap_or(sim.frames).min(sim.frames);
    let mut label_file = if labels {
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(&labels_path).map_err(io_err(&labels_path))?,
        );
        crate::npy::write_header_fixed(&mut f, crate::npy::Dtype::I32, &[n_frames, h, w])
            .map_err(io_err(&labels_path))?;
        Some(f)
    } else {
        None
    };
    let lidar_dst = SocketAddr::new(dst_ip, sim.info.udp_port_lidar);
    let imu_dst = SocketAddr::new(dst_ip, sim.info.udp_port_imu);
    let lidar_src = SocketAddr::new(src_ip, sim.info.udp_port_lidar);
    let imu_src = SocketAddr::new(src_ip, sim.info.udp_port_imu);
    let mut packets = PacketGen::new(sim, imu);
    let mut summary = RecordSummary {
        person_points_max: vec![0; sim.people.len()],
        person_points_total: vec![0; sim.people.len()],
        ..RecordSummary::default()
    };
    let mut write_err = None;
    for k in 0..n_frames {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let t = packets.frame(sim, k, |ts, port, bytes| {
            let (src, dst) = match port {
                Port::Lidar => {
                    summary.lidar_packets += 1;
                    (lidar_src, lidar_dst)
                }
                Port::Imu => {
                    summary.imu_packets += 1;
                    (imu_src, imu_dst)
                }
            };
            if write_err.is_none() {
                write_err = pcap.write_udp(ts, src, dst, bytes).err();
            }
        });
        if let Some(e) = write_err.take() {
            return Err(RecordError {
                path: pcap_path.display().to_string(),
                msg: e.to_string(),
            });
        }
        for p in &t.persons {
            let i = p.track_id as usize - 1;
            summary.person_points_max[i] = summary.person_points_max[i].max(p.num_points);
            summary.person_points_total[i] += p.num_points as u64;
        }
        writeln!(truth, "{}", t.to_json()).map_err(io_err(&truth_path))?;
        if let Some(f) = label_file.as_mut() {
            for &l in &sim.returns.label {
                let v = if l == NONE_LABEL { -1i32 } else { l as i32 };
                f.write_all(&v.to_le_bytes())
                    .map_err(io_err(&labels_path))?;
            }
        }
        summary.frames += 1;
    }
    summary.pcap_records = pcap.frames_written();
    pcap.finish().map_err(|e| RecordError {
        path: pcap_path.display().to_string(),
        msg: e.to_string(),
    })?;
    truth.flush().map_err(io_err(&truth_path))?;
    if let Some(f) = label_file {
        let mut f = f
            .into_inner()
            .map_err(|e| io_err(&labels_path)(e.into_error()))?;
        if summary.frames < n_frames {
            // The header was written for n_frames; the fixed-size header is rewritten in
            // place so that the file is a valid array of the frames written.
            f.seek(SeekFrom::Start(0)).map_err(io_err(&labels_path))?;
            crate::npy::write_header_fixed(&mut f, crate::npy::Dtype::I32, &[summary.frames, h, w])
                .map_err(io_err(&labels_path))?;
        }
        f.flush().map_err(io_err(&labels_path))?;
    }
    Ok(summary)
}
