//! The shared-memory message types: fixed-size `#[repr(C)]` structs, the one source of truth
//! for every consumer (the Python client mirrors them with ctypes; a test checks sizes and
//! offsets against [`layout_json`]). Change a layout only together with [`LAYOUT_VERSION`].

use iceoryx2::prelude::ZeroCopySend;

/// Bumped whenever a field is added, removed, resized or moved.
pub const LAYOUT_VERSION: u32 = 2;
/// Persons per frame: more people than this in one scan are dropped (lowest confidence first).
pub const MAX_PERSONS: usize = 32;
pub const NUM_JOINTS: usize = 24;
pub const NUM_BETAS: usize = 10;

/// One tracked person in one scan. Sensor frame, metres; SMPL joint order.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("livehps::Person")]
pub struct Person {
    pub track_id: u32,
    /// Points on the person in this scan.
    pub num_points: u32,
    /// 0..1: how much the window behind this estimate can be trusted (fraction of its frames
    /// with enough points).
    pub confidence: f32,
    /// Frames of the track's window that were filled (<= T).
    pub window_frames: u32,
    /// Local joint rotations as axis-angle (joint 0: global orientation in the sensor frame).
    pub pose_aa: [[f32; 3]; NUM_JOINTS],
    /// The same rotations as row-major 3x3 matrices.
    pub rotmats: [[f32; 9]; NUM_JOINTS],
    pub betas: [f32; NUM_BETAS],
    /// SMPL translation: joints = FK(pose, betas) + translation.
    pub translation: [f32; 3],
    /// Global joint positions.
    pub joints: [[f32; 3]; NUM_JOINTS],
}

impl Person {
    pub const ZERO: Person = Person {
        track_id: 0,
        num_points: 0,
        confidence: 0.0,
        window_frames: 0,
        pose_aa: [[0.0; 3]; NUM_JOINTS],
        rotmats: [[0.0; 9]; NUM_JOINTS],
        betas: [0.0; NUM_BETAS],
        translation: [0.0; 3],
        joints: [[0.0; 3]; NUM_JOINTS],
    };
}

/// Everything the daemon knows about the people in one scan.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("livehps::HumanFrame")]
pub struct HumanFrame {
    pub layout_version: u32,
    pub n_persons: u32,
    /// The sensor's serial number.
    pub sensor_id: u64,
    pub frame_id: u64,
    /// Timestamp of the scan's first valid column (sensor clock, ns).
    pub timestamp_ns: u64,
    /// From the scan's last packet to this publication (host clock, ns).
    pub latency_ns: u64,
    pub persons: [Person; MAX_PERSONS],
}

impl HumanFrame {
    pub const EMPTY: HumanFrame = HumanFrame {
        layout_version: LAYOUT_VERSION,
        n_persons: 0,
        sensor_id: 0,
        frame_id: 0,
        timestamp_ns: 0,
        latency_ns: 0,
        persons: [Person::ZERO; MAX_PERSONS],
    };

    pub fn persons(&self) -> &[Person] {
        &self.persons[..(self.n_persons as usize).min(MAX_PERSONS)]
    }
}

/// One foreground point with the track it belongs to (0: not a person).
#[derive(Debug, Clone, Copy, ZeroCopySend, PartialEq)]
#[repr(C)]
#[type_name("livehps::TrackPoint")]
pub struct TrackPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub track_id: u32,
}

/// Pipeline stages whose latency is reported.
pub const STAGES: [&str; 6] = ["decode", "segment", "track", "infer", "body", "publish"];

/// Counters and latencies, about once a second.
#[derive(Debug, Clone, Copy, ZeroCopySend, Default)]
#[repr(C)]
#[type_name("livehps::Stats")]
pub struct Stats {
    pub layout_version: u32,
    pub _reserved: u32,
    pub sensor_id: u64,
    /// Host time of this snapshot (ns since the epoch).
    pub time_ns: u64,
    pub uptime_ns: u64,
    pub lidar_packets: u64,
    pub imu_packets: u64,
    pub dropped_wrong_size: u64,
    pub dropped_bad_crc: u64,
    pub dropped_unknown_type: u64,
    pub dropped_serial: u64,
    pub dropped_init_id: u64,
    pub dropped_foreign: u64,
    pub dropped_late: u64,
    pub kernel_drops: u64,
    pub scans_complete: u64,
    pub scans_partial: u64,
    pub queue_overflows: u64,
    pub frames_published: u64,
    /// Confirmed tracks in the latest scan.
    pub people: u64,
    /// Per stage (order of [`STAGES`]): p50 and p99 latency in microseconds since start.
    pub latency_p50_us: [f32; 6],
    pub latency_p99_us: [f32; 6],
    // Version 2: every other drop reason and event the daemon counts, and the sensor's mode.
    /// Datagrams the reader took off the socket (every one is counted once below or above:
    /// foreign, queue overflow, decoded lidar/IMU, or dropped while resyncing).
    pub datagrams: u64,
    /// Datagrams longer than the receive buffer (truncated by the kernel, dropped).
    pub dropped_oversize: u64,
    /// Sensor datagrams dropped while no metadata matched them (start-up, restart, mode change).
    pub dropped_resync: u64,
    /// Columns with a measurement id past the frame width (a sensor in another mode).
    pub bad_measurement_ids: u64,
    /// Columns received twice within one frame.
    pub duplicate_columns: u64,
    /// recvmsg/poll failures (the reader carries on).
    pub socket_errors: u64,
    /// Decoders replaced after the first: sensor restarts (new init_id) and mode changes.
    pub resyncs: u64,
    /// Resyncs whose metadata had another geometry or profile (new decoder, table and pipeline).
    pub mode_changes: u64,
    /// Metadata reads after the first that succeeded (whether or not anything had changed).
    pub metadata_reloads: u64,
    /// Metadata reads that failed (sensor unreachable, bad JSON); retried.
    pub metadata_failures: u64,
    /// Times the sensor went silent for `input.silence_timeout_s`.
    pub silences: u64,
    pub publish_failures: u64,
    /// Scans the pipeline failed on (skipped).
    pub pipeline_errors: u64,
    /// The mode the decoder runs now (0 before the first metadata).
    pub columns_per_frame: u32,
    pub pixels_per_column: u32,
    pub frames_per_s: u32,
    pub init_id: u32,
}

