//! The shared-memory message types: fixed-size `#[repr(C)]` structs, the one source of truth
//! for every consumer (the Python client mirrors them with ctypes; a test checks sizes and
//! offsets against [`layout_json`]). Change a layout only together with [`LAYOUT_VERSION`].

use iceoryx2::prelude::ZeroCopySend;

use crate::perception::mount::{Mount, MountSource};

/// Bumped whenever a field is added, removed, resized or moved.
/// 3: `HumanFrame::{frame, mount_source, sensor_to_world}` and the `Stats::mount_*` fields.
pub const LAYOUT_VERSION: u32 = 3;
/// Persons per frame: more people than this in one scan are dropped (lowest confidence first).
pub const MAX_PERSONS: usize = 32;
pub const NUM_JOINTS: usize = 24;
pub const NUM_BETAS: usize = 10;

/// `HumanFrame::frame`: the persons are in the sensor frame (no mount known: the level
/// assumption, `sensor_to_world` the identity).
pub const FRAME_SENSOR: u32 = 0;
/// `HumanFrame::frame`: the persons are in the gravity-aligned world frame of docs/frames.md
/// (a configured or estimated mount); `sensor_to_world` takes the sensor frame there.
pub const FRAME_WORLD: u32 = 1;

/// The name of a `frame` code ("sensor", "world"; "unknown" for any other value).
pub fn frame_name(code: u32) -> &'static str {
    match code {
        FRAME_SENSOR => "sensor",
        FRAME_WORLD => "world",
        _ => "unknown",
    }
}

/// `mount_source` codes (HumanFrame and Stats), in this order: level, configured, imu,
/// ground, imu+ground.
pub const MOUNT_SOURCES: [MountSource; 5] = [
    MountSource::Level,
    MountSource::Configured,
    MountSource::Imu,
    MountSource::Ground,
    MountSource::ImuGround,
];

pub fn mount_source_code(s: MountSource) -> u32 {
    MOUNT_SOURCES.iter().position(|m| *m == s).unwrap_or(0) as u32
}

/// The name of a `mount_source` code (`MountSource::name`; "unknown" for any other value).
pub fn mount_source_name(code: u32) -> &'static str {
    MOUNT_SOURCES
        .get(code as usize)
        .map_or("unknown", |s| s.name())
}

/// Row-major 4x4 identity.
pub const IDENTITY4: [f32; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

/// `p_sensor = R^T (p - t)` for a row-major 4x4 `[R t; 0 1]` taking the sensor frame to the
/// frame of `p`.
pub fn to_sensor_frame(sensor_to_world: &[f32; 16], p: [f32; 3]) -> [f32; 3] {
    let m = sensor_to_world;
    let d = [p[0] - m[3], p[1] - m[7], p[2] - m[11]];
    [
        m[0] * d[0] + m[4] * d[1] + m[8] * d[2],
        m[1] * d[0] + m[5] * d[1] + m[9] * d[2],
        m[2] * d[0] + m[6] * d[1] + m[10] * d[2],
    ]
}

/// One tracked person in one scan. Metres, SMPL joint order, in the frame its
/// [`HumanFrame::frame`] names (the world frame when a mount is known, else the sensor frame).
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
    /// Local joint rotations as axis-angle (joint 0: global orientation, in the frame
    /// [`HumanFrame::frame`] names).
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
    // Version 3: which frame the persons are in, and the transform from the sensor frame.
    /// [`FRAME_SENSOR`] or [`FRAME_WORLD`].
    pub frame: u32,
    /// Where the mount behind `sensor_to_world` comes from (see [`MOUNT_SOURCES`]).
    pub mount_source: u32,
    /// Row-major 4x4 `[R t; 0 1]` used for this scan: `p_world = R p_sensor + t`, so
    /// `p_sensor = R^T (p_world - t)`. The identity in the sensor frame.
    pub sensor_to_world: [f32; 16],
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
        frame: FRAME_SENSOR,
        mount_source: 0,
        sensor_to_world: IDENTITY4,
    };

    pub fn persons(&self) -> &[Person] {
        &self.persons[..(self.n_persons as usize).min(MAX_PERSONS)]
    }

    /// Records the mount the persons are in: the world frame unless it is the level
    /// assumption (the sensor frame, identity).
    pub fn set_mount(&mut self, m: &Mount) {
        self.mount_source = mount_source_code(m.source);
        if m.source == MountSource::Level {
            self.frame = FRAME_SENSOR;
            self.sensor_to_world = IDENTITY4;
        } else {
            self.frame = FRAME_WORLD;
            self.sensor_to_world = m.sensor_to_world;
        }
    }

    /// A point of this frame's persons (a joint, a translation) in the sensor frame.
    pub fn to_sensor(&self, p: [f32; 3]) -> [f32; 3] {
        to_sensor_frame(&self.sensor_to_world, p)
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
    // Version 3: the mount perception uses (`perception::Mount`) and how sure it is.
    /// Sensor height above the ground (m; 0 while unknown).
    pub mount_height_m: f32,
    /// Positive: +x tipped toward the ground.
    pub mount_pitch_deg: f32,
    pub mount_roll_deg: f32,
    /// Where the mount comes from (see [`MOUNT_SOURCES`]: 0 level, 1 configured, 2 imu,
    /// 3 ground, 4 imu+ground).
    pub mount_source: u32,
    /// 1: the height (and so the whole transform) is known (configured, or a ground fit
    /// passing its tests); 0 otherwise.
    pub mount_confident: u32,
    /// Ground fit: low points sampled in the last observed scan, and the plane's inliers.
    pub mount_ground_candidates: u32,
    pub mount_ground_inliers: u32,
    /// RMS distance of the running fit's inliers from the plane (m); 0 without a fit.
    pub mount_ground_rms_m: f32,
    /// Still IMU samples in the running gravity mean.
    pub mount_imu_samples: u32,
    /// Angle between the IMU's up and the ground plane's normal (degrees); negative unless
    /// both are known.
    pub mount_imu_ground_deg: f32,
    /// Row-major 4x4 `p_world = R p_sensor + t` of that mount (the identity for the level
    /// assumption, and before the daemon has a pipeline).
    pub mount_sensor_to_world: [f32; 16],
}

