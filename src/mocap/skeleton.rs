//! Which BVH joints stand for SMPL's 24, per skeleton family (after
//! shared/data/cmu-mocap/SMPL24_MAPPING.tsv), and the family's units and quirks.

use super::bvh::{Bvh, BvhJoint, BvhPose, Channel};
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
    /// added T-pose). Also the same skeleton re-saved by other BVH tools (MANIFEST variant
    /// `CMU31-resaved`: 6-decimal values, zero End Sites, no T-pose frame).
    CmuMb,
    /// CMU, the older 3dsMax-friendly release (LeftHip, LeftKnee... names; arms hang down in
    /// its rest pose).
    Cmu3dsMax,
    /// CMU AMC converted to BVH without renaming (MANIFEST variant `CMU-amc2bvh-raw`): the
    /// ASF bone names (lfemur, ltibia, lowerback, thorax, lclavicle, lhumerus, ...), 1/0.45
    /// inch, no T-pose frame; the header says 30 fps but the motion is CMU's 120 Hz (see
    /// [`Mapping::frame_time`]).
    CmuAmcRaw,
    /// CMU, cgspeed Daz-friendly conversion (MANIFEST variant `CMU-daz43`: 43 joints hip,
    /// abdomen, chest, neck, head, lCollar, lShldr, ..., onto one fixed Daz figure, in
    /// centimetres; frame 0 an added T-pose).
    CmuDaz43,
    /// The Daz skeleton re-scaled by a hosting repository (MANIFEST variant
    /// `CMU-daz43-scaled`: every length times 0.0078125 = 1/128 of the centimetre file, so
    /// 1.28 m per unit; no T-pose frame).
    CmuDaz43Scaled,
    /// ACCAD Open Motion Project (22 joints, centimetres).
    Accad22,
}

