//! One training sequence: one person from a mocap clip with random shape, placed at a random
//! distance, bearing and heading around a sensor, cast with the sensor's rays (only those
//! that can reach the person or the occluder), with the paper's occlusion crop and optional
//! occluder and noise points.

use super::nearest::VertexGrid;
use crate::body::rotation::mat_mul;
use crate::body::{BodyModel, BodyOutput, NUM_BETAS, NUM_JOINTS};
use crate::mocap::Motion;
use crate::sim::bvh::Bvh;
use crate::sim::caster::{HitBuffer, MeshRef, RayTable};
use crate::sim::geom::{Aabb, Rigid, V3, add, dist2, rot_z, sub};
use crate::sim::motion::to_axis_angle;
use crate::sim::rng::Rng;
use crate::sim::sensor::{RangeCode, SensorModel};
use crate::sim::world::Mesh;

/// Augmentation settings (the manifest records them).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Augment {
    pub min_distance_m: f32,
    pub max_distance_m: f32,
    /// Sensor height above the ground, drawn from this range (metres).
    pub sensor_height_m: [f32; 2],
    /// Sensor pitch down (about its y axis, +x tipping toward the ground), drawn from this
    /// range (degrees): installations look down at the people.
    pub pitch_down_deg: [f32; 2],
    /// Sensor roll drawn from +-this (degrees).
    pub roll_deg: f32,
    pub betas_clip: f32,
    /// Probability of the occlusion crop, and its radius range (metres).
    pub crop_prob: f32,
    pub crop_radius_m: [f32; 2],
    /// Probability of a box between the sensor and the person.
    pub occluder_prob: f32,
    /// Probability of stray points near the person, and their share of the points at most.
    pub noise_prob: f32,
    pub noise_max_fraction: f32,
}

impl Default for Augment {
    fn default() -> Self {
        Augment {
            min_distance_m: 2.0,
            max_distance_m: 35.0,
            // The mounts of the perception issue: 1-6 m, pitched down 0-20 deg, rolled +-5.
            sensor_height_m: [1.0, 6.0],
            pitch_down_deg: [0.0, 20.0],
            roll_deg: 5.0,
            betas_clip: 3.0,
            crop_prob: 0.3,
            crop_radius_m: [0.15, 0.4],
            occluder_prob: 0.25,
            noise_prob: 0.3,
            noise_max_fraction: 0.03,
        }
    }
}

/// One finished sequence, laid out as the shard arrays want it.
pub struct Sequence {
    pub points: Vec<[f32; 3]>,
    pub is_noise: Vec<u8>,
    pub num_points: Vec<i32>,
    pub true_points: Vec<i32>,
    pub nearest_vertex: Vec<[f32; 3]>,
    pub pose: Vec<[f32; 3]>,
    pub betas: [f32; NUM_BETAS],
    pub trans: Vec<[f32; 3]>,
    pub joints: Vec<[f32; 3]>,
    pub distance: f32,
    /// The sensor's pose in the world frame (row-major 4x4, sensor -> world).
    pub sensor_to_world: [f32; 16],
}

/// Reusable buffers (one per generator) so a sequence allocates little.
pub struct Workspace {
    out: BodyOutput,
    verts: Vec<Vec<V3>>,
    hits: HitBuffer,
    grid: VertexGrid,
    bvh: Option<Bvh>,
    cand: Vec<(V3, bool)>,
}

impl Workspace {
    pub fn new(model: &BodyModel, rays: &RayTable, t: usize) -> Workspace {
        Workspace {
            out: model.new_output(true),
            verts: vec![vec![[0.0; 3]; model.num_vertices()]; t],
            hits: HitBuffer::new(rays.w * rays.h),
            grid: VertexGrid::new(),
            bvh: None,
            cand: Vec::new(),
        }
    }
}

/// Everything fixed across sequences.
pub struct Setup<'a> {
    pub model: &'a BodyModel,
    pub rays: &'a RayTable,
    pub code: RangeCode,
    pub sensor: SensorModel,
    pub aug: Augment,
    pub t: usize,
    pub max_points: usize,
    /// Set by a signal: `generate` returns at the next frame with the sequence unfinished
    /// (the caller discards it), so that a stop never waits for a whole sequence.
    pub stop: &'a std::sync::atomic::AtomicBool,
}

const PERSON: u32 = 1;
const OCCLUDER: u32 = 2;

