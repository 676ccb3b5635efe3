//! Checks of a retargeted clip against its BVH: bone directions, feet on the ground,
//! rotation flips, and twist.
//!
//! Bone directions alone do not catch a twisted body: a joint turned about its own bone
//! points the bone the same way. A file whose rest pose is not an upright figure
//! (shared/data/bvh-fixtures/Male1_B3_Walk.bvh) comes out with matching directions and
//! local rotations that twist the neck, head and elbows by 90-160 degrees on average. The
//! twist check measures, per joint, the mean over the clip of the local rotation's twist
//! about the joint's own bone (swing-twist split, the bone from the joint to its child in
//! the model's rest pose; leaves: the bone from the parent).

use super::retarget::{Motion, foot_vertices, ground_vertices, lowest, rotation_step};
use crate::body::rotation::matrix_to_quaternion;
use crate::body::{BodyModel, NUM_JOINTS, SMPL_JOINT_NAMES, SMPL_PARENTS};

/// Flip threshold: a joint turning more than this between consecutive frames.
pub const FLIP_DEG: f32 = 90.0;
/// How much more than the BVH's own turn a step may be and still count as the BVH's motion.
pub const FAST_MARGIN_DEG: f32 = 30.0;
/// Largest mean twist of a joint over a clip (degrees, joints outside [`TWIST_UNCHECKED`])
/// that can still be a body's own: forearm pronation or supination, neck rotation reach
/// about 80-90 from neutral, so a clip-long mean above 90 is not anatomy. The shipped clips
/// stay under 75 except four whose capture spins an ankle or elbow around (01_12, 05_05,
/// 05_06, Female1_C18: 102-151, the same clips have 14-16 near-180 degree "fast" steps); the
/// rest-pose fixture Male1_B3_Walk has 159 at the neck.
pub const MAX_TWIST_DEG: f32 = 90.0;

#[derive(Debug, Clone)]
pub struct ClipCheck {
    pub frames: usize,
    /// Angle between each SMPL bone (parent -> child joint) and the BVH bone between the
    /// mapped positions: mean and 95th percentile over bones and frames, degrees.
    pub bone_err_mean_deg: f32,
    pub bone_err_p95_deg: f32,
    /// Mean per bone, indexed by the child joint (entry 0 unused).
    pub bone_err_per_bone_deg: [f32; NUM_JOINTS],
    /// Lowest foot vertex over the clip (m above the ground), and the median over frames of
    /// each frame's lowest foot vertex.
    pub feet_lowest_m: f32,
    pub feet_median_m: f32,
    /// Lowest vertex of the whole body over the clip (below 0: something, e.g. a hand
    /// reaching lower than the actor's, goes through the ground).
    pub body_lowest_m: f32,
    /// Local joint rotation steps over FLIP_DEG between consecutive frames that the BVH does
    /// not make itself (its own rotation between the same joints turns less than the step
    /// minus FAST_MARGIN_DEG): flips of the retargeting.
    pub flips: usize,
    /// Steps over FLIP_DEG that the BVH makes too: real fast motion.
    pub fast: usize,
    pub max_step_deg: f32,
    pub max_step_joint: usize,
    /// Mean over frames of each joint's local rotation angle (entry 0: the global
    /// orientation, not a body angle), degrees.
    pub local_angle_mean_deg: [f32; NUM_JOINTS],
    /// Mean over frames of each joint's twist about its own bone (see the module docs;
    /// entry 0 unused), degrees.
    pub twist_mean_deg: [f32; NUM_JOINTS],
    /// The largest of `twist_mean_deg` outside [`TWIST_UNCHECKED`], and its joint.
    pub twist_max_deg: f32,
    pub twist_max_joint: usize,
}

impl ClipCheck {
    /// Why the clip's local rotations look twisted (a joint's mean twist over
    /// [`MAX_TWIST_DEG`]), if they do.
    pub fn twist_problem(&self) -> Option<String> {
        (self.twist_max_deg > MAX_TWIST_DEG).then(|| {
            format!(
                "{} twists {:.0} deg about its bone on average (limit {MAX_TWIST_DEG}; neck {:.0}, \
                 head {:.0}, elbows {:.0} {:.0} deg mean local angle): a twisted body (a rest \
                 pose that is not an upright T-pose, or a capture that spins the joint around)",
                SMPL_JOINT_NAMES[self.twist_max_joint],
                self.twist_max_deg,
                self.local_angle_mean_deg[12],
                self.local_angle_mean_deg[15],
                self.local_angle_mean_deg[18],
                self.local_angle_mean_deg[19],
            )
        })
    }
}

