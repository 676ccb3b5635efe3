//! The body model stage: SMPL-layout model files, rotation conversions, forward kinematics
//! and linear blend skinning.
//!
//! Conventions (shared with `training/livehps_train/body.py`):
//! - Model frame: SMPL's own, Y-up, metres, the body facing +Z in the rest (T) pose. The
//!   shipped `models/body/open-body.npz` uses it too, so a licensed SMPL file converted to
//!   npz drops in unchanged.
//! - The world frame is set by joint 0's rotation (global orientation) and `trans`: the
//!   daemon's world is the sensor frame and mocap retargeting's is Z-up with the ground at
//!   z = 0 (see `crate::mocap`).
//! - `joints = FK(pose, betas) + trans`, where FK puts the root at the shaped template's
//!   regressed root joint, as SMPL does: `trans` is not the pelvis position.
//! - Rotations: row-major matrices acting on column vectors; 6D = the first two ROWS (the
//!   pytorch3d convention that LiveHPS uses; see [`rotation`]).

pub mod model;
pub mod npz;
pub mod rotation;

pub use model::{BodyModel, BodyModelError, BodyOutput, Problem};
pub use rotation::Mat3;

/// Joints in SMPL's skeleton.
pub const NUM_JOINTS: usize = 24;
/// Shape coefficients used (a file may carry more shape directions; the rest are ignored).
pub const NUM_BETAS: usize = 10;

/// SMPL's joint names, in SMPL's order.
pub const SMPL_JOINT_NAMES: [&str; NUM_JOINTS] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// SMPL's kinematic tree: the parent of each joint (-1 for the root). Parents precede
/// children, so one pass in index order is a valid traversal.
pub const SMPL_PARENTS: [i32; NUM_JOINTS] = [
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
];
