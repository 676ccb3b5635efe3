//! Mocap retargeting on real clips from shared/data/cmu-mocap (beside the repository, as in
//! CI): bone directions, feet, flips, rates, the contact sheet, and errors for bad input.
//! The whole folder's table: `livehps mocap ../shared/data/cmu-mocap --report`, or
//! `cargo test --test body_mocap -- --ignored --nocapture` (slow in a debug build).

use livehps::body::BodyModel;
use livehps::mocap::check::check;
use livehps::mocap::{retarget_file, retarget_file_counted};
use std::path::PathBuf;
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn clips_dir() -> Option<PathBuf> {
    let d = root().join("../shared/data/cmu-mocap");
    if d.is_dir() {
        Some(d)
    } else {
        println!(
            "SKIPPED: no clips at {} (shared/ is not beside the repository)",
            d.display()
        );
        None
    }
}

fn model() -> BodyModel {
    BodyModel::load(root().join("models/body/open-body.npz")).unwrap()
}

/// A walk (CMU, 120 Hz, frame 0 a T-pose), a run, ACCAD clips (30 Hz, other skeleton), and
/// one clip of each CMU variant of MANIFEST.tsv: Daz (centimetres, T-pose frame), Daz
/// re-scaled (1/128 m), re-saved 31-joint. (The raw AMC conversion's two clips are jumps,
/// with the knees tucked above the upright test's bounds: see `rates_and_frame_counts`.)
const SAMPLE: [&str; 7] = [
    "02_01.bvh",
    "09_01.bvh",
    "Female1_A03_Swing.bvh",
    "Female1_B09_WalkTurnLeft90.bvh",
    "12_01.bvh",
    "61_01.bvh",
    "16_11.bvh",
];

#[test]
fn sample_clips_pass_the_checks() {
    let Some(dir) = clips_dir() else { return };
    let m = model();
    for name in SAMPLE {
        let motion = retarget_file(&dir.join(name), &m, 20.0).unwrap();
        let c = check(&m, &motion);
        println!("{name}: {c:?}");
        assert!(
            c.bone_err_mean_deg < 5.0,
            "{name}: bone error {}",
            c.bone_err_mean_deg
        );
        assert!(motion.feet_support, "{name}");
        assert!(
            c.feet_lowest_m.abs() < 0.03,
            "{name}: feet lowest {}",
            c.feet_lowest_m
        );
        assert_eq!(c.flips, 0, "{name}");
        assert!(
            c.twist_problem().is_none(),
            "{name}: {:?}",
            c.twist_problem()
        );
        // Z-up world: the head above the pelvis above the ankles, in every frame.
        let mut out = m.new_output(false);
        for f in &motion.frames {
            m.forward(&f.pose, &motion.betas, f.trans, &mut out);
            let z = |j: usize| out.joints[j][2];
            assert!(
                z(15) > z(0) + 0.3 && z(0) > z(7).min(z(8)) + 0.5,
                "{name}: not upright: head {} pelvis {} ankles {} {}",
                z(15),
                z(0),
                z(7),
                z(8)
            );
        }
    }
}

#[test]
fn rates_and_frame_counts() {
    let Some(dir) = clips_dir() else { return };
    let m = model();
    // 02_01: 344 frames at 120 Hz, frame 0 dropped: 343 frames, 2.85 s: 58 frames at 20 Hz.
    let a = retarget_file(&dir.join("02_01.bvh"), &m, 20.0).unwrap();
    let b = retarget_file(&dir.join("02_01.bvh"), &m, 10.0).unwrap();
    assert_eq!((a.frames.len(), b.frames.len()), (58, 29));
    assert_eq!(a.fps, 20.0);
    // 10 Hz frames are every other 20 Hz frame.
    for (k, f) in b.frames.iter().enumerate() {
        let g = &a.frames[2 * k];
        for j in 0..24 {
            for r in 0..3 {
                for c in 0..3 {
                    assert!((f.pose[j][r][c] - g.pose[j][r][c]).abs() < 1e-5);
                }
            }
        }
    }
    // 16_01 (raw AMC conversion): 322 frames, header 30 fps, truly 120 (its jump's apex
    // falls at g only then), no T-pose frame: 321 / 120 s = 2.675 s: 54 frames at 20 Hz.
    let r = retarget_file(&dir.join("16_01.bvh"), &m, 20.0).unwrap();
    assert_eq!(r.frames.len(), 54);
    // 61_01 (Daz re-scaled): 2242 frames at 120 Hz, no T-pose frame.
    let d = retarget_file(&dir.join("61_01.bvh"), &m, 20.0).unwrap();
    assert_eq!(
        d.frames.len(),
        (2241.0 * 0.008333 * 20.0 + 1e-3) as usize + 1
    );
    // ACCAD at 30 Hz resampled to 20 Hz interpolates between source frames.
    let c = retarget_file(&dir.join("Female1_A01_Stand.bvh"), &m, 20.0).unwrap();
    assert_eq!(
        c.frames.len(),
        ((91 - 1) as f64 / 30.0 * 20.0).floor() as usize + 1
    );
}

#[test]
fn contact_sheet_is_a_png_of_the_body() {
    let Some(dir) = clips_dir() else { return };
    let out = std::env::temp_dir().join(format!("livehps-sheet-{}.png", std::process::id()));
    let status = Command::new(env!("CARGO_BIN_EXE_livehps"))
        .args(["mocap", "--columns", "6", "--body-model"])
        .arg(root().join("models/body/open-body.npz"))
        .arg(dir.join("02_01.bvh"))
        .arg("--png")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&out).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (6 * 200, 600));
    // Red skeleton pixels in every cell of both rows.
    for row in 0..2 {
        for col in 0..6 {
            let red = (row * 300..(row + 1) * 300)
                .flat_map(|y| (col * 200..(col + 1) * 200).map(move |x| (x, y)))
                .filter(|&(x, y)| {
                    let i = (y * 1200 + x) * 3;
                    buf[i] > 200 && buf[i + 1] < 60 && buf[i + 2] < 60
                })
                .count();
            assert!(red > 200, "cell ({row}, {col}) has {red} skeleton pixels");
        }
    }
    let _ = std::fs::remove_file(&out);
}

