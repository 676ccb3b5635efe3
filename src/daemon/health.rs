//! Health counters: packets by kind, drops by reason, scans, people, frames published, queue
//! overflows, stage latencies. Snapshotted into [`Stats`] for `livehps/<sensor>/stats` and
//! into one log line.

use super::source::ReaderCounters;
use crate::ipc::{LAYOUT_VERSION, Stats};
use crate::ouster::decoder::DecodeStats;
use crate::ouster::metadata::SensorInfo;
use crate::perception::Mount;
use crate::pipeline::StageLatency;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// Counters the pipeline thread keeps beside the decoder's.
#[derive(Debug, Default, Clone, Copy, serde::Serialize)]
pub struct DaemonCounters {
    pub frames_published: u64,
    /// Publications iceoryx2 refused (counted, never fatal).
    pub publish_failures: u64,
    /// Scans the pipeline failed on (logged, skipped).
    pub pipeline_errors: u64,
    /// Datagrams dropped while no metadata matched the sensor (restart, mode change).
    pub dropped_resync: u64,
    /// Metadata re-reads that produced a new decoder (and, for a new mode, a new pipeline).
    pub resyncs: u64,
    /// Times the sensor went silent.
    pub silences: u64,
    /// Resyncs to metadata of another geometry or profile.
    pub mode_changes: u64,
    /// Successful metadata reads after the first, and failed reads.
    pub metadata_reloads: u64,
    pub metadata_failures: u64,
    /// People in the latest scan.
    pub people: u64,
}

/// Sum of two decoders' counters: a replaced decoder's totals are kept, not lost.
pub fn add(a: &DecodeStats, b: &DecodeStats) -> DecodeStats {
    let (x, y) = (&a.assembly, &b.assembly);
    DecodeStats {
        lidar_packets: a.lidar_packets + b.lidar_packets,
        imu_packets: a.imu_packets + b.imu_packets,
        accepted_lidar: a.accepted_lidar + b.accepted_lidar,
        accepted_imu: a.accepted_imu + b.accepted_imu,
        wrong_size: a.wrong_size + b.wrong_size,
        unknown_packet_type: a.unknown_packet_type + b.unknown_packet_type,
        bad_crc: a.bad_crc + b.bad_crc,
        serial_mismatch: a.serial_mismatch + b.serial_mismatch,
        init_id_mismatch: a.init_id_mismatch + b.init_id_mismatch,
        assembly: crate::ouster::scan::AssemblyStats {
            scans_complete: x.scans_complete + y.scans_complete,
            scans_partial: x.scans_partial + y.scans_partial,
            late_packets: x.late_packets + y.late_packets,
            duplicate_columns: x.duplicate_columns + y.duplicate_columns,
            bad_measurement_ids: x.bad_measurement_ids + y.bad_measurement_ids,
            invalid_columns: x.invalid_columns + y.invalid_columns,
            out_of_window_columns: x.out_of_window_columns + y.out_of_window_columns,
        },
    }
}

/// Everything counted, at one moment.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Snapshot {
    pub datagrams: u64,
    pub foreign: u64,
    pub queue_overflows: u64,
    pub kernel_drops: u64,
    pub oversize: u64,
    pub socket_errors: u64,
    pub decode: DecodeStats,
    pub daemon: DaemonCounters,
}

impl Snapshot {
    pub fn take(reader: &ReaderCounters, decode: DecodeStats, daemon: DaemonCounters) -> Snapshot {
        Snapshot {
            datagrams: reader.datagrams.load(Relaxed),
            foreign: reader.foreign.load(Relaxed),
            queue_overflows: reader.queue_overflows.load(Relaxed),
            kernel_drops: reader.kernel_drops.load(Relaxed),
            oversize: reader.oversize.load(Relaxed),
            socket_errors: reader.socket_errors.load(Relaxed),
            decode,
            daemon,
        }
    }

