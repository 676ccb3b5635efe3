//! Retargeting a BVH clip onto the body model: SMPL local rotations and translation per
//! frame, resampled to a fixed rate, in the world frame (Z-up, metres, ground at z = 0).
//!
//! Per frame, for each SMPL joint j (parents first):
//! - joints with one child bone: start from the BVH rotation source's global rotation times a
//!   rest-pose correction (the nearest framed joint's correction, pelvis or spine3, followed
//!   by the smallest rotation taking the body model's T-pose bone direction so turned to the
//!   BVH rest skeleton's, all channels zero: so the limbs' corrections turn with the torso's,
//!   whatever the file's rest pose), then turn it by the smallest rotation that makes
//!   the bone point exactly where the BVH bone points. The BVH supplies the twist, the mapped
//!   positions the direction;
//! - the pelvis and spine3 (three child bones each): the frame spanned by the spine direction
//!   and the left-right hip (shoulder) axis, BVH's now against the model's rest;
//! - leaf joints (feet, head, hands): the BVH's rotation relative to the parent's source.

//!
//! The body's shape: beta0 is fitted so that the model's leg (hip-knee-ankle) is as long as
//! the BVH actor's, the other betas are 0. The pelvis follows the BVH hips, scaled by the
//! leg-length ratio that remains; one vertical offset per clip puts the lowest point of the
//! feet (over the whole clip) on the ground, or of the whole body for clips that do not stand
//! on their feet (see [`Motion::feet_support`]).

use super::bvh::{Bvh, BvhPose};
use super::skeleton::Mapping;
use crate::body::rotation::{
    IDENTITY, Mat3, angle_between, cross, dot, mat_mul, mat_vec, matrix_to_quaternion,
    quaternion_to_matrix, transpose,
};
use crate::body::{BodyModel, NUM_BETAS, NUM_JOINTS, SMPL_PARENTS};

/// Body model frame (Y-up, facing +Z; also the BVH files' axes) -> world (Z-up): y -> z,
/// z -> -y.
pub const MODEL_TO_WORLD: Mat3 = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]];

/// One retargeted frame: local rotations (joint 0's maps the model frame into the world) and
/// SMPL's `trans` (world; not the pelvis position, see `crate::body`).
#[derive(Debug, Clone)]
pub struct Frame {
    pub pose: [Mat3; NUM_JOINTS],
    pub trans: [f32; 3],
}

/// A retargeted clip.
#[derive(Debug, Clone)]
pub struct Motion {
    pub fps: f64,
    pub betas: [f32; NUM_BETAS],
    pub frames: Vec<Frame>,
    /// The BVH skeleton's SMPL-joint positions per frame, in the same world frame, scale and
    /// offset as the body, for comparing the two.
    pub reference: Vec<[[f32; 3]; NUM_JOINTS]>,
    /// Model leg length over the BVH actor's (after the beta0 fit).
    pub scale: f64,
    /// The BVH's own rotation of each SMPL joint's rotation source relative to its parent's
    /// (joint 0: the source's global rotation), per frame: tells real fast motion from flips.
    pub source_local: Vec<[Mat3; NUM_JOINTS]>,
    /// Whether the clip stands on its feet: the BVH's ankles and toes come within
    /// [`FEET_SUPPORT_M`] of its lowest joint. Then the lowest foot vertex over the clip is
    /// put on the ground, else the lowest vertex of the whole body (crawling with the feet
    /// lifted, for example).
    pub feet_support: bool,
}

/// See [`Motion::feet_support`].
pub const FEET_SUPPORT_M: f32 = 0.05;

