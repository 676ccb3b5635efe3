//! Which BVH joints stand for SMPL's 24, per skeleton family (after
//! shared/data/cmu-mocap/SMPL24_MAPPING.tsv), and the family's units and quirks.

use super::bvh::{Bvh, BvhPose};
use crate::body::NUM_JOINTS;

/// Where an SMPL joint's position comes from in a BVH skeleton.
#[derive(Debug, Clone)]
pub enum PosSource {
    /// A weighted sum of joint positions (weights sum to 1).
    Mix(Vec<(usize, f64)>),
    EndSite(usize),
    /// A point fixed to a joint: `position(j) + R(j) offset`, offset in the joint's rest frame
    /// (metres are applied later). Used for the CMU hands, whose End Site hangs off finger
    /// joints whose rotations are not captured (they hold noise and 150-degree jumps).
    Rigid(usize, [f64; 3]),
}

/// The skeleton families we know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// CMU, cgspeed Motionbuilder-friendly conversion (31 joints, 1/0.45 inch, frame 0 an
    /// added T-pose).
    CmuMb,
    /// CMU, the older 3dsMax-friendly release (LeftHip, LeftKnee... names).
    Cmu3dsMax,
    /// ACCAD Open Motion Project (22 joints, centimetres).
    Accad22,
}

/// A BVH skeleton mapped onto SMPL's joints.
#[derive(Debug, Clone)]
pub struct Mapping {
    pub family: Family,
    /// Metres per file unit.
    pub metres_per_unit: f64,
    /// Frames to skip at the start (the CMU conversion's synthetic T-pose).
    pub skip_frames: usize,
    pub position: [PosSource; NUM_JOINTS],
    /// The BVH joint whose global rotation gives each SMPL joint's twist.
    pub rotation: [usize; NUM_JOINTS],
}

/// Name sets per family: (position source, rotation source) per SMPL joint. A position is a
/// joint, `a.end` (a joint's End Site), `a.end@b` (where `a.end` is in the rest pose, fixed to
/// joint `b`), or a weighted sum `a*w+b*w` (`a+b` is the midpoint).
///
/// The positions follow shared/data/cmu-mocap/SMPL24_MAPPING.tsv for the limbs, but put the
/// torso joints where the shipped body model has them, so that the bones from the pelvis and
/// from spine3 point the same way in both skeletons: the pelvis just above the middle of the
/// hip joints (not at the BVH root, which sits about 10 cm higher in the CMU files), the
/// spine joints spread along the lower back in the model's proportions, and the collars at
/// the inner end of the clavicle, 2.4 cm off the midline at the base of the neck. (The
/// table's own choices aim at SMPL's torso; with them the collar bones differ by up to 100
/// degrees between the two skeletons, whatever the motion.)
const CMU_MB: [(&str, &str); NUM_JOINTS] = [
    ("LeftUpLeg*0.42+RightUpLeg*0.42+Hips*0.16", "Hips"),
    ("LeftUpLeg", "LeftUpLeg"),
    ("RightUpLeg", "RightUpLeg"),
    ("Hips*0.7+Spine*0.3", "LowerBack"),
    ("LeftLeg", "LeftLeg"),
    ("RightLeg", "RightLeg"),
    ("Hips*0.4+Spine*0.6", "LowerBack"),
    ("LeftFoot", "LeftFoot"),
    ("RightFoot", "RightFoot"),
    ("Spine", "Spine"),
    ("LeftToeBase", "LeftToeBase"),
    ("RightToeBase", "RightToeBase"),
    ("Neck1", "Neck1"),
    ("LeftShoulder*0.88+LeftArm*0.12", "LeftShoulder"),
    ("RightShoulder*0.88+RightArm*0.12", "RightShoulder"),
    ("Head", "Head"),
    ("LeftArm", "LeftArm"),
    ("RightArm", "RightArm"),
    ("LeftForeArm", "LeftForeArm"),
    ("RightForeArm", "RightForeArm"),
    ("LeftHand", "LeftHand"),
    ("RightHand", "RightHand"),
    ("LeftHandIndex1.end@LeftHand", "LeftHand"),
    ("RightHandIndex1.end@RightHand", "RightHand"),
];

/// The same recipe with the 3dsMax release's names (LeftHip = LeftUpLeg, Chest = Spine,
/// Chest2 = Spine1, LeftCollar = LeftShoulder, LeftShoulder = LeftArm, ...).
const CMU_3DSMAX: [(&str, &str); NUM_JOINTS] = [
    ("LeftHip*0.42+RightHip*0.42+Hips*0.16", "Hips"),
    ("LeftHip", "LeftHip"),
    ("RightHip", "RightHip"),
    ("Hips*0.7+Chest*0.3", "Hips"),
    ("LeftKnee", "LeftKnee"),
    ("RightKnee", "RightKnee"),
    ("Hips*0.4+Chest*0.6", "Hips"),
    ("LeftAnkle", "LeftAnkle"),
    ("RightAnkle", "RightAnkle"),
    ("Chest", "Chest"),
    ("LeftToe", "LeftToe"),
    ("RightToe", "RightToe"),
    ("Neck", "Neck"),
    ("LeftCollar*0.88+LeftShoulder*0.12", "LeftCollar"),
    ("RightCollar*0.88+RightShoulder*0.12", "RightCollar"),
    ("Head", "Head"),
    ("LeftShoulder", "LeftShoulder"),
    ("RightShoulder", "RightShoulder"),
    ("LeftElbow", "LeftElbow"),
    ("RightElbow", "RightElbow"),
    ("LeftWrist", "LeftWrist"),
    ("RightWrist", "RightWrist"),
    ("LFingers.end@LeftWrist", "LeftWrist"),
    ("RFingers.end@RightWrist", "RightWrist"),
];