    /// The shared-memory form: every counter of the log line, the sensor's current mode
    /// (`info`, None before the first metadata) and the mount perception uses (`mount`, None
    /// before the first pipeline: the level assumption).
    pub fn to_stats(
        &self,
        info: Option<&SensorInfo>,
        started: Instant,
        latency: Option<&StageLatency>,
        mount: Option<&Mount>,
    ) -> Stats {
        let dm = &self.daemon;
        let d = &self.decode;
        let mut s = Stats {
            layout_version: LAYOUT_VERSION,
            sensor_id: info.map_or(0, |i| i.prod_sn),
            time_ns: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |t| t.as_nanos() as u64),
            uptime_ns: started.elapsed().as_nanos() as u64,
            lidar_packets: d.lidar_packets,
            imu_packets: d.imu_packets,
            dropped_wrong_size: d.wrong_size,
            dropped_bad_crc: d.bad_crc,
            dropped_unknown_type: d.unknown_packet_type,
            dropped_serial: d.serial_mismatch,
            dropped_init_id: d.init_id_mismatch,
            dropped_foreign: self.foreign,
            dropped_late: d.assembly.late_packets,
            kernel_drops: self.kernel_drops,
            scans_complete: d.assembly.scans_complete,
            scans_partial: d.assembly.scans_partial,
            queue_overflows: self.queue_overflows,
            frames_published: self.daemon.frames_published,
            people: dm.people,
            datagrams: self.datagrams,
            dropped_oversize: self.oversize,
            dropped_resync: dm.dropped_resync,
            bad_measurement_ids: d.assembly.bad_measurement_ids,
            duplicate_columns: d.assembly.duplicate_columns,
            socket_errors: self.socket_errors,
            resyncs: dm.resyncs,
            mode_changes: dm.mode_changes,
            metadata_reloads: dm.metadata_reloads,
            metadata_failures: dm.metadata_failures,
            silences: dm.silences,
            publish_failures: dm.publish_failures,
            pipeline_errors: dm.pipeline_errors,
            columns_per_frame: info.map_or(0, |i| i.columns_per_frame as u32),
            pixels_per_column: info.map_or(0, |i| i.pixels_per_column as u32),
            frames_per_s: info.map_or(0, |i| i.fps),
            init_id: info.map_or(0, |i| i.init_id),
            ..Stats::default()
        };
        s.set_mount(mount.unwrap_or(&Mount::level()));
        if let Some(l) = latency {
            // Order of ipc::types::STAGES: decode, segment, track, infer, body, publish. The
            // pipeline times segmentation and tracking as one stage: it is reported as
            // "segment", and "track" stays 0.
            let hs = [
                Some(&l.decode),
                Some(&l.perception),
                None,
                Some(&l.infer),
                Some(&l.body),
                Some(&l.publish),
            ];
            for (i, h) in hs.iter().enumerate() {
                if let Some(h) = h {
                    s.latency_p50_us[i] = (h.quantile_ns(0.5) / 1e3) as f32;
                    s.latency_p99_us[i] = (h.quantile_ns(0.99) / 1e3) as f32;
                }
            }
        }
        s
    }

    /// One line for the log: every counter an operator looks at first.
    pub fn log_line(&self) -> String {
        let d = &self.decode;
        let a = &d.assembly;
        format!(
            "datagrams={} packets lidar={} imu={} | scans complete={} partial={} | people={} published={} | \
             drops: queue={} kernel={} foreign={} wrong_size={} bad_crc={} unknown_type={} serial={} \
             init_id={} late={} oversize={} resync={} bad_column_ids={} duplicate_columns={} socket_errors={} | \
             resyncs={} mode_changes={} metadata_reloads={} metadata_failures={} silences={} publish_failures={} pipeline_errors={}",
            self.datagrams,
            d.lidar_packets,
            d.imu_packets,
            a.scans_complete,
            a.scans_partial,
            self.daemon.people,
            self.daemon.frames_published,
            self.queue_overflows,
            self.kernel_drops,
            self.foreign,
            d.wrong_size,
            d.bad_crc,
            d.unknown_packet_type,
            d.serial_mismatch,
            d.init_id_mismatch,
            a.late_packets,
            self.oversize,
            self.daemon.dropped_resync,
            a.bad_measurement_ids,
            a.duplicate_columns,
            self.socket_errors,
            self.daemon.resyncs,
            self.daemon.mode_changes,
            self.daemon.metadata_reloads,
            self.daemon.metadata_failures,
            self.daemon.silences,
            self.daemon.publish_failures,
            self.daemon.pipeline_errors,
        )
    }
}

/// Current resident set size of this process in KiB (Linux /proc), for the log line.
pub fn vm_rss_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}