/// Generates the sequence of `clip` frames `start..start + T` with `rng`'s draws.
pub fn generate(
    s: &Setup<'_>,
    ws: &mut Workspace,
    clip: &Motion,
    start: usize,
    rng: &mut Rng,
) -> Sequence {
    let (t_len, p_max, a) = (s.t, s.max_points, &s.aug);
    let mut betas = [0.0f32; NUM_BETAS];
    for b in &mut betas {
        *b = rng.normal().clamp(-a.betas_clip, a.betas_clip);
    }
    // Place the clip: its pelvis at the first frame goes to (distance, bearing), the whole
    // clip turned by a random heading about the vertical.
    let j0 = s.model.rest_joints(&betas)[0];
    let first = &clip.frames[start];
    let pelvis0 = add(first.trans, j0);
    let dist = rng.range(a.min_distance_m, a.max_distance_m);
    let bearing = rng.range(-std::f32::consts::PI, std::f32::consts::PI);
    let turn = rot_z(rng.range(-std::f32::consts::PI, std::f32::consts::PI));
    let target = [dist * bearing.cos(), dist * bearing.sin()];
    let height = rng.range(a.sensor_height_m[0], a.sensor_height_m[1]);
    let pitch = rng
        .range(a.pitch_down_deg[0], a.pitch_down_deg[1])
        .to_radians();
    let roll = a.roll_deg.to_radians();
    // Positive pitch about y tips the sensor's +x toward the ground (Rigid::from_ypr).
    let s2w = Rigid::from_ypr([0.0, 0.0, height], 0.0, pitch, rng.range(-roll, roll));
    let w2s = s2w.inverse();
    // Clip world -> placed world: rotate about the first pelvis, move it to the target.
    let place = |p: V3| -> V3 {
        let q = crate::body::rotation::mat_vec(&turn, sub(p, [pelvis0[0], pelvis0[1], 0.0]));
        [q[0] + target[0], q[1] + target[1], q[2]]
    };
    // Pose every frame in the placed world; ground the whole sequence once (new betas change
    // leg length, so the clip's own grounding no longer holds).
    let mut pose_mats = Vec::with_capacity(t_len);
    let mut min_z = f32::INFINITY;
    let stopped = || s.stop.load(std::sync::atomic::Ordering::Relaxed);
    for k in 0..t_len {
        if stopped() {
            break;
        }
        let f = &clip.frames[start + k];
        let mut pose = f.pose;
        pose[0] = mat_mul(&turn, &f.pose[0]);
        // trans' so that the root (J0 + trans) moves like a point under `place`.
        let root = place(add(f.trans, j0));
        let trans = sub(root, j0);
        s.model.forward(&pose, &betas, trans, &mut ws.out);
        let vz = ws
            .out
            .vertices
            .iter()
            .fold(f32::INFINITY, |m, v| m.min(v[2]));
        min_z = min_z.min(vz);
        ws.verts[k].copy_from_slice(&ws.out.vertices);
        pose_mats.push((pose, trans, ws.out.joints));
    }
    let mut seq = Sequence {
        points: Vec::with_capacity(t_len * p_max),
        is_noise: Vec::with_capacity(t_len * p_max),
        num_points: Vec::with_capacity(t_len),
        true_points: Vec::with_capacity(t_len),
        nearest_vertex: Vec::with_capacity(t_len * p_max),
        pose: Vec::with_capacity(t_len * NUM_JOINTS),
        betas,
        trans: Vec::with_capacity(t_len),
        joints: Vec::with_capacity(t_len * NUM_JOINTS),
        distance: 0.0,
        sensor_to_world: s2w.to_matrix4(),
    };
    // Truth in the world frame (docs/frames.md): gravity-aligned, z up, the ground at z = 0,
    // the origin under the sensor. The placed world is that frame once the sequence is
    // grounded (z - min_z); the sensor sits at (0, 0, height), pitched and rolled.
    for (pose, trans, joints) in &pose_mats {
        seq.pose.extend(to_axis_angle(pose));
        seq.trans.push([trans[0], trans[1], trans[2] - min_z]);
        for j in joints {
            seq.joints.push([j[0], j[1], j[2] - min_z]);
        }
        let r = [j0[0] + trans[0], j0[1] + trans[1]];
        seq.distance += (r[0] * r[0] + r[1] * r[1]).sqrt() / t_len as f32;
    }
    for v in ws.verts.iter_mut().take(t_len) {
        for p in v.iter_mut() {
            *p = w2s.apply([p[0], p[1], p[2] - min_z]);
        }
    }
    // Augmentation draws for the whole sequence (so occlusions persist over time).
    let crop = rng.chance(a.crop_prob).then(|| {
        (
            rng.below(s.model.num_vertices()),
            rng.range(a.crop_radius_m[0], a.crop_radius_m[1]),
        )
    });
    let occluder = rng.chance(a.occluder_prob).then(|| {
        let f = rng.range(0.35, 0.85);
        let side = rng.range(-0.6, 0.6);
        let (bx, by) = (
            target[0] * f - side * bearing.sin(),
            target[1] * f + side * bearing.cos(),
        );
        let size = [
            rng.range(0.3, 1.2),
            rng.range(0.3, 1.2),
            rng.range(0.5, 1.6),
        ];
        let mut m = Mesh::default();
        let pose = Rigid {
            r: rot_z(rng.range(0.0, std::f32::consts::PI)),
            t: [bx, by, size[2] / 2.0],
        };
        m.add_box(&pose, size.map(|x| x / 2.0), OCCLUDER);
        m.transform(&w2s);
        let bvh = m.build_bvh();
        (m, bvh)
    });
    let noise_frac = if rng.chance(a.noise_prob) {
        rng.range(0.0, a.noise_max_fraction)
    } else {
        0.0
    };
    let faces = s.model.faces();
    for k in 0..t_len {
        if stopped() {
            break;
        }
        let verts = &ws.verts[k];
        match &mut ws.bvh {
            Some(b) if k > 0 => b.refit(verts),
            slot => *slot = Some(Bvh::build(verts, faces)),
        }
        let Some(bvh) = ws.bvh.as_ref() else { continue };
        let person = MeshRef {
            vertices: verts,
            faces,
            bvh,
        };
        ws.hits.clear();
        let occ = occluder.as_ref().map(|(m, b)| MeshRef {
            vertices: &m.vertices,
            faces: &m.faces,
            bvh: b,
        });
        let hits = &mut ws.hits;
        s.rays.for_each_pixel_in(&bvh.bounds(), |p| {
            if let Some(o) = &occ {
                s.rays.cast_one(o, OCCLUDER, p, hits);
            }
            s.rays.cast_one(&person, PERSON, p, hits);
        });
        ws.cand.clear();
        let crop_at = crop.map(|(v, r)| (verts[v], r * r));
        for &p in hits.touched() {
            let p = p as usize;
            if hits.id[p] != PERSON {
                continue;
            }
            let Some(ret) = s.sensor.sense(hits.t[p], hits.cos[p], 0.45, s.code, rng) else {
                continue;
            };
            // Exactly what decoding the packet gives: range (mm) * direction + offset.
            let m = ret.range_mm as f32 * 1e-3;
            let (d, o) = (s.rays.dir[p], s.rays.origin[p]);
            let q = [m * d[0] + o[0], m * d[1] + o[1], m * d[2] + o[2]];
            if let Some((c, r2)) = crop_at
                && dist2(q, c) < r2
            {
                continue;
            }
            ws.cand.push((q, false));
        }
        let true_n = ws.cand.len();
        // Stray points in the person's neighbourhood (segmentation leftovers).
        let n_noise = (true_n as f32 * noise_frac).round() as usize;
        if n_noise > 0 {
            let bb: Aabb = bvh.bounds().expanded(0.15);
            for _ in 0..n_noise {
                let q = std::array::from_fn(|c| rng.range(bb.min[c], bb.max[c]));
                ws.cand.push((q, true));
            }
        }
        // Deterministic random subsample (partial Fisher-Yates) down to P.
        let n = ws.cand.len();
        let keep = n.min(p_max);
        if n > p_max {
            for i in 0..keep {
                let j = i + rng.below(n - i);
                ws.cand.swap(i, j);
            }
        }
        if keep > 0 {
            ws.grid.build(verts, 0.05);
        }
        for i in 0..p_max {
            if i < keep {
                // Cast in the sensor frame (what the sensor measures), stored in the world
                // frame like the truth.
                let (q, noise) = ws.cand[i];
                seq.points.push(s2w.apply(q));
                seq.is_noise.push(noise as u8);
                seq.nearest_vertex
                    .push(s2w.apply(verts[ws.grid.nearest(verts, q) as usize]));
            } else {
                seq.points.push([0.0; 3]);
                seq.is_noise.push(0);
                seq.nearest_vertex.push([0.0; 3]);
            }
        }
        seq.num_points.push(keep as i32);
        seq.true_points.push(true_n as i32);
    }
    seq
}
