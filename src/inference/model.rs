//! The network in tract: loads the f32 or int8 ONNX model, reads T from its input, pins one
//! plan per batch size, and runs all active tracks of a scan as one padded batch.
//!
//! Interface (SYSTEM.md, Files: Model): input `points [B,T,256,3]` (centred per frame);
//! outputs `joints [B,T,24,3]` root-relative, `pose6d [B,T,24,6]`, `betas [B,10]`,
//! `trans_bias [B,T,3]` (translation = bias + the frame's point mean).

use super::fps::NUM_FPS;
use std::path::Path;
use std::sync::Arc;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;

pub const NUM_JOINTS: usize = 24;
pub const NUM_BETAS: usize = 10;

#[derive(Debug, thiserror::Error)]
#[error("{path}: {detail}")]
pub struct ModelError {
    pub path: String,
    pub detail: String,
}

/// What the network says about one track's newest frame (and its window's shape).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackEstimate {
    /// Root-relative joints of the newest frame.
    pub joints: [[f32; 3]; NUM_JOINTS],
    /// 6D rotations (first two columns of each local rotation matrix) of the newest frame.
    pub pose6d: [[f32; 6]; NUM_JOINTS],
    pub betas: [f32; NUM_BETAS],
    /// Translation bias of the newest frame (add the frame's point mean).
    pub trans_bias: [f32; 3],
    /// Whether `betas` were estimated on this window (the streaming path estimates a track's
    /// shape every few scans and repeats the last one in between).
    pub betas_fresh: bool,
}

impl TrackEstimate {
    pub const ZERO: TrackEstimate = TrackEstimate {
        joints: [[0.0; 3]; NUM_JOINTS],
        pose6d: [[0.0; 6]; NUM_JOINTS],
        betas: [0.0; NUM_BETAS],
        trans_bias: [0.0; 3],
        betas_fresh: false,
    };
}

struct Plan {
    batch: usize,
    plan: Arc<TypedRunnableModel>,
    /// The input tensor, reused across runs once tract has released it.
    input: Arc<Tensor>,
}

pub struct Network {
    path: String,
    window: usize,
    plans: Vec<Plan>,
    /// Output positions of joints, pose6d, betas, trans_bias.
    outputs: [usize; 4],
}

const OUTPUT_NAMES: [&str; 4] = ["joints", "pose6d", "betas", "trans_bias"];

impl Network {
    /// Loads `path` and builds plans for batches 1, 2, 4, ... up to `max_batch`.
    pub fn load(path: &Path, max_batch: usize) -> Result<Network, ModelError> {
        let name = path.display().to_string();
        let e = |d: String| ModelError {
            path: name.clone(),
            detail: d,
        };
        if !path.exists() {
            return Err(e("model file not found".into()));
        }
        let model = tract_onnx::onnx()
            .model_for_path(path)
            .map_err(|x| e(format!("not a loadable ONNX model: {x}")))?;
        let fact = model
            .input_fact(0)
            .map_err(|x| e(format!("no input: {x}")))?;
        let dims: Vec<Option<i64>> = fact
            .shape
            .dims()
            .map(|d| d.concretize().and_then(|t| t.to_i64().ok()))
            .collect();
        if dims.len() != 4 || dims[2] != Some(NUM_FPS as i64) || dims[3] != Some(3) {
            return Err(e(format!(
                "input must be points [B,T,{NUM_FPS},3], got {dims:?}"
            )));
        }
        let window = match dims[1] {
            Some(t) if (1..=256).contains(&t) => t as usize,
            other => return Err(e(format!("input T must be fixed (1..=256), got {other:?}"))),
        };
        let mut outputs = [usize::MAX; 4];
        let outlets = model
            .output_outlets()
            .map_err(|x| e(x.to_string()))?
            .to_vec();
        for (i, o) in outlets.iter().enumerate() {
            let label = model
                .outlet_label(*o)
                .map(str::to_string)
                .unwrap_or_else(|| model.node(o.node).name.clone());
            if let Some(k) = OUTPUT_NAMES.iter().position(|n| *n == label) {
                outputs[k] = i;
            }
        }
        if let Some(k) = outputs.iter().position(|o| *o == usize::MAX) {
            return Err(e(format!(
                "missing output {:?} (need {OUTPUT_NAMES:?})",
                OUTPUT_NAMES[k]
            )));
        }
        let mut plans = Vec::new();
        let mut b = 1;
        while b <= max_batch.max(1) {
            let shape = [b, window, NUM_FPS, 3];
            let plan = model
                .clone()
                .with_input_fact(0, f32::fact(shape).into())
                .and_then(|m| m.into_optimized())
                .and_then(|m| m.into_runnable())
                .map_err(|x| e(format!("cannot prepare batch {b}: {x}")))?;
            let input = Arc::new(Tensor::zero::<f32>(&shape).map_err(|x| e(x.to_string()))?);
            plans.push(Plan {
                batch: b,
                plan,
                input,
            });
            b *= 2;
        }
        Ok(Network {
            path: name,
            window,
            plans,
            outputs,
        })
    }