/// Joints whose twist is not held to [`MAX_TWIST_DEG`]: the pelvis (no parent), the hips,
/// collars and shoulders. Their bones swing far from the T-pose (arms down, legs forward when
/// sitting), and the twist about the T-pose bone of a rotation that lowers the arm and then
/// raises it forward is the forward angle itself (90 degrees for an arm held forward): a
/// convention, not a twisted body. Shipped clips: shoulders 25-60 on average.
pub const TWIST_UNCHECKED: [usize; 7] = [0, 1, 2, 13, 14, 16, 17];

/// Unit axis of joint `j`'s own bone in rest joints `rest`: to its child (spine3: to the
/// neck), for leaves from the parent.
pub fn twist_axis(rest: &[[f32; 3]; NUM_JOINTS], j: usize) -> Option<[f32; 3]> {
    let kids: Vec<usize> = (0..NUM_JOINTS)
        .filter(|&c| SMPL_PARENTS[c] == j as i32)
        .collect();
    let (a, b) = match kids.as_slice() {
        [] => (SMPL_PARENTS[j].try_into().ok()?, j),
        [c] => (j, *c),
        _ if j == 9 => (9, 12),
        _ => return None,
    };
    let d: [f32; 3] = std::array::from_fn(|c| rest[b][c] - rest[a][c]);
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    (n > 1e-6).then(|| d.map(|x| x / n))
}

/// Twist (degrees, 0-180) of rotation `q` ([w, x, y, z]) about unit `axis`.
pub fn twist_deg(q: [f32; 4], axis: [f32; 3]) -> f32 {
    let p = q[1] * axis[0] + q[2] * axis[1] + q[3] * axis[2];
    (2.0 * p.abs().atan2(q[0].abs())).to_degrees()
}

fn angle_deg(a: [f32; 3], b: [f32; 3]) -> Option<f32> {
    let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
    if na < 1e-6 || nb < 1e-6 {
        return None;
    }
    let c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (na * nb);
    Some(c.clamp(-1.0, 1.0).acos().to_degrees())
}

/// Limits of the verdict: mean bone-direction error, and the feet's lowest point off the
/// ground for clips that stand on their feet.
pub const MAX_BONE_ERR_DEG: f32 = 5.0;
pub const MAX_FEET_LOWEST_M: f32 = 0.03;

/// Why a retargeted clip is not fit for training, in words (the first problem found): mean
/// bone error over [`MAX_BONE_ERR_DEG`], feet off the ground by more than
/// [`MAX_FEET_LOWEST_M`] (for clips that stand on their feet), a flip, or a joint's mean twist
/// over [`MAX_TWIST_DEG`]; `None` when it passes. `livehps mocap --report` and
/// `simulate --dataset` use this same rule.
pub fn problem(m: &Motion, c: &ClipCheck) -> Option<String> {
    if c.bone_err_mean_deg > MAX_BONE_ERR_DEG {
        return Some(format!(
            "mean bone-direction error {:.2} deg (limit {MAX_BONE_ERR_DEG})",
            c.bone_err_mean_deg
        ));
    }
    if m.feet_support && c.feet_lowest_m.abs() > MAX_FEET_LOWEST_M {
        return Some(format!(
            "feet's lowest point {:.1} cm off the ground (limit {} cm)",
            c.feet_lowest_m * 100.0,
            MAX_FEET_LOWEST_M * 100.0
        ));
    }
    if c.flips > 0 {
        return Some(format!(
            "{} joint flips (turns over {FLIP_DEG} deg between frames that the BVH does not make)",
            c.flips
        ));
    }
    c.twist_problem()
}

