//! The streaming pair exported by `python -m livehps_train export --split` (export.py,
//! `export_split`): a per-frame encoder, run once per new frame, and a newest-frame head run
//! per scan for all tracks as one batch.
//!
//! - encoder: `points [N,256,3]` -> `frame_feature [N,C]`, `point_tokens [N,256,d]`;
//! - head: `frame_feature [B,T,C]` (the window) and `point_tokens [B,1,256,d]` (its newest
//!   frame) -> `joints [B,1,24,3]`, `pose6d [B,1,24,6]`, `betas [B,10]`, `trans_bias [B,1,3]`,
//!   the one-file model's outputs for the newest frame;
//! - pose head (optional): the head without the shape block, the same outputs less `betas`.
//!
//! T, C and d are read from the files; plans are pinned per batch size (1, 2, 4, ...).

use super::fps::NUM_FPS;
use super::model::{ModelError, NUM_BETAS, NUM_JOINTS, TrackEstimate};
use std::path::Path;
use std::sync::Arc;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

/// One optimised plan for a fixed batch, with its reusable input tensors.
struct Plan {
    batch: usize,
    plan: Arc<TypedRunnableModel>,
    inputs: Vec<Arc<Tensor>>,
}

/// A loaded graph: its inputs' fixed trailing dims, output positions by name, and plans.
struct Graph {
    path: String,
    plans: Vec<Plan>,
    outputs: Vec<usize>,
}

fn err(path: &str, d: impl std::fmt::Display) -> ModelError {
    ModelError {
        path: path.to_string(),
        detail: d.to_string(),
    }
}

/// The concrete dims of input `i` after the batch axis (None where not fixed).
fn input_dims(model: &InferenceModel, i: usize) -> TractResult<Vec<Option<usize>>> {
    Ok(model
        .input_fact(i)?
        .shape
        .dims()
        .map(|d| {
            d.concretize()
                .and_then(|t| t.to_i64().ok())
                .map(|v| v as usize)
        })
        .collect())
}

impl Graph {
    /// Loads `path`, checks the output names, and pins a plan per batch 1, 2, 4, ... up to
    /// `max_batch`, with input i of shape [batch] + `trailing[i]`.
    fn load(
        path: &Path,
        model: InferenceModel,
        trailing: &[Vec<usize>],
        output_names: &[&str],
        max_batch: usize,
    ) -> Result<Graph, ModelError> {
        let name = path.display().to_string();
        let outlets = model.output_outlets().map_err(|x| err(&name, x))?.to_vec();
        let mut outputs = vec![usize::MAX; output_names.len()];
        for (i, o) in outlets.iter().enumerate() {
            let label = model
                .outlet_label(*o)
                .map(str::to_string)
                .unwrap_or_else(|| model.node(o.node).name.clone());
            if let Some(k) = output_names.iter().position(|n| *n == label) {
                outputs[k] = i;
            }
        }
        if let Some(k) = outputs.iter().position(|o| *o == usize::MAX) {
            return Err(err(
                &name,
                format!(
                    "missing output {:?} (need {output_names:?})",
                    output_names[k]
                ),
            ));
        }
        let mut plans = Vec::new();
        let mut b = 1;
        while b <= max_batch.max(1) {
            let shapes: Vec<Vec<usize>> = trailing
                .iter()
                .map(|t| std::iter::once(b).chain(t.iter().copied()).collect())
                .collect();
            let mut m = model.clone();
            for (i, s) in shapes.iter().enumerate() {
                m = m
                    .with_input_fact(i, f32::fact(s).into())
                    .map_err(|x| err(&name, format!("batch {b}: {x}")))?;
            }
            let plan = m
                .into_optimized()
                .and_then(|m| m.into_runnable())
                .map_err(|x| err(&name, format!("cannot prepare batch {b}: {x}")))?;
            let mut inputs = Vec::new();
            for s in &shapes {
                inputs.push(Arc::new(Tensor::zero::<f32>(s).map_err(|x| err(&name, x))?));
            }
            plans.push(Plan {
                batch: b,
                plan,
                inputs,
            });
            b *= 2;
        }
        Ok(Graph {
            path: name,
            plans,
            outputs,
        })
    }

    /// The largest plan that `n` fills: tract's time grows linearly with the batch here
    /// (measured: the head costs the same per window at batch 1 and 8), so 6 windows run as
    /// 4 + 2 rather than as 8 with 2 of padding.
    fn plan_for(&self, n: usize) -> usize {
        self.plans
            .iter()
            .rposition(|p| p.batch <= n.max(1))
            .unwrap_or(0)
    }

