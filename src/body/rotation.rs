//! Rotation conversions: 6D <-> rotation matrix <-> axis-angle, in f32.
//!
//! Matrices are row-major `[[f32; 3]; 3]` (`m[row][col]`) and act on column vectors
//! (`v' = m v`), as in SMPL and PyTorch.
//!
//! ## The 6D convention
//!
//! The 6D vector is the first two ROWS of the rotation matrix, `[m[0][0], m[0][1], m[0][2],
//! m[1][0], m[1][1], m[1][2]]`; back to a matrix, `b1 = normalize(a1)`, `b2 = normalize(a2 -
//! (b1.a2) b1)`, `b3 = b1 x b2` are the rows. This is pytorch3d's `matrix_to_rotation_6d` /
//! `rotation_6d_to_matrix`, which the released LiveHPS code (`test.py`: `from
//! pytorch3d.transforms import *`) uses for its pose head and its ground truth. Zhou et al.'s
//! own code takes the first two COLUMNS instead (that is the transpose's rows); both are the
//! same continuous representation, but a network trained with one reads wrong with the other,
//! so we follow LiveHPS. `livehps_train.body` (Python) uses the same convention.

/// A row-major 3x3 matrix.
pub type Mat3 = [[f32; 3]; 3];

/// The identity matrix.
pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Same epsilon as `torch.nn.functional.normalize`, so degenerate input behaves alike.
const NORM_EPS: f32 = 1e-12;

pub(crate) fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f32; 3]) -> [f32; 3] {
    let n = dot(a, a).sqrt().max(NORM_EPS);
    [a[0] / n, a[1] / n, a[2] / n]
}

/// `a * b`.
pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0f32; 3]; 3];
    for (r, row) in m.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = a[r][0] * b[0][c] + a[r][1] * b[1][c] + a[r][2] * b[2][c];
        }
    }
    m
}

/// `m v`.
pub fn mat_vec(m: &Mat3, v: [f32; 3]) -> [f32; 3] {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

/// `m^T`.
pub fn transpose(m: &Mat3) -> Mat3 {
    [
        [m[0][0], m[1][0], m[2][0]],
        [m[0][1], m[1][1], m[2][1]],
        [m[0][2], m[1][2], m[2][2]],
    ]
}

/// 6D (first two rows, see the module docs) -> rotation matrix, by Gram-Schmidt.
pub fn sixd_to_matrix(d: &[f32; 6]) -> Mat3 {
    let a1 = [d[0], d[1], d[2]];
    let a2 = [d[3], d[4], d[5]];
    let b1 = normalize(a1);
    let p = dot(b1, a2);
    let b2 = normalize([a2[0] - p * b1[0], a2[1] - p * b1[1], a2[2] - p * b1[2]]);
    let b3 = cross(b1, b2);
    [b1, b2, b3]
}

/// Rotation matrix -> 6D: its first two rows.
pub fn matrix_to_sixd(m: &Mat3) -> [f32; 6] {
    [m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2]]
}

/// Axis-angle (axis times angle in radians) -> rotation matrix (Rodrigues).
pub fn axis_angle_to_matrix(aa: [f32; 3]) -> Mat3 {
    let theta2 = dot(aa, aa);
    // Below this the Taylor series of sin(t)/t and (1-cos t)/t^2 are exact in f32; the
    // closed forms would divide by ~0.
    let (a, b) = if theta2 < 1e-8 {
        (1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0)
    } else {
        let t = theta2.sqrt();
        (t.sin() / t, (1.0 - t.cos()) / theta2)
    };
    let [x, y, z] = aa;
    // R = I + a K + b K^2, K the cross-product matrix of aa.
    [
        [
            1.0 - b * (y * y + z * z),
            -a * z + b * x * y,
            a * y + b * x * z,
        ],
        [
            a * z + b * x * y,
            1.0 - b * (x * x + z * z),
            -a * x + b * y * z,
        ],
        [
            -a * y + b * x * z,
            a * x + b * y * z,
            1.0 - b * (x * x + y * y),
        ],
    ]
}

/// Rotation matrix -> unit quaternion `[w, x, y, z]` with `w >= 0` (Shepperd's method: the
/// largest diagonal term picks the branch, so it is stable near 180 degrees).
pub fn matrix_to_quaternion(m: &Mat3) -> [f32; 4] {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > m[0][0].max(m[1][1]).max(m[2][2]) {
        let s = (1.0 + tr).max(0.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] >= m[1][1] && m[0][0] >= m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).max(0.0).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] >= m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).max(0.0).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).max(0.0).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        .sqrt()
        .max(NORM_EPS);
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    [
        sign * q[0] / n,
        sign * q[1] / n,
        sign * q[2] / n,
        sign * q[3] / n,
    ]
}