fn v3(a: [f64; 3]) -> [f32; 3] {
    a.map(|x| x as f32)
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn norm(a: [f32; 3]) -> f32 {
    dot(a, a).sqrt()
}

fn unit(a: [f32; 3]) -> [f32; 3] {
    let n = norm(a).max(1e-12);
    a.map(|x| x / n)
}

/// The smallest rotation taking direction `a` to direction `b` (an arbitrary half turn
/// when they are opposite).
pub fn shortest_arc(a: [f32; 3], b: [f32; 3]) -> Mat3 {
    let (a, b) = (unit(a), unit(b));
    let c = dot(a, b);
    if c < -0.999_999 {
        // Any axis perpendicular to a.
        let p = if a[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let ax = unit(cross(a, p));
        return quaternion_to_matrix([0.0, ax[0], ax[1], ax[2]]);
    }
    let v = cross(a, b);
    let k = 1.0 / (1.0 + c);
    [
        [
            c + k * v[0] * v[0],
            k * v[0] * v[1] - v[2],
            k * v[0] * v[2] + v[1],
        ],
        [
            k * v[0] * v[1] + v[2],
            c + k * v[1] * v[1],
            k * v[1] * v[2] - v[0],
        ],
        [
            k * v[0] * v[2] - v[1],
            k * v[1] * v[2] + v[0],
            c + k * v[2] * v[2],
        ],
    ]
}

/// An orthonormal frame (as matrix columns): first axis along `lateral`, second along the
/// part of `up` perpendicular to it.
fn frame(lateral: [f32; 3], up: [f32; 3]) -> Mat3 {
    let x = unit(lateral);
    let y = unit(sub(up, x.map(|c| c * dot(x, up))));
    let z = cross(x, y);
    [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]]
}

/// Joints with three child bones, and the children that span their frame
/// (right -> left lateral axis, up axis).
const FRAMED: [(usize, usize, usize, usize); 2] = [(0, 2, 1, 3), (9, 17, 16, 12)];

fn children(j: usize) -> impl Iterator<Item = usize> {
    (0..NUM_JOINTS).filter(move |&c| SMPL_PARENTS[c] == j as i32)
}

/// Global rotation of framed joint `j` for joint positions `p`.
fn framed(j: usize, p: &[[f32; 3]; NUM_JOINTS]) -> Option<Mat3> {
    FRAMED
        .iter()
        .find(|f| f.0 == j)
        .map(|&(_, r, l, u)| frame(sub(p[l], p[r]), sub(p[u], p[j])))
}

/// A retargeted source frame: the frame, the reference positions, the BVH source rotations.
pub type Computed = (Frame, [[f32; 3]; NUM_JOINTS], [Mat3; NUM_JOINTS]);

/// Sets up and runs the retargeting of one clip.
pub struct Retargeter<'a> {
    bvh: &'a Bvh,
    map: Mapping,
    /// Source frames used: `first..end` (the CMU T-pose and blank frames left out).
    first: usize,
    /// Seconds between source frames (the mapping's correction of a wrong header, if any).
    src_dt: f64,
    end: usize,
    model: &'a BodyModel,
    betas: [f32; NUM_BETAS],
    /// Model rest joints (shaped).
    rest: [[f32; 3]; NUM_JOINTS],
    /// Rest-pose corrections (see the module docs).
    correction: [Mat3; NUM_JOINTS],
    scale: f64,
    pose: BvhPose,
}

/// Plausible rest leg lengths (hip-knee-ankle, metres after unit scaling): the leg is about
/// 0.48 of the stature, so 0.65-1.0 m for 1.4-2.1 m. The shipped clips: 0.78-0.89.
pub const LEG_M: (f32, f32) = (0.65, 1.0);

fn leg_length(p: &[[f32; 3]; NUM_JOINTS]) -> f32 {
    let l = norm(sub(p[1], p[4])) + norm(sub(p[4], p[7]));
    let r = norm(sub(p[2], p[5])) + norm(sub(p[5], p[8]));
    0.5 * (l + r)
}