    /// T, the frames per window.
    pub fn window(&self) -> usize {
        self.window
    }

    pub fn max_batch(&self) -> usize {
        self.plans.last().map(|p| p.batch).unwrap_or(1)
    }

    /// Runs `n` windows held in `points` (n x T x 256 x 3, row-major) and writes one estimate
    /// per window into `out`. More windows than the largest batch run in several batches.
    pub fn run(
        &mut self,
        points: &[[f32; 3]],
        n: usize,
        out: &mut [TrackEstimate],
    ) -> Result<(), ModelError> {
        let per = self.window * NUM_FPS;
        let mut done = 0;
        while done < n {
            let left = n - done;
            // The largest plan that what is left fills: tract's time grows linearly with the
            // batch (measured), so 6 windows run as 4 + 2 rather than as 8 with 2 of padding.
            let pi = self
                .plans
                .iter()
                .rposition(|p| p.batch <= left)
                .unwrap_or(0);
            let b = self.plans[pi].batch;
            let take = left.min(b);
            self.run_plan(
                pi,
                &points[done * per..(done + take) * per],
                take,
                &mut out[done..done + take],
            )?;
            done += take;
        }
        Ok(())
    }

    fn run_plan(
        &mut self,
        pi: usize,
        points: &[[f32; 3]],
        take: usize,
        out: &mut [TrackEstimate],
    ) -> Result<(), ModelError> {
        let (t, outs) = (self.window, self.outputs);
        let path = self.path.clone();
        let e = |d: String| ModelError {
            path: path.clone(),
            detail: d,
        };
        let plan = &mut self.plans[pi];
        let shape = [plan.batch, t, NUM_FPS, 3];
        // Reuse the input buffer when tract has let go of it (it has, after a finished run).
        if Arc::get_mut(&mut plan.input).is_none() {
            plan.input = Arc::new(Tensor::zero::<f32>(&shape).map_err(|x| e(x.to_string()))?);
        }
        let Some(input) = Arc::get_mut(&mut plan.input) else {
            return Err(e("input tensor still shared".into()));
        };
        let mut view = input.try_as_plain_ram_mut().map_err(|x| e(x.to_string()))?;
        let buf = view.as_slice_mut::<f32>().map_err(|x| e(x.to_string()))?;
        let used = points.len() * 3;
        for (dst, src) in buf[..used].chunks_exact_mut(3).zip(points) {
            dst.copy_from_slice(src);
        }
        buf[used..].fill(0.0);
        let result = plan
            .plan
            .run(tvec![TValue::from_const(plan.input.clone())])
            .map_err(|x| e(format!("inference failed: {x}")))?;
        let view = |k: usize| {
            result[outs[k]]
                .try_as_plain_ram()
                .map_err(|x| e(x.to_string()))
        };
        let (vj, vp, vb, vt) = (view(0)?, view(1)?, view(2)?, view(3)?);
        let joints = vj.as_slice::<f32>().map_err(|x| e(x.to_string()))?;
        let pose = vp.as_slice::<f32>().map_err(|x| e(x.to_string()))?;
        let betas = vb.as_slice::<f32>().map_err(|x| e(x.to_string()))?;
        let bias = vt.as_slice::<f32>().map_err(|x| e(x.to_string()))?;
        let need = [
            take * t * NUM_JOINTS * 3,
            take * t * NUM_JOINTS * 6,
            take * NUM_BETAS,
            take * t * 3,
        ];
        if joints.len() < need[0]
            || pose.len() < need[1]
            || betas.len() < need[2]
            || bias.len() < need[3]
        {
            return Err(e("outputs are smaller than the interface says".into()));
        }
        let last = t - 1;
        for (i, o) in out.iter_mut().enumerate().take(take) {
            let jf = (i * t + last) * NUM_JOINTS;
            for j in 0..NUM_JOINTS {
                o.joints[j].copy_from_slice(&joints[(jf + j) * 3..(jf + j) * 3 + 3]);
                o.pose6d[j].copy_from_slice(&pose[(jf + j) * 6..(jf + j) * 6 + 6]);
            }
            o.betas
                .copy_from_slice(&betas[i * NUM_BETAS..(i + 1) * NUM_BETAS]);
            let bf = (i * t + last) * 3;
            o.trans_bias.copy_from_slice(&bias[bf..bf + 3]);
            o.betas_fresh = true;
        }
        Ok(())
    }
}
