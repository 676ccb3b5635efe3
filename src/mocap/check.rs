//! Checks of a retargeted clip against its BVH: bone directions, feet on the ground, and
//! rotation flips.

use super::retarget::{Motion, foot_vertices, ground_vertices, lowest, rotation_step};
use crate::body::{BodyModel, NUM_JOINTS, SMPL_PARENTS};

/// Flip threshold: a joint turning more than this between consecutive frames.
pub const FLIP_DEG: f32 = 90.0;
/// How much more than the BVH's own turn a step may be and still count as the BVH's motion.
pub const FAST_MARGIN_DEG: f32 = 30.0;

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
    }
}