impl<'a> Retargeter<'a> {
    pub fn new(bvh: &'a Bvh, model: &'a BodyModel) -> Result<Self, String> {
        let map = Mapping::detect(bvh)?;
        let first = map.skip_frames;
        let mut end = bvh.num_frames();
        while end > first && bvh.blank_root(end - 1) {
            end -= 1;
        }
        let first = (first..end).find(|&f| !bvh.blank_root(f)).unwrap_or(end);
        if end <= first {
            return Err(format!(
                "no motion frames (the file has {}, none with root data after the first {})",
                bvh.num_frames(),
                map.skip_frames
            ));
        }
        let mut pose = BvhPose::default();
        bvh.pose(None, &mut pose);
        let bvh_rest: [[f32; 3]; NUM_JOINTS] = map.positions(bvh, &pose).map(v3);
        let target = leg_length(&bvh_rest);
        // Written so that NaN (a degenerate skeleton) fails too.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(LEG_M.0..=LEG_M.1).contains(&target) {
            return Err(format!(
                "the rest skeleton's legs (hip-knee-ankle) are {target:.3} m long at {} m per \
                 file unit ({:?} skeleton), not the {}-{} m of a person 1.4-2.1 m tall: wrong units?",
                map.metres_per_unit, map.family, LEG_M.0, LEG_M.1
            ));
        }
        // beta0 by bisection: leg length grows with beta0 in the shipped model and in SMPL.
        let leg = |b0: f32| {
            let mut b = [0.0; NUM_BETAS];
            b[0] = b0;
            leg_length(&model.rest_joints(&b))
        };
        let (mut lo, mut hi) = (-3.0f32, 3.0f32);
        let increasing = leg(hi) > leg(lo);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            if (leg(mid) < target) == increasing {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let mut betas = [0.0; NUM_BETAS];
        betas[0] = 0.5 * (lo + hi);
        let rest = model.rest_joints(&betas);
        let scale = (leg_length(&rest) / target) as f64;
        let mut correction = [IDENTITY; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let kids: Vec<usize> = children(j).collect();
            correction[j] = if let (Some(b), Some(m)) = (framed(j, &bvh_rest), framed(j, &rest)) {
                mat_mul(&b, &transpose(&m))
            } else if kids.len() == 1 {
                // The correction of the nearest framed joint above (pelvis or spine3, whose
                // frames come from three points each) first, then the smallest turn that
                // puts the bone where the BVH's rest bone is. (A shortest arc from the
                // model's bone alone picks a twist per bone; where the file's rest pose is
                // not a T-pose, e.g. a torso along +x, the limbs then get twists of 90
                // degrees and more against the torso. The chain's own corrections are not
                // passed on: the collar bones differ by up to 100 degrees between the two
                // skeletons, which would twist the arms.)
                let c = kids[0];
                let mut a = SMPL_PARENTS[j].max(0) as usize;
                while a != 0 && !FRAMED.iter().any(|f| f.0 == a) {
                    a = SMPL_PARENTS[a].max(0) as usize;
                }
                let par = correction[a];
                let m = mat_vec(&par, sub(rest[c], rest[j]));
                mat_mul(&shortest_arc(m, sub(bvh_rest[c], bvh_rest[j])), &par)
            } else {
                // Leaves take their parent's correction.
                correction[SMPL_PARENTS[j] as usize]
            };
        }
        let src_dt = map.frame_time.unwrap_or(bvh.frame_time);
        Ok(Retargeter {
            bvh,
            map,
            first,
            src_dt,
            end,
            model,
            betas,
            rest,
            correction,
            scale,
            pose,
        })
    }

    /// Source frames used.
    pub fn source_frames(&self) -> usize {
        self.end - self.first
    }

