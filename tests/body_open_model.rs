//! The shipped open body model: loads, has SMPL's frame and a sensible shape space.

use livehps::body::rotation::{IDENTITY, Mat3, axis_angle_to_matrix};
use livehps::body::{BodyModel, SMPL_JOINT_NAMES};

fn open_model() -> BodyModel {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/models/body/open-body.npz");
    BodyModel::load(path).unwrap()
}

fn joint(name: &str) -> usize {
    SMPL_JOINT_NAMES.iter().position(|n| *n == name).unwrap()
}

fn height(m: &BodyModel, b0: f32) -> f32 {
    let mut out = m.new_output(true);
    let mut betas = [0.0; 10];
    betas[0] = b0;
    m.forward(&[IDENTITY; 24], &betas, [0.0; 3], &mut out);
    let (lo, hi) = out
        .vertices
        .iter()
        .fold((f32::MAX, f32::MIN), |(lo, hi), v| {
            (lo.min(v[1]), hi.max(v[1]))
        });
    hi - lo
}

#[test]
fn open_model_loads_with_its_sizes() {
    let m = open_model();
    assert_eq!(m.num_vertices(), 13718);
    assert_eq!(m.faces().len(), 27420);
    assert!(!m.has_posedirs());
}

#[test]
fn heights_along_beta0_span_about_1_5_to_2_0_m() {
    let m = open_model();
    let h: Vec<f32> = [-2.0, -1.0, 0.0, 1.0, 2.0]
        .iter()
        .map(|&b| height(&m, b))
        .collect();
    println!("heights at beta0 = -2..2: {h:.3?}");
    assert!(h.windows(2).all(|w| w[1] > w[0] + 0.05), "{h:?}");
    assert!(
        (1.45..1.55).contains(&h[0]) && (1.95..2.05).contains(&h[4]),
        "{h:?}"
    );
}

#[test]
fn rest_pose_is_smpl_frame_t_pose() {
    let m = open_model();
    let j = m.rest_joints(&[0.0; 10]);
    // Pelvis at the origin, head up (+Y), the body's left at +X, toes forward (+Z).
    assert!(j[0].iter().all(|c| c.abs() < 1e-4), "{:?}", j[0]);
    assert!(j[joint("head")][1] > 0.5);
    assert!(j[joint("left_hip")][0] > 0.05 && j[joint("right_hip")][0] < -0.05);
    assert!(j[joint("left_foot")][2] > j[joint("left_ankle")][2] + 0.08);
    // Arms straight out sideways (T-pose): shoulder, elbow, wrist, hand at one height.
    for side in ["left", "right"] {
        let ys: Vec<f32> = ["shoulder", "elbow", "wrist", "hand"]
            .iter()
            .map(|p| j[joint(&format!("{side}_{p}"))][1])
            .collect();
        assert!(
            ys.iter().all(|y| (y - ys[0]).abs() < 0.01),
            "{side}: {ys:?}"
        );
    }
    assert!(j[joint("left_wrist")][0] > 0.6 && j[joint("right_wrist")][0] < -0.6);
}

#[test]
fn posing_moves_skin_with_the_bones() {
    // Elbow bent 90 degrees: the hand vertices follow the hand joint.
    let m = open_model();
    let mut pose: [Mat3; 24] = [IDENTITY; 24];
    pose[joint("left_elbow")] = axis_angle_to_matrix([0.0, std::f32::consts::FRAC_PI_2, 0.0]);
    let mut rest = m.new_output(true);
    let mut out = m.new_output(true);
    m.forward(&[IDENTITY; 24], &[0.0; 10], [0.0; 3], &mut rest);
    m.forward(&pose, &[0.0; 10], [0.0; 3], &mut out);
    let hand = joint("left_hand");
    // Vertices near the rest hand joint must now sit near the posed hand joint.
    let near: Vec<usize> = (0..m.num_vertices())
        .filter(|&v| {
            (0..3)
                .map(|c| (rest.vertices[v][c] - rest.joints[hand][c]).powi(2))
                .sum::<f32>()
                < 0.03f32.powi(2)
        })
        .collect();
    assert!(near.len() > 10);
    for v in near {
        let d: f32 = (0..3)
            .map(|c| (out.vertices[v][c] - out.joints[hand][c]).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!(d < 0.05, "vertex {v} is {d} m from the posed hand joint");
    }
    // Rotating about +Y by +90 degrees takes +X (out along the arm) to -Z: behind the body.
    assert!(out.joints[hand][2] < -0.2, "{:?}", out.joints[hand]);
}
