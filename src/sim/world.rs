//! Static geometry: triangle meshes for the scene's boxes, walls, poles and benches, merged
//! into one mesh (with the object each triangle belongs to) under one tree.

use super::bvh::Bvh;
use super::geom::{Rigid, V3, rot_z};
use super::scene::ObjectSpec;

/// A triangle mesh with, per triangle, the object it belongs to.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    pub vertices: Vec<V3>,
    pub faces: Vec<[u32; 3]>,
    pub tri_obj: Vec<u32>,
}

impl Mesh {
    /// Adds an axis-aligned box of half extents `half` placed by `pose`.
    pub fn add_box(&mut self, pose: &Rigid, half: V3, obj: u32) {
        let b = self.vertices.len() as u32;
        for i in 0..8 {
            let c = [
                if i & 1 != 0 { half[0] } else { -half[0] },
                if i & 2 != 0 { half[1] } else { -half[1] },
                if i & 4 != 0 { half[2] } else { -half[2] },
            ];
            self.vertices.push(pose.apply(c));
        }
        // Two triangles per face (winding is irrelevant: the caster is two-sided).
        const F: [[u32; 3]; 12] = [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ];
        for f in F {
            self.faces.push([b + f[0], b + f[1], b + f[2]]);
            self.tri_obj.push(obj);
        }
    }

    /// Adds a vertical cylinder (sides and top) standing on `base`.
    pub fn add_cylinder(&mut self, base: V3, radius: f32, height: f32, obj: u32) {
        const SEG: u32 = 16;
        let b = self.vertices.len() as u32;
        for i in 0..SEG {
            let a = i as f32 * std::f32::consts::TAU / SEG as f32;
            let (x, y) = (base[0] + radius * a.cos(), base[1] + radius * a.sin());
            self.vertices.push([x, y, base[2]]);
            self.vertices.push([x, y, base[2] + height]);
        }
        self.vertices.push([base[0], base[1], base[2] + height]);
        let top = b + 2 * SEG;
        for i in 0..SEG {
            let j = (i + 1) % SEG;
            let (l0, h0, l1, h1) = (b + 2 * i, b + 2 * i + 1, b + 2 * j, b + 2 * j + 1);
            self.faces
                .extend([[l0, l1, h1], [l0, h1, h0], [h0, h1, top]]);
            self.tri_obj.extend([obj; 3]);
        }
    }

    /// Adds one scene object, as object `obj`.
    pub fn add_object(&mut self, o: &ObjectSpec, obj: u32) {
        match *o {
            ObjectSpec::Box {
                center,
                size,
                yaw_deg,
                ..
            } => {
                let pose = Rigid {
                    r: rot_z(yaw_deg.to_radians()),
                    t: center,
                };
                self.add_box(&pose, size.map(|s| s / 2.0), obj);
            }
            ObjectSpec::Wall {
                from,
                to,
                height,
                thickness,
                ..
            } => {
                let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
                let len = (dx * dx + dy * dy).sqrt();
                let c = [
                    (from[0] + to[0]) / 2.0,
                    (from[1] + to[1]) / 2.0,
                    height / 2.0,
                ];
                let pose = Rigid {
                    r: rot_z(dy.atan2(dx)),
                    t: c,
                };
                self.add_box(&pose, [len / 2.0, thickness / 2.0, height / 2.0], obj);
            }
            ObjectSpec::Pole {
                at, radius, height, ..
            } => self.add_cylinder([at[0], at[1], 0.0], radius, height, obj),
            ObjectSpec::Bench {
                at,
                yaw_deg,
                length,
                ..
            } => {
                let r = rot_z(yaw_deg.to_radians());
                let base = Rigid {
                    r,
                    t: [at[0], at[1], 0.0],
                };
                let place = |local: V3| Rigid {
                    r,
                    t: base.apply(local),
                };
                // Seat 0.45 m high, back rest behind it, a leg under each corner.
                self.add_box(&place([0.0, 0.0, 0.45]), [length / 2.0, 0.22, 0.03], obj);
                self.add_box(&place([0.0, -0.2, 0.75]), [length / 2.0, 0.02, 0.2], obj);
                for sx in [-1.0, 1.0] {
                    for sy in [-1.0, 1.0] {
                        let leg = [sx * (length / 2.0 - 0.1), sy * 0.18, 0.21];
                        self.add_box(&place(leg), [0.03, 0.03, 0.21], obj);
                    }
                }
            }
        }
    }

    /// Moves every vertex by `t` (into the sensor frame, for instance).
    pub fn transform(&mut self, t: &Rigid) {
        for v in &mut self.vertices {
            *v = t.apply(*v);
        }
    }

    pub fn build_bvh(&self) -> Bvh {
        Bvh::build(&self.vertices, &self.faces)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn objects_stand_where_the_scene_puts_them() {
        let mut m = Mesh::default();
        m.add_object(
            &ObjectSpec::Wall {
                from: [0.0, 5.0],
                to: [4.0, 5.0],
                height: 2.0,
                thickness: 0.2,
                albedo: 0.4,
            },
            1,
        );
        m.add_object(
            &ObjectSpec::Pole {
                at: [-3.0, 1.0],
                radius: 0.1,
                height: 3.0,
                albedo: 0.4,
            },
            2,
        );
        m.add_object(
            &ObjectSpec::Bench {
                at: [2.0, -2.0],
                yaw_deg: 90.0,
                length: 1.8,
                albedo: 0.4,
            },
            3,
        );
        let bvh = m.build_bvh();
        let bb = |obj: u32| {
            let mut b = super::super::geom::Aabb::EMPTY;
            for (f, o) in m.faces.iter().zip(&m.tri_obj) {
                if *o == obj {
                    f.iter().for_each(|&v| b.grow(m.vertices[v as usize]));
                }
            }
            b
        };
        let w = bb(1);
        assert!(
            (w.min[0] - 0.0).abs() < 1e-5
                && (w.max[0] - 4.0).abs() < 1e-5
                && (w.max[2] - 2.0).abs() < 1e-5
        );
        assert!((w.min[1] - 4.9).abs() < 1e-5);
        let b = bb(3);
        assert!(
            (b.max[1] - b.min[1] - 1.8).abs() < 1e-4,
            "bench turned 90 degrees runs along y"
        );
        assert!(b.min[2].abs() < 1e-5, "bench legs reach the ground");
        // A ray along +y at 1 m height hits the wall at y = 4.9.
        let h = bvh
            .intersect(&m.vertices, [2.0, 0.0, 1.0], [0.0, 1.0, 0.0], 100.0)
            .unwrap();
        assert!((h.t - 4.9).abs() < 1e-4 && m.tri_obj[h.tri as usize] == 1);
    }
}