/// Sizes and field offsets of every message type, as JSON, for foreign-language clients.
pub fn layout_json() -> serde_json::Value {
    use core::mem::{offset_of, size_of};
    serde_json::json!({
        "layout_version": LAYOUT_VERSION,
        "Person": {
            "size": size_of::<Person>(),
            "offsets": {
                "track_id": offset_of!(Person, track_id),
                "num_points": offset_of!(Person, num_points),
                "confidence": offset_of!(Person, confidence),
                "window_frames": offset_of!(Person, window_frames),
                "pose_aa": offset_of!(Person, pose_aa),
                "rotmats": offset_of!(Person, rotmats),
                "betas": offset_of!(Person, betas),
                "translation": offset_of!(Person, translation),
                "joints": offset_of!(Person, joints),
            }
        },
        "HumanFrame": {
            "size": size_of::<HumanFrame>(),
            "offsets": {
                "layout_version": offset_of!(HumanFrame, layout_version),
                "n_persons": offset_of!(HumanFrame, n_persons),
                "sensor_id": offset_of!(HumanFrame, sensor_id),
                "frame_id": offset_of!(HumanFrame, frame_id),
                "timestamp_ns": offset_of!(HumanFrame, timestamp_ns),
                "latency_ns": offset_of!(HumanFrame, latency_ns),
                "persons": offset_of!(HumanFrame, persons),
            }
        },
        "TrackPoint": {
            "size": size_of::<TrackPoint>(),
            "offsets": {
                "x": offset_of!(TrackPoint, x), "y": offset_of!(TrackPoint, y),
                "z": offset_of!(TrackPoint, z), "track_id": offset_of!(TrackPoint, track_id),
            }
        },
        "Stats": {
            "size": size_of::<Stats>(),
            "offsets": stats_offsets(),
        },
        "type_names": {
            "Person": "livehps::Person",
            "HumanFrame": "livehps::HumanFrame",
            "TrackPoint": "livehps::TrackPoint",
            "Stats": "livehps::Stats",
        }
    })
}

/// Offsets of every [`Stats`] field (one object: json! would recurse too deep for them).
fn stats_offsets() -> serde_json::Value {
    use core::mem::offset_of;
    let fields = [
        ("layout_version", offset_of!(Stats, layout_version)),
        ("_reserved", offset_of!(Stats, _reserved)),
        ("sensor_id", offset_of!(Stats, sensor_id)),
        ("time_ns", offset_of!(Stats, time_ns)),
        ("uptime_ns", offset_of!(Stats, uptime_ns)),
        ("lidar_packets", offset_of!(Stats, lidar_packets)),
        ("imu_packets", offset_of!(Stats, imu_packets)),
        ("dropped_wrong_size", offset_of!(Stats, dropped_wrong_size)),
        ("dropped_bad_crc", offset_of!(Stats, dropped_bad_crc)),
        (
            "dropped_unknown_type",
            offset_of!(Stats, dropped_unknown_type),
        ),
        ("dropped_serial", offset_of!(Stats, dropped_serial)),
        ("dropped_init_id", offset_of!(Stats, dropped_init_id)),
        ("dropped_foreign", offset_of!(Stats, dropped_foreign)),
        ("dropped_late", offset_of!(Stats, dropped_late)),
        ("kernel_drops", offset_of!(Stats, kernel_drops)),
        ("scans_complete", offset_of!(Stats, scans_complete)),
        ("scans_partial", offset_of!(Stats, scans_partial)),
        ("queue_overflows", offset_of!(Stats, queue_overflows)),
        ("frames_published", offset_of!(Stats, frames_published)),
        ("people", offset_of!(Stats, people)),
        ("latency_p50_us", offset_of!(Stats, latency_p50_us)),
        ("latency_p99_us", offset_of!(Stats, latency_p99_us)),
        ("datagrams", offset_of!(Stats, datagrams)),
        ("dropped_oversize", offset_of!(Stats, dropped_oversize)),
        ("dropped_resync", offset_of!(Stats, dropped_resync)),
        (
            "bad_measurement_ids",
            offset_of!(Stats, bad_measurement_ids),
        ),
        ("duplicate_columns", offset_of!(Stats, duplicate_columns)),
        ("socket_errors", offset_of!(Stats, socket_errors)),
        ("resyncs", offset_of!(Stats, resyncs)),
        ("mode_changes", offset_of!(Stats, mode_changes)),
        ("metadata_reloads", offset_of!(Stats, metadata_reloads)),
        ("metadata_failures", offset_of!(Stats, metadata_failures)),
        ("silences", offset_of!(Stats, silences)),
        ("publish_failures", offset_of!(Stats, publish_failures)),
        ("pipeline_errors", offset_of!(Stats, pipeline_errors)),
        ("columns_per_frame", offset_of!(Stats, columns_per_frame)),
        ("pixels_per_column", offset_of!(Stats, pixels_per_column)),
        ("frames_per_s", offset_of!(Stats, frames_per_s)),
        ("init_id", offset_of!(Stats, init_id)),
    ];
    serde_json::Value::Object(
        fields
            .iter()
            .map(|(k, v)| (k.to_string(), serde_json::Value::from(*v)))
            .collect(),
    )
}
