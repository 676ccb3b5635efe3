//! The SMPL-layout body model: loading and validating an `.npz`, and the forward pass
//! (shape blend, forward kinematics, pose correctives, linear blend skinning).

use super::npz::{Npz, NpzError};
use super::rotation::{IDENTITY, Mat3, mat_mul, mat_vec};
use super::{NUM_BETAS, NUM_JOINTS, SMPL_PARENTS};
use crate::npy::{Dtype, NpyArray};
use std::fmt;
use std::path::{Path, PathBuf};

/// Number of pose-corrective features: (R - I) of joints 1..24, row-major.
const NUM_POSE_FEATURES: usize = (NUM_JOINTS - 1) * 9;

/// A body model file that could not be loaded: which file, and what was wrong with it.
#[derive(Debug, thiserror::Error)]
#[error("body model {}: {problem}", path.display())]
pub struct BodyModelError {
    pub path: PathBuf,
    pub problem: Problem,
}

/// What was wrong with a body model file.
#[derive(Debug, thiserror::Error)]
pub enum Problem {
    #[error(transparent)]
    Npz(#[from] NpzError),
    #[error("key `{key}` has shape {got:?}, expected {want}")]
    Shape {
        key: &'static str,
        got: Vec<usize>,
        want: String,
    },
    #[error("key `{key}`: {msg}")]
    Value { key: &'static str, msg: String },
}

/// A loaded body model. All arrays are f32 (float64 files are converted on load).
///
/// Frame: whatever the file uses; SMPL and the shipped open model are Y-up, metres, the body
/// facing +Z in the rest pose. Joint 0's rotation and `trans` place the body in the world.
pub struct BodyModel {
    path: PathBuf,
    num_vertices: usize,
    /// (V, 3) rest template.
    v_template: Vec<[f32; 3]>,
    /// (V, 3, 10): the first ten shape directions.
    shapedirs: Vec<[[f32; NUM_BETAS]; 3]>,
    /// (V, 3, 207), or `None` when the file's are all zero (skips the work).
    posedirs: Option<Vec<[[f32; NUM_POSE_FEATURES]; 3]>>,
    /// `J_regressor @ v_template` and `J_regressor @ shapedirs`, computed once in f64, so a
    /// joints-only forward pass never touches the vertices.
    j_template: [[f32; 3]; NUM_JOINTS],
    j_shapedirs: [[[f32; NUM_BETAS]; 3]; NUM_JOINTS],
    /// Skin weights, sparse by vertex: `skin[skin_start[v]..skin_start[v + 1]]`.
    skin_start: Vec<u32>,
    skin: Vec<(u8, f32)>,
    faces: Vec<[u32; 3]>,
}

impl fmt::Debug for BodyModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("BodyModel")
            .field("path", &self.path)
            .field("num_vertices", &self.num_vertices)
            .field("num_faces", &self.faces.len())
            .field("posedirs", &self.posedirs.is_some())
            .finish()
    }
}

/// The result of [`BodyModel::forward`], allocated once by [`BodyModel::new_output`] and reused.
#[derive(Debug, Clone)]
pub struct BodyOutput {
    /// Posed joint positions, `trans` included.
    pub joints: [[f32; 3]; NUM_JOINTS],
    /// Global joint rotations (the product of the local rotations from the root down).
    pub rotations: [Mat3; NUM_JOINTS],
    /// Joints of the shaped rest template (`J_regressor @ (v_template + shapedirs betas)`).
    pub rest_joints: [[f32; 3]; NUM_JOINTS],
    /// Posed vertices, `trans` included; empty unless the output was made with vertices.
    pub vertices: Vec<[f32; 3]>,
}

fn err(path: &Path, problem: impl Into<Problem>) -> BodyModelError {
    BodyModelError {
        path: path.to_path_buf(),
        problem: problem.into(),
    }
}

/// Checks that `a` has exactly `want` shape (`None` = any length) and is a float array.
fn expect_shape(
    key: &'static str,
    a: &NpyArray,
    want: &[Option<usize>],
    want_txt: &str,
) -> Result<(), Problem> {
    let ok = a.shape.len() == want.len()
        && a.shape
            .iter()
            .zip(want)
            .all(|(&g, w)| w.is_none_or(|w| g == w));
    if !ok {
        return Err(Problem::Shape {
            key,
            got: a.shape.clone(),
            want: want_txt.to_string(),
        });
    }
    Ok(())
}

fn floats(key: &'static str, a: &NpyArray) -> Result<Vec<f64>, Problem> {
    if !matches!(a.dtype, Dtype::F32 | Dtype::F64) {
        return Err(Problem::Value {
            key,
            msg: format!("is {:?}, expected float32 or float64", a.dtype),
        });
    }
    let v = a.to_f64();
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(Problem::Value {
            key,
            msg: format!("element {i} is not finite"),
        });
    }
    Ok(v)
}