    /// Runs plan `pi` with input i filled from `data[i]` (zero-padded to the batch), and hands
    /// the outputs (in `output_names` order) to `read`.
    fn run(
        &mut self,
        pi: usize,
        data: &[&[f32]],
        read: impl FnOnce(&[&[f32]]) -> Result<(), ModelError>,
    ) -> Result<(), ModelError> {
        let path = self.path.clone();
        let plan = &mut self.plans[pi];
        for (t, src) in plan.inputs.iter_mut().zip(data) {
            // Reuse the tensor when tract has let go of it (it has, after a finished run).
            if Arc::get_mut(t).is_none() {
                let shape = t.shape().to_vec();
                *t = Arc::new(Tensor::zero::<f32>(&shape).map_err(|x| err(&path, x))?);
            }
            let Some(t) = Arc::get_mut(t) else {
                return Err(err(&path, "input tensor still shared"));
            };
            let mut view = t.try_as_plain_ram_mut().map_err(|x| err(&path, x))?;
            let buf = view.as_slice_mut::<f32>().map_err(|x| err(&path, x))?;
            if src.len() > buf.len() {
                return Err(err(&path, "more input than the plan holds"));
            }
            buf[..src.len()].copy_from_slice(src);
            buf[src.len()..].fill(0.0);
        }
        let inputs: TVec<TValue> = plan
            .inputs
            .iter()
            .map(|t| TValue::from_const(t.clone()))
            .collect();
        let result = plan
            .plan
            .run(inputs)
            .map_err(|x| err(&path, format!("inference failed: {x}")))?;
        // TVec holds up to 4 inline: no allocation per run.
        let mut views: TVec<_> = TVec::new();
        for &o in &self.outputs {
            views.push(result[o].try_as_plain_ram().map_err(|x| err(&path, x))?);
        }
        let mut slices: [&[f32]; 4] = [&[]; 4];
        for (s, v) in slices.iter_mut().zip(&views) {
            *s = v.as_slice::<f32>().map_err(|x| err(&path, x))?;
        }
        read(&slices[..views.len()])
    }
}

fn load_onnx(path: &Path) -> Result<InferenceModel, ModelError> {
    let name = path.display().to_string();
    if !path.exists() {
        return Err(err(&name, "model file not found"));
    }
    tract_onnx::onnx()
        .model_for_path(path)
        .map_err(|x| err(&name, format!("not a loadable ONNX model: {x}")))
}

/// The encoder and newest-frame head (and the head without the shape block), with widths.
pub struct SplitNetwork {
    encoder: Graph,
    head: Graph,
    pose_head: Option<Graph>,
    window: usize,
    feature_dim: usize,
    token_dim: usize,
}

const HEAD_OUTPUTS: [&str; 4] = ["joints", "pose6d", "betas", "trans_bias"];
const POSE_OUTPUTS: [&str; 3] = ["joints", "pose6d", "trans_bias"];

impl SplitNetwork {
    /// Loads the pair (and the pose head if given, which takes the head's inputs); encoder
    /// plans up to `max_frames` frames per run, head plans up to `max_batch` windows per run.
    pub fn load(
        encoder: &Path,
        head: &Path,
        pose_head: Option<&Path>,
        max_frames: usize,
        max_batch: usize,
    ) -> Result<SplitNetwork, ModelError> {
        let hname = head.display().to_string();
        let hm = load_onnx(head)?;
        let bad = |d: String| err(&hname, d);
        let (f, k) = match (input_dims(&hm, 0), input_dims(&hm, 1)) {
            (Ok(f), Ok(k)) => (f, k),
            _ => {
                return Err(bad(
                    "the head needs inputs frame_feature and point_tokens".into()
                ));
            }
        };
        let (window, feature_dim, token_dim) = match (f.as_slice(), k.as_slice()) {
            ([_, Some(t), Some(c)], [_, Some(1), Some(p), Some(d)])
                if (1..=256).contains(t) && *p == NUM_FPS =>
            {
                (*t, *c, *d)
            }
            _ => {
                return Err(bad(format!(
                    "head inputs must be frame_feature [B,T,C] and point_tokens [B,1,{NUM_FPS},d] \
                     (the newest frame's), got {f:?} and {k:?}"
                )));
            }
        };
        let ename = encoder.display().to_string();
        let em = load_onnx(encoder)?;
        let e = input_dims(&em, 0).map_err(|x| err(&ename, x))?;
        if e.len() != 3 || e[1] != Some(NUM_FPS) || e[2] != Some(3) {
            return Err(err(
                &ename,
                format!("encoder input must be points [N,{NUM_FPS},3], got {e:?}"),
            ));
        }
        let encoder = Graph::load(
            encoder,
            em,
            &[vec![NUM_FPS, 3]],
            &["frame_feature", "point_tokens"],
            max_frames,
        )?;
        let head_inputs = [vec![window, feature_dim], vec![1, NUM_FPS, token_dim]];
        let head = Graph::load(head, hm, &head_inputs, &HEAD_OUTPUTS, max_batch)?;
        let pose_head = match pose_head {
            Some(p) => Some(Graph::load(
                p,
                load_onnx(p)?,
                &head_inputs,
                &POSE_OUTPUTS,
                max_batch,
            )?),
            None => None,
        };
        Ok(SplitNetwork {
            encoder,
            head,
            pose_head,
            window,
            feature_dim,
            token_dim,
        })
    }

