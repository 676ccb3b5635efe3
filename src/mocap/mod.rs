//! Mocap (BVH) parsing and retargeting onto the SMPL-layout body model.
