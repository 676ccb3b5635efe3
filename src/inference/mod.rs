//! The network stage: preprocessing identical to training (`fps`) and the ONNX model in tract
//! (`model`, behind the `inference` feature).

pub mod fps;
#[cfg(feature = "inference")]
pub mod model;
#[cfg(feature = "inference")]
pub mod split;