/// Unit quaternion `[w, x, y, z]` -> rotation matrix.
pub fn quaternion_to_matrix(q: [f32; 4]) -> Mat3 {
    let [w, x, y, z] = q;
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Rotation matrix -> axis-angle with the angle in [0, pi].
pub fn matrix_to_axis_angle(m: &Mat3) -> [f32; 3] {
    let [w, x, y, z] = matrix_to_quaternion(m);
    let s = (x * x + y * y + z * z).sqrt();
    // angle = 2 atan2(|v|, w); angle / |v| -> 2 / w as |v| -> 0 (w ~ 1 there).
    let k = if s < 1e-7 {
        2.0 / w.max(NORM_EPS)
    } else {
        2.0 * s.atan2(w) / s
    };
    [k * x, k * y, k * z]
}

/// Geodesic angle in radians between two rotations.
pub fn angle_between(a: &Mat3, b: &Mat3) -> f32 {
    // trace(a^T b) = 1 + 2 cos(angle)
    let mut tr = 0.0;
    for r in 0..3 {
        for c in 0..3 {
            tr += a[r][c] * b[r][c];
        }
    }
    ((tr - 1.0) * 0.5).clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Mat3, b: &Mat3, tol: f32) -> bool {
        (0..3).all(|r| (0..3).all(|c| (a[r][c] - b[r][c]).abs() <= tol))
    }

    /// A small deterministic generator so tests need no extra crate.
    fn lcg(state: &mut u64) -> f32 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    #[test]
    fn quarter_turn_about_z_by_hand() {
        let r = axis_angle_to_matrix([0.0, 0.0, std::f32::consts::FRAC_PI_2]);
        // x -> y, y -> -x.
        let want = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(close(&r, &want, 1e-6), "{r:?}");
        assert_eq!(
            matrix_to_sixd(&r),
            [r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2]]
        );
        let aa = matrix_to_axis_angle(&r);
        assert!((aa[2] - std::f32::consts::FRAC_PI_2).abs() < 1e-6 && aa[0].abs() < 1e-6);
    }

    #[test]
    fn sixd_uses_rows_and_gram_schmidt() {
        // Rows (2,0,0) and (1,3,0): b1 = x, b2 = y, b3 = z.
        let r = sixd_to_matrix(&[2.0, 0.0, 0.0, 1.0, 3.0, 0.0]);
        assert!(close(&r, &IDENTITY, 1e-7), "{r:?}");
        // Rows y and x -> b3 = y x x = -z: a proper rotation, a half turn about (1,1,0).
        let r = sixd_to_matrix(&[0.0, 1.0, 0.0, 1.0, 0.0, 0.0]);
        assert!(close(
            &r,
            &[[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]],
            1e-7
        ));
        let aa = matrix_to_axis_angle(&r);
        let s = std::f32::consts::PI / 2f32.sqrt();
        assert!(
            (aa[0].abs() - s).abs() < 1e-5 && (aa[1].abs() - s).abs() < 1e-5,
            "{aa:?}"
        );
    }

    #[test]
    fn round_trips_on_random_rotations() {
        let mut st = 7u64;
        for i in 0..2000 {
            // Angles up to pi, including near-pi and near-zero ones.
            let scale = match i % 4 {
                0 => 1e-5,
                1 => std::f32::consts::PI * 0.999,
                _ => std::f32::consts::PI,
            };
            let axis = normalize([lcg(&mut st), lcg(&mut st), lcg(&mut st)]);
            let ang = scale * (0.5 + 0.5 * lcg(&mut st)).max(0.01);
            let aa = [axis[0] * ang, axis[1] * ang, axis[2] * ang];
            let r = axis_angle_to_matrix(aa);
            let rt = mat_mul(&r, &transpose(&r));
            assert!(close(&rt, &IDENTITY, 2e-6));
            assert!(close(&sixd_to_matrix(&matrix_to_sixd(&r)), &r, 2e-6));
            let back = axis_angle_to_matrix(matrix_to_axis_angle(&r));
            assert!(close(&back, &r, 2e-5), "{aa:?}");
            assert!(close(
                &quaternion_to_matrix(matrix_to_quaternion(&r)),
                &r,
                2e-6
            ));
            assert!(angle_between(&r, &back) < 1e-3);
        }
    }
}