pub fn check(model: &BodyModel, m: &Motion) -> ClipCheck {
    let mut out = model.new_output(false);
    let feet = foot_vertices(model);
    let mut buf = vec![[0.0f32; 3]; feet.len()];
    let body = ground_vertices(model);
    let mut body_buf = vec![[0.0f32; 3]; body.len()];
    let mut body_low = f32::MAX;
    let mut errs = Vec::with_capacity(m.frames.len() * (NUM_JOINTS - 1));
    let mut per_bone = [0.0f64; NUM_JOINTS];
    let mut per_bone_n = [0usize; NUM_JOINTS];
    let mut lows = Vec::with_capacity(m.frames.len());
    for (f, fr) in m.frames.iter().enumerate() {
        let _ = fr;
        lows.push(lowest(model, m, f, &feet, &mut out, &mut buf));
        body_low = body_low.min(lowest(model, m, f, &body, &mut out, &mut body_buf));
        let r = &m.reference[f];
        for j in 1..NUM_JOINTS {
            let p = SMPL_PARENTS[j] as usize;
            let a = std::array::from_fn(|c| out.joints[j][c] - out.joints[p][c]);
            let b = std::array::from_fn(|c| r[j][c] - r[p][c]);
            if let Some(e) = angle_deg(a, b) {
                errs.push(e);
                per_bone[j] += e as f64;
                per_bone_n[j] += 1;
            }
        }
    }
    let (mut flips, mut fast) = (0, 0);
    let (mut max_step, mut max_joint) = (0.0f32, 0);
    for (k, w) in m.frames.windows(2).enumerate() {
        for j in 0..NUM_JOINTS {
            let s = rotation_step(&w[0].pose[j], &w[1].pose[j]).to_degrees();
            if s > FLIP_DEG {
                let own =
                    rotation_step(&m.source_local[k][j], &m.source_local[k + 1][j]).to_degrees();
                if own >= s - FAST_MARGIN_DEG {
                    fast += 1;
                } else {
                    flips += 1;
                }
            }
            if s > max_step {
                (max_step, max_joint) = (s, j);
            }
        }
    }
    let rest = model.rest_joints(&m.betas);
    let axes: [Option<[f32; 3]>; NUM_JOINTS] = std::array::from_fn(|j| twist_axis(&rest, j));
    let mut local_sum = [0.0f64; NUM_JOINTS];
    let mut twist_sum = [0.0f64; NUM_JOINTS];
    for fr in &m.frames {
        for j in 0..NUM_JOINTS {
            let q = matrix_to_quaternion(&fr.pose[j]);
            local_sum[j] += (2.0 * q[0].abs().min(1.0).acos().to_degrees()) as f64;
            if let (Some(a), true) = (axes[j], j > 0) {
                twist_sum[j] += twist_deg(q, a) as f64;
            }
        }
    }
    let nf = m.frames.len().max(1) as f64;
    let local_angle_mean_deg = local_sum.map(|x| (x / nf) as f32);
    let twist_mean_deg = twist_sum.map(|x| (x / nf) as f32);
    let (twist_max_joint, twist_max_deg) = twist_mean_deg
        .iter()
        .copied()
        .enumerate()
        .filter(|(j, _)| !TWIST_UNCHECKED.contains(j))
        .fold((0, 0.0f32), |b, (j, t)| if t > b.1 { (j, t) } else { b });
    let mean = errs.iter().map(|&e| e as f64).sum::<f64>() / errs.len().max(1) as f64;
    errs.sort_by(f32::total_cmp);
    lows.sort_by(f32::total_cmp);
    ClipCheck {
        frames: m.frames.len(),
        bone_err_mean_deg: mean as f32,
        bone_err_p95_deg: errs.get(errs.len() * 95 / 100).copied().unwrap_or(0.0),
        bone_err_per_bone_deg: std::array::from_fn(|j| {
            (per_bone[j] / per_bone_n[j].max(1) as f64) as f32
        }),
        feet_lowest_m: lows.first().copied().unwrap_or(0.0),
        feet_median_m: lows.get(lows.len() / 2).copied().unwrap_or(0.0),
        body_lowest_m: body_low,
        flips,
        fast,
        max_step_deg: max_step,
        max_step_joint: max_joint,
        local_angle_mean_deg,
        twist_mean_deg,
        twist_max_deg,
        twist_max_joint,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::body::rotation::{axis_angle_to_matrix, mat_mul};

    #[test]
    fn twist_is_the_turn_about_the_bone_only() {
        let x = [1.0, 0.0, 0.0];
        let q = |aa: [f32; 3]| matrix_to_quaternion(&axis_angle_to_matrix(aa));
        // A pure turn about the bone, a pure swing, and a swing after a twist.
        assert!((twist_deg(q([0.7, 0.0, 0.0]), x) - 0.7f32.to_degrees()).abs() < 1e-3);
        assert!(twist_deg(q([0.0, 1.2, 0.0]), x).abs() < 1e-3);
        let r = mat_mul(
            &axis_angle_to_matrix([0.0, 0.0, 0.9]),
            &axis_angle_to_matrix([0.5, 0.0, 0.0]),
        );
        let t = twist_deg(matrix_to_quaternion(&r), x);
        assert!((t - 0.5f32.to_degrees()).abs() < 1e-2, "{t}");
    }
}
