//! results.jsonl: one JSON object per frame, the format of the simulator's truth.jsonl
//! (SYSTEM.md, Files), so that `livehps eval` compares them directly.

use crate::ipc::HumanFrame;
use crate::ipc::types::{frame_name, mount_source_name};

/// A frame as one results.jsonl line. `frame` ("sensor" or "world") names the frame of the
/// persons' translations and joints; `sensor_to_world` (row-major 4x4, `p_world = R p_sensor
/// + t`) takes them back to the sensor frame: `p_sensor = R^T (p - t)`.
pub fn frame_json(f: &HumanFrame) -> serde_json::Value {
    serde_json::json!({
        "frame_id": f.frame_id,
        "timestamp_ns": f.timestamp_ns,
        "latency_ns": f.latency_ns,
        "frame": frame_name(f.frame),
        "mount_source": mount_source_name(f.mount_source),
        "sensor_to_world": f.sensor_to_world,
        "persons": f.persons().iter().map(|p| serde_json::json!({
            "track_id": p.track_id,
            "num_points": p.num_points,
            "confidence": p.confidence,
            "pose_aa": p.pose_aa.iter().flatten().collect::<Vec<_>>(),
            "betas": p.betas,
            "translation": p.translation,
            "joints": p.joints,
        })).collect::<Vec<_>>(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::mount::{Mount, MountConfidence, MountSource};

    #[test]
    fn ipc_json_names_the_frame_and_carries_the_transform() {
        let mut f = HumanFrame::EMPTY;
        let v = frame_json(&f);
        assert_eq!(v["frame"], "sensor");
        assert_eq!(v["mount_source"], "level");
        assert_eq!(v["sensor_to_world"][0], 1.0);
        let m = Mount::new(
            3.0,
            10.0,
            0.0,
            MountSource::Configured,
            MountConfidence::default(),
        );
        f.set_mount(&m);
        let v = frame_json(&f);
        assert_eq!(v["frame"], "world");
        assert_eq!(v["mount_source"], "configured");
        assert_eq!(v["sensor_to_world"].as_array().map(|a| a.len()), Some(16));
        assert_eq!(v["sensor_to_world"][11], 3.0);
        // `livehps eval --results` scores it in the world frame.
        assert!(crate::cli::eval::hyp_in_world_frame(&v));
        assert!(!crate::cli::eval::hyp_in_world_frame(&frame_json(
            &HumanFrame::EMPTY
        )));
    }
}
