//! Analytic synthetic scans for tests and benchmarks of the perception stage: a sloped
//! ground plane, box walls and obstacles, and people as upright cylinders moving at constant
//! velocity, ray-cast exactly through a sensor's lookup-table rays, with per-pixel instance
//! labels. Independent of the full simulator so perception can be tested on its own.

use crate::ouster::lut::XyzLut;
use crate::ouster::scan::LidarScan;

/// An axis-aligned box (walls, benches, crates).
#[derive(Debug, Clone, Copy)]
pub struct Aabb {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

/// A person: an upright cylinder standing on the ground.
#[derive(Debug, Clone, Copy)]
pub struct SynthPerson {
    /// Truth id (labels hold it; 0 means "not a person").
    pub id: u32,
    /// Ground-plane position at t = 0 and velocity.
    pub pos: [f32; 2],
    pub vel: [f32; 2],
    pub radius: f32,
    pub height: f32,
}

impl SynthPerson {
    pub fn at(&self, t: f32) -> [f32; 2] {
        [self.pos[0] + self.vel[0] * t, self.pos[1] + self.vel[1] * t]
    }
}

/// Something a person carries: a box moving with them (bounds relative to their ground
/// position: x and y offsets, z above the ground under them). Its returns are labelled
/// `label`, which no person has: a carried object is not the person.
#[derive(Debug, Clone, Copy)]
pub struct SynthCarried {
    /// Index of the carrier in `SynthScene::people`.
    pub carrier: usize,
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub label: u32,
}

#[derive(Debug, Clone)]
pub struct SynthScene {
    /// Sensor height above the ground under it.
    pub sensor_height: f32,
    /// Ground slope dz/dx, dz/dy.
    pub slope: [f32; 2],
    pub boxes: Vec<Aabb>,
    pub people: Vec<SynthPerson>,
    pub carried: Vec<SynthCarried>,
    /// Uniform range noise amplitude (m).
    pub noise_m: f32,
    pub max_range_m: f32,
}

impl Default for SynthScene {
    fn default() -> Self {
        SynthScene {
            sensor_height: 1.5,
            slope: [0.0; 2],
            boxes: Vec::new(),
            people: Vec::new(),
            carried: Vec::new(),
            noise_m: 0.02,
            max_range_m: 100.0,
        }
    }
}

impl SynthScene {
    /// Ground height at (x, y).
    pub fn ground_z(&self, x: f32, y: f32) -> f32 {
        -self.sensor_height + self.slope[0] * x + self.slope[1] * y
    }

    /// A walled yard: four walls `half` metres from the sensor, 3 m high.
    pub fn yard(half: f32) -> SynthScene {
        let wall = |min: [f32; 3], max: [f32; 3]| Aabb { min, max };
        let (lo, hi) = (-2.0, 1.5);
        SynthScene {
            boxes: vec![
                wall([half, -half, lo], [half + 0.3, half, hi]),
                wall([-half - 0.3, -half, lo], [-half, half, hi]),
                wall([-half, half, lo], [half, half + 0.3, hi]),
                wall([-half, -half - 0.3, lo], [half, -half, hi]),
            ],
            ..SynthScene::default()
        }
    }