    pub fn window(&self) -> usize {
        self.window
    }

    /// C, the per-frame feature width.
    pub fn feature_dim(&self) -> usize {
        self.feature_dim
    }

    /// d, the width of one point token.
    pub fn token_dim(&self) -> usize {
        self.token_dim
    }

    /// Most frames one encoder run takes (more run in several).
    pub fn max_frames(&self) -> usize {
        self.encoder.plans.last().map(|p| p.batch).unwrap_or(1)
    }

    /// Encodes `n` frames of `points` (n x 256 x 3, centred, canonical frame) into `features`
    /// (n x C) and `tokens` (n x 256 x d).
    pub fn encode(
        &mut self,
        points: &[[f32; 3]],
        n: usize,
        features: &mut [f32],
        tokens: &mut [f32],
    ) -> Result<(), ModelError> {
        let (c, td) = (self.feature_dim, self.token_dim * NUM_FPS);
        let path = self.encoder.path.clone();
        if points.len() < n * NUM_FPS || features.len() < n * c || tokens.len() < n * td {
            return Err(err(&path, "encode: buffers smaller than n frames"));
        }
        let mut done = 0;
        while done < n {
            let pi = self.encoder.plan_for(n - done);
            let take = (n - done).min(self.encoder.plans[pi].batch);
            let flat = points[done * NUM_FPS..(done + take) * NUM_FPS].as_flattened();
            let (f, t) = (
                &mut features[done * c..(done + take) * c],
                &mut tokens[done * td..(done + take) * td],
            );
            self.encoder.run(pi, &[flat], |o| {
                if o[0].len() < f.len() || o[1].len() < t.len() {
                    return Err(err(
                        &path,
                        "encoder outputs are smaller than its inputs say",
                    ));
                }
                f.copy_from_slice(&o[0][..f.len()]);
                t.copy_from_slice(&o[1][..t.len()]);
                Ok(())
            })?;
            done += take;
        }
        Ok(())
    }

    /// Whether a head without the shape block is loaded.
    pub fn has_pose_head(&self) -> bool {
        self.pose_head.is_some()
    }

    /// Runs the head for `n` windows: `features` n x T x C, `tokens` n x 256 x d (each
    /// window's newest frame); one estimate per window into `out`. With `betas` false and a
    /// pose head loaded, the pose head runs and `out`'s betas are left as they are.
    pub fn head(
        &mut self,
        features: &[f32],
        tokens: &[f32],
        n: usize,
        betas: bool,
        out: &mut [TrackEstimate],
    ) -> Result<(), ModelError> {
        let (fc, td) = (self.window * self.feature_dim, self.token_dim * NUM_FPS);
        let graph = match (&mut self.pose_head, betas) {
            (Some(g), false) => g,
            _ => &mut self.head,
        };
        let with_betas = graph.outputs.len() == HEAD_OUTPUTS.len();
        let path = graph.path.clone();
        if features.len() < n * fc || tokens.len() < n * td || out.len() < n {
            return Err(err(&path, "head: buffers smaller than n windows"));
        }
        let mut done = 0;
        while done < n {
            let pi = graph.plan_for(n - done);
            let take = (n - done).min(graph.plans[pi].batch);
            let f = &features[done * fc..(done + take) * fc];
            let t = &tokens[done * td..(done + take) * td];
            let out = &mut out[done..done + take];
            graph.run(pi, &[f, t], |o| {
                // Outputs in HEAD_OUTPUTS or POSE_OUTPUTS order: the bias is the last one.
                let (joints, pose, bias) = (o[0], o[1], o[o.len() - 1]);
                let betas = if with_betas { o[2] } else { &[] };
                let short = joints.len() < take * NUM_JOINTS * 3
                    || pose.len() < take * NUM_JOINTS * 6
                    || bias.len() < take * 3
                    || (with_betas && betas.len() < take * NUM_BETAS);
                if short {
                    return Err(err(
                        &path,
                        "head outputs are smaller than the interface says",
                    ));
                }
                for (i, e) in out.iter_mut().enumerate() {
                    for j in 0..NUM_JOINTS {
                        let b = i * NUM_JOINTS + j;
                        e.joints[j].copy_from_slice(&joints[b * 3..b * 3 + 3]);
                        e.pose6d[j].copy_from_slice(&pose[b * 6..b * 6 + 6]);
                    }
                    if with_betas {
                        e.betas
                            .copy_from_slice(&betas[i * NUM_BETAS..(i + 1) * NUM_BETAS]);
                    }
                    e.betas_fresh = with_betas;
                    e.trans_bias.copy_from_slice(&bias[i * 3..i * 3 + 3]);
                }
                Ok(())
            })?;
            done += take;
        }
        Ok(())
    }
}