    /// Retargets used source frame `i` (counted from the first used). Returns the frame in the world
    /// frame before the ground offset, and the reference positions likewise.
    pub fn frame(&mut self, i: usize) -> Computed {
        self.bvh.pose(Some(i + self.first), &mut self.pose);
        let p: [[f32; 3]; NUM_JOINTS] = self.map.positions(self.bvh, &self.pose).map(v3);
        let src: [Mat3; NUM_JOINTS] = std::array::from_fn(|j| {
            self.pose.rotations[self.map.rotation[j]].map(|r| r.map(|x| x as f32))
        });
        let mut global = [IDENTITY; NUM_JOINTS];
        let mut first = [IDENTITY; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            first[j] = mat_mul(&src[j], &self.correction[j]);
            let kids: Vec<usize> = children(j).collect();
            global[j] = if let Some(f) = framed(j, &p) {
                let m = framed(j, &self.rest).unwrap_or(IDENTITY);
                mat_mul(&f, &transpose(&m))
            } else if kids.len() == 1 {
                let c = kids[0];
                let now = mat_vec(&first[j], sub(self.rest[c], self.rest[j]));
                mat_mul(&shortest_arc(now, sub(p[c], p[j])), &first[j])
            } else {
                let par = SMPL_PARENTS[j] as usize;
                mat_mul(&global[par], &mat_mul(&transpose(&first[par]), &first[j]))
            };
        }
        let mut pose = [IDENTITY; NUM_JOINTS];
        pose[0] = mat_mul(&MODEL_TO_WORLD, &global[0]);
        for j in 1..NUM_JOINTS {
            pose[j] = mat_mul(&transpose(&global[SMPL_PARENTS[j] as usize]), &global[j]);
        }
        let s = self.scale as f32;
        let pelvis = mat_vec(&MODEL_TO_WORLD, p[0].map(|c| c * s));
        let trans = sub(pelvis, self.rest[0]);
        let reference = p.map(|q| mat_vec(&MODEL_TO_WORLD, q.map(|c| c * s)));
        let mut source_local = src;
        for j in 1..NUM_JOINTS {
            source_local[j] = mat_mul(&transpose(&src[SMPL_PARENTS[j] as usize]), &src[j]);
        }
        (Frame { pose, trans }, reference, source_local)
    }

    /// The whole clip at `fps`: local rotations slerped, translation and reference
    /// positions interpolated linearly between source frames; then grounded.
    pub fn run(mut self, fps: f64) -> Motion {
        let src_dt = self.src_dt;
        let n_src = self.source_frames();
        let duration = (n_src - 1) as f64 * src_dt;
        // Frame times like .0333333 are not exactly 1/30 s: allow a thousandth of a frame.
        let n = (duration * fps + 1e-3).floor() as usize + 1;
        let mut frames = Vec::with_capacity(n);
        let mut reference = Vec::with_capacity(n);
        let mut source_local = Vec::with_capacity(n);
        // Consecutive output frames share source frames: keep the last two.
        let mut cache: Vec<(usize, Computed)> = Vec::with_capacity(3);
        let mut fetch = |this: &mut Self, idx: usize| -> Computed {
            if let Some(x) = cache.iter().find(|x| x.0 == idx) {
                return x.1.clone();
            }
            let v = this.frame(idx);
            if cache.len() == 2 {
                cache.remove(0);
            }
            cache.push((idx, v.clone()));
            v
        };
        for k in 0..n {
            let t = k as f64 / fps / src_dt;
            let i = (t.floor() as usize).min(n_src - 1);
            let a = (t - i as f64) as f32;
            let (f0, r0, s0) = fetch(&mut self, i);
            if a < 1e-4 || i + 1 >= n_src {
                frames.push(f0);
                reference.push(r0);
                source_local.push(s0);
                continue;
            }
            let (f1, r1, s1) = fetch(&mut self, i + 1);
            source_local.push(std::array::from_fn(|j| slerp(&s0[j], &s1[j], a)));
            let pose = std::array::from_fn(|j| slerp(&f0.pose[j], &f1.pose[j], a));
            let trans = std::array::from_fn(|c| f0.trans[c] + a * (f1.trans[c] - f0.trans[c]));
            frames.push(Frame { pose, trans });
            reference.push(std::array::from_fn(|j| {
                std::array::from_fn(|c| r0[j][c] + a * (r1[j][c] - r0[j][c]))
            }));
        }
        let mut motion = Motion {
            fps,
            betas: self.betas,
            frames,
            reference,
            scale: self.scale,
            source_local,
            feet_support: true,
        };
        ground(self.model, &mut motion);
        motion
    }
}