    /// Renders the scene at time `t_s` into `scan` (range in mm, staggered, as decoded) and
    /// `labels` (per staggered pixel: the person id hit, a carried object's label, 0 for
    /// anything else).
    pub fn render(
        &self,
        lut: &XyzLut,
        t_s: f32,
        frame: u32,
        scan: &mut LidarScan,
        labels: &mut [u32],
    ) {
        let (w, h) = (lut.w, lut.h);
        let people: Vec<([f32; 2], &SynthPerson)> =
            self.people.iter().map(|p| (p.at(t_s), p)).collect();
        let carried: Vec<(Aabb, u32)> = self
            .carried
            .iter()
            .filter_map(|c| {
                let (pos, _) = people.get(c.carrier)?;
                let z0 = self.ground_z(pos[0], pos[1]);
                let at = |o: [f32; 3]| [pos[0] + o[0], pos[1] + o[1], z0 + o[2]];
                Some((
                    Aabb {
                        min: at(c.min),
                        max: at(c.max),
                    },
                    c.label,
                ))
            })
            .collect();
        scan.frame_id = frame;
        for c in 0..w {
            scan.timestamp[c] = (t_s as f64 * 1e9) as u64 + c as u64 * 100_000_000 / w as u64;
            scan.received[c] = true;
            scan.status[c] = 1;
            scan.measurement_id[c] = c as u16;
        }
        scan.valid_columns = w;
        scan.complete = true;
        for r in 0..h {
            for c in 0..w {
                let i = r * w + c;
                let (o, d) = (lut.offset(r, c), lut.direction(r, c));
                let mut best = (self.max_range_m, 0u32);
                // Ground plane.
                let den = d[2] - self.slope[0] * d[0] - self.slope[1] * d[1];
                if den.abs() > 1e-6 {
                    let t = (self.ground_z(o[0], o[1]) - o[2]) / den;
                    if t > 0.0 && t < best.0 {
                        best = (t, 0);
                    }
                }
                for b in &self.boxes {
                    if let Some(t) = ray_box(o, d, b) {
                        if t < best.0 {
                            best = (t, 0);
                        }
                    }
                }
                for (b, label) in &carried {
                    if let Some(t) = ray_box(o, d, b) {
                        if t < best.0 {
                            best = (t, *label);
                        }
                    }
                }
                for (pos, p) in &people {
                    let z0 = self.ground_z(pos[0], pos[1]);
                    if let Some(t) = ray_cylinder(o, d, *pos, p.radius, z0, z0 + p.height) {
                        if t < best.0 {
                            best = (t, p.id);
                        }
                    }
                }
                labels[i] = best.1;
                scan.range[i] = if best.0 >= self.max_range_m {
                    0
                } else {
                    let n = self.noise_m * (2.0 * hash01(frame, i as u32) - 1.0);
                    ((best.0 + n).max(0.01) * 1000.0) as u32
                };
            }
        }
    }
}

/// A deterministic pseudo-random number in [0, 1) per (frame, pixel).
fn hash01(frame: u32, i: u32) -> f32 {
    let mut x = frame.wrapping_mul(0x9E37_79B9) ^ i.wrapping_mul(0x85EB_CA6B);
    x ^= x >> 16;
    x = x.wrapping_mul(0x7FEB_352D);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846C_A68B);
    x ^= x >> 16;
    (x >> 8) as f32 / (1u32 << 24) as f32
}

fn ray_box(o: [f32; 3], d: [f32; 3], b: &Aabb) -> Option<f32> {
    let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
    for k in 0..3 {
        if d[k].abs() < 1e-9 {
            if o[k] < b.min[k] || o[k] > b.max[k] {
                return None;
            }
            continue;
        }
        let (a, c) = ((b.min[k] - o[k]) / d[k], (b.max[k] - o[k]) / d[k]);
        t0 = t0.max(a.min(c));
        t1 = t1.min(a.max(c));
        if t0 > t1 {
            return None;
        }
    }
    (t0 > 0.0).then_some(t0)
}

fn ray_cylinder(o: [f32; 3], d: [f32; 3], c: [f32; 2], r: f32, z0: f32, z1: f32) -> Option<f32> {
    let (ox, oy) = (o[0] - c[0], o[1] - c[1]);
    let a = d[0] * d[0] + d[1] * d[1];
    if a < 1e-12 {
        return None;
    }
    let b = 2.0 * (ox * d[0] + oy * d[1]);
    let cc = ox * ox + oy * oy - r * r;
    let disc = b * b - 4.0 * a * cc;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / (2.0 * a);
    let z = o[2] + t * d[2];
    (t > 0.0 && z >= z0 && z <= z1).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::LidarProfile;

    #[test]
    fn a_person_gets_labelled_points_at_their_position() {
        let info = synthetic_sensor("OS-1-64", 64, "1024x10", LidarProfile::Legacy).unwrap();
        let lut = XyzLut::new(&info, false);
        let mut scene = SynthScene::yard(15.0);
        scene.people.push(SynthPerson {
            id: 7,
            pos: [5.0, 0.0],
            vel: [0.0; 2],
            radius: 0.25,
            height: 1.75,
        });
        let mut scan = LidarScan::new(lut.w, lut.h, LidarProfile::Legacy);
        let mut labels = vec![0; lut.w * lut.h];
        scene.render(&lut, 0.0, 0, &mut scan, &mut labels);
        let hits: Vec<usize> = (0..labels.len()).filter(|&i| labels[i] == 7).collect();
        assert!(hits.len() > 50, "{}", hits.len());
        for &i in &hits {
            let p = lut.point(i / lut.w, i % lut.w, scan.range[i]);
            assert!((p[0] - 4.75).abs() < 0.3 && p[1].abs() < 0.3, "{p:?}");
        }
        // Every other pixel hits the ground or a wall.
        assert!(scan.range.iter().filter(|r| **r == 0).count() < labels.len() / 2);
    }
}
