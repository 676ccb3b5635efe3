//! The network works in each window's canonical heading frame: the window is turned about the
//! sensor's vertical axis until its mean bearing lies on +x (training/livehps_train/batches.py
//! `canonicalize`). Centred points alone cannot tell the network where the sensor is, hence
//! which side of the person it sees; in this frame the sensor is always at -x. Outputs are
//! turned back (`outputs_to_sensor` there; `to_sensor` here).

use crate::body::rotation::{mat_mul, matrix_to_sixd, sixd_to_matrix};
use crate::inference::model::TrackEstimate;

/// cos and sin of the window's mean bearing (the rotation by minus that angle brings it to +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heading {
    pub c: f32,
    pub s: f32,
}

impl Heading {
    pub const IDENTITY: Heading = Heading { c: 1.0, s: 0.0 };

    /// From the window's per-frame point means (sensor frame).
    pub fn of_window(loc: &[[f32; 3]]) -> Heading {
        if loc.is_empty() {
            return Heading::IDENTITY;
        }
        let n = loc.len() as f32;
        let mx = loc.iter().map(|l| l[0]).sum::<f32>() / n;
        let my = loc.iter().map(|l| l[1]).sum::<f32>() / n;
        let norm = (mx * mx + my * my).sqrt().max(1e-6);
        Heading {
            c: mx / norm,
            s: my / norm,
        }
    }

    /// Sensor frame -> canonical frame (rotation by minus the bearing).
    #[inline]
    pub fn to_canonical(&self, p: [f32; 3]) -> [f32; 3] {
        [
            self.c * p[0] + self.s * p[1],
            -self.s * p[0] + self.c * p[1],
            p[2],
        ]
    }

    /// Canonical frame -> sensor frame.
    #[inline]
    pub fn to_sensor_vec(&self, p: [f32; 3]) -> [f32; 3] {
        [
            self.c * p[0] - self.s * p[1],
            self.s * p[0] + self.c * p[1],
            p[2],
        ]
    }

    /// Turns a network estimate back into the sensor frame. `rest_pelvis` is the shaped rest
    /// pelvis j0 of the estimated betas: SMPL's translation turns about it, so the bias
    /// becomes R^T b + (R^T - I) j0 (then the frame's point mean plus the bias is the SMPL
    /// translation, as in the sensor frame).
    pub fn to_sensor(&self, e: &mut TrackEstimate, rest_pelvis: [f32; 3]) {
        for j in e.joints.iter_mut() {
            *j = self.to_sensor_vec(*j);
        }
        let b = self.to_sensor_vec(e.trans_bias);
        let r = self.to_sensor_vec(rest_pelvis);
        e.trans_bias = [
            b[0] + r[0] - rest_pelvis[0],
            b[1] + r[1] - rest_pelvis[1],
            b[2] + r[2] - rest_pelvis[2],
        ];
        // The raw 6D is made a rotation first (Gram-Schmidt), then turned: Gram-Schmidt does
        // not commute with mixing the two rows, and turning the raw rows put the root 2.2 deg
        // (median) off the rotation training scores (batches.outputs_to_sensor does the same).
        let m = sixd_to_matrix(&e.pose6d[0]);
        let rt = [
            [self.c, -self.s, 0.0],
            [self.s, self.c, 0.0],
            [0.0, 0.0, 1.0],
        ];
        e.pose6d[0] = matrix_to_sixd(&mat_mul(&rt, &m));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rotation::axis_angle_to_matrix;

    #[test]
    fn a_person_at_plus_y_is_turned_onto_plus_x_and_back() {
        let h = Heading::of_window(&[[0.0, 5.0, 1.0], [0.0, 5.2, 1.0]]);
        let q = h.to_canonical([0.0, 5.0, 1.0]);
        assert!(
            (q[0] - 5.0).abs() < 1e-6 && q[1].abs() < 1e-6 && q[2] == 1.0,
            "{q:?}"
        );
        assert_eq!(
            h.to_sensor_vec(q).map(|v| (v * 1e5).round()),
            [0.0, 5e5, 1e5]
        );
    }

    #[test]
    fn a_raw_root_6d_is_orthonormalised_before_it_is_turned() {
        // The network's 6D is not orthonormal; the rotation it means is Gram-Schmidt of it,
        // and that rotation is what must turn (turning the raw rows first gives another one).
        let h = Heading::of_window(&[[1.0, 2.0, 0.0]]);
        let raw = [0.9f32, 0.3, -0.2, 0.5, 1.1, 0.4];
        let mut e = TrackEstimate::ZERO;
        e.pose6d[0] = raw;
        h.to_sensor(&mut e, [0.0; 3]);
        let rt = [[h.c, -h.s, 0.0], [h.s, h.c, 0.0], [0.0, 0.0, 1.0]];
        let want = mat_mul(&rt, &sixd_to_matrix(&raw));
        let got = sixd_to_matrix(&e.pose6d[0]);
        for r in 0..3 {
            for k in 0..3 {
                assert!((got[r][k] - want[r][k]).abs() < 1e-5, "{got:?} vs {want:?}");
            }
        }
    }

    #[test]
    fn root_rotation_and_translation_go_back_to_the_sensor_frame() {
        let h = Heading::of_window(&[[3.0, -4.0, 0.0]]);
        // A root orientation in the sensor frame, and its canonical version Rz(-phi) M.
        let m = axis_angle_to_matrix([0.3, -0.2, 1.1]);
        let rz = [[h.c, h.s, 0.0], [-h.s, h.c, 0.0], [0.0, 0.0, 1.0]];
        let mut e = TrackEstimate::ZERO;
        e.pose6d[0] = matrix_to_sixd(&mat_mul(&rz, &m));
        let j0 = [0.0, 0.9, 0.1];
        // A true sensor-frame SMPL translation t and its canonical version R(t + j0) - j0.
        let t = [1.0f32, 2.0, 0.5];
        let c = h.to_canonical([t[0] + j0[0], t[1] + j0[1], t[2] + j0[2]]);
        e.trans_bias = [c[0] - j0[0], c[1] - j0[1], c[2] - j0[2]]; // loc = 0 here
        h.to_sensor(&mut e, j0);
        let back = sixd_to_matrix(&e.pose6d[0]);
        for r in 0..3 {
            for k in 0..3 {
                assert!((back[r][k] - m[r][k]).abs() < 1e-5);
            }
        }
        for k in 0..3 {
            assert!((e.trans_bias[k] - t[k]).abs() < 1e-5, "{:?}", e.trans_bias);
        }
    }
}
