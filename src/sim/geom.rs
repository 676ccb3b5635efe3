//! Small 3D helpers on `[f32; 3]`: vector arithmetic, axis-aligned boxes, rigid transforms and
//! the ray-triangle test (Moller-Trumbore) the ray caster is built on.

use crate::body::Mat3;

pub type V3 = [f32; 3];

#[inline(always)]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline(always)]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline(always)]
pub fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline(always)]
pub fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline(always)]
pub fn norm(a: V3) -> f32 {
    dot(a, a).sqrt()
}
pub fn normalize(a: V3) -> V3 {
    let n = norm(a);
    if n > 0.0 { scale(a, 1.0 / n) } else { a }
}
#[inline(always)]
pub fn dist2(a: V3, b: V3) -> f32 {
    let d = sub(a, b);
    dot(d, d)
}

/// Rotation about Z by `a` radians (row-major, acting on column vectors).
pub fn rot_z(a: f32) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}
pub fn rot_y(a: f32) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}
pub fn rot_x(a: f32) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// A rigid transform `x -> r x + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    pub r: Mat3,
    pub t: V3,
}

impl Rigid {
    pub const IDENTITY: Rigid = Rigid {
        r: crate::body::rotation::IDENTITY,
        t: [0.0; 3],
    };

    /// Yaw (about Z), then pitch (about Y), then roll (about X), in the usual vehicle
    /// convention `R = Rz(yaw) Ry(pitch) Rx(roll)`, at `t`.
    pub fn from_ypr(t: V3, yaw: f32, pitch: f32, roll: f32) -> Rigid {
        use crate::body::rotation::mat_mul;
        Rigid {
            r: mat_mul(&mat_mul(&rot_z(yaw), &rot_y(pitch)), &rot_x(roll)),
            t,
        }
    }
    #[inline(always)]
    pub fn apply(&self, p: V3) -> V3 {
        add(crate::body::rotation::mat_vec(&self.r, p), self.t)
    }
    #[inline(always)]
    pub fn rotate(&self, v: V3) -> V3 {
        crate::body::rotation::mat_vec(&self.r, v)
    }
    /// Row-major homogeneous 4x4 `[R t; 0 1]` (how datasets and configs store a pose).
    pub fn to_matrix4(&self) -> [f32; 16] {
        let (r, t) = (&self.r, &self.t);
        [
            r[0][0], r[0][1], r[0][2], t[0], r[1][0], r[1][1], r[1][2], t[1], r[2][0], r[2][1],
            r[2][2], t[2], 0.0, 0.0, 0.0, 1.0,
        ]
    }
    pub fn inverse(&self) -> Rigid {
        let rt = crate::body::rotation::transpose(&self.r);
        let t = crate::body::rotation::mat_vec(&rt, self.t);
        Rigid {
            r: rt,
            t: [-t[0], -t[1], -t[2]],
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub min: V3,
    pub max: V3,
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb {
        min: [f32::INFINITY; 3],
        max: [f32::NEG_INFINITY; 3],
    };

    #[inline(always)]
    pub fn grow(&mut self, p: V3) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(p[k]);
            self.max[k] = self.max[k].max(p[k]);
        }
    }
    #[inline(always)]
    pub fn merge(&mut self, b: &Aabb) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(b.min[k]);
            self.max[k] = self.max[k].max(b.max[k]);
        }
    }
    pub fn is_empty(&self) -> bool {
        self.min[0] > self.max[0]
    }
    pub fn expanded(&self, m: f32) -> Aabb {
        Aabb {
            min: self.min.map(|x| x - m),
            max: self.max.map(|x| x + m),
        }
    }
    pub fn center(&self) -> V3 {
        std::array::from_fn(|k| 0.5 * (self.min[k] + self.max[k]))
    }
    /// Half the surface area (the SAH cost only needs ratios).
    pub fn half_area(&self) -> f32 {
        if self.is_empty() {
            return 0.0;
        }
        let d = sub(self.max, self.min);
        d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
    }
    /// Entry distance of a ray (origin `o`, inverse direction `inv`) within [0, tmax], or
    /// infinity when it misses.
    #[inline(always)]
    pub fn ray_entry(&self, o: V3, inv: V3, tmax: f32) -> f32 {
        let mut t0 = 0.0f32;
        let mut t1 = tmax;
        for k in 0..3 {
            let a = (self.min[k] - o[k]) * inv[k];
            let b = (self.max[k] - o[k]) * inv[k];
            // min/max written so that NaN (0 * inf, a ray in the slab's plane) is ignored.
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        if t0 <= t1 { t0 } else { f32::INFINITY }
    }
}

/// Moller-Trumbore: distance along the ray to triangle (a, b, c), if hit in (eps, tmax).
#[inline(always)]
pub fn ray_triangle(o: V3, d: V3, a: V3, b: V3, c: V3, tmax: f32) -> Option<f32> {
    let e1 = sub(b, a);
    let e2 = sub(c, a);
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det.abs() < 1e-12 {
        return None;
    }
    let inv = 1.0 / det;
    let s = sub(o, a);
    let u = dot(s, p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = cross(s, e1);
    let v = dot(d, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = dot(e2, q) * inv;
    (t > 1e-4 && t < tmax).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_hits_triangle_at_the_right_distance_and_misses_outside() {
        let (a, b, c) = ([5.0, -1.0, -1.0], [5.0, 1.0, -1.0], [5.0, 0.0, 1.0]);
        let t = ray_triangle([0.0; 3], [1.0, 0.0, 0.0], a, b, c, 100.0);
        assert!((t.unwrap_or(0.0) - 5.0).abs() < 1e-5);
        assert_eq!(
            ray_triangle([0.0; 3], [0.0, 1.0, 0.0], a, b, c, 100.0),
            None
        );
        assert_eq!(
            ray_triangle([0.0; 3], [1.0, 0.0, 0.0], a, b, c, 4.0),
            None,
            "beyond tmax"
        );
    }

    #[test]
    fn box_entry_and_inverse_transform() {
        let bx = Aabb {
            min: [2.0, -1.0, -1.0],
            max: [3.0, 1.0, 1.0],
        };
        let inv = [1.0, f32::INFINITY, f32::INFINITY];
        assert!((bx.ray_entry([0.0; 3], inv, 100.0) - 2.0).abs() < 1e-6);
        assert!(bx.ray_entry([0.0, 2.0, 0.0], inv, 100.0).is_infinite());
        let r = Rigid::from_ypr([1.0, 2.0, 3.0], 0.3, -0.2, 0.1);
        let p = r.inverse().apply(r.apply([0.5, -0.7, 2.0]));
        assert!(dist2(p, [0.5, -0.7, 2.0]) < 1e-10);
    }
}
