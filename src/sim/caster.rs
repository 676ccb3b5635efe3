//! Casts a sensor's rays against the scene. The rays are exactly the XYZ lookup table's
//! (`direction`, `offset` per pixel, staggered), so a range found here decodes back to the
//! same point. Meshes are cast in object order: only the pixels whose direction can reach
//! the object's bounding box are tried, which is what makes one person among 262k rays, or
//! a dataset sequence that needs only that person, cheap.

use super::bvh::Bvh;
use super::geom::{Aabb, V3, cross, dot, normalize, sub};
use crate::ouster::lut::XyzLut;
use crate::ouster::metadata::SensorInfo;
use std::f32::consts::PI;

/// No object at this pixel.
pub const NONE: u32 = u32::MAX;

/// Per-row angular layout, when the row's azimuth advances by a constant step per column and
/// its elevation is constant (true for every lidar-to-sensor transform that is a rotation
/// about Z, i.e. every real Ouster metadata). Other rows fall back to all columns.
#[derive(Debug, Clone, Copy)]
struct RowAngles {
    az0: f32,
    el_min: f32,
    el_max: f32,
    regular: bool,
}

#[derive(Debug, Clone)]
pub struct RayTable {
    pub w: usize,
    pub h: usize,
    pub dir: Vec<V3>,
    pub origin: Vec<V3>,
    rows: Vec<RowAngles>,
    /// Azimuth change per column (radians, signed).
    step: f32,
    /// Largest |component| of any ray origin: boxes grow by this to stay conservative.
    origin_pad: f32,
}

fn wrap_pi(a: f32) -> f32 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a <= -PI {
        a += 2.0 * PI;
    }
    a
}

impl RayTable {
    pub fn new(info: &SensorInfo) -> RayTable {
        let lut = XyzLut::new(info, false);
        let (w, h) = (lut.w, lut.h);
        let mut dir = Vec::with_capacity(w * h);
        let mut origin = Vec::with_capacity(w * h);
        for r in 0..h {
            for c in 0..w {
                dir.push(lut.direction(r, c));
                origin.push(lut.offset(r, c));
            }
        }
        let az = |d: V3| d[1].atan2(d[0]);
        let el = |d: V3| d[2].atan2((d[0] * d[0] + d[1] * d[1]).sqrt());
        // The sign of the per-column step: from column 0 to 1 of row 0.
        let step = if w > 1 {
            wrap_pi(az(dir[1]) - az(dir[0]))
        } else {
            0.0
        };
        let step = step.signum() * 2.0 * PI / w as f32;
        let rows = (0..h)
            .map(|r| {
                let az0 = az(dir[r * w]);
                let (mut el_min, mut el_max, mut regular) =
                    (f32::INFINITY, f32::NEG_INFINITY, true);
                for c in 0..w {
                    let d = dir[r * w + c];
                    let e = el(d);
                    el_min = el_min.min(e);
                    el_max = el_max.max(e);
                    if wrap_pi(az(d) - (az0 + step * c as f32)).abs() > 1e-3 {
                        regular = false;
                    }
                }
                regular &= el_max - el_min < 1e-3;
                RowAngles {
                    az0,
                    el_min,
                    el_max,
                    regular,
                }
            })
            .collect();
        let origin_pad = origin
            .iter()
            .flat_map(|o| o.iter())
            .fold(0.0f32, |m, x| m.max(x.abs()))
            + 1e-3;
        RayTable {
            w,
            h,
            dir,
            origin,
            rows,
            step,
            origin_pad,
        }
    }

