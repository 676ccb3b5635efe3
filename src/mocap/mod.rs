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

/// Joint rotations faster than this, that come back within [`GLITCH_RUN_S`], are capture
/// glitches (see [`Bvh::repair_glitches`]); 3000 deg/s is twice a fast pirouette's peak.
pub const GLITCH_DEG_PER_S: f64 = 3000.0;
pub const GLITCH_RUN_S: f64 = 0.1;

/// Loads, repairs and retargets one clip at `fps`; errors name the file.
pub fn retarget_file(path: &Path, model: &BodyModel, fps: f64) -> Result<Motion, String> {
    retarget_file_counted(path, model, fps).map(|(m, _)| m)
}

/// [`retarget_file`], also returning how many BVH joint-frames were repaired as glitches.
pub fn retarget_file_counted(
    path: &Path,
    model: &BodyModel,
    fps: f64,
) -> Result<(Motion, usize), String> {
    let mut bvh = Bvh::load(path).map_err(|e| e.to_string())?;
    let map = skeleton::Mapping::detect(&bvh).map_err(|e| format!("{}: {e}", path.display()))?;
    // A header with the wrong rate (CMU-amc2bvh-raw): the glitch repair needs the true one.
    if let Some(dt) = map.frame_time {
        bvh.frame_time = dt;
    }
    // A converter's T-pose frame 0 is no reference for what comes after it.
    let (start, _) = bvh.trim_blank(map.skip_frames);
    let fixed = bvh.repair_glitches(start, GLITCH_DEG_PER_S, GLITCH_RUN_S);
    let r = Retargeter::new(&bvh, model).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok((r.run(fps), fixed))
}