/// Spherical interpolation of two rotations.
pub fn slerp(a: &Mat3, b: &Mat3, t: f32) -> Mat3 {
    let qa = matrix_to_quaternion(a);
    let mut qb = matrix_to_quaternion(b);
    let mut d: f32 = (0..4).map(|i| qa[i] * qb[i]).sum();
    if d < 0.0 {
        qb = qb.map(|x| -x);
        d = -d;
    }
    let (wa, wb) = if d > 0.9995 {
        (1.0 - t, t)
    } else {
        let th = d.min(1.0).acos();
        (((1.0 - t) * th).sin() / th.sin(), (t * th).sin() / th.sin())
    };
    let q: [f32; 4] = std::array::from_fn(|i| wa * qa[i] + wb * qb[i]);
    let n = q.iter().map(|x| x * x).sum::<f32>().sqrt();
    quaternion_to_matrix(q.map(|x| x / n))
}

/// Vertices used to find the body's lowest point: every 4th vertex, which on the shipped
/// model is a point every centimetre or two.
pub fn ground_vertices(model: &BodyModel) -> Vec<usize> {
    (0..model.num_vertices()).step_by(4).collect()
}

/// Vertices of the feet (skinned mostly to the ankles and feet).
pub fn foot_vertices(model: &BodyModel) -> Vec<usize> {
    (0..model.num_vertices())
        .filter(|&v| {
            [7, 8, 10, 11]
                .iter()
                .map(|&j| model.weight(v, j))
                .sum::<f32>()
                > 0.5
        })
        .collect()
}

/// Lowest z of `verts` for frame `f` of `motion`; `buf` is scratch of `verts.len()`.
pub fn lowest(
    model: &BodyModel,
    motion: &Motion,
    f: usize,
    verts: &[usize],
    out: &mut crate::body::BodyOutput,
    buf: &mut [[f32; 3]],
) -> f32 {
    let fr = &motion.frames[f];
    model.forward(&fr.pose, &motion.betas, fr.trans, out);
    model.vertices_at(verts, &fr.pose, &motion.betas, out, buf);
    buf.iter().map(|p| p[2]).fold(f32::MAX, f32::min)
}

/// Shifts the clip vertically so that its feet (or, if it does not stand on them, its body)
/// touch z = 0 at their lowest over the clip.
fn ground(model: &BodyModel, motion: &mut Motion) {
    let low_of = |js: &[usize]| {
        motion
            .reference
            .iter()
            .flat_map(|r| js.iter().map(move |&j| r[j][2]))
            .fold(f32::MAX, f32::min)
    };
    let all: Vec<usize> = (0..NUM_JOINTS).collect();
    motion.feet_support = low_of(&[7, 8, 10, 11]) - low_of(&all) <= FEET_SUPPORT_M;
    let verts = if motion.feet_support {
        foot_vertices(model)
    } else {
        ground_vertices(model)
    };
    let mut out = model.new_output(false);
    let mut buf = vec![[0.0f32; 3]; verts.len()];
    let low = (0..motion.frames.len())
        .map(|f| lowest(model, motion, f, &verts, &mut out, &mut buf))
        .fold(f32::MAX, f32::min);
    for f in &mut motion.frames {
        f.trans[2] -= low;
    }
    for r in &mut motion.reference {
        for p in r.iter_mut() {
            p[2] -= low;
        }
    }
}

/// Angle in radians between two rotations (re-exported for the checks).
pub fn rotation_step(a: &Mat3, b: &Mat3) -> f32 {
    angle_between(a, b)
}