fn ints(key: &'static str, a: &NpyArray) -> Result<Vec<i64>, Problem> {
    a.to_i64().map_err(|e| Problem::Value {
        key,
        msg: e.to_string(),
    })
}

impl BodyModel {
    /// Loads an SMPL-layout `.npz`: `v_template (V,3)`, `shapedirs (V,3,B>=10)`, `posedirs
    /// (V,3,207)`, `J_regressor (24,V)` (dense), `weights (V,24)`, `kintree_table (2,24)`
    /// with SMPL's parents, `f (F,3)`. Other keys are ignored.
    pub fn load(path: impl AsRef<Path>) -> Result<BodyModel, BodyModelError> {
        let path = path.as_ref();
        let mut npz = Npz::open(path).map_err(|e| err(path, e))?;
        Self::from_npz(&mut npz, path).map_err(|p| err(path, p))
    }

    fn from_npz(npz: &mut Npz, path: &Path) -> Result<BodyModel, Problem> {
        let a = npz.array("v_template")?;
        if a.shape.len() != 2 || a.shape[1] != 3 || a.shape[0] == 0 {
            return Err(Problem::Shape {
                key: "v_template",
                got: a.shape,
                want: "(V, 3), V > 0".into(),
            });
        }
        let nv = a.shape[0];
        let v_template: Vec<[f32; 3]> = floats("v_template", &a)?
            .chunks_exact(3)
            .map(|c| [c[0] as f32, c[1] as f32, c[2] as f32])
            .collect();
        let vt64 = floats("v_template", &a)?;

        let a = npz.array("shapedirs")?;
        let want = format!("(V={nv}, 3, B) with B >= {NUM_BETAS}");
        expect_shape("shapedirs", &a, &[Some(nv), Some(3), None], &want)?;
        let nb = a.shape[2];
        if nb < NUM_BETAS {
            return Err(Problem::Shape {
                key: "shapedirs",
                got: a.shape,
                want,
            });
        }
        let sd64 = floats("shapedirs", &a)?;
        // Keep the first ten components; SMPL+H/SMPL 1.1 files carry up to 300.
        let shapedirs: Vec<[[f32; NUM_BETAS]; 3]> = (0..nv)
            .map(|v| {
                std::array::from_fn(|c| std::array::from_fn(|b| sd64[(v * 3 + c) * nb + b] as f32))
            })
            .collect();

        let a = npz.array("posedirs")?;
        expect_shape(
            "posedirs",
            &a,
            &[Some(nv), Some(3), Some(NUM_POSE_FEATURES)],
            &format!("(V={nv}, 3, 207)"),
        )?;
        let pd64 = floats("posedirs", &a)?;
        let posedirs = if pd64.iter().all(|&x| x == 0.0) {
            None
        } else {
            Some(
                pd64.chunks_exact(NUM_POSE_FEATURES * 3)
                    .map(|c| {
                        std::array::from_fn(|k| {
                            std::array::from_fn(|p| c[k * NUM_POSE_FEATURES + p] as f32)
                        })
                    })
                    .collect(),
            )
        };

        let a = npz.array("J_regressor")?;
        expect_shape(
            "J_regressor",
            &a,
            &[Some(NUM_JOINTS), Some(nv)],
            &format!("(24, V={nv}) dense (convert SMPL's sparse matrix with .toarray())"),
        )?;
        let jr = floats("J_regressor", &a)?;
        let mut j_template = [[0.0f32; 3]; NUM_JOINTS];
        let mut j_shapedirs = [[[0.0f32; NUM_BETAS]; 3]; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let row = &jr[j * nv..(j + 1) * nv];
            let mut acc = [0.0f64; 3];
            let mut acc_s = [[0.0f64; NUM_BETAS]; 3];
            for (v, &w) in row.iter().enumerate().filter(|(_, w)| **w != 0.0) {
                for c in 0..3 {
                    acc[c] += w * vt64[v * 3 + c];
                    for b in 0..NUM_BETAS {
                        acc_s[c][b] += w * sd64[(v * 3 + c) * nb + b];
                    }
                }
            }
            j_template[j] = acc.map(|x| x as f32);
            j_shapedirs[j] = acc_s.map(|r| r.map(|x| x as f32));
        }

        let a = npz.array("weights")?;
        expect_shape(
            "weights",
            &a,
            &[Some(nv), Some(NUM_JOINTS)],
            &format!("(V={nv}, 24)"),
        )?;
        let w64 = floats("weights", &a)?;
        let mut skin_start = Vec::with_capacity(nv + 1);
        let mut skin = Vec::new();
        for (v, row) in w64.chunks_exact(NUM_JOINTS).enumerate() {
            let sum: f64 = row.iter().sum();
            if (sum - 1.0).abs() > 1e-3 || row.iter().any(|&w| w < 0.0) {
                return Err(Problem::Value {
                    key: "weights",
                    msg: format!(
                        "vertex {v}: weights must be >= 0 and sum to 1, they sum to {sum}"
                    ),
                });
            }
            skin_start.push(skin.len() as u32);
            skin.extend(
                row.iter()
                    .enumerate()
                    .filter(|(_, w)| **w != 0.0)
                    .map(|(j, &w)| (j as u8, w as f32)),
            );
        }
        skin_start.push(skin.len() as u32);

        let a = npz.array("kintree_table")?;
        expect_shape("kintree_table", &a, &[Some(2), Some(NUM_JOINTS)], "(2, 24)")?;
        let kt = ints("kintree_table", &a)?;
        // Row 0 holds the parents; the root's entry is -1 (or 2^32-1 in uint32 files).
        for j in 1..NUM_JOINTS {
            if kt[j] != SMPL_PARENTS[j] as i64 {
                return Err(Problem::Value {
                    key: "kintree_table",
                    msg: format!(
                        "parent of joint {j} is {}, SMPL's is {}",
                        kt[j], SMPL_PARENTS[j]
                    ),
                });
            }
        }

        let a = npz.array("f")?;
        expect_shape("f", &a, &[None, Some(3)], "(F, 3)")?;
        let fi = ints("f", &a)?;
        if let Some(i) = fi.iter().position(|&x| x < 0 || x as usize >= nv) {
            return Err(Problem::Value {
                key: "f",
                msg: format!("index {} at {i} is outside 0..{nv}", fi[i]),
            });
        }
        let faces = fi
            .chunks_exact(3)
            .map(|c| [c[0] as u32, c[1] as u32, c[2] as u32])
            .collect();

        Ok(BodyModel {
            path: path.to_path_buf(),
            num_vertices: nv,
            v_template,
            shapedirs,
            posedirs,
            j_template,
            j_shapedirs,
            skin_start,
            skin,
            faces,
        })
    }

