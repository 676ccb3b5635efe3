//! The shared-memory message types: fixed-size `#[repr(C)]` structs, the one source of truth
//! for every consumer (the Python client mirrors them with ctypes; a test checks sizes and
//! offsets against [`layout_json`]). Change a layout only together with [`LAYOUT_VERSION`].

use iceoryx2::prelude::ZeroCopySend;

/// Bumped whenever a field is added, removed, resized or moved.
pub const LAYOUT_VERSION: u32 = 1;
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
            "offsets": {
                "layout_version": offset_of!(Stats, layout_version),
                "sensor_id": offset_of!(Stats, sensor_id),
                "time_ns": offset_of!(Stats, time_ns),
                "uptime_ns": offset_of!(Stats, uptime_ns),
                "lidar_packets": offset_of!(Stats, lidar_packets),
                "frames_published": offset_of!(Stats, frames_published),
                "people": offset_of!(Stats, people),
                "latency_p50_us": offset_of!(Stats, latency_p50_us),
                "latency_p99_us": offset_of!(Stats, latency_p99_us),
            }
        },
        "type_names": {
            "Person": "livehps::Person",
            "HumanFrame": "livehps::HumanFrame",
            "TrackPoint": "livehps::TrackPoint",
            "Stats": "livehps::Stats",
        }
    })
}
