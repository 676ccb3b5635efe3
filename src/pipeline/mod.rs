//! The whole path for one sensor, scan by scan: perception (segment, track, windows) ->
//! preprocessing -> the network -> body model -> one [`HumanFrame`]. Every buffer is sized at
//! construction for the configured maximum of people; steady state allocates nothing here.

pub mod config;
pub mod heading;
pub mod latency;
pub mod stream;

use crate::body::rotation::{Mat3, matrix_to_axis_angle, sixd_to_matrix};
use crate::body::{BodyModel, BodyOutput, NUM_BETAS, NUM_JOINTS};
use crate::inference::fps::{FpsScratch, NUM_FPS, sample_window};
use crate::inference::model::{Network, TrackEstimate};
use crate::inference::split::SplitNetwork;
use crate::ipc::{HumanFrame, MAX_PERSONS, Person};
use crate::ouster::metadata::SensorInfo;
use crate::ouster::scan::LidarScan;
use crate::perception::{Perception, PerceptionConfig};
use heading::Heading;
use latency::Histogram;
use std::path::{Path, PathBuf};
use std::time::Instant;
use stream::Streamer;

pub use config::PipelineConfig;

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("pipeline.max_people: {0} (allowed 1..={MAX_PERSONS})")]
    MaxPeople(usize),
    #[error("{0}")]
    Model(#[from] crate::inference::model::ModelError),
    #[error("{0}")]
    Body(#[from] crate::body::BodyModelError),
    #[error("perception: {0}")]
    Perception(#[from] crate::perception::ConfigError),
}

/// Stages timed per scan (the order of `ipc::types::STAGES` after decode).
#[derive(Default, Clone)]
pub struct StageLatency {
    pub decode: Histogram,
    pub perception: Histogram,
    pub infer: Histogram,
    pub body: Histogram,
    pub publish: Histogram,
    pub total: Histogram,
}

/// Shape coefficients fused over a track's life, weighted by its points.
#[derive(Clone, Copy)]
struct FusedBetas {
    track_id: u32,
    weight: f32,
    betas: [f32; NUM_BETAS],
}

/// The streaming files of a one-file model path NAME.onnx (training's export `--stream`):
/// NAME.encoder.onnx and NAME.head.onnx when both exist, and NAME.posehead.onnx if present.
pub fn split_pair(model: &Path) -> Option<(PathBuf, PathBuf, Option<PathBuf>)> {
    let stem = model.file_stem()?.to_str()?;
    let file = |k: &str| model.with_file_name(format!("{stem}.{k}.onnx"));
    let (enc, head, pose) = (file("encoder"), file("head"), file("posehead"));
    let pose = pose.exists().then_some(pose);
    (enc.exists() && head.exists()).then_some((enc, head, pose))
}

/// The network as it runs: one file over whole windows, or the streaming pair.
enum Engine {
    Whole(Network),
    Split(Box<Streamer>),
}

pub struct Pipeline {
    perception: Perception,
    engine: Engine,
    body: BodyModel,
    body_out: BodyOutput,
    scratch: FpsScratch,
    window: usize,
    max_people: usize,
    input: Vec<[f32; 3]>,
    loc: Vec<[f32; 3]>,
    estimates: Vec<TrackEstimate>,
    headings: Vec<Heading>,
    ids: Vec<(u32, u32, f32, u32)>,
    fused: heapless::Vec<FusedBetas, 64>,
    frame: HumanFrame,
    sensor_id: u64,
    pub latency: StageLatency,
}

impl Pipeline {
    pub fn new(info: &SensorInfo, cfg: &PipelineConfig) -> Result<Pipeline, PipelineError> {
        if cfg.max_people == 0 || cfg.max_people > MAX_PERSONS {
            return Err(PipelineError::MaxPeople(cfg.max_people));
        }
        let batch = cfg.max_batch.min(cfg.max_people);
        let engine = match split_pair(&cfg.model).filter(|_| cfg.streaming) {
            Some((enc, head, pose)) => {
                // Encoder runs of up to 32 frames: one new frame per track, more on a re-encode.
                let net = SplitNetwork::load(&enc, &head, pose.as_deref(), 32, batch)?;
                let (tol, every) = (cfg.heading_tolerance_deg, cfg.betas_every);
                let s = Streamer::new(net, cfg.max_people, tol, every);
                Engine::Split(Box::new(s))
            }
            None => Engine::Whole(Network::load(&cfg.model, batch)?),
        };
        let body = BodyModel::load(&cfg.body_model)?;
        let body_out = body.new_output(false);
        let perception = Perception::new(info, cfg.perception.clone())?;
        let t = match &engine {
            Engine::Whole(n) => n.window(),
            Engine::Split(s) => s.window(),
        };
        let n = cfg.max_people;
        Ok(Pipeline {
            perception,
            scratch: FpsScratch::new(cfg.window_points.max(NUM_FPS) * 4),
            window: t,
            max_people: n,
            // Whole windows are only assembled for the one-file model.
            input: match engine {
                Engine::Whole(_) => vec![[0.0; 3]; n * t * NUM_FPS],
                Engine::Split(_) => Vec::new(),
            },
            loc: vec![[0.0; 3]; n * t],
            estimates: vec![TrackEstimate::ZERO; n],
            headings: vec![Heading::IDENTITY; n],
            ids: Vec::with_capacity(n),
            fused: heapless::Vec::new(),
            frame: HumanFrame::EMPTY,
            sensor_id: info.prod_sn,
            engine,
            body,
            body_out,
            latency: StageLatency::default(),
        })
    }

    pub fn perception(&self) -> &Perception {
        &self.perception
    }

    /// One IMU sample of the sensor (the perception's mount estimate reads gravity from it).
    pub fn imu(&mut self, s: &crate::ouster::packet::ImuRepr) {
        self.perception.imu(s);
    }

    /// New perception tunables in place (tracks and background kept); an error when the change
    /// needs a rebuild (capacities), which the caller then does.
    pub fn set_perception_config(&mut self, cfg: PerceptionConfig) -> Result<(), PipelineError> {
        Ok(self.perception.set_config(cfg)?)
    }

    pub fn window(&self) -> usize {
        self.window
    }

    /// Frames the streaming encoder ran on in the last scan (None: the one-file model runs).
    pub fn encoded_frames(&self) -> Option<usize> {
        match &self.engine {
            Engine::Whole(_) => None,
            Engine::Split(s) => Some(s.encoded_last),
        }
    }

    /// Tracks whose shape the streaming head estimated in the last scan (None: one-file model,
    /// which estimates every track's shape every scan).
    pub fn shape_estimates(&self) -> Option<usize> {
        match &self.engine {
            Engine::Whole(_) => None,
            Engine::Split(s) => Some(s.shapes_last),
        }
    }

    /// Runs one scan through every stage and returns the frame to publish.
    pub fn process(&mut self, scan: &LidarScan) -> Result<&HumanFrame, PipelineError> {
        let t0 = Instant::now();
        self.perception.process(scan);
        let t1 = Instant::now();

        // Windows of the confirmed people, most points first, at most max_people.
        self.ids.clear();
        let t = self.window;
        for w in self.perception.windows() {
            if self.ids.len() == self.max_people || w.is_empty() {
                continue;
            }
            let latest = w.latest().map(|f| f.raw_len).unwrap_or(0);
            let filled = w.frames().filter(|f| !f.too_few).count() as f32 / t as f32;
            self.ids
                .push((w.track_id, latest, filled.min(1.0), w.len() as u32));
        }
        let n = self.ids.len();
        match &mut self.engine {
            Engine::Whole(net) => {
                Self::whole_windows(
                    &self.perception,
                    &self.ids,
                    t,
                    &mut self.scratch,
                    &mut self.input,
                    &mut self.loc,
                    &mut self.headings,
                );
                if n > 0 {
                    net.run(&self.input[..n * t * NUM_FPS], n, &mut self.estimates[..n])?;
                }
            }
            Engine::Split(s) => {
                let perception = &self.perception;
                let windows = self
                    .ids
                    .iter()
                    .filter_map(|&(id, ..)| perception.windows().find(|w| w.track_id == id));
                let done = s.run(
                    windows,
                    &mut self.scratch,
                    &mut self.loc,
                    &mut self.headings,
                    &mut self.estimates,
                )?;
                debug_assert_eq!(done, n, "every selected window has a cache");
            }
        }
        let t2 = Instant::now();

        // Forget fused shapes of tracks that are gone.
        let ids = &self.ids;
        self.fused.retain(|f| ids.iter().any(|i| i.0 == f.track_id));
        let mut frame = HumanFrame::EMPTY;
        frame.sensor_id = self.sensor_id;
        frame.frame_id = scan.frame_id as u64;
        frame.timestamp_ns = scan
            .timestamp
            .iter()
            .copied()
            .find(|&t| t != 0)
            .unwrap_or(0);
        frame.n_persons = n as u32;
        // The persons are in the frame of the points perception used for this scan.
        frame.set_mount(self.perception.mount());
        for k in 0..n {
            let (id, num_points, confidence, frames) = self.ids[k];
            let mut est = self.estimates[k];
            let rest_pelvis = self.body.rest_joints(&est.betas)[0];
            self.headings[k].to_sensor(&mut est, rest_pelvis);
            // A repeated (not fresh) shape adds no weight: it was fused when estimated.
            let weight = num_points.max(1) as f32 * confidence.max(0.05);
            let weight = if est.betas_fresh { weight } else { 0.0 };
            let betas = self.fuse_betas(id, &est.betas, weight);
            let mut pose: [Mat3; NUM_JOINTS] = [[[0.0; 3]; 3]; NUM_JOINTS];
            for j in 0..NUM_JOINTS {
                pose[j] = sixd_to_matrix(&est.pose6d[j]);
            }
            let l = self.loc[k * t + t - 1];
            let trans = [
                l[0] + est.trans_bias[0],
                l[1] + est.trans_bias[1],
                l[2] + est.trans_bias[2],
            ];
            self.body.forward(&pose, &betas, trans, &mut self.body_out);
            let p = &mut frame.persons[k];
            *p = Person::ZERO;
            p.track_id = id;
            p.num_points = num_points;
            p.confidence = confidence;
            p.window_frames = frames;
            for j in 0..NUM_JOINTS {
                p.pose_aa[j] = matrix_to_axis_angle(&pose[j]);
                for r in 0..3 {
                    p.rotmats[j][r * 3..r * 3 + 3].copy_from_slice(&pose[j][r]);
                }
            }
            p.betas = betas;
            p.translation = trans;
            p.joints = self.body_out.joints;
        }
        self.frame = frame;
        let t3 = Instant::now();
        self.latency.perception.record((t1 - t0).as_nanos() as u64);
        self.latency.infer.record((t2 - t1).as_nanos() as u64);
        self.latency.body.record((t3 - t2).as_nanos() as u64);
        Ok(&self.frame)
    }

    /// The one-file path: every window sampled in full and turned into its own heading.
    fn whole_windows(
        perception: &Perception,
        ids: &[(u32, u32, f32, u32)],
        t: usize,
        scratch: &mut FpsScratch,
        input: &mut [[f32; 3]],
        loc_all: &mut [[f32; 3]],
        headings: &mut [Heading],
    ) {
        for (k, &(id, ..)) in ids.iter().enumerate() {
            let Some(w) = perception.windows().find(|w| w.track_id == id) else {
                continue;
            };
            // A young track has fewer than T frames: its oldest frame stands in for the rest.
            let len = w.len();
            let frames =
                (0..t).filter_map(|i| w.frame((i + len).saturating_sub(t)).map(|f| f.points));
            let pts = &mut input[k * t * NUM_FPS..(k + 1) * t * NUM_FPS];
            let loc = &mut loc_all[k * t..(k + 1) * t];
            sample_window(frames, scratch, pts, loc);
            // Into the window's canonical heading frame, as in training.
            let h = Heading::of_window(loc);
            for p in pts.iter_mut() {
                *p = h.to_canonical(*p);
            }
            headings[k] = h;
        }
    }

    fn fuse_betas(&mut self, id: u32, betas: &[f32; NUM_BETAS], weight: f32) -> [f32; NUM_BETAS] {
        let pos = self.fused.iter().position(|f| f.track_id == id);
        let f = match pos {
            Some(i) => &mut self.fused[i],
            None => {
                let entry = FusedBetas {
                    track_id: id,
                    weight: 0.0,
                    betas: [0.0; NUM_BETAS],
                };
                if self.fused.push(entry).is_err() {
                    return *betas;
                }
                let last = self.fused.len() - 1;
                &mut self.fused[last]
            }
        };
        let total = f.weight + weight;
        if total <= 0.0 {
            return *betas;
        }
        for (a, b) in f.betas.iter_mut().zip(betas) {
            *a = (*a * f.weight + b * weight) / total;
        }
        f.weight = total;
        f.betas
    }
}