/// ACCAD: the collars' BVH joints are 8 cm off the midline; 0.65/0.35 of the two is 2.4 cm.
const ACCAD22: [(&str, &str); NUM_JOINTS] = [
    ("LeftUpLeg*0.42+RightUpLeg*0.42+Hips*0.16", "Hips"),
    ("LeftUpLeg", "LeftUpLeg"),
    ("RightUpLeg", "RightUpLeg"),
    ("Hips*0.8+Spine*0.2", "ToSpine"),
    ("LeftLeg", "LeftLeg"),
    ("RightLeg", "RightLeg"),
    ("Hips*0.2+Spine*0.8", "ToSpine"),
    ("LeftFoot", "LeftFoot"),
    ("RightFoot", "RightFoot"),
    ("Spine*0.4+Spine1*0.6", "Spine"),
    ("LeftToeBase", "LeftToeBase"),
    ("RightToeBase", "RightToeBase"),
    ("Neck", "Neck"),
    ("LeftShoulder*0.65+RightShoulder*0.35", "LeftShoulder"),
    ("RightShoulder*0.65+LeftShoulder*0.35", "RightShoulder"),
    ("Head", "Head"),
    ("LeftArm", "LeftArm"),
    ("RightArm", "RightArm"),
    ("LeftForeArm", "LeftForeArm"),
    ("RightForeArm", "RightForeArm"),
    ("LeftHand", "LeftHand"),
    ("RightHand", "RightHand"),
    ("LeftHand.end", "LeftHand"),
    ("RightHand.end", "RightHand"),
];

impl Mapping {
    /// Recognises the skeleton by its joint names; the error says what is missing.
    pub fn detect(bvh: &Bvh) -> Result<Mapping, String> {
        let (family, names, metres, skip) = if bvh.joint("LeftHandIndex1").is_some() {
            (Family::CmuMb, &CMU_MB, 0.0254 / 0.45, 1)
        } else if bvh.joint("LFingers").is_some() {
            (Family::Cmu3dsMax, &CMU_3DSMAX, 0.0254 / 0.45, 1)
        } else if bvh.joint("ToSpine").is_some() {
            (Family::Accad22, &ACCAD22, 0.01, 0)
        } else {
            return Err(
                "unknown skeleton: expected the CMU (cgspeed or 3dsMax release) or ACCAD \
                        joint names (LeftHandIndex1, LFingers or ToSpine not found)"
                    .into(),
            );
        };
        let find = |n: &str| {
            bvh.joint(n)
                .ok_or_else(|| format!("{family:?} skeleton without joint {n}"))
        };
        let mut position: [PosSource; NUM_JOINTS] =
            std::array::from_fn(|_| PosSource::Mix(vec![(0, 1.0)]));
        let mut rotation = [0; NUM_JOINTS];
        for (j, (pos, rot)) in names.iter().enumerate() {
            position[j] = if let Some((end, b)) = pos.split_once(".end@") {
                let (i, k) = (find(end)?, find(b)?);
                if bvh.joints[i].end_site.is_none() {
                    return Err(format!("joint {end} has no End Site"));
                }
                let mut rest = BvhPose::default();
                bvh.pose(None, &mut rest);
                let e = bvh.end_site(i, &rest);
                let o = rest.positions[k];
                // Rest global rotations are the identity, so the world offset is the local one.
                PosSource::Rigid(k, std::array::from_fn(|c| e[c] - o[c]))
            } else if let Some(a) = pos.strip_suffix(".end") {
                let i = find(a)?;
                if bvh.joints[i].end_site.is_none() {
                    return Err(format!("joint {a} has no End Site"));
                }
                PosSource::EndSite(i)
            } else {
                let terms: Vec<&str> = pos.split('+').collect();
                let even = 1.0 / terms.len() as f64;
                let mut mix = Vec::new();
                for t in terms {
                    let (name, w) = match t.split_once('*') {
                        // The tables are constants; a bad weight is a bug, caught by the tests.
                        Some((n, w)) => (n, w.parse::<f64>().unwrap_or(f64::NAN)),
                        None => (t, even),
                    };
                    mix.push((find(name)?, w));
                }
                PosSource::Mix(mix)
            };
            rotation[j] = find(rot)?;
        }
        Ok(Mapping {
            family,
            metres_per_unit: metres,
            skip_frames: skip,
            position,
            rotation,
        })
    }

    /// The 24 SMPL-joint positions of a posed BVH skeleton, in metres (the file's axes).
    pub fn positions(&self, bvh: &Bvh, pose: &BvhPose) -> [[f64; 3]; NUM_JOINTS] {
        std::array::from_fn(|j| {
            let p = match &self.position[j] {
                PosSource::EndSite(i) => bvh.end_site(*i, pose),
                PosSource::Rigid(k, o) => {
                    let r = &pose.rotations[*k];
                    std::array::from_fn(|c| {
                        pose.positions[*k][c] + r[c][0] * o[0] + r[c][1] * o[1] + r[c][2] * o[2]
                    })
                }
                PosSource::Mix(mix) => std::array::from_fn(|c| {
                    mix.iter().map(|&(i, w)| w * pose.positions[i][c]).sum()
                }),
            };
            p.map(|c| c * self.metres_per_unit)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_have_weights_that_sum_to_one() {
        for table in [&CMU_MB, &CMU_3DSMAX, &ACCAD22] {
            for (pos, _) in table.iter() {
                if pos.ends_with(".end") || !pos.contains('*') {
                    continue;
                }
                let sum: f64 = pos
                    .split('+')
                    .map(|t| t.split_once('*').unwrap().1.parse::<f64>().unwrap())
                    .sum();
                assert!((sum - 1.0).abs() < 1e-9, "{pos}");
            }
        }
    }
}
