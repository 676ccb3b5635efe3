//! Rust and Python (torch, `training/livehps_train/body.py`) compute the same joints,
//! vertices and rotation conversions, within 1e-5 m.
//!
//! Two checks, so that neither language's suite depends on the other being run first:
//! - against `training/tests/data/body_fk_reference.npz`, which this test wrote from Rust
//!   (`LIVEHPS_WRITE_FK_REFERENCE=1 cargo test --test body_fk_python`) and which
//!   `training/tests/test_body.py` also compares torch against;
//! - live: runs `python -m livehps_train.fk_dump` with the project's test venv (`.venv`, or
//!   the interpreter in `LIVEHPS_PYTHON`) and compares. Skipped, with a message, only when
//!   that interpreter does not exist; a venv that exists but lacks torch fails.

use livehps::body::npz::{Npz, NpzWriter};
use livehps::body::rotation::{
    Mat3, axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_sixd, sixd_to_matrix,
};
use livehps::body::{BodyModel, BodyOutput};
use std::path::{Path, PathBuf};
use std::process::Command;

const N: usize = 4;
const M: usize = 64;
/// Every VSTEP-th vertex goes into the committed reference (keeps the file small).
const VSTEP: usize = 4;
const TOL: f32 = 1e-5;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

struct Lcg(u64);
impl Lcg {
    /// Uniform in [-1, 1).
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    fn vec3(&mut self, s: f32) -> [f32; 3] {
        [self.next() * s, self.next() * s, self.next() * s]
    }
}

struct Params {
    pose: Vec<[Mat3; 24]>,
    betas: Vec<[f32; 10]>,
    trans: Vec<[f32; 3]>,
    sixd: Vec<[f32; 6]>,
    mats: Vec<Mat3>,
}

fn params() -> Params {
    let mut r = Lcg(20240611);
    let mut p = Params {
        pose: vec![],
        betas: vec![],
        trans: vec![],
        sixd: vec![],
        mats: vec![],
    };
    for _ in 0..N {
        let pose: [Mat3; 24] = std::array::from_fn(|j| {
            // Any root orientation; joints within about 70 degrees.
            axis_angle_to_matrix(r.vec3(if j == 0 { 1.8 } else { 0.7 }))
        });
        p.pose.push(pose);
        p.betas.push(std::array::from_fn(|_| r.next() * 2.5));
        p.trans.push(r.vec3(3.0));
    }
    for i in 0..M {
        p.sixd.push(std::array::from_fn(|_| r.next()));
        // Rotations of all sizes, a quarter of them within 0.05 rad of a half turn.
        let axis = r.vec3(1.0);
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
            .sqrt()
            .max(1e-3);
        let ang = if i % 4 == 0 {
            std::f32::consts::PI - 0.05 * (r.next() + 1.0) / 2.0
        } else {
            3.1 * (r.next() + 1.0) / 2.0
        };
        p.mats.push(axis_angle_to_matrix(axis.map(|c| c / n * ang)));
    }
    p
}

fn flat<const K: usize>(v: &[[f32; K]]) -> Vec<f32> {
    v.iter().flatten().copied().collect()
}

fn flat_m(v: &[Mat3]) -> Vec<f32> {
    v.iter().flatten().flatten().copied().collect()
}

/// The Rust results, in the layout fk_dump writes.
struct Results {
    joints: Vec<f32>,
    rotations: Vec<f32>,
    vertices: Vec<f32>,
    sixd_to_matrix: Vec<f32>,
    matrix_to_sixd: Vec<f32>,
    axis_angle_to_matrix: Vec<f32>,
}

fn rust_results(m: &BodyModel, p: &Params) -> Results {
    let mut out: BodyOutput = m.new_output(true);
    let mut res = Results {
        joints: vec![],
        rotations: vec![],
        vertices: vec![],
        sixd_to_matrix: flat_m(&p.sixd.iter().map(sixd_to_matrix).collect::<Vec<_>>()),
        matrix_to_sixd: flat(&p.mats.iter().map(matrix_to_sixd).collect::<Vec<_>>()),
        axis_angle_to_matrix: flat_m(
            &p.mats
                .iter()
                .map(|r| axis_angle_to_matrix(matrix_to_axis_angle(r)))
                .collect::<Vec<_>>(),
        ),
    };
    for i in 0..N {
        m.forward(&p.pose[i], &p.betas[i], p.trans[i], &mut out);
        res.joints.extend(flat(&out.joints));
        res.rotations.extend(flat_m(&out.rotations));
        res.vertices.extend(flat(&out.vertices));
    }
    res
}

fn max_diff(what: &str, a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "{what}: lengths differ");
    let d = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    println!("{what}: max |rust - other| = {d:.2e}");
    d
}

fn every_vstep(vertices: &[f32], nv: usize) -> Vec<f32> {
    vertices
        .chunks_exact(3)
        .enumerate()
        .filter(|(i, _)| (i % nv) % VSTEP == 0)
        .flat_map(|(_, c)| c.to_vec())
        .collect()
}