    /// The file this model came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn num_vertices(&self) -> usize {
        self.num_vertices
    }

    /// Triangles, as vertex indices.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// Whether the file has non-zero pose correctives.
    pub fn has_posedirs(&self) -> bool {
        self.posedirs.is_some()
    }

    /// A reusable output; `with_vertices` sizes its vertex buffer for this model.
    pub fn new_output(&self, with_vertices: bool) -> BodyOutput {
        BodyOutput {
            joints: [[0.0; 3]; NUM_JOINTS],
            rotations: [IDENTITY; NUM_JOINTS],
            rest_joints: [[0.0; 3]; NUM_JOINTS],
            vertices: if with_vertices {
                vec![[0.0; 3]; self.num_vertices]
            } else {
                Vec::new()
            },
        }
    }

    /// Joints of the shaped rest template (T-pose, no translation).
    pub fn rest_joints(&self, betas: &[f32; NUM_BETAS]) -> [[f32; 3]; NUM_JOINTS] {
        std::array::from_fn(|j| {
            std::array::from_fn(|c| {
                let s: f32 = (0..NUM_BETAS)
                    .map(|b| self.j_shapedirs[j][c][b] * betas[b])
                    .sum();
                self.j_template[j][c] + s
            })
        })
    }

    /// The SMPL forward pass, exactly as SMPL defines it:
    ///
    /// - `J = J_regressor (v_template + shapedirs betas)`: the shaped rest joints;
    /// - global transforms `G_0 = [R_0 | J_0]`, `G_i = G_parent(i) [R_i | J_i - J_parent(i)]`;
    /// - `joints_i = translation(G_i) + trans`, so `trans` is NOT the pelvis position: with
    ///   identity pose the pelvis is at `J_0 + trans`;
    /// - vertices (if `out` has a vertex buffer): `v = sum_i w_i G_i [I | -J_i] (v_shaped +
    ///   posedirs (R_1..23 - I)) + trans`.
    ///
    /// `pose` holds the local rotation matrices (joint 0's is the global orientation).
    /// Allocates nothing.
    pub fn forward(
        &self,
        pose: &[Mat3; NUM_JOINTS],
        betas: &[f32; NUM_BETAS],
        trans: [f32; 3],
        out: &mut BodyOutput,
    ) {
        let rest = self.rest_joints(betas);
        out.rest_joints = rest;
        let mut g_t = [[0.0f32; 3]; NUM_JOINTS];
        out.rotations[0] = pose[0];
        g_t[0] = rest[0];
        for j in 1..NUM_JOINTS {
            let p = SMPL_PARENTS[j] as usize;
            let rel = [
                rest[j][0] - rest[p][0],
                rest[j][1] - rest[p][1],
                rest[j][2] - rest[p][2],
            ];
            let off = mat_vec(&out.rotations[p], rel);
            g_t[j] = [g_t[p][0] + off[0], g_t[p][1] + off[1], g_t[p][2] + off[2]];
            out.rotations[j] = mat_mul(&out.rotations[p], &pose[j]);
        }
        for j in 0..NUM_JOINTS {
            out.joints[j] = [
                g_t[j][0] + trans[0],
                g_t[j][1] + trans[1],
                g_t[j][2] + trans[2],
            ];
        }
        if out.vertices.len() != self.num_vertices {
            return;
        }
        // Skinning transforms A_j = G_j [I | -J_j], with trans folded into the translation.
        let mut a_t = [[0.0f32; 3]; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let rj = mat_vec(&out.rotations[j], rest[j]);
            a_t[j] = std::array::from_fn(|c| out.joints[j][c] - rj[c]);
        }
        let pose_feature = self.pose_feature(pose);
        for v in 0..self.num_vertices {
            out.vertices[v] = self.skin(v, &pose_feature, betas, &out.rotations, &a_t);
        }
    }

    fn pose_feature(&self, pose: &[Mat3; NUM_JOINTS]) -> [f32; NUM_POSE_FEATURES] {
        let mut f = [0.0f32; NUM_POSE_FEATURES];
        if self.posedirs.is_some() {
            for j in 1..NUM_JOINTS {
                for r in 0..3 {
                    for c in 0..3 {
                        let id = if r == c { 1.0 } else { 0.0 };
                        f[(j - 1) * 9 + r * 3 + c] = pose[j][r][c] - id;
                    }
                }
            }
        }
        f
    }

    /// Posed vertices `indices` into `dst` (same length), for callers that need some (e.g.
    /// the feet) without skinning all. `out` must hold the result of `forward` with the same
    /// `pose`, `betas` and `trans` (its vertex buffer may be empty). Allocates nothing.
    pub fn vertices_at(
        &self,
        indices: &[usize],
        pose: &[Mat3; NUM_JOINTS],
        betas: &[f32; NUM_BETAS],
        out: &BodyOutput,
        dst: &mut [[f32; 3]],
    ) {
        let mut a_t = [[0.0f32; 3]; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let rj = mat_vec(&out.rotations[j], out.rest_joints[j]);
            a_t[j] = std::array::from_fn(|c| out.joints[j][c] - rj[c]);
        }
        let pf = self.pose_feature(pose);
        for (d, &v) in dst.iter_mut().zip(indices) {
            *d = self.skin(v, &pf, betas, &out.rotations, &a_t);
        }
    }

    /// Joint `j`'s skin weight at vertex `v`.
    pub fn weight(&self, v: usize, j: usize) -> f32 {
        let range = self.skin_start[v] as usize..self.skin_start[v + 1] as usize;
        self.skin[range]
            .iter()
            .find(|(k, _)| *k as usize == j)
            .map_or(0.0, |(_, w)| *w)
    }

    fn skin(
        &self,
        v: usize,
        pose_feature: &[f32; NUM_POSE_FEATURES],
        betas: &[f32; NUM_BETAS],
        rotations: &[Mat3; NUM_JOINTS],
        a_t: &[[f32; 3]; NUM_JOINTS],
    ) -> [f32; 3] {
        let mut p = self.v_template[v];
        let sd = &self.shapedirs[v];
        for c in 0..3 {
            p[c] += (0..NUM_BETAS).map(|b| sd[c][b] * betas[b]).sum::<f32>();
        }
        if let Some(pd) = &self.posedirs {
            for c in 0..3 {
                p[c] += pd[v][c]
                    .iter()
                    .zip(pose_feature)
                    .map(|(a, b)| a * b)
                    .sum::<f32>();
            }
        }
        // Blend the transforms, then apply once (12 mult-adds per influence).
        let mut m = [[0.0f32; 3]; 3];
        let mut t = [0.0f32; 3];
        for &(j, w) in &self.skin[self.skin_start[v] as usize..self.skin_start[v + 1] as usize] {
            let j = j as usize;
            for r in 0..3 {
                for c in 0..3 {
                    m[r][c] += w * rotations[j][r][c];
                }
                t[r] += w * a_t[j][r];
            }
        }
        let q = mat_vec(&m, p);
        [q[0] + t[0], q[1] + t[1], q[2] + t[2]]
    }
}
