//! `livehps mocap`: retarget BVH clips onto the body model; contact sheets, pose sequences,
//! and the per-clip check table.

use super::CliError;
use crate::body::npz::NpzWriter;
use crate::body::rotation::{matrix_to_axis_angle, matrix_to_sixd};
use crate::body::{BodyModel, NUM_JOINTS};
use crate::mocap::check::{ClipCheck, FLIP_DEG, MAX_TWIST_DEG, check};
use crate::mocap::render::contact_sheet;
use crate::mocap::{Motion, retarget_file, retarget_file_counted};
use std::path::{Path, PathBuf};

/// Limits of `--report` (kept in [`crate::mocap::check`], where `simulate --dataset` uses
/// them too).
pub use crate::mocap::check::{MAX_BONE_ERR_DEG, MAX_FEET_LOWEST_M};

/// Whether a clip fails `--report`'s checks ([`crate::mocap::check::problem`]). The tests
/// hold the whole clip set to the same rule.
pub fn clip_fails(m: &Motion, c: &ClipCheck) -> bool {
    crate::mocap::check::problem(m, c).is_some()
}

#[derive(clap::Args, Debug)]
pub struct MocapArgs {
    /// BVH clips (CMU cgspeed or 3dsMax release, ACCAD), or folders of them.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Write a contact sheet (front and side views of several frames) of the one clip given.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Frames on the contact sheet.
    #[arg(long, default_value_t = 8)]
    pub columns: usize,
    /// Write each clip's SMPL pose sequence per rate to DIR/<clip>_<fps>hz.npz: pose_aa
    /// (T,24,3) and pose_6d (T,24,6) local rotations, trans (T,3), betas (10), joints and
    /// bvh_joints (T,24,3), fps; world frame Z-up, metres, ground at z = 0.
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// Rates to resample to, in Hz.
    #[arg(long, value_delimiter = ',', default_value = "10,20")]
    pub fps: Vec<f64>,
    /// Print the per-clip checks at 20 Hz (bone directions against the BVH, feet, flips);
    /// fails if a clip's mean bone error is over 5 degrees, its feet's lowest point is more
    /// than 3 cm off the ground (for clips that stand on their feet), a joint turns over
    /// 90 degrees between two frames where the BVH does not, or a joint's mean twist about
    /// its own bone is over 90 degrees (a twisted body). The default when neither --png nor
    /// --out-dir is given.
    #[arg(long)]
    pub report: bool,
    /// The body model (SMPL-layout npz).
    #[arg(long, default_value = "models/body/open-body.npz")]
    pub body_model: PathBuf,
}

