//! livehps: real-time 3D human pose and shape from Ouster LiDAR.
//!
//! The data path, one module per stage (see ../shared/design/SYSTEM.md):
//! `capture` (pcap / UDP datagrams) -> `ouster` (packet decode, metadata, scan assembly,
//! XYZ lookup table) -> later stages (perception, inference, body, ipc).

pub mod body;
pub mod capture;
pub mod cli;
pub mod cputime;
#[cfg(all(feature = "ipc", feature = "inference"))]
pub mod daemon;
/// Without the runtime features, only the daemon's config parser (fuzzing, tools).
#[cfg(not(all(feature = "ipc", feature = "inference")))]
pub mod daemon {
    pub mod config;
}
pub mod eval;
pub mod inference;
#[cfg(feature = "ipc")]
pub mod ipc;
pub mod mocap;
pub mod npy;
pub mod ouster;
pub mod pages;
pub mod perception;
#[cfg(all(feature = "ipc", feature = "inference"))]
pub mod pipeline;
/// Without the runtime features, only the pipeline's settings (the daemon's config needs them).
#[cfg(not(all(feature = "ipc", feature = "inference")))]
pub mod pipeline {
    pub mod config;
    pub use config::PipelineConfig;
}
pub mod shutdown;
pub mod sim;
pub mod viz;
