//! A simulated person: where they are on their path at time t, their pose from the gait, the
//! skinned body mesh in the sensor frame (with its tree refit each frame), and their truth
//! (SMPL pose, shape, translation and joints in the sensor frame).

use super::bvh::Bvh;
use super::geom::{Rigid, V3, sub};
use super::motion::{GaitStyle, to_axis_angle, upright};
use super::scene::{Carry, MotionKind, PathEnd, PersonSpec};
use super::world::Mesh;
use crate::body::rotation::{mat_mul, mat_vec};
use crate::body::{BodyModel, BodyOutput, Mat3, NUM_BETAS, NUM_JOINTS};

/// SMPL truth of one person in one frame, sensor frame, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyTruth {
    pub pose_aa: [[f32; 3]; NUM_JOINTS],
    pub betas: [f32; NUM_BETAS],
    pub trans: V3,
    pub joints: [V3; NUM_JOINTS],
}

/// A polyline on the ground with its cumulative lengths.
#[derive(Debug, Clone)]
pub struct GroundPath {
    pts: Vec<[f32; 2]>,
    cum: Vec<f32>,
}

impl GroundPath {
    pub fn new(pts: &[[f32; 2]]) -> GroundPath {
        let mut cum = vec![0.0];
        for w in pts.windows(2) {
            let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            cum.push(cum.last().copied().unwrap_or(0.0) + d);
        }
        GroundPath {
            pts: pts.to_vec(),
            cum,
        }
    }

    pub fn length(&self) -> f32 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    /// The point at arc length `s` (clamped to the path).
    pub fn at(&self, s: f32) -> [f32; 2] {
        let s = s.clamp(0.0, self.length());
        let i = self
            .cum
            .partition_point(|&c| c <= s)
            .saturating_sub(1)
            .min(self.pts.len().saturating_sub(2));
        if self.pts.len() < 2 {
            return self.pts.first().copied().unwrap_or([0.0; 2]);
        }
        let seg = (self.cum[i + 1] - self.cum[i]).max(1e-9);
        let a = ((s - self.cum[i]) / seg).clamp(0.0, 1.0);
        let (p, q) = (self.pts[i], self.pts[i + 1]);
        [p[0] + a * (q[0] - p[0]), p[1] + a * (q[1] - p[1])]
    }
}

/// Where a person is and what they do at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    pub xy: [f32; 2],
    pub heading: f32,
    pub phase: f32,
    pub kind: MotionKind,
}

pub struct Person {
    pub name: String,
    pub betas: [f32; NUM_BETAS],
    pub albedo: f32,
    pub carry: Option<Carry>,
    gait: GaitStyle,
    idle: GaitStyle,
    path: GroundPath,
    speed: f32,
    start_s: f32,
    stand_s: f32,
    end: PathEnd,
    heading0: f32,
    out: BodyOutput,
    /// Posed vertices in the sensor frame (valid while present).
    pub vertices: Vec<V3>,
    pub bvh: Option<Bvh>,
    /// The carried object's mesh in the sensor frame (rebuilt per frame; 12 triangles).
    pub carried: Option<(Mesh, Bvh)>,
    clip: Option<ClipPlayer>,
}

/// A retargeted mocap clip, placed in the scene, with one grounding offset for these betas.
struct ClipPlayer {
    motion: crate::mocap::Motion,
    /// Rotation and translation from the clip's world into the scene's.
    turn: Mat3,
    pelvis0: V3,
    at: [f32; 2],
    dz: f32,
}

impl Person {
    /// A person; a clip is retargeted at `fps` (errors name the clip file).
    pub fn new(spec: &PersonSpec, model: &BodyModel, fps: f64) -> Result<Person, String> {
        let mut p = Person::with_gait(spec, model);
        if let Some(path) = &spec.clip {
            let motion = crate::mocap::retarget_file(path, model, fps)?;
            if motion.frames.is_empty() {
                return Err(format!("{}: the clip has no frames", path.display()));
            }
            if spec.betas.is_empty() {
                p.betas = motion.betas;
            }
            let j0 = model.rest_joints(&p.betas)[0];
            let pelvis0 = super::geom::add(motion.frames[0].trans, j0);
            // Ground the clip once for these betas: its lowest vertex over the clip on z = 0.
            let mut min_z = f32::INFINITY;
            for f in motion.frames.iter().step_by(3) {
                model.forward(&f.pose, &p.betas, f.trans, &mut p.out);
                min_z = p.out.vertices.iter().fold(min_z, |m, v| m.min(v[2]));
            }
            p.clip = Some(ClipPlayer {
                motion,
                turn: super::geom::rot_z(spec.heading_deg.to_radians()),
                pelvis0,
                at: spec.path[0],
                dz: -min_z,
            });
        }
        Ok(p)
    }

