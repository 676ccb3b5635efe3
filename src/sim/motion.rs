//! Procedural human motion in SMPL's joint layout: walking, running and standing gaits with
//! per-style variation (stride, arm swing, knee lift, posture). People move with these until
//! retargeted mocap clips are available (see .notes/sim-needs-body.md); a gait is a function
//! of its phase, so a person's legs follow the distance they actually cover.
//!
//! Angles are local joint rotations in the body model's rest frame (Y-up, facing +Z, the
//! body's left at +X): hip flexion is a negative rotation about X, knee flexion positive.

use super::geom::{rot_x, rot_y, rot_z};
use super::rng::Rng;
use super::scene::MotionKind;
use crate::body::rotation::{IDENTITY, mat_mul, matrix_to_axis_angle};
use crate::body::{Mat3, NUM_JOINTS};
use std::f32::consts::PI;

/// How one person moves: amplitudes in radians, stride in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitStyle {
    pub kind: MotionKind,
    /// Distance covered per full gait cycle (two steps).
    pub stride_m: f32,
    pub hip: f32,
    pub knee: f32,
    pub arm: f32,
    pub elbow: f32,
    pub lean: f32,
    /// How far the arms hang out from the body (radians from straight down).
    pub arm_out: f32,
    pub twist: f32,
}

impl GaitStyle {
    /// A style drawn from `style` (any integer gives a plausible gait of that kind).
    pub fn new(kind: MotionKind, style: u64) -> GaitStyle {
        let mut r = Rng::derive(0x6a17, style);
        let j = |r: &mut Rng, lo: f32, hi: f32| r.range(lo, hi);
        let d = PI / 180.0;
        match kind {
            MotionKind::Walk | MotionKind::Stand => GaitStyle {
                kind,
                stride_m: j(&mut r, 1.2, 1.6),
                hip: j(&mut r, 20.0, 30.0) * d,
                knee: j(&mut r, 45.0, 65.0) * d,
                arm: j(&mut r, 10.0, 30.0) * d,
                elbow: j(&mut r, 10.0, 35.0) * d,
                lean: j(&mut r, 0.0, 6.0) * d,
                arm_out: j(&mut r, 6.0, 15.0) * d,
                twist: j(&mut r, 3.0, 8.0) * d,
            },
            MotionKind::Run => GaitStyle {
                kind,
                stride_m: j(&mut r, 2.2, 3.0),
                hip: j(&mut r, 35.0, 45.0) * d,
                knee: j(&mut r, 80.0, 105.0) * d,
                arm: j(&mut r, 30.0, 45.0) * d,
                elbow: j(&mut r, 70.0, 95.0) * d,
                lean: j(&mut r, 6.0, 14.0) * d,
                arm_out: j(&mut r, 8.0, 18.0) * d,
                twist: j(&mut r, 5.0, 10.0) * d,
            },
        }
    }

    /// Local joint rotations at gait `phase` (radians; one cycle is 2 pi) and time `t`
    /// (seconds, for the idle sway of a standing person). Joint 0 is identity: the caller
    /// sets the global orientation.
    pub fn pose(&self, phase: f32, t: f32) -> [Mat3; NUM_JOINTS] {
        let mut p = [IDENTITY; NUM_JOINTS];
        let (hip, knee, arm, twist) = if self.kind == MotionKind::Stand {
            // Weight shifts and a little arm movement, about every 4 s.
            let s = (t * 1.6).sin();
            (
                0.04 * s,
                0.08 + 0.04 * (t * 0.9).cos().abs(),
                0.05 * (t * 1.1).sin(),
                0.03 * s,
            )
        } else {
            (self.hip, self.knee, self.arm, self.twist)
        };
        let stand = self.kind == MotionKind::Stand;
        for (side, ph) in [(0usize, phase), (1usize, phase + PI)] {
            let (hip_j, knee_j, ankle_j) = [(1, 4, 7), (2, 5, 8)][side];
            let flex = hip * ph.sin();
            // The knee bends most in mid-swing (hip moving forward), little in stance.
            let k = if stand {
                knee
            } else {
                0.08 + knee * ph.cos().max(0.0).powf(1.5) + 0.1 * (2.0 * ph).sin().max(0.0)
            };
            p[hip_j] = rot_x(-flex);
            p[knee_j] = rot_x(k);
            p[ankle_j] = rot_x(-0.15 * ph.sin() - 0.05);
        }
        // Arms: down by the sides, swinging against the legs.
        let sway = if stand { arm } else { arm * phase.sin() };
        let down = PI / 2.0 - self.arm_out;
        p[16] = mat_mul(&rot_x(sway), &rot_z(-down));
        p[17] = mat_mul(&rot_x(-sway), &rot_z(down));
        let elbow = self.elbow
            + if stand {
                0.0
            } else {
                0.3 * self.elbow * phase.sin()
            };
        p[18] = rot_y(-elbow);
        p[19] = rot_y(elbow);
        // Trunk: forward lean, counter-rotation of shoulders against the pelvis.
        p[3] = mat_mul(&rot_x(self.lean), &rot_y(-twist * phase.sin()));
        p[6] = rot_y(-0.5 * twist * phase.sin());
        p[12] = rot_x(-0.6 * self.lean);
        p
    }

    /// Vertical bob of the pelvis (metres): lowest at double support, twice per cycle.
    pub fn bob(&self, phase: f32) -> f32 {
        match self.kind {
            MotionKind::Stand => 0.0,
            MotionKind::Walk => 0.02 * (2.0 * phase).cos(),
            MotionKind::Run => 0.04 * (2.0 * phase).cos() - 0.03,
        }
    }
}

/// Rotation matrices to SMPL axis-angle (72 numbers, joint-major).
pub fn to_axis_angle(pose: &[Mat3; NUM_JOINTS]) -> [[f32; 3]; NUM_JOINTS] {
    std::array::from_fn(|j| matrix_to_axis_angle(&pose[j]))
}

/// The global orientation that turns the body model's frame (Y-up, facing +Z) into a Z-up
/// world with the body facing `heading` (radians from +X, counter-clockwise).
pub fn upright(heading: f32) -> Mat3 {
    mat_mul(&rot_z(heading + PI / 2.0), &rot_x(PI / 2.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rotation::mat_vec;

    #[test]
    fn upright_faces_the_heading_with_the_head_up() {
        let r = upright(0.5);
        let up = mat_vec(&r, [0.0, 1.0, 0.0]);
        let fwd = mat_vec(&r, [0.0, 0.0, 1.0]);
        assert!((up[2] - 1.0).abs() < 1e-6);
        assert!((fwd[0] - 0.5f32.cos()).abs() < 1e-6 && (fwd[1] - 0.5f32.sin()).abs() < 1e-6);
    }

    #[test]
    fn legs_alternate_over_a_cycle() {
        let g = GaitStyle::new(MotionKind::Walk, 3);
        // At phase pi/2 the left thigh is forward (+Z) and the right one back.
        let p = g.pose(PI / 2.0, 0.0);
        let l = mat_vec(&p[1], [0.0, -1.0, 0.0]);
        let r = mat_vec(&p[2], [0.0, -1.0, 0.0]);
        assert!(l[2] > 0.2 && r[2] < -0.2, "left {l:?} right {r:?}");
    }
}
