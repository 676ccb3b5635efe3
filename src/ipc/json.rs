//! results.jsonl: one JSON object per frame, the format of the simulator's truth.jsonl
//! (SYSTEM.md, Files), so that `livehps eval` compares them directly.

use crate::ipc::HumanFrame;

/// A frame as one results.jsonl line.
pub fn frame_json(f: &HumanFrame) -> serde_json::Value {
    serde_json::json!({
        "frame_id": f.frame_id,
        "timestamp_ns": f.timestamp_ns,
        "latency_ns": f.latency_ns,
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