    fn with_gait(spec: &PersonSpec, model: &BodyModel) -> Person {
        let mut betas = [0.0; NUM_BETAS];
        betas[..spec.betas.len().min(NUM_BETAS)]
            .copy_from_slice(&spec.betas[..spec.betas.len().min(NUM_BETAS)]);
        let gait = GaitStyle::new(spec.motion, spec.style);
        let speed = spec.speed.unwrap_or(if spec.motion == MotionKind::Run {
            3.0
        } else {
            1.3
        });
        Person {
            name: spec.name.clone(),
            betas,
            albedo: spec.albedo,
            carry: spec.carry,
            gait,
            idle: GaitStyle::new(MotionKind::Stand, spec.style),
            path: GroundPath::new(&spec.path),
            speed,
            start_s: spec.start_s,
            stand_s: spec.stand_s,
            end: spec.end,
            heading0: spec.heading_deg.to_radians(),
            out: model.new_output(true),
            vertices: vec![[0.0; 3]; model.num_vertices()],
            bvh: None,
            carried: None,
            clip: None,
        }
    }

    /// Where the person is at time `t`, or `None` before they enter or after they leave.
    pub fn placement(&self, t: f32) -> Option<Placement> {
        let dt = t - self.start_s;
        if dt < 0.0 {
            return None;
        }
        let len = self.path.length();
        if self.gait.kind == MotionKind::Stand || len <= 0.0 {
            return Some(Placement {
                xy: self.path.at(0.0),
                heading: self.heading0,
                phase: 0.0,
                kind: MotionKind::Stand,
            });
        }
        if dt < self.stand_s {
            // Standing at the start, facing along the path, before walking off.
            let (a, b) = (self.path.at(0.0), self.path.at(0.4));
            let heading = (b[1] - a[1]).atan2(b[0] - a[0]);
            return Some(Placement {
                xy: a,
                heading: if heading.is_finite() {
                    heading
                } else {
                    self.heading0
                },
                phase: 0.0,
                kind: MotionKind::Stand,
            });
        }
        let travelled = (dt - self.stand_s) * self.speed;
        let (s, dir, walking) = match self.end {
            PathEnd::Bounce => {
                let k = (travelled / len).floor();
                let r = travelled - k * len;
                if (k as i64) % 2 == 0 {
                    (r, 1.0, true)
                } else {
                    (len - r, -1.0, true)
                }
            }
            PathEnd::Stop => (travelled.min(len), 1.0, travelled < len),
            PathEnd::Leave => {
                if travelled > len {
                    return None;
                }
                (travelled, 1.0, true)
            }
        };
        // Heading from a chord around the point, so corners turn over a step or so.
        let (a, b) = (self.path.at(s - 0.4 * dir), self.path.at(s + 0.4 * dir));
        let mut heading = (b[1] - a[1]).atan2(b[0] - a[0]);
        if !heading.is_finite() || (a == b) {
            heading = self.heading0;
        }
        let phase = std::f32::consts::TAU * travelled / self.gait.stride_m;
        let kind = if walking {
            self.gait.kind
        } else {
            MotionKind::Stand
        };
        Some(Placement {
            xy: self.path.at(s),
            heading,
            phase,
            kind,
        })
    }

