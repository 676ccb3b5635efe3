//! The LiDAR simulator (issue 4): synthetic captures with ground truth, training sequences,
//! and a sensor emulator.
//!
//! - `caster` casts a sensor's rays (the XYZ lookup table's, so decoding gives back what was
//!   simulated) against a ground plane and triangle meshes held in `bvh` trees;
//! - `sensor` turns hits into what the sensor reports (noise, dropouts, signal, NIR) with
//!   ranges quantised as the profile carries them;
//! - `rng` makes everything reproducible from a seed.

pub mod bvh;
pub mod caster;
pub mod dataset;
pub mod emulate;
pub mod frame;
pub mod geom;
pub mod http;
pub mod motion;
pub mod packets;
pub mod person;
pub mod random_scene;
pub mod record;
pub mod render;
pub mod rng;
pub mod scene;
pub mod sensor;
pub mod world;