    /// Calls `f(pixel)` for every pixel (row-major, staggered index) whose ray may hit `bb`
    /// (sensor frame). Conservative: never skips a pixel that hits.
    pub fn for_each_pixel_in(&self, bb: &Aabb, mut f: impl FnMut(usize)) {
        let bb = bb.expanded(self.origin_pad);
        // Horizontal distance range of the box's footprint from the Z axis.
        let cx = 0.0f32.clamp(bb.min[0], bb.max[0]);
        let cy = 0.0f32.clamp(bb.min[1], bb.max[1]);
        let d_min = (cx * cx + cy * cy).sqrt();
        let corners = [
            [bb.min[0], bb.min[1]],
            [bb.max[0], bb.min[1]],
            [bb.min[0], bb.max[1]],
            [bb.max[0], bb.max[1]],
        ];
        let d_max = corners
            .iter()
            .map(|c| (c[0] * c[0] + c[1] * c[1]).sqrt())
            .fold(0.0, f32::max);
        let (z0, z1) = (bb.min[2], bb.max[2]);
        let eps = 2e-4;
        let el_hi = if z1 >= 0.0 {
            z1.atan2(d_min)
        } else {
            z1.atan2(d_max)
        } + eps;
        let el_lo = if z0 >= 0.0 {
            z0.atan2(d_max)
        } else {
            z0.atan2(d_min)
        } - eps;
        // The azimuth interval; all of it when the footprint contains the axis.
        let all_az = d_min <= 1e-6;
        let (mut a_lo, mut a_hi, mut a_c) = (0.0f32, 0.0f32, 0.0f32);
        if !all_az {
            let c = bb.center();
            a_c = c[1].atan2(c[0]);
            a_lo = f32::INFINITY;
            a_hi = f32::NEG_INFINITY;
            for k in corners {
                let a = wrap_pi(k[1].atan2(k[0]) - a_c);
                a_lo = a_lo.min(a);
                a_hi = a_hi.max(a);
            }
            a_lo -= eps;
            a_hi += eps;
        }
        let w = self.w as i64;
        for (r, ra) in self.rows.iter().enumerate() {
            if ra.regular && (ra.el_max < el_lo || ra.el_min > el_hi) {
                continue;
            }
            let base = r * self.w;
            if all_az || !ra.regular {
                (0..self.w).for_each(|c| f(base + c));
                continue;
            }
            // Columns whose azimuth az0 + step * c lies in [a0, a0 + span] (mod 2 pi): the
            // first such column counted from 0, then as many as the span covers.
            let (a0, span) = (a_c + a_lo, a_hi - a_lo);
            let s = self.step.abs();
            let start = if self.step > 0.0 {
                a0 - ra.az0
            } else {
                ra.az0 - a0 - span
            };
            let start = start.rem_euclid(2.0 * PI);
            let lo = (start / s).floor() as i64;
            let hi = ((start + span) / s).ceil() as i64;
            if hi - lo + 1 >= w {
                (0..self.w).for_each(|c| f(base + c));
                continue;
            }
            for c in lo..=hi {
                f(base + c.rem_euclid(w) as usize);
            }
        }
    }
}

/// Per-pixel closest hits of a frame.
#[derive(Debug, Clone)]
pub struct HitBuffer {
    pub t: Vec<f32>,
    pub id: Vec<u32>,
    /// |cos| of the incidence angle at the hit.
    pub cos: Vec<f32>,
    /// Pixels written since the last clear (so a sparse frame clears only those).
    touched: Vec<u32>,
}

impl HitBuffer {
    pub fn new(n: usize) -> HitBuffer {
        HitBuffer {
            t: vec![f32::INFINITY; n],
            id: vec![NONE; n],
            cos: vec![0.0; n],
            touched: Vec::new(),
        }
    }

    /// Resets the pixels written since the last clear.
    pub fn clear(&mut self) {
        for &p in &self.touched {
            let p = p as usize;
            self.t[p] = f32::INFINITY;
            self.id[p] = NONE;
        }
        self.touched.clear();
    }

    #[inline(always)]
    fn offer(&mut self, p: usize, t: f32, id: u32, cos: f32) {
        if t < self.t[p] {
            if self.id[p] == NONE {
                self.touched.push(p as u32);
            }
            self.t[p] = t;
            self.id[p] = id;
            self.cos[p] = cos;
        }
    }

    /// Pixels holding a hit, in the order first written.
    pub fn touched(&self) -> &[u32] {
        &self.touched
    }
}