    /// Poses the body at time `t` and moves it into the sensor frame (`w2s`: world to
    /// sensor). Returns the truth, or `None` when the person is not in the scene.
    pub fn update(&mut self, model: &BodyModel, t: f32, w2s: &Rigid) -> Option<BodyTruth> {
        let (truth, heading) = if let Some(c) = &self.clip {
            let n = c.motion.frames.len();
            let k = ((t - self.start_s).max(0.0) as f64 * c.motion.fps).floor() as usize;
            if t < self.start_s {
                return None;
            }
            let k = match self.end {
                PathEnd::Bounce => k % n,
                PathEnd::Stop => k.min(n - 1),
                PathEnd::Leave if k >= n => return None,
                PathEnd::Leave => k,
            };
            let f = &c.motion.frames[k];
            let mut pose = f.pose;
            pose[0] = mat_mul(&c.turn, &f.pose[0]);
            let j0 = model.rest_joints(&self.betas)[0];
            let rel = mat_vec(
                &c.turn,
                sub(
                    super::geom::add(f.trans, j0),
                    [c.pelvis0[0], c.pelvis0[1], 0.0],
                ),
            );
            let root = [rel[0] + c.at[0], rel[1] + c.at[1], rel[2] + c.dz];
            let trans = sub(root, j0);
            let heading = self.heading0;
            (
                place_posed(
                    model,
                    &pose,
                    &self.betas,
                    trans,
                    w2s,
                    &mut self.out,
                    &mut self.vertices,
                ),
                heading,
            )
        } else {
            let pl = self.placement(t)?;
            let style = if pl.kind == MotionKind::Stand {
                &self.idle
            } else {
                &self.gait
            };
            let mut pose = style.pose(pl.phase, t);
            pose[0] = upright(pl.heading);
            (
                pose_into(
                    model,
                    &pose,
                    &self.betas,
                    pl.xy,
                    style.bob(pl.phase),
                    w2s,
                    &mut self.out,
                    &mut self.vertices,
                ),
                pl.heading,
            )
        };
        match &mut self.bvh {
            Some(b) => b.refit(&self.vertices),
            None => self.bvh = Some(Bvh::build(&self.vertices, model.faces())),
        }
        self.carried = self.carry.map(|c| {
            let mut m = Mesh::default();
            let r = mat_mul(&w2s.r, &super::geom::rot_z(heading));
            let (center, half) = match c {
                // Hanging from the right wrist.
                Carry::Bag => (
                    sub(truth.joints[21], mat_vec(&w2s.r, [0.0, 0.0, 0.2])),
                    [0.06, 0.17, 0.15],
                ),
                // In front of the chest, between the hands.
                Carry::Box => {
                    let fwd = mat_vec(&r, [0.3, 0.0, 0.0]);
                    let mid: V3 = std::array::from_fn(|k| {
                        0.5 * (truth.joints[3][k] + truth.joints[6][k]) + fwd[k]
                    });
                    (mid, [0.15, 0.22, 0.18])
                }
            };
            m.add_box(&Rigid { r, t: center }, half, 0);
            let bvh = m.build_bvh();
            (m, bvh)
        });
        Some(truth)
    }
}

/// Poses `model` with local rotations `pose` (joint 0 = orientation in the Z-up world),
/// standing at ground point `xy` with its lowest vertex on z = 0 (plus `bob`), then moves
/// vertices into the sensor frame. Returns the truth in the sensor frame.
#[allow(clippy::too_many_arguments)]
pub fn pose_into(
    model: &BodyModel,
    pose: &[Mat3; NUM_JOINTS],
    betas: &[f32; NUM_BETAS],
    xy: [f32; 2],
    bob: f32,
    w2s: &Rigid,
    out: &mut BodyOutput,
    vertices_sensor: &mut [V3],
) -> BodyTruth {
    let j0 = model.rest_joints(betas)[0];
    model.forward(pose, betas, [xy[0] - j0[0], xy[1] - j0[1], 0.0], out);
    let min_z = out.vertices.iter().fold(f32::INFINITY, |m, v| m.min(v[2]));
    let dz = -min_z + bob.max(0.0);
    for (s, v) in vertices_sensor.iter_mut().zip(&out.vertices) {
        *s = w2s.apply([v[0], v[1], v[2] + dz]);
    }
    let trans_w = [xy[0] - j0[0], xy[1] - j0[1], dz];
    let mut pose_s = *pose;
    pose_s[0] = mat_mul(&w2s.r, &pose[0]);
    // joints = R0 (x - J0) + J0 + trans: moving the body by w2s keeps that form with
    // trans_s = R (J0 + trans_w) + t - J0.
    let p = w2s.apply(std::array::from_fn(|k| j0[k] + trans_w[k]));
    let trans = sub(p, j0);
    BodyTruth {
        pose_aa: to_axis_angle(&pose_s),
        betas: *betas,
        trans,
        joints: std::array::from_fn(|j| {
            w2s.apply([out.joints[j][0], out.joints[j][1], out.joints[j][2] + dz])
        }),
    }
}

/// Poses `model` with world-frame `pose` and `trans` as they are (no grounding) and moves the
/// vertices into the sensor frame.
pub fn place_posed(
    model: &BodyModel,
    pose: &[Mat3; NUM_JOINTS],
    betas: &[f32; NUM_BETAS],
    trans: V3,
    w2s: &Rigid,
    out: &mut BodyOutput,
    vertices_sensor: &mut [V3],
) -> BodyTruth {
    let j0 = model.rest_joints(betas)[0];
    model.forward(pose, betas, trans, out);
    for (s, v) in vertices_sensor.iter_mut().zip(&out.vertices) {
        *s = w2s.apply(*v);
    }
    let mut pose_s = *pose;
    pose_s[0] = mat_mul(&w2s.r, &pose[0]);
    let p = w2s.apply(std::array::from_fn(|k| j0[k] + trans[k]));
    BodyTruth {
        pose_aa: to_axis_angle(&pose_s),
        betas: *betas,
        trans: sub(p, j0),
        joints: std::array::from_fn(|j| w2s.apply(out.joints[j])),
    }
}
