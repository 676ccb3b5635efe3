//! Seeing what the pipeline sees: pictures of scans (`replay --png`) and Rerun recordings
//! (`replay --rerun`, `livehps view`), both drawn from one [`scene::SceneView`] a scan.

pub mod canvas;
#[cfg(feature = "ipc")]
pub mod pictures;
#[cfg(feature = "rerun")]
pub mod rerun;
#[cfg(feature = "ipc")]
pub mod scene;
