//! Everything Ouster: packet formats (`packet`), sensor metadata (`metadata`), scan assembly
//! (`scan`), the XYZ lookup table (`lut`), and the per-sensor decoder that ties them together
//! with drop accounting (`decoder`).

pub mod decoder;
pub mod emit;
pub mod http;
mod image;
pub mod lut;
pub mod metadata;
pub mod packet;
mod pixels;
pub mod scan;
pub mod sensors;
