//! The body model's loader and forward pass on a tiny hand-built model whose results can be
//! worked out by hand: 24 vertices, vertex i at joint i and skinned to it, the identity
//! joint regressor.

use livehps::body::npz::NpzWriter;
use livehps::body::rotation::{IDENTITY, Mat3, axis_angle_to_matrix};
use livehps::body::{BodyModel, SMPL_PARENTS};
use std::f32::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};

/// Rest joints of the toy skeleton (Y-up, metres, facing +Z).
fn toy_joints() -> [[f32; 3]; 24] {
    let mut j = [[0.0f32; 3]; 24];
    let set = |j: &mut [[f32; 3]; 24], i: usize, v: [f32; 3]| j[i] = v;
    set(&mut j, 0, [0.0, 0.0, 0.0]);
    set(&mut j, 1, [0.1, -0.1, 0.0]);
    set(&mut j, 2, [-0.1, -0.1, 0.0]);
    set(&mut j, 3, [0.0, 0.1, 0.0]);
    set(&mut j, 4, [0.1, -0.5, 0.0]);
    set(&mut j, 5, [-0.1, -0.5, 0.0]);
    set(&mut j, 6, [0.0, 0.2, 0.0]);
    set(&mut j, 7, [0.1, -0.9, 0.0]);
    set(&mut j, 8, [-0.1, -0.9, 0.0]);
    set(&mut j, 9, [0.0, 0.3, 0.0]);
    set(&mut j, 10, [0.1, -0.95, 0.1]);
    set(&mut j, 11, [-0.1, -0.95, 0.1]);
    set(&mut j, 12, [0.0, 0.5, 0.0]);
    set(&mut j, 13, [0.1, 0.45, 0.0]);
    set(&mut j, 14, [-0.1, 0.45, 0.0]);
    set(&mut j, 15, [0.0, 0.6, 0.0]);
    set(&mut j, 16, [0.2, 0.45, 0.0]);
    set(&mut j, 17, [-0.2, 0.45, 0.0]);
    set(&mut j, 18, [0.45, 0.45, 0.0]);
    set(&mut j, 19, [-0.45, 0.45, 0.0]);
    set(&mut j, 20, [0.7, 0.45, 0.0]);
    set(&mut j, 21, [-0.7, 0.45, 0.0]);
    set(&mut j, 22, [0.8, 0.45, 0.0]);
    set(&mut j, 23, [-0.8, 0.45, 0.0]);
    j
}

/// What to put in the toy file; tests break one field at a time.
struct Toy {
    v_template: Vec<f64>,
    shapedirs: (Vec<usize>, Vec<f32>),
    posedirs: Vec<f32>,
    j_regressor: (Vec<usize>, Vec<f32>),
    weights: Vec<f32>,
    kintree: Vec<i64>,
    faces: Vec<u32>,
    skip: Option<&'static str>,
}

/// Vertex 24 sits between hip and knee, half skinned to each; vertex 25 moves with a pose
/// corrective of the left hip.
const NV: usize = 26;

fn toy() -> Toy {
    let j = toy_joints();
    let mut v: Vec<[f32; 3]> = j.to_vec();
    v.push([0.1, -0.3, 0.0]);
    v.push([0.1, -0.2, 0.05]);
    // Beta 0 stretches every vertex by 10% in y; beta 1 moves everything +1 cm in x.
    let mut sd = vec![0.0f32; NV * 3 * 10];
    for (i, p) in v.iter().enumerate() {
        sd[(i * 3 + 1) * 10] = 0.1 * p[1];
        sd[i * 3 * 10 + 1] = 0.01;
    }
    let mut pd = vec![0.0f32; NV * 3 * 207];
    // Feature 0 is R_1[0][0] - 1 (left hip), moving vertex 25 along x.
    pd[25 * 3 * 207] = 0.5;
    let mut jr = vec![0.0f32; 24 * NV];
    for i in 0..24 {
        jr[i * NV + i] = 1.0;
    }
    let mut w = vec![0.0f32; NV * 24];
    for i in 0..24 {
        w[i * 24 + i] = 1.0;
    }
    w[24 * 24 + 1] = 0.5;
    w[24 * 24 + 4] = 0.5;
    w[25 * 24 + 1] = 1.0;
    let mut kt = vec![0i64; 48];
    for i in 0..24 {
        kt[i] = SMPL_PARENTS[i] as i64;
        kt[24 + i] = i as i64;
    }
    Toy {
        v_template: v.iter().flat_map(|p| p.map(f64::from)).collect(),
        shapedirs: (vec![NV, 3, 10], sd),
        posedirs: pd,
        j_regressor: (vec![24, NV], jr),
        weights: w,
        kintree: kt,
        faces: vec![0, 1, 4, 1, 4, 24],
        skip: None,
    }
}