impl Stats {
    /// Datagrams dropped for any reason (the sum of every `dropped_*` counter, kernel drops
    /// and queue overflows).
    pub fn dropped_datagrams(&self) -> u64 {
        self.queue_overflows
            + self.kernel_drops
            + self.dropped_foreign
            + self.dropped_oversize
            + self.dropped_resync
            + self.dropped_wrong_size
            + self.dropped_bad_crc
            + self.dropped_unknown_type
            + self.dropped_serial
            + self.dropped_init_id
            + self.dropped_late
    }

    /// Fills the `mount_*` fields from the mount in use.
    pub fn set_mount(&mut self, m: &Mount) {
        let c = &m.confidence;
        self.mount_height_m = m.height_m;
        self.mount_pitch_deg = m.pitch_deg;
        self.mount_roll_deg = m.roll_deg;
        self.mount_source = mount_source_code(m.source);
        self.mount_confident = c.confident as u32;
        self.mount_ground_candidates = c.ground_candidates;
        self.mount_ground_inliers = c.ground_inliers;
        self.mount_ground_rms_m = c.ground_rms_m;
        self.mount_imu_samples = c.imu_samples;
        self.mount_imu_ground_deg = c.imu_ground_deg;
        self.mount_sensor_to_world = if m.source == MountSource::Level {
            IDENTITY4
        } else {
            m.sensor_to_world
        };
    }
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
                "frame": offset_of!(HumanFrame, frame),
                "mount_source": offset_of!(HumanFrame, mount_source),
                "sensor_to_world": offset_of!(HumanFrame, sensor_to_world),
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
        ("mount_height_m", offset_of!(Stats, mount_height_m)),
        ("mount_pitch_deg", offset_of!(Stats, mount_pitch_deg)),
        ("mount_roll_deg", offset_of!(Stats, mount_roll_deg)),
        ("mount_source", offset_of!(Stats, mount_source)),
        ("mount_confident", offset_of!(Stats, mount_confident)),
        (
            "mount_ground_candidates",
            offset_of!(Stats, mount_ground_candidates),
        ),
        (
            "mount_ground_inliers",
            offset_of!(Stats, mount_ground_inliers),
        ),
        ("mount_ground_rms_m", offset_of!(Stats, mount_ground_rms_m)),
        ("mount_imu_samples", offset_of!(Stats, mount_imu_samples)),
        (
            "mount_imu_ground_deg",
            offset_of!(Stats, mount_imu_ground_deg),
        ),
        (
            "mount_sensor_to_world",
            offset_of!(Stats, mount_sensor_to_world),
        ),
    ];
    serde_json::Value::Object(
        fields
            .iter()
            .map(|(k, v)| (k.to_string(), serde_json::Value::from(*v)))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::mount::MountConfidence;
    use core::mem::{offset_of, size_of};

    #[test]
    fn dropped_datagrams_counts_every_reason_once() {
        let s = Stats {
            queue_overflows: 1,
            kernel_drops: 2,
            dropped_foreign: 4,
            dropped_oversize: 8,
            dropped_resync: 16,
            dropped_wrong_size: 32,
            dropped_bad_crc: 64,
            dropped_unknown_type: 128,
            dropped_serial: 256,
            dropped_init_id: 512,
            dropped_late: 1024,
            lidar_packets: 1 << 20,
            ..Stats::default()
        };
        assert_eq!(s.dropped_datagrams(), 2047);
    }

    fn tilted() -> Mount {
        let c = MountConfidence {
            confident: true,
            ground_candidates: 1500,
            ground_inliers: 1234,
            ground_rms_m: 0.012,
            imu_samples: 400,
            imu_ground_deg: 0.05,
        };
        Mount::new(4.0, 6.0, 2.0, MountSource::ImuGround, c)
    }

    #[test]
    fn version_3_appends_the_frame_and_the_mount() {
        assert_eq!(LAYOUT_VERSION, 3);
        let p = size_of::<Person>();
        // Version 2's fields keep their offsets; version 3 comes after the persons.
        assert_eq!(offset_of!(HumanFrame, persons), 40);
        assert_eq!(offset_of!(HumanFrame, frame), 40 + MAX_PERSONS * p);
        assert_eq!(offset_of!(HumanFrame, mount_source), 44 + MAX_PERSONS * p);
        assert_eq!(
            offset_of!(HumanFrame, sensor_to_world),
            48 + MAX_PERSONS * p
        );
        assert_eq!(size_of::<HumanFrame>(), 48 + MAX_PERSONS * p + 64);
        let v2 = 8 + 18 * 8 + 48 + 13 * 8 + 16;
        assert_eq!(offset_of!(Stats, init_id), v2 - 4);
        assert_eq!(offset_of!(Stats, mount_height_m), v2);
        assert_eq!(offset_of!(Stats, mount_imu_ground_deg), v2 + 36);
        assert_eq!(offset_of!(Stats, mount_sensor_to_world), v2 + 40);
        assert_eq!(size_of::<Stats>(), v2 + 40 + 64);
        let l = layout_json();
        assert_eq!(
            l["HumanFrame"]["offsets"]["sensor_to_world"],
            48 + MAX_PERSONS * p
        );
        assert_eq!(l["Stats"]["offsets"]["mount_sensor_to_world"], v2 + 40);
    }

    #[test]
    fn a_frame_names_its_frame_and_goes_back_to_the_sensor() {
        let mut f = HumanFrame::EMPTY;
        assert_eq!((f.frame, f.sensor_to_world), (FRAME_SENSOR, IDENTITY4));
        f.set_mount(&Mount::level());
        assert_eq!((f.frame, f.mount_source), (FRAME_SENSOR, 0));
        assert_eq!(f.to_sensor([1.0, 2.0, 3.0]), [1.0, 2.0, 3.0]);
        let m = tilted();
        f.set_mount(&m);
        assert_eq!(f.frame, FRAME_WORLD);
        assert_eq!(frame_name(f.frame), "world");
        assert_eq!(mount_source_name(f.mount_source), "imu+ground");
        assert_eq!(f.sensor_to_world, m.sensor_to_world);
        let p_sensor = [7.0, -1.5, -2.5];
        let p_world = m.pose().apply(p_sensor);
        let back = f.to_sensor(p_world);
        for k in 0..3 {
            assert!((back[k] - p_sensor[k]).abs() < 1e-5, "{back:?}");
        }
        assert_eq!(frame_name(7), "unknown");
        assert_eq!(mount_source_name(9), "unknown");
        for (i, s) in MOUNT_SOURCES.iter().enumerate() {
            assert_eq!(mount_source_code(*s), i as u32);
            assert_eq!(mount_source_name(i as u32), s.name());
        }
    }

    #[test]
    fn stats_carry_the_mount_and_its_confidence() {
        let mut s = Stats::default();
        s.set_mount(&tilted());
        assert_eq!(
            (s.mount_height_m, s.mount_pitch_deg, s.mount_roll_deg),
            (4.0, 6.0, 2.0)
        );
        assert_eq!((s.mount_source, s.mount_confident), (4, 1));
        assert_eq!(
            (s.mount_ground_candidates, s.mount_ground_inliers),
            (1500, 1234)
        );
        assert_eq!((s.mount_ground_rms_m, s.mount_imu_samples), (0.012, 400));
        assert_eq!(s.mount_imu_ground_deg, 0.05);
        assert_eq!(s.mount_sensor_to_world[11], 4.0);
        s.set_mount(&Mount::level());
        assert_eq!((s.mount_source, s.mount_confident), (0, 0));
        assert_eq!(s.mount_sensor_to_world, IDENTITY4);
    }
}
