//! The pipeline's settings, the `[pipeline]` table of the daemon's config. Plain data with no
//! runtime behind it, so that the daemon's config parser builds without the `ipc` and
//! `inference` features (fuzzing, tools).

use crate::perception::PerceptionConfig;
use serde::Deserialize;
use std::path::PathBuf;

/// Most people estimated per scan: the capacity of `ipc::HumanFrame` (`ipc::MAX_PERSONS`,
/// checked at compile time there).
pub const MAX_PEOPLE: usize = 32;
#[cfg(feature = "ipc")]
const _: () = assert!(MAX_PEOPLE == crate::ipc::MAX_PERSONS);

/// Pipeline settings (the `[pipeline]` table of the daemon's config).
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// The ONNX network (f32 or int8). When its streaming pair sits beside it (NAME.onnx ->
    /// NAME.encoder.onnx and NAME.head.onnx, from `export --split`), that pair runs instead.
    pub model: PathBuf,
    /// Use the streaming pair when present (false: always the one-file model).
    pub streaming: bool,
    /// Streaming: how far (degrees) a window's heading may turn from the one its cached frames
    /// were encoded in before the track encodes its window again (0: every scan, exact).
    pub heading_tolerance_deg: f32,
    /// Streaming with NAME.posehead.onnx present: a track's shape is estimated every this
    /// many scans (1: every scan), the pose head runs in between.
    pub betas_every: usize,
    /// An SMPL-layout body model (.npz): the shipped open model, or a licensed SMPL file.
    pub body_model: PathBuf,
    /// Most people estimated per scan (at most 32, the HumanFrame capacity).
    pub max_people: usize,
    /// Largest batch the network runs at once.
    pub max_batch: usize,
    /// Points per frame kept in a track's window (more are downsampled by the window stage).
    pub window_points: usize,
    pub perception: PerceptionConfig,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            model: PathBuf::from("models/livehps-edge-f32.onnx"),
            streaming: true,
            heading_tolerance_deg: 3.0,
            betas_every: 4,
            body_model: PathBuf::from("models/body/open-body.npz"),
            max_people: 16,
            max_batch: 8,
            window_points: 1024,
            perception: PerceptionConfig::default(),
        }
    }
}