fn write(t: &Toy, name: &str) -> PathBuf {
    // One file per call: tests run in parallel threads, and one must never read another's
    // half-written file.
    static SEQ: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("livehps-body-test-{}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    let mut w = NpzWriter::create(&path).unwrap();
    let keep = |k: &str| t.skip != Some(k);
    // float64 on purpose for v_template: the loader must take both.
    if keep("v_template") {
        w.add("v_template", &[t.v_template.len() / 3, 3], &t.v_template)
            .unwrap();
    }
    if keep("shapedirs") {
        w.add("shapedirs", &t.shapedirs.0, &t.shapedirs.1).unwrap();
    }
    if keep("posedirs") {
        w.add("posedirs", &[NV, 3, 207], &t.posedirs).unwrap();
    }
    if keep("J_regressor") {
        w.add("J_regressor", &t.j_regressor.0, &t.j_regressor.1)
            .unwrap();
    }
    if keep("weights") {
        w.add("weights", &[NV, 24], &t.weights).unwrap();
    }
    if keep("kintree_table") {
        w.add("kintree_table", &[2, 24], &t.kintree).unwrap();
    }
    if keep("f") {
        w.add("f", &[t.faces.len() / 3, 3], &t.faces).unwrap();
    }
    w.add("extra_junk", &[1], &[7u8]).unwrap();
    w.finish().unwrap();
    path
}

fn load_toy() -> BodyModel {
    BodyModel::load(write(&toy(), "toy.npz")).unwrap()
}

fn assert_close(a: [f32; 3], b: [f32; 3], what: &str) {
    for c in 0..3 {
        assert!((a[c] - b[c]).abs() < 1e-6, "{what}: got {a:?}, want {b:?}");
    }
}

fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[test]
fn identity_pose_gives_rest_joints_plus_trans() {
    let m = load_toy();
    assert_eq!(m.num_vertices(), NV);
    assert_eq!(m.faces(), &[[0, 1, 4], [1, 4, 24]]);
    assert!(m.has_posedirs());
    let mut out = m.new_output(true);
    let t = [1.0, 2.0, 3.0];
    m.forward(&[IDENTITY; 24], &[0.0; 10], t, &mut out);
    let j = toy_joints();
    for i in 0..24 {
        assert_close(out.joints[i], add(j[i], t), "joint");
        assert_close(out.vertices[i], add(j[i], t), "vertex");
    }
    assert_close(out.vertices[24], [1.1, 1.7, 3.0], "blended vertex");
}

#[test]
fn hip_rotation_by_hand() {
    let m = load_toy();
    let mut out = m.new_output(true);
    let mut pose: [Mat3; 24] = [IDENTITY; 24];
    // Left hip 90 degrees about +Z: the leg below swings from -Y to +X.
    pose[1] = axis_angle_to_matrix([0.0, 0.0, FRAC_PI_2]);
    m.forward(&pose, &[0.0; 10], [0.0; 3], &mut out);
    assert_close(out.joints[1], [0.1, -0.1, 0.0], "hip stays");
    assert_close(out.joints[4], [0.5, -0.1, 0.0], "knee");
    assert_close(out.joints[7], [0.9, -0.1, 0.0], "ankle");
    // Toe (0, -0.05, 0.1) below the ankle: rotated to (0.05, 0, 0.1).
    assert_close(out.joints[10], [0.95, -0.1, 0.1], "toe");
    assert_close(out.joints[5], [-0.1, -0.5, 0.0], "other leg untouched");
    // Vertex 24: half hip transform, half knee transform; both rotate about the hip here, so
    // (0, -0.2) from the hip goes to (0.2, 0).
    assert_close(out.vertices[24], [0.3, -0.1, 0.0], "blended vertex");
    // Vertex 25: pose corrective 0.5 * (R[0][0] - 1) = -0.5 in x before skinning: rest
    // (-0.4, -0.2, 0.05), i.e. (-0.5, -0.1, 0.05) from the hip, rotated: (0.1, -0.5, 0.05).
    assert_close(out.vertices[25], [0.2, -0.6, 0.05], "pose corrective");
    assert_close(out.rotations[7][1], pose[1][1], "global rotation inherited");
}

#[test]
fn root_orientation_and_trans_by_hand() {
    let m = load_toy();
    let mut out = m.new_output(false);
    assert!(out.vertices.is_empty());
    let mut pose: [Mat3; 24] = [IDENTITY; 24];
    // Half turn about Y: x -> -x, z -> -z, about the root joint (at the origin).
    pose[0] = axis_angle_to_matrix([0.0, std::f32::consts::PI, 0.0]);
    m.forward(&pose, &[0.0; 10], [0.0, 1.0, 0.0], &mut out);
    let j = toy_joints();
    for i in 0..24 {
        assert_close(out.joints[i], [-j[i][0], j[i][1] + 1.0, -j[i][2]], "joint");
    }
}

#[test]
fn shape_blend_moves_joints_through_the_regressor() {
    let m = load_toy();
    let mut out = m.new_output(true);
    let mut betas = [0.0; 10];
    betas[0] = 1.0;
    betas[1] = -2.0;
    m.forward(&[IDENTITY; 24], &betas, [0.0; 3], &mut out);
    let j = toy_joints();
    for i in 0..24 {
        let want = [j[i][0] - 0.02, j[i][1] * 1.1, j[i][2]];
        assert_close(out.rest_joints[i], want, "rest joint");
        assert_close(out.joints[i], want, "joint");
        assert_close(out.vertices[i], want, "vertex");
    }
    assert_eq!(m.rest_joints(&betas), out.rest_joints);
}

fn load_err(t: &Toy, name: &str) -> String {
    let path = write(t, name);
    let e = BodyModel::load(&path).unwrap_err().to_string();
    assert!(
        e.contains(&path.display().to_string()),
        "error must name the file: {e}"
    );
    e
}

#[test]
fn missing_key_is_named() {
    let mut t = toy();
    t.skip = Some("weights");
    let e = load_err(&t, "no-weights.npz");
    assert!(e.contains("`weights`") && e.contains("missing"), "{e}");
}

#[test]
fn mismatched_shapes_are_named() {
    let mut t = toy();
    t.j_regressor = (vec![24, NV - 1], vec![0.0; 24 * (NV - 1)]);
    let e = load_err(&t, "bad-jreg.npz");
    assert!(
        e.contains("`J_regressor`") && e.contains(&format!("[24, {}]", NV - 1)),
        "{e}"
    );

    let mut t = toy();
    t.shapedirs = (vec![NV, 3, 5], vec![0.0; NV * 15]);
    let e = load_err(&t, "few-betas.npz");
    assert!(e.contains("`shapedirs`") && e.contains(">= 10"), "{e}");
}

#[test]
fn bad_values_are_named() {
    let mut t = toy();
    t.kintree[5] = 3;
    let e = load_err(&t, "bad-tree.npz");
    assert!(
        e.contains("`kintree_table`") && e.contains("joint 5"),
        "{e}"
    );

    let mut t = toy();
    t.faces[2] = NV as u32;
    let e = load_err(&t, "bad-face.npz");
    assert!(e.contains("`f`") && e.contains("outside"), "{e}");

    let mut t = toy();
    t.weights[3 * 24 + 3] = 0.5;
    let e = load_err(&t, "bad-weights.npz");
    assert!(e.contains("`weights`") && e.contains("vertex 3"), "{e}");

    let mut t = toy();
    t.v_template[4] = f64::NAN;
    let e = load_err(&t, "nan.npz");
    assert!(
        e.contains("`v_template`") && e.contains("not finite"),
        "{e}"
    );
}

#[test]
fn not_an_npz_is_a_clear_error() {
    let path = std::env::temp_dir().join(format!("livehps-not-npz-{}.npz", std::process::id()));
    std::fs::write(&path, b"hello").unwrap();
    let e = BodyModel::load(&path).unwrap_err().to_string();
    assert!(
        e.contains(&path.display().to_string()) && e.contains("zip"),
        "{e}"
    );
    let e = BodyModel::load(Path::new("/nonexistent/model.npz"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/nonexistent/model.npz") && e.contains("cannot open"),
        "{e}"
    );
}
