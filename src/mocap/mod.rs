//! Mocap (BVH) clips retargeted onto the SMPL-layout body model.
//!
//! Output frame: the world is Z-up, metres, the ground at z = 0; joint 0's rotation maps the
//! body model's frame (Y-up, facing +Z) into it, and `trans` is SMPL's (see [`crate::body`]).
//! Clips come out as SMPL pose sequences (24 local rotations + `trans`) at a chosen rate
//! (10 and 20 Hz for training), with the body's beta0 fitted to the actor's leg length.

pub mod bvh;
pub mod check;
pub mod render;
pub mod retarget;
pub mod skeleton;

pub use bvh::{Bvh, BvhError};
pub use retarget::{Frame, Motion, Retargeter};

use crate::body::BodyModel;
use std::path::Path;

/// Loads and retargets one clip at `fps`; errors name the file.
pub fn retarget_file(path: &Path, model: &BodyModel, fps: f64) -> Result<Motion, String> {
    let bvh = Bvh::load(path).map_err(|e| e.to_string())?;
    let r = Retargeter::new(&bvh, model).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(r.run(fps))
}