/// A mesh to cast against: vertices in the sensor frame and the tree over its faces.
pub struct MeshRef<'a> {
    pub vertices: &'a [V3],
    pub faces: &'a [[u32; 3]],
    pub bvh: &'a Bvh,
}

impl RayTable {
    /// Casts every pixel against the plane `n . x = d` (e.g. the ground), as object `id`.
    pub fn cast_plane(&self, n: V3, d: f32, id: u32, hits: &mut HitBuffer) {
        for p in 0..self.w * self.h {
            let (o, dir) = (self.origin[p], self.dir[p]);
            let den = dot(n, dir);
            if den.abs() < 1e-9 {
                continue;
            }
            let t = (d - dot(n, o)) / den;
            if t > 1e-3 {
                hits.offer(p, t, id, den.abs());
            }
        }
    }

    /// Casts the pixels that can reach `mesh`'s bounds against it, as object `id`.
    pub fn cast_mesh(&self, mesh: &MeshRef<'_>, id: u32, hits: &mut HitBuffer) {
        let bb = mesh.bvh.bounds();
        if bb.is_empty() {
            return;
        }
        self.for_each_pixel_in(&bb, |p| self.cast_one(mesh, id, p, hits));
    }

    /// Casts one pixel against `mesh`, as object `id`.
    #[inline]
    pub fn cast_one(&self, mesh: &MeshRef<'_>, id: u32, p: usize, hits: &mut HitBuffer) {
        self.cast_labelled(mesh, |_| id, p, hits);
    }

    /// Casts one pixel against `mesh`; `id_of(triangle)` names the object hit.
    #[inline]
    pub fn cast_labelled(
        &self,
        mesh: &MeshRef<'_>,
        id_of: impl Fn(u32) -> u32,
        p: usize,
        hits: &mut HitBuffer,
    ) {
        let (o, dir) = (self.origin[p], self.dir[p]);
        if let Some(h) = mesh.bvh.intersect(mesh.vertices, o, dir, hits.t[p]) {
            let f = mesh.faces[h.tri as usize];
            let (a, b, c) = (
                mesh.vertices[f[0] as usize],
                mesh.vertices[f[1] as usize],
                mesh.vertices[f[2] as usize],
            );
            let n = normalize(cross(sub(b, a), sub(c, a)));
            hits.offer(p, h.t, id_of(h.tri), dot(n, dir).abs());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::LidarProfile;

    /// The angular window must contain every pixel whose ray hits a box, for boxes all
    /// around the sensor (including across the +-pi seam and right above it).
    #[test]
    fn pixel_window_is_conservative() {
        let info = synthetic_sensor(
            "OS-1-64",
            64,
            "512x10",
            LidarProfile::RNG19_RFL8_SIG16_NIR16,
        )
        .unwrap();
        let rt = RayTable::new(&info);
        let mut rng = super::super::rng::Rng::new(5);
        for k in 0..60 {
            let c = if k == 0 {
                [-4.0, 0.0, 0.0]
            } else {
                [
                    rng.range(-8.0, 8.0),
                    rng.range(-8.0, 8.0),
                    rng.range(-2.0, 2.0),
                ]
            };
            let half = [
                rng.range(0.05, 1.0),
                rng.range(0.05, 1.0),
                rng.range(0.05, 1.0),
            ];
            let bb = Aabb {
                min: sub(c, half),
                max: super::super::geom::add(c, half),
            };
            let mut inside = vec![false; rt.w * rt.h];
            rt.for_each_pixel_in(&bb, |p| inside[p] = true);
            let mut hits = 0;
            for p in 0..rt.w * rt.h {
                let inv = rt.dir[p].map(|x| 1.0 / x);
                if bb.ray_entry(rt.origin[p], inv, 1e3).is_finite() {
                    hits += 1;
                    assert!(
                        inside[p],
                        "box {k} at {c:?}: pixel {p} hits but is outside the window"
                    );
                }
            }
            let n_in = inside.iter().filter(|x| **x).count();
            assert!(
                n_in <= 4 * hits + 4 * rt.h,
                "box {k}: window {n_in} far larger than hits {hits}"
            );
        }
    }
}