fn write_params(path: &Path, p: &Params) {
    let mut w = NpzWriter::create(path).unwrap();
    w.add(
        "pose",
        &[N, 24, 3, 3],
        &p.pose.iter().flat_map(|q| flat_m(q)).collect::<Vec<_>>(),
    )
    .unwrap();
    w.add("betas", &[N, 10], &flat(&p.betas)).unwrap();
    w.add("trans", &[N, 3], &flat(&p.trans)).unwrap();
    w.add("sixd", &[M, 6], &flat(&p.sixd)).unwrap();
    w.add("mats", &[M, 3, 3], &flat_m(&p.mats)).unwrap();
    w.finish().unwrap();
}

fn model_path() -> PathBuf {
    root().join("models/body/open-body.npz")
}

fn reference_path() -> PathBuf {
    root().join("training/tests/data/body_fk_reference.npz")
}

#[test]
fn rust_matches_the_committed_reference() {
    let m = BodyModel::load(model_path()).unwrap();
    let p = params();
    let r = rust_results(&m, &p);
    let nv = m.num_vertices();
    if std::env::var_os("LIVEHPS_WRITE_FK_REFERENCE").is_some() {
        let mut w = NpzWriter::create(&reference_path()).unwrap();
        w.add(
            "pose",
            &[N, 24, 3, 3],
            &p.pose.iter().flat_map(|q| flat_m(q)).collect::<Vec<_>>(),
        )
        .unwrap();
        w.add("betas", &[N, 10], &flat(&p.betas)).unwrap();
        w.add("trans", &[N, 3], &flat(&p.trans)).unwrap();
        w.add("sixd", &[M, 6], &flat(&p.sixd)).unwrap();
        w.add("mats", &[M, 3, 3], &flat_m(&p.mats)).unwrap();
        w.add("joints", &[N, 24, 3], &r.joints).unwrap();
        w.add("rotations", &[N, 24, 3, 3], &r.rotations).unwrap();
        let sub = every_vstep(&r.vertices, nv);
        w.add("vertices_every4", &[N, sub.len() / 3 / N, 3], &sub)
            .unwrap();
        w.add("sixd_to_matrix", &[M, 3, 3], &r.sixd_to_matrix)
            .unwrap();
        w.add("matrix_to_sixd", &[M, 6], &r.matrix_to_sixd).unwrap();
        w.add("axis_angle_to_matrix", &[M, 3, 3], &r.axis_angle_to_matrix)
            .unwrap();
        w.finish().unwrap();
        println!("wrote {}", reference_path().display());
    }
    let mut z = Npz::open(&reference_path()).unwrap();
    let get = |z: &mut Npz, k: &str| z.array(k).unwrap().to_f32();
    assert!(max_diff("joints", &r.joints, &get(&mut z, "joints")) < TOL);
    assert!(max_diff("rotations", &r.rotations, &get(&mut z, "rotations")) < TOL);
    assert!(
        max_diff(
            "vertices",
            &every_vstep(&r.vertices, nv),
            &get(&mut z, "vertices_every4")
        ) < TOL
    );
    assert!(
        max_diff(
            "sixd_to_matrix",
            &r.sixd_to_matrix,
            &get(&mut z, "sixd_to_matrix")
        ) < TOL
    );
}

#[test]
fn rust_matches_torch_live() {
    let python = std::env::var_os("LIVEHPS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join(".venv/bin/python"));
    if !python.exists() {
        println!(
            "SKIPPED rust_matches_torch_live: no Python test venv at {} (create it as the README's \
             test command does, with torch and `pip install -e training`, or set LIVEHPS_PYTHON)",
            python.display()
        );
        return;
    }
    let m = BodyModel::load(model_path()).unwrap();
    let p = params();
    let r = rust_results(&m, &p);
    let dir = std::env::temp_dir().join(format!("livehps-fk-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (pp, op) = (dir.join("params.npz"), dir.join("out.npz"));
    write_params(&pp, &p);
    let status = Command::new(&python)
        .args(["-m", "livehps_train.fk_dump"])
        .arg(model_path())
        .arg(&pp)
        .arg(&op)
        .env("PYTHONPATH", root().join("training"))
        .status()
        .unwrap();
    assert!(
        status.success(),
        "{} -m livehps_train.fk_dump failed: {status}",
        python.display()
    );
    let mut z = Npz::open(&op).unwrap();
    let checks: [(&str, &[f32], f32); 6] = [
        ("joints", &r.joints, TOL),
        ("rotations", &r.rotations, TOL),
        ("vertices", &r.vertices, TOL),
        ("sixd_to_matrix", &r.sixd_to_matrix, TOL),
        ("matrix_to_sixd", &r.matrix_to_sixd, TOL),
        ("axis_angle_to_matrix", &r.axis_angle_to_matrix, 1e-4),
    ];
    for (key, ours, tol) in checks {
        let theirs = z.array(key).unwrap().to_f32();
        let d = max_diff(key, ours, &theirs);
        assert!(
            d < tol,
            "{key}: max difference {d:.2e} to Python, allowed {tol:.0e}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