/// A BVH skeleton mapped onto SMPL's joints.
#[derive(Debug, Clone)]
pub struct Mapping {
    pub family: Family,
    /// Metres per file unit.
    pub metres_per_unit: f64,
    /// Frames to skip at the start: 1 where frame 0 is a converter's synthetic T-pose
    /// (decided from the data, see [`added_tpose`]), else 0.
    pub skip_frames: usize,
    /// The true time between frames where the file's header is wrong (CMU-amc2bvh-raw),
    /// else `None`: use the header's.
    pub frame_time: Option<f64>,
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
/// Chest2 = Spine1, LeftCollar = LeftShoulder, LeftShoulder = LeftArm, ...). `a|b`: the first
/// of the names the file has. Files of that release seen so far name the hips LeftHip; the
/// cgspeed names are accepted as well for the legs and spine, which some re-saved copies use.
const CMU_3DSMAX: [(&str, &str); NUM_JOINTS] = [
    (
        "LeftHip|LeftUpLeg*0.42+RightHip|RightUpLeg*0.42+Hips*0.16",
        "Hips",
    ),
    ("LeftHip|LeftUpLeg", "LeftHip|LeftUpLeg"),
    ("RightHip|RightUpLeg", "RightHip|RightUpLeg"),
    ("Hips*0.7+Chest|Spine*0.3", "Hips"),
    ("LeftKnee|LeftLeg", "LeftKnee|LeftLeg"),
    ("RightKnee|RightLeg", "RightKnee|RightLeg"),
    ("Hips*0.4+Chest|Spine*0.6", "Hips"),
    ("LeftAnkle|LeftFoot", "LeftAnkle|LeftFoot"),
    ("RightAnkle|RightFoot", "RightAnkle|RightFoot"),
    ("Chest|Spine", "Chest|Spine"),
    ("LeftToe|LeftToeBase", "LeftToe|LeftToeBase"),
    ("RightToe|RightToeBase", "RightToe|RightToeBase"),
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

/// The cgspeed recipe with the CMU ASF names of a raw AMC-to-BVH conversion (hip = Hips,
/// lfemur = LeftUpLeg, ltibia = LeftLeg, lfoot = LeftFoot, ltoes = LeftToeBase, lowerback =
/// LowerBack, upperback = Spine, thorax = Spine1, upperneck = Neck1, lclavicle =
/// LeftShoulder, lhumerus = LeftArm, lradius = LeftForeArm, lwrist = LeftHand, lfingers =
/// LeftHandIndex1). The geometry is the cgspeed one: same offsets, same T-pose rest.
const CMU_AMC_RAW: [(&str, &str); NUM_JOINTS] = [
    ("lfemur*0.42+rfemur*0.42+hip|root*0.16", "hip|root"),
    ("lfemur", "lfemur"),
    ("rfemur", "rfemur"),
    ("hip|root*0.7+upperback*0.3", "lowerback"),
    ("ltibia", "ltibia"),
    ("rtibia", "rtibia"),
    ("hip|root*0.4+upperback*0.6", "lowerback"),
    ("lfoot", "lfoot"),
    ("rfoot", "rfoot"),
    ("upperback", "upperback"),
    ("ltoes", "ltoes"),
    ("rtoes", "rtoes"),
    ("upperneck", "upperneck"),
    ("lclavicle*0.88+lhumerus*0.12", "lclavicle"),
    ("rclavicle*0.88+rhumerus*0.12", "rclavicle"),
    ("head", "head"),
    ("lhumerus", "lhumerus"),
    ("rhumerus", "rhumerus"),
    ("lradius", "lradius"),
    ("rradius", "rradius"),
    ("lwrist", "lwrist"),
    ("rwrist", "rwrist"),
    ("lfingers.end@lwrist", "lwrist"),
    ("rfingers.end@rwrist", "rwrist"),
];

/// cgspeed's Daz figure (centimetres, or 1/128 m in the re-scaled copies). Its root `hip`
/// sits 2.6 cm below the thigh joints (cgspeed's Hips: 10 cm above them), the spine is
/// hip -> abdomen (+20.7 cm) -> chest (+11.7) -> neck (+22.2, the base of the neck) -> head
/// (+7.1, base of the skull); the collars (lCollar) start 2.7 cm off the midline, as the
/// body model's do. The torso joints are put at the body model's fractions of the
/// hip-centre-to-neck height (pelvis 1.6 cm above the hip centre; spine1 0.17, spine2 0.30,
/// spine3 0.44), on the Daz chain. The thighs are lThigh (lButtock is a 3 cm connector
/// before it), the hand point is the middle finger's knuckle lMid1 (9 cm past the wrist,
/// a child of lHand, so rigid with it), the foot point the foot's End Site (no toe joint).
const CMU_DAZ43: [(&str, &str); NUM_JOINTS] = [
    ("lThigh*0.46+rThigh*0.46+abdomen*0.08", "hip"),
    ("lThigh", "lThigh"),
    ("rThigh", "rThigh"),
    ("hip*0.44+abdomen*0.56", "hip"),
    ("lShin", "lShin"),
    ("rShin", "rShin"),
    ("hip*0.13+abdomen*0.87", "abdomen"),
    ("lFoot", "lFoot"),
    ("rFoot", "rFoot"),
    ("abdomen*0.58+chest*0.42", "chest"),
    ("lFoot.end", "lFoot"),
    ("rFoot.end", "rFoot"),
    ("neck", "neck"),
    ("lCollar", "lCollar"),
    ("rCollar", "rCollar"),
    ("head", "head"),
    ("lShldr", "lShldr"),
    ("rShldr", "rShldr"),
    ("lForeArm", "lForeArm"),
    ("rForeArm", "rForeArm"),
    ("lHand", "lHand"),
    ("rHand", "rHand"),
    ("lMid1", "lHand"),
    ("rMid1", "rHand"),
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

/// The families in the order they are tried, with their name tables, units (metres per file
/// unit) and the joints whose presence marks them (a family is taken when its marks are there;
/// then every name of its table must be there too).
const FAMILIES: [(Family, &[(&str, &str); NUM_JOINTS], f64, &[&str]); 6] = [
    (Family::CmuMb, &CMU_MB, 0.0254 / 0.45, &["LeftHandIndex1"]),
    (Family::Cmu3dsMax, &CMU_3DSMAX, 0.0254 / 0.45, &["LFingers"]),
    (
        Family::CmuAmcRaw,
        &CMU_AMC_RAW,
        0.0254 / 0.45,
        &["lfemur", "lhumerus"],
    ),
    (Family::CmuDaz43, &CMU_DAZ43, 0.01, &["abdomen", "lShldr"]),
    (
        Family::CmuDaz43Scaled,
        &CMU_DAZ43,
        1.28,
        &["abdomen", "lShldr"],
    ),
    (Family::Accad22, &ACCAD22, 0.01, &["ToSpine"]),
];

/// Highest frame-0 rotation (degrees) of a converter's T-pose: cgspeed's have 21 (the thumbs)
/// and 10 (Daz), real first frames 50 to 90 (the arms hang down).
const TPOSE_MAX_DEG: f32 = 30.0;

/// Whether frame 0 is a converter's synthetic T-pose rather than capture: the root's rotation
/// channels exactly 0 (a capture never gives exactly 0) and no joint turned more than
/// [`TPOSE_MAX_DEG`] about any axis. cgspeed adds such a frame to every file (Motionbuilder
/// and Daz conversions); re-saved and raw conversions have none.
pub fn added_tpose(bvh: &Bvh) -> bool {
    if bvh.num_frames() < 2 || bvh.joints.is_empty() {
        return false;
    }
    let row = &bvh.motion[..bvh.num_channels];
    // The frame-0 values of joint j's rotation channels.
    let rotations = |j: &BvhJoint| -> Vec<f32> {
        j.channels
            .iter()
            .enumerate()
            .filter(|&(_, &c)| {
                matches!(
                    c,
                    Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
                )
            })
            .map(|(k, _)| row[j.first_channel + k])
            .collect()
    };
    let root = rotations(&bvh.joints[0]);
    !root.is_empty()
        && root.iter().all(|&v| v == 0.0)
        && bvh
            .joints
            .iter()
            .all(|j| rotations(j).iter().all(|v| v.abs() <= TPOSE_MAX_DEG))
}

/// Hip-to-ankle length of the rest skeleton in file units, through the joints named (the
/// first present of each `a|b`), for telling the Daz files in centimetres from the re-scaled
/// ones.
fn rest_leg_units(bvh: &Bvh, hip: &str, knee: &str, ankle: &str) -> Option<f64> {
    let mut rest = BvhPose::default();
    bvh.pose(None, &mut rest);
    let p = |n: &str| bvh.joint(n).map(|i| rest.positions[i]);
    let d = |a: [f64; 3], b: [f64; 3]| (0..3).map(|c| (a[c] - b[c]).powi(2)).sum::<f64>().sqrt();
    Some(d(p(hip)?, p(knee)?) + d(p(knee)?, p(ankle)?))
}

/// The first of the `|`-separated names that the file has.
fn resolve(bvh: &Bvh, names: &str) -> Option<usize> {
    names.split('|').find_map(|n| bvh.joint(n))
}

impl Mapping {
    /// Recognises the skeleton by its joint names (and, for the two Daz variants, by its
    /// size); the error says which names were looked for and which are missing.
    pub fn detect(bvh: &Bvh) -> Result<Mapping, String> {
        let has = |ms: &[&str]| ms.iter().all(|m| bvh.joint(m).is_some());
        let daz_scaled = rest_leg_units(bvh, "lThigh", "lShin", "lFoot").is_some_and(|l| l < 5.0);
        let found = FAMILIES.iter().find(|(f, _, _, marks)| {
            has(marks)
                && match f {
                    Family::CmuDaz43 => !daz_scaled,
                    Family::CmuDaz43Scaled => daz_scaled,
                    _ => true,
                }
        });
        let Some(&(family, names, metres, _)) = found else {
            let mut looked = Vec::new();
            for (f, table, _, marks) in FAMILIES.iter() {
                if matches!(f, Family::CmuDaz43Scaled) {
                    continue;
                }
                let missing: Vec<&str> = marks
                    .iter()
                    .copied()
                    .filter(|m| bvh.joint(m).is_none())
                    .collect();
                let table_missing = table
                    .iter()
                    .flat_map(|(p, r)| p.split('+').chain(std::iter::once(*r)))
                    .map(|t| t.split_once('*').map_or(t, |x| x.0))
                    .map(|t| t.split_once(".end").map_or(t, |x| x.0))
                    .filter(|n| resolve(bvh, n).is_none())
                    .count();
                looked.push(format!(
                    "{f:?} (marked by {}: {} missing; {table_missing} of its table's names missing)",
                    marks.join("+"),
                    missing.join(", ")
                ));
            }
            let names: Vec<&str> = bvh.joints.iter().take(8).map(|j| j.name.as_str()).collect();
            return Err(format!(
                "unknown skeleton: looked for {}; the file's joints begin {}",
                looked.join("; "),
                names.join(" ")
            ));
        };
        let find = |n: &str| {
            resolve(bvh, n).ok_or_else(|| {
                format!(
                    "{family:?} skeleton without joint {}",
                    n.replace('|', " or ")
                )
            })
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
        // CMU captured at 120 Hz; the raw AMC conversions write 0.033333 (30 fps). Their
        // jumps say 120: the root's height near the apex is a parabola of -10.2 m/s^2 at
        // 120 fps (g = 9.81), -0.64 m/s^2 at 30 fps (16_01, 16_02).
        let frame_time = match family {
            Family::CmuAmcRaw if bvh.frame_time > 1.5 / 120.0 => Some(1.0 / 120.0),
            _ => None,
        };
        Ok(Mapping {
            family,
            metres_per_unit: metres,
            skip_frames: usize::from(added_tpose(bvh)),
            frame_time,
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

    use std::path::{Path, PathBuf};

    /// BVH text for a skeleton given as (name, parent index, offset, End Site), 3 rotation
    /// channels per joint (6 for the root), and `frames` (rows of channel values).
    fn bvh_text(
        joints: &[(&str, Option<usize>, [f64; 3], Option<[f64; 3]>)],
        frame_time: f64,
        frames: &[Vec<f64>],
    ) -> String {
        fn emit(
            out: &mut String,
            joints: &[(&str, Option<usize>, [f64; 3], Option<[f64; 3]>)],
            i: usize,
            depth: usize,
        ) {
            let pad = " ".repeat(depth);
            let (name, parent, o, end) = joints[i];
            let kind = if parent.is_none() { "ROOT" } else { "JOINT" };
            out.push_str(&format!(
                "{pad}{kind} {name}\n{pad}{{\n{pad} OFFSET {} {} {}\n",
                o[0], o[1], o[2]
            ));
            if parent.is_none() {
                out.push_str(&format!(
                    "{pad} CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
                ));
            } else {
                out.push_str(&format!("{pad} CHANNELS 3 Zrotation Yrotation Xrotation\n"));
            }
            for c in (0..joints.len()).filter(|&c| joints[c].1 == Some(i)) {
                emit(out, joints, c, depth + 1);
            }
            if let Some(e) = end {
                out.push_str(&format!(
                    "{pad} End Site\n{pad} {{\n{pad}  OFFSET {} {} {}\n{pad} }}\n",
                    e[0], e[1], e[2]
                ));
            }
            out.push_str(&format!("{pad}}}\n"));
        }
        let mut out = String::from("HIERARCHY\n");
        emit(&mut out, joints, 0, 0);
        out.push_str(&format!(
            "MOTION\nFrames: {}\nFrame Time: {frame_time}\n",
            frames.len()
        ));
        for f in frames {
            let row: Vec<String> = f.iter().map(|v| v.to_string()).collect();
            out.push_str(&(row.join(" ") + "\n"));
        }
        out
    }

    type J = (&'static str, Option<usize>, [f64; 3], Option<[f64; 3]>);

    /// A skeleton from (name, parent name, offset, End Site); parents listed first.
    fn skeleton(spec: &[(&'static str, &str, [f64; 3], Option<[f64; 3]>)]) -> Vec<J> {
        spec.iter()
            .map(|&(n, p, o, e)| (n, spec.iter().position(|s| s.0 == p), o, e))
            .collect()
    }

    /// Frames: a T-pose (all rotations 0, the root at `height`) then one capture frame with
    /// every rotation channel at `deg`, or just capture frames.
    fn frames(joints: &[J], height: f64, tpose: bool, deg: f64) -> Vec<Vec<f64>> {
        let n = 3 + 3 * joints.len();
        let mut v = Vec::new();
        if tpose {
            let mut f = vec![0.0; n];
            f[1] = height;
            v.push(f);
        }
        for k in 0..3 {
            let mut f = vec![deg + k as f64; n];
            f[0] = 0.01 * k as f64;
            f[1] = height;
            f[2] = 0.0;
            v.push(f);
        }
        v
    }

    fn parse(text: &str, name: &str) -> Bvh {
        Bvh::parse(text, Path::new(name)).unwrap()
    }

    /// cgspeed's Daz figure (12_01.bvh's offsets, centimetres), times `k`.
    fn daz(k: f64) -> Vec<J> {
        let s = |v: [f64; 3]| v.map(|x| x * k);
        let mut spec: Vec<(&'static str, &str, [f64; 3], Option<[f64; 3]>)> = vec![
            ("hip", "", [0.0; 3], None),
            ("abdomen", "hip", s([0.0, 20.6881, -0.73152]), None),
            ("chest", "abdomen", s([0.0, 11.7043, -0.48768]), None),
            ("neck", "chest", s([0.0, 22.1894, -2.19456]), None),
            (
                "head",
                "neck",
                s([-0.24384, 7.07133, 1.2192]),
                Some(s([0.0, 15.0, 0.0])),
            ),
        ];
        for (side, x) in [("l", 1.0), ("r", -1.0)] {
            let n = |b: &str| -> &'static str { Box::leak(format!("{side}{b}").into_boxed_str()) };
            spec.extend([
                (
                    n("Collar"),
                    "chest",
                    s([2.68224 * x, 19.2634, -4.8768]),
                    None,
                ),
                (
                    n("Shldr"),
                    n("Collar"),
                    s([8.77824 * x, -1.95073, 1.46304]),
                    None,
                ),
                (
                    n("ForeArm"),
                    n("Shldr"),
                    s([28.1742 * x, -1.7115, 0.48768]),
                    None,
                ),
                (
                    n("Hand"),
                    n("ForeArm"),
                    s([22.5879 * x, 0.773209, 7.07136]),
                    None,
                ),
                (
                    n("Mid1"),
                    n("Hand"),
                    s([8.24714 * x, 1.18213, 3.41376]),
                    Some(s([3.0 * x, 0.0, 0.0])),
                ),
                (n("Buttock"), "hip", s([8.77824 * x, 4.35084, 1.2192]), None),
                (n("Thigh"), n("Buttock"), s([0.0, -1.70687, -2.19456]), None),
                (n("Shin"), n("Thigh"), s([0.0, -36.8199, 0.73152]), None),
                (
                    n("Foot"),
                    n("Shin"),
                    s([0.73152 * x, -45.1104, -5.12064]),
                    Some(s([-1.1221 * x, -3.69964, 12.103])),
                ),
            ]);
        }
        skeleton(&spec)
    }

    /// The CMU ASF skeleton under `names` (cgspeed 31-joint names, or raw ASF names), in
    /// CMU units (1/0.45 inch), T-pose rest; offsets of 16_11/16_01.
    fn cmu(raw: bool) -> Vec<J> {
        let n = |mb: &'static str, asf: &'static str| if raw { asf } else { mb };
        let mut spec: Vec<(&'static str, &str, [f64; 3], Option<[f64; 3]>)> = vec![
            (n("Hips", "hip"), "", [0.0; 3], None),
            (
                n("LowerBack", "lowerback"),
                n("Hips", "hip"),
                [0.0; 3],
                None,
            ),
            (
                n("Spine", "upperback"),
                n("LowerBack", "lowerback"),
                [0.028, 2.036, -0.193],
                None,
            ),
            (
                n("Spine1", "thorax"),
                n("Spine", "upperback"),
                [0.057, 2.049, -0.043],
                None,
            ),
            (
                n("Neck", "lowerneck"),
                n("Spine1", "thorax"),
                [0.0; 3],
                None,
            ),
            (
                n("Neck1", "upperneck"),
                n("Neck", "lowerneck"),
                [-0.054, 1.746, 0.172],
                None,
            ),
            (
                n("Head", "head"),
                n("Neck1", "upperneck"),
                [0.104, 1.761, -0.124],
                Some([0.0, 1.7, 0.0]),
            ),
        ];
        for (l, x) in [(true, 1.0), (false, -1.0)] {
            let s = |mb: &str, asf: &str| -> &'static str {
                let t = if raw {
                    format!("{}{asf}", if l { "l" } else { "r" })
                } else {
                    mb.replace('#', if l { "Left" } else { "Right" })
                        .replace('%', if l { "L" } else { "R" })
                };
                Box::leak(t.into_boxed_str())
            };
            spec.extend([
                (s("%HipJoint", "hipjoint"), n("Hips", "hip"), [0.0; 3], None),
                (
                    s("#UpLeg", "femur"),
                    s("%HipJoint", "hipjoint"),
                    [1.36 * x, -1.795, 0.839],
                    None,
                ),
                (
                    s("#Leg", "tibia"),
                    s("#UpLeg", "femur"),
                    [2.448 * x, -6.726, 0.0],
                    None,
                ),
                (
                    s("#Foot", "foot"),
                    s("#Leg", "tibia"),
                    [2.562 * x, -7.04, 0.0],
                    None,
                ),
                (
                    s("#ToeBase", "toes"),
                    s("#Foot", "foot"),
                    [0.158 * x, -0.433, 2.323],
                    Some([0.0, 0.0, 1.1]),
                ),
                (
                    s("#Shoulder", "clavicle"),
                    n("Spine1", "thorax"),
                    [0.0; 3],
                    None,
                ),
                (
                    s("#Arm", "humerus"),
                    s("#Shoulder", "clavicle"),
                    [3.362 * x, 1.201, -0.311],
                    None,
                ),
                (
                    s("#ForeArm", "radius"),
                    s("#Arm", "humerus"),
                    [4.983 * x, 0.0, 0.0],
                    None,
                ),
                (
                    s("#Hand", "wrist"),
                    s("#ForeArm", "radius"),
                    [3.484 * x, 0.0, 0.0],
                    None,
                ),
                (
                    s("#FingerBase", "hand"),
                    s("#Hand", "wrist"),
                    [0.0; 3],
                    None,
                ),
                (
                    s("#HandIndex1", "fingers"),
                    s("#FingerBase", "hand"),
                    [0.715 * x, 0.0, 0.0],
                    Some([0.577 * x, 0.0, 0.0]),
                ),
            ]);
        }
        skeleton(&spec)
    }

    fn leg_m(bvh: &Bvh, m: &Mapping) -> f64 {
        let mut rest = BvhPose::default();
        bvh.pose(None, &mut rest);
        let p = m.positions(bvh, &rest);
        let d = |a: usize, b: usize| {
            (0..3)
                .map(|c| (p[a][c] - p[b][c]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        d(1, 4) + d(4, 7)
    }

    #[test]
    fn daz43_in_centimetres_with_a_tpose_frame() {
        let j = daz(1.0);
        let b = parse(
            &bvh_text(&j, 1.0 / 120.0, &frames(&j, 85.0, true, 40.0)),
            "12_01.bvh",
        );
        let m = Mapping::detect(&b).unwrap();
        assert_eq!(m.family, Family::CmuDaz43);
        assert_eq!(
            (m.metres_per_unit, m.skip_frames, m.frame_time),
            (0.01, 1, None)
        );
        let leg = leg_m(&b, &m);
        assert!((0.78..0.86).contains(&leg), "{leg}");
        // No T-pose frame: nothing skipped.
        let b = parse(
            &bvh_text(&j, 1.0 / 120.0, &frames(&j, 85.0, false, 40.0)),
            "x.bvh",
        );
        assert_eq!(Mapping::detect(&b).unwrap().skip_frames, 0);
    }

    #[test]
    fn daz43_rescaled_is_told_by_its_size() {
        let j = daz(0.0078125);
        let b = parse(
            &bvh_text(&j, 1.0 / 120.0, &frames(&j, 0.65, false, 40.0)),
            "61_01.bvh",
        );
        let m = Mapping::detect(&b).unwrap();
        assert_eq!(m.family, Family::CmuDaz43Scaled);
        assert_eq!((m.metres_per_unit, m.skip_frames), (1.28, 0));
        let leg = leg_m(&b, &m);
        assert!((0.78..0.86).contains(&leg), "{leg}");
    }

    #[test]
    fn amc2bvh_raw_names_and_its_true_rate() {
        let j = cmu(true);
        let b = parse(
            &bvh_text(&j, 0.033333, &frames(&j, 17.8, false, 40.0)),
            "16_01.bvh",
        );
        let m = Mapping::detect(&b).unwrap();
        assert_eq!(m.family, Family::CmuAmcRaw);
        assert_eq!(m.skip_frames, 0);
        assert_eq!(m.frame_time, Some(1.0 / 120.0));
        assert!((0.75..0.9).contains(&leg_m(&b, &m)));
        // A header that already says 120 fps is left alone.
        let b = parse(
            &bvh_text(&j, 1.0 / 120.0, &frames(&j, 17.8, false, 40.0)),
            "x.bvh",
        );
        assert_eq!(Mapping::detect(&b).unwrap().frame_time, None);
    }

    #[test]
    fn cmu31_with_and_without_the_tpose_frame() {
        let j = cmu(false);
        let b = parse(
            &bvh_text(&j, 1.0 / 120.0, &frames(&j, 17.8, true, 40.0)),
            "02_01.bvh",
        );
        let m = Mapping::detect(&b).unwrap();
        assert_eq!(
            (m.family, m.skip_frames, m.metres_per_unit),
            (Family::CmuMb, 1, 0.0254 / 0.45)
        );
        // The re-saved copies (16_11, 16_26) start with capture, not a T-pose.
        let b = parse(
            &bvh_text(&j, 0.008333, &frames(&j, 17.8, false, 40.0)),
            "16_11.bvh",
        );
        assert_eq!(Mapping::detect(&b).unwrap().skip_frames, 0);
        // A first frame with small rotations but a turned root is capture too.
        let mut f = frames(&j, 17.8, true, 40.0);
        f[0][4] = 0.5;
        let b = parse(&bvh_text(&j, 0.008333, &f), "y.bvh");
        assert_eq!(Mapping::detect(&b).unwrap().skip_frames, 0);
    }

    #[test]
    fn cmu_3dsmax_release_with_either_leg_names() {
        let rename = |j: &mut Vec<J>, legs: bool| {
            for x in j.iter_mut() {
                let n = match x.0 {
                    "Spine" => "Chest",
                    "Spine1" => "Chest2",
                    "Neck" => "lowerneck",
                    "Neck1" => "Neck",
                    "LeftShoulder" => "LeftCollar",
                    "RightShoulder" => "RightCollar",
                    "LeftArm" => "LeftShoulder",
                    "RightArm" => "RightShoulder",
                    "LeftForeArm" => "LeftElbow",
                    "RightForeArm" => "RightElbow",
                    "LeftHand" => "LeftWrist",
                    "RightHand" => "RightWrist",
                    "LeftHandIndex1" => "LFingers",
                    "RightHandIndex1" => "RFingers",
                    "LeftUpLeg" if legs => "LeftHip",
                    "RightUpLeg" if legs => "RightHip",
                    "LeftLeg" if legs => "LeftKnee",
                    "RightLeg" if legs => "RightKnee",
                    "LeftFoot" if legs => "LeftAnkle",
                    "RightFoot" if legs => "RightAnkle",
                    "LeftToeBase" if legs => "LeftToe",
                    "RightToeBase" if legs => "RightToe",
                    n => n,
                };
                x.0 = n;
            }
        };
        for legs in [true, false] {
            let mut j = cmu(false);
            rename(&mut j, legs);
            let b = parse(
                &bvh_text(&j, 1.0 / 120.0, &frames(&j, 17.8, true, 40.0)),
                "max.bvh",
            );
            let m = Mapping::detect(&b).unwrap_or_else(|e| panic!("legs renamed {legs}: {e}"));
            assert_eq!((m.family, m.skip_frames), (Family::Cmu3dsMax, 1));
            assert!((0.75..0.9).contains(&leg_m(&b, &m)));
        }
    }

    #[test]
    fn unknown_skeleton_says_what_was_looked_for() {
        let j = skeleton(&[
            ("Pelvis", "", [0.0; 3], None),
            (
                "Thigh_L",
                "Pelvis",
                [0.1, -0.1, 0.0],
                Some([0.0, -0.4, 0.0]),
            ),
        ]);
        let b = parse(&bvh_text(&j, 0.1, &frames(&j, 1.0, false, 0.0)), "odd.bvh");
        let e = Mapping::detect(&b).unwrap_err();
        for want in [
            "unknown skeleton",
            "LeftHandIndex1",
            "LFingers",
            "lfemur",
            "abdomen",
            "ToSpine",
            "Pelvis Thigh_L",
        ] {
            assert!(e.contains(want), "{want} not in: {e}");
        }
    }

    /// The shared clips (beside the repository, as in CI), when present: every file's
    /// skeleton is recognised, with units giving a person's size and the T-pose frame found
    /// where cgspeed added one. (Retargeting and checking all of them: tests/body_mocap.rs.)
    #[test]
    fn every_shared_clip_is_recognised_with_plausible_units() {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/cmu-mocap");
        let Ok(manifest) = std::fs::read_to_string(dir.join("MANIFEST.tsv")) else {
            println!("SKIPPED: no clips at {}", dir.display());
            return;
        };
        let mut n = 0;
        for line in manifest.lines().skip(1) {
            let cols: Vec<&str> = line.split('\t').collect();
            let (Some(file), Some(cat)) = (cols.first(), cols.get(4)) else {
                continue;
            };
            let variant = cat.split(";variant=").nth(1).unwrap_or("CMU31");
            let b = Bvh::load(dir.join(file)).unwrap();
            let m = Mapping::detect(&b).unwrap_or_else(|e| panic!("{file}: {e}"));
            let (family, skip, dt) = match variant {
                // cgspeed's own files have the T-pose frame; some hosting repositories' copies
                // lack it (104_43 starts with capture): the data decide, see added_tpose.
                "CMU31" => (Family::CmuMb, m.skip_frames, None),
                "CMU31-resaved" => (Family::CmuMb, 0, None),
                "CMU-daz43" => (Family::CmuDaz43, 1, None),
                "CMU-daz43-scaled" => (Family::CmuDaz43Scaled, 0, None),
                "CMU-amc2bvh-raw" => (Family::CmuAmcRaw, 0, Some(1.0 / 120.0)),
                "ACCAD22" => (Family::Accad22, 0, None),
                v => panic!("{file}: variant {v} not known to this test"),
            };
            assert_eq!(
                (m.family, m.skip_frames, m.frame_time),
                (family, skip, dt),
                "{file}"
            );
            // Size: the rest legs (hip-knee-ankle) 0.7-0.95 m, about 0.48 of a stature of
            // 1.45-1.95 m; the rest pose's extent from its lowest to its highest point
            // (joints and End Sites; CMU's head End Site is well below the top of the head,
            // Daz has none above the eyes) at least 1.2 m.
            let leg = leg_m(&b, &m);
            assert!((0.7..0.95).contains(&leg), "{file}: legs {leg:.3} m");
            let mut rest = BvhPose::default();
            b.pose(None, &mut rest);
            let ys: Vec<f64> = (0..b.joints.len())
                .flat_map(|i| [rest.positions[i][1], b.end_site(i, &rest)[1]])
                .collect();
            let top = ys.iter().copied().fold(f64::MIN, f64::max);
            let low = ys.iter().copied().fold(f64::MAX, f64::min);
            let extent = (top - low) * m.metres_per_unit;
            assert!((1.2..1.95).contains(&extent), "{file}: {extent:.2} m tall");
            n += 1;
        }
        assert!(n >= 200, "{n} clips");
    }

    #[test]
    fn tables_have_weights_that_sum_to_one() {
        for table in [&CMU_MB, &CMU_3DSMAX, &CMU_AMC_RAW, &CMU_DAZ43, &ACCAD22] {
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