#[test]
fn bad_bvh_is_a_clear_error() {
    let dir = std::env::temp_dir().join(format!("livehps-badbvh-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("broken.bvh");
    std::fs::write(
        &bad,
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 zero\n}\nMOTION\nFrames: 0\nFrame Time: 0.1\n",
    )
    .unwrap();
    let e = retarget_file(&bad, &model(), 20.0).unwrap_err();
    assert!(
        e.contains("broken.bvh:4") && e.contains("`zero` is not a number"),
        "{e}"
    );
    // A well-formed file with an unknown skeleton.
    let odd = dir.join("odd.bvh");
    std::fs::write(
        &odd,
        "HIERARCHY\nROOT Pelvis\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n",
    )
    .unwrap();
    let e = retarget_file(&odd, &model(), 20.0).unwrap_err();
    assert!(
        e.contains("odd.bvh") && e.contains("unknown skeleton"),
        "{e}"
    );
    // Through the command line: one line naming the file, non-zero exit.
    let out = Command::new(env!("CARGO_BIN_EXE_livehps"))
        .args(["mocap", "--report", "--body-model"])
        .arg(root().join("models/body/open-body.npz"))
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.bvh:4"), "{err}");
    let out = Command::new(env!("CARGO_BIN_EXE_livehps"))
        .args(["mocap", "--body-model", "/nonexistent/model.npz"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/model.npz"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Clips whose capture spins a joint around (14-16 near-180 degree steps of the BVH's own
/// ankle or elbow): they retarget, but the twist check fails them, as it should; `simulate
/// --dataset` skips them.
const TWISTED_CAPTURES: [&str; 4] = ["01_12", "05_05", "05_06", "Female1_C18_RunChangeDirection"];

/// Every clip in the folder retargets and passes the checks of `livehps mocap --report`
/// (bone directions, feet, flips, twist), but for [`TWISTED_CAPTURES`], which fail the twist
/// check only. The full folder takes many minutes in a debug build, so the test retargets
/// every 6th clip by name, one clip of each rare skeleton variant (Daz, raw AMC, re-saved)
/// and the known twisted captures (at 20 Hz, as the report); `livehps mocap DIR --report`
/// and `simulate --dataset` check all of them.
#[test]
fn every_clip_retargets_and_passes_the_checks() {
    let Some(dir) = clips_dir() else { return };
    let m = model();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bvh"))
        .collect();
    files.sort();
    assert!(files.len() >= 200, "{} clips", files.len());
    let mut bad = Vec::new();
    let sample = files.iter().enumerate().filter(|(i, f)| {
        let name = f.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        i % 6 == 0
            || TWISTED_CAPTURES.contains(&name)
            || ["12_01", "61_01", "16_01", "16_11"].contains(&name)
    });
    for (_, f) in sample {
        let name = f.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        match retarget_file(f, &m, 20.0) {
            Err(e) => bad.push(format!("{name}: {e}")),
            Ok(motion) => {
                let c = check(&m, &motion);
                let why = livehps::mocap::check::problem(&motion, &c);
                let known = TWISTED_CAPTURES.contains(&name);
                match (why, known) {
                    (None, false) => {}
                    (Some(w), true) if w.contains("twists") => {}
                    (w, _) => bad.push(format!("{name}: {w:?} (known twisted capture: {known})")),
                }
            }
        }
    }
    assert!(bad.is_empty(), "clips failing: {bad:#?}");
}

/// The rest-pose fixture (shared/data/bvh-fixtures/Male1_B3_Walk.bvh): its bone directions
/// match, but its local rotations are twisted, and the twist check must say so.
#[test]
fn twisted_rest_pose_fixture_is_flagged() {
    let f = root().join("../shared/data/bvh-fixtures/Male1_B3_Walk.bvh");
    if !f.is_file() {
        println!("SKIPPED: no {}", f.display());
        return;
    }
    let m = model();
    let motion = retarget_file(&f, &m, 20.0).unwrap();
    let c = check(&m, &motion);
    println!("{c:?}");
    assert!(c.bone_err_mean_deg < 5.0, "{}", c.bone_err_mean_deg);
    let why = livehps::mocap::check::problem(&motion, &c);
    assert!(
        why.as_deref().is_some_and(|w| w.contains("twists")),
        "{why:?}"
    );
}

/// Every clip in the folder, with the table. Slow in a debug build (minutes).
#[test]
#[ignore]
fn all_clips_table() {
    let Some(dir) = clips_dir() else { return };
    let m = model();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bvh"))
        .collect();
    files.sort();
    println!("{}", livehps::cli::mocap::REPORT_HEADER);
    let mut bad = Vec::new();
    for f in &files {
        let (motion, fixed) = retarget_file_counted(f, &m, 20.0).unwrap();
        let c = check(&m, &motion);
        let name = f.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        println!(
            "{}",
            livehps::cli::mocap::report_row(name, &motion, &c, fixed)
        );
        if livehps::cli::mocap::clip_fails(&motion, &c) {
            bad.push(name.to_string());
        }
    }
    assert!(bad.is_empty(), "clips failing a check: {bad:?}");
}