fn clips(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, CliError> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let rd = std::fs::read_dir(p)
                .map_err(|e| CliError(format!("{}: cannot list: {e}", p.display())))?;
            let mut v: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")))
                .collect();
            if v.is_empty() {
                return Err(CliError(format!(
                    "{}: no .bvh files in this folder",
                    p.display()
                )));
            }
            v.sort();
            out.extend(v);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

fn write_sequence(path: &Path, model: &BodyModel, m: &Motion) -> Result<(), CliError> {
    let t = m.frames.len();
    let mut aa = Vec::with_capacity(t * NUM_JOINTS * 3);
    let mut sixd = Vec::with_capacity(t * NUM_JOINTS * 6);
    let mut trans = Vec::with_capacity(t * 3);
    let mut joints: Vec<f32> = Vec::with_capacity(t * NUM_JOINTS * 3);
    let mut out = model.new_output(false);
    for f in &m.frames {
        for r in &f.pose {
            aa.extend(matrix_to_axis_angle(r));
            sixd.extend(matrix_to_sixd(r));
        }
        trans.extend(f.trans);
        model.forward(&f.pose, &m.betas, f.trans, &mut out);
        joints.extend(out.joints.iter().flatten());
    }
    let bvh: Vec<f32> = m.reference.iter().flatten().flatten().copied().collect();
    let io = |e: std::io::Error| CliError(format!("{}: cannot write: {e}", path.display()));
    let mut w = NpzWriter::create(path).map_err(io)?;
    w.add("pose_aa", &[t, NUM_JOINTS, 3], &aa).map_err(io)?;
    w.add("pose_6d", &[t, NUM_JOINTS, 6], &sixd).map_err(io)?;
    w.add("trans", &[t, 3], &trans).map_err(io)?;
    w.add("betas", &[10], &m.betas).map_err(io)?;
    w.add("joints", &[t, NUM_JOINTS, 3], &joints).map_err(io)?;
    w.add("bvh_joints", &[t, NUM_JOINTS, 3], &bvh).map_err(io)?;
    w.add("fps", &[1], &[m.fps]).map_err(io)?;
    w.finish().map_err(io)?;
    Ok(())
}

/// One row of the check table.
pub fn report_row(name: &str, m: &Motion, c: &ClipCheck, fixed: usize) -> String {
    format!(
        "{name:<34} {:>6} {:>6.2} {:>8.2} {:>8.2} {:>9.1} {:>9.1} {:>5} {:>9.1} {:>5} {:>5} {:>8.1} {:>15} {:>6} {:>6.1} {:>15} {:>5.0} {:>5.0} {:>5.0} {:>5.0}",
        c.frames,
        m.betas[0],
        c.bone_err_mean_deg,
        c.bone_err_p95_deg,
        c.feet_lowest_m * 100.0,
        c.feet_median_m * 100.0,
        if m.feet_support { "yes" } else { "no" },
        c.body_lowest_m * 100.0,
        c.flips,
        c.fast,
        c.max_step_deg,
        crate::body::SMPL_JOINT_NAMES[c.max_step_joint],
        fixed,
        c.twist_max_deg,
        crate::body::SMPL_JOINT_NAMES[c.twist_max_joint],
        c.local_angle_mean_deg[12],
        c.local_angle_mean_deg[15],
        c.local_angle_mean_deg[18],
        c.local_angle_mean_deg[19],
    )
}

/// Columns: 20 Hz frames; fitted beta0; mean and 95th percentile bone-direction error
/// against the BVH (deg); lowest and median-per-frame lowest foot vertex (cm above ground);
/// whether the clip stands on its feet (else the body, not the feet, is grounded); lowest
/// body vertex (cm);
/// joint turns over 90 deg between frames that the BVH does not make (flips) and that it does
/// make (fast); the largest turn (deg) and its joint; BVH joint-frames repaired as capture
/// glitches; the largest per-joint mean twist about the joint's own bone (deg) and its joint;
/// the mean local rotation angle (deg) of the neck, head, left and right elbow.
pub const REPORT_HEADER: &str = "clip                               frames  beta0 bone_err bone_p95  feet_low  feet_med  feet  body_low flips  fast max_step        at_joint  fixed  twist     twist_joint  neck  head  l_elb r_elb";

pub fn run(args: MocapArgs) -> Result<(), CliError> {
    let model = BodyModel::load(&args.body_model)?;
    let files = clips(&args.inputs)?;
    if args.png.is_some() && files.len() != 1 {
        return Err(CliError(format!(
            "--png draws one clip, {} were given",
            files.len()
        )));
    }
    if let Some(f) = args.fps.iter().find(|f| !(**f > 0.0 && f.is_finite())) {
        return Err(CliError(format!("--fps {f}: rates must be positive")));
    }
    if let Some(d) = &args.out_dir {
        std::fs::create_dir_all(d)
            .map_err(|e| CliError(format!("{}: cannot create: {e}", d.display())))?;
    }
    // Nothing else asked for: the checks.
    let report = args.report || (args.png.is_none() && args.out_dir.is_none());
    if report {
        println!("{REPORT_HEADER}");
    }
    let mut failed = Vec::new();
    for file in &files {
        let stem = file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        if let Some(d) = &args.out_dir {
            for &fps in &args.fps {
                let m = retarget_file(file, &model, fps).map_err(CliError)?;
                write_sequence(&d.join(format!("{stem}_{fps}hz.npz")), &model, &m)?;
            }
        }
        if report || args.png.is_some() {
            let (m, fixed) = retarget_file_counted(file, &model, 20.0).map_err(CliError)?;
            if let Some(png) = &args.png {
                contact_sheet(&model, &m, args.columns, png).map_err(CliError)?;
            }
            if report {
                let c = check(&model, &m);
                println!("{}", report_row(&stem, &m, &c, fixed));
                if let Some(why) = crate::mocap::check::problem(&m, &c) {
                    eprintln!("{}: {why}", file.display());
                    failed.push(stem.clone());
                }
            }
        }
    }
    if !failed.is_empty() {
        return Err(CliError(format!(
            "{} of {} clips fail a check (bone error > {MAX_BONE_ERR_DEG} deg, feet > {} cm off the ground, \
             a joint turning > {FLIP_DEG} deg between frames, or a mean twist > {MAX_TWIST_DEG} deg): {}",
            failed.len(),
            files.len(),
            MAX_FEET_LOWEST_M * 100.0,
            failed.join(", ")
        )));
    }
    Ok(())
}
