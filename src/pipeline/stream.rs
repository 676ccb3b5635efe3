//! Streaming inference with the split pair (inference::split): each frame is sampled and
//! encoded once, when it enters its track's window, and cached; per scan only the newest-frame
//! head runs, for all tracks as one batch.
//!
//! The network sees each window in a canonical heading frame (heading.rs), and the encoder's
//! features depend on it, so a cached feature is only valid for the heading it was computed
//! in. Each track holds one heading and encodes new frames in it; when the window's own
//! heading has turned more than `tolerance` away from it, the track takes the new heading and
//! encodes its whole window again. With tolerance 0 every output equals the one-file model's
//! on the same window; with a few degrees, the model sees its sensor within that angle of -x
//! (as from a person a few degrees off the window's mean bearing) and re-encodes rarely.
//!
//! A track's shape (betas) is estimated on its first scan and then every `betas_every` scans,
//! by the full head; on the other scans the pose head (the head without the shape block, half
//! its work) runs and the last shape stands. The pipeline fuses only fresh shapes.
//!
//! Every buffer is sized at construction for `max_people` tracks; nothing allocates per scan.

use super::heading::Heading;
use crate::inference::fps::{FpsScratch, NUM_FPS, fill_empty_locs, sample_frame};
use crate::inference::model::{ModelError, NUM_BETAS, TrackEstimate};
use crate::inference::split::SplitNetwork;
use crate::perception::window::TrackWindow;

const NONE: usize = usize::MAX;

/// One cached frame of a track: which frame it is, and whether its features are current.
#[derive(Clone, Copy)]
struct Slot {
    key: Option<(u32, u64)>,
    /// The frame's point mean; None for an empty frame (its points are zeros).
    mean: Option<[f32; 3]>,
    encoded: bool,
}

struct TrackCache {
    track_id: Option<u32>,
    heading: Option<Heading>,
    slots: Vec<Slot>,
    /// Per slot: 256 sampled points, centred, sensor frame.
    points: Vec<[f32; 3]>,
    /// Per slot: the encoder's frame feature (C).
    features: Vec<f32>,
    /// The newest frame's point tokens (256 x d), and which slot they came from.
    tokens: Vec<f32>,
    tokens_slot: usize,
    /// Per window frame (oldest first, at most T): its slot.
    window: Vec<usize>,
    live: Vec<bool>,
    /// The last estimated shape, and scans since (NONE: never).
    betas: [f32; NUM_BETAS],
    betas_age: usize,
}

impl TrackCache {
    fn new(t: usize, c: usize, d: usize) -> TrackCache {
        TrackCache {
            track_id: None,
            heading: None,
            slots: vec![
                Slot {
                    key: None,
                    mean: None,
                    encoded: false,
                };
                t
            ],
            points: vec![[0.0; 3]; t * NUM_FPS],
            features: vec![0.0; t * c],
            tokens: vec![0.0; NUM_FPS * d],
            tokens_slot: NONE,
            window: Vec::with_capacity(t),
            live: vec![false; t],
            betas: [0.0; NUM_BETAS],
            betas_age: NONE,
        }
    }

    fn reset(&mut self, id: u32) {
        self.track_id = Some(id);
        self.heading = None;
        self.slots.iter_mut().for_each(|s| {
            *s = Slot {
                key: None,
                mean: None,
                encoded: false,
            }
        });
        self.tokens_slot = NONE;
        self.window.clear();
        self.betas_age = NONE;
    }

    /// Matches the window's frames to slots, sampling the frames not seen before.
    fn take_window(&mut self, w: &TrackWindow, scratch: &mut FpsScratch) {
        let t = self.slots.len();
        let len = w.len().min(t);
        let first = w.len() - len;
        self.live.fill(false);
        self.window.clear();
        for i in 0..len {
            let s = w.frame(first + i).and_then(|f| {
                let key = Some((f.frame_id, f.timestamp_ns));
                self.slots.iter().position(|s| s.key == key)
            });
            if let Some(s) = s {
                self.live[s] = true;
            }
            self.window.push(s.unwrap_or(NONE));
        }
        for i in 0..len {
            if self.window[i] != NONE {
                continue;
            }
            let Some(f) = w.frame(first + i) else {
                continue;
            };
            let Some(s) = self.live.iter().position(|l| !l) else {
                continue;
            };
            self.live[s] = true;
            self.window[i] = s;
            let out = &mut self.points[s * NUM_FPS..(s + 1) * NUM_FPS];
            let mean = sample_frame(f.points, scratch, out);
            if mean.is_none() {
                out.fill([0.0; 3]);
            }
            self.slots[s] = Slot {
                key: Some((f.frame_id, f.timestamp_ns)),
                mean,
                encoded: false,
            };
        }
    }

    /// The slot of window position `i` of T (a young track's oldest frame fills the front).
    fn slot_at(&self, i: usize, t: usize) -> usize {
        let len = self.window.len();
        self.window[(i + len).saturating_sub(t).min(len - 1)]
    }
}

pub struct Streamer {
    net: SplitNetwork,
    caches: Vec<TrackCache>,
    /// Which cache each of this scan's tracks uses.
    assigned: Vec<usize>,
    /// cos of the heading tolerance: below it a track re-encodes its window.
    min_cos: f32,
    /// A track's shape is estimated every `betas_every` scans (with the pose head loaded).
    betas_every: usize,
    /// This scan's tracks, those due for a shape first: head rows -> track index.
    order: Vec<usize>,
    head_out: Vec<TrackEstimate>,
    have: Vec<bool>,
    /// Frames to encode this scan: (cache, slot), and the encoder's batch buffers.
    queue: Vec<(usize, usize)>,
    enc_points: Vec<[f32; 3]>,
    enc_features: Vec<f32>,
    enc_tokens: Vec<f32>,
    head_features: Vec<f32>,
    head_tokens: Vec<f32>,
    /// Frames encoded, and tracks whose shape was estimated, in the last scan (for benchmarks
    /// and tests).
    pub encoded_last: usize,
    pub shapes_last: usize,
}

impl Streamer {
    pub fn new(
        net: SplitNetwork,
        max_people: usize,
        tolerance_deg: f32,
        betas_every: usize,
    ) -> Streamer {
        let (t, c, d) = (net.window(), net.feature_dim(), net.token_dim());
        let m = net.max_frames();
        Streamer {
            caches: (0..max_people).map(|_| TrackCache::new(t, c, d)).collect(),
            assigned: Vec::with_capacity(max_people),
            min_cos: tolerance_deg.max(0.0).to_radians().cos(),
            betas_every: if net.has_pose_head() {
                betas_every.max(1)
            } else {
                1
            },
            order: Vec::with_capacity(max_people),
            head_out: vec![TrackEstimate::ZERO; max_people],
            have: vec![false; t],
            queue: Vec::with_capacity(max_people * t),
            enc_points: vec![[0.0; 3]; m * NUM_FPS],
            enc_features: vec![0.0; m * c],
            enc_tokens: vec![0.0; m * NUM_FPS * d],
            head_features: vec![0.0; max_people * t * c],
            head_tokens: vec![0.0; max_people * NUM_FPS * d],
            encoded_last: 0,
            shapes_last: 0,
            net,
        }
    }

    pub fn window(&self) -> usize {
        self.net.window()
    }

    /// Estimates the newest frame of each window in `windows` (at most max_people, none
    /// empty). Writes each window's T frame means into `loc` (n x T, as sample_window does),
    /// the heading its points were turned by into `headings`, and the estimate into `out`.
    pub fn run<'a>(
        &mut self,
        windows: impl Iterator<Item = TrackWindow<'a>> + Clone,
        scratch: &mut FpsScratch,
        loc: &mut [[f32; 3]],
        headings: &mut [Heading],
        out: &mut [TrackEstimate],
    ) -> Result<usize, ModelError> {
        let t = self.net.window();
        // Caches of tracks that are gone are free again.
        for c in self.caches.iter_mut() {
            if let Some(id) = c.track_id
                && !windows.clone().any(|w| w.track_id == id)
            {
                c.track_id = None;
            }
        }
        self.assigned.clear();
        self.queue.clear();
        for (k, w) in windows.enumerate() {
            if k == self.caches.len() {
                break;
            }
            let ci = match self
                .caches
                .iter()
                .position(|c| c.track_id == Some(w.track_id))
            {
                Some(ci) => ci,
                None => {
                    let Some(ci) = self.caches.iter().position(|c| c.track_id.is_none()) else {
                        break;
                    };
                    self.caches[ci].reset(w.track_id);
                    ci
                }
            };
            self.assigned.push(ci);
            let c = &mut self.caches[ci];
            c.take_window(&w, scratch);
            let loc = &mut loc[k * t..(k + 1) * t];
            for i in 0..t {
                let m = c.slots[c.slot_at(i, t)].mean;
                loc[i] = m.unwrap_or([0.0; 3]);
                self.have[i] = m.is_some();
            }
            fill_empty_locs(loc, &self.have);
            let h = Heading::of_window(loc);
            let keep = c.heading.filter(|g| g.c * h.c + g.s * h.s >= self.min_cos);
            if keep.is_none() {
                c.heading = Some(h);
                c.slots.iter_mut().for_each(|s| s.encoded = false);
            }
            headings[k] = c.heading.unwrap_or(h);
            // The newest frame's tokens must be its own, in the current heading.
            let newest = c.window[c.window.len() - 1];
            if c.tokens_slot != newest {
                c.slots[newest].encoded = false;
            }
            // A window's frames sit in distinct slots: each is queued at most once.
            for &s in c.window.iter() {
                if !c.slots[s].encoded {
                    self.queue.push((ci, s));
                }
            }
        }
        self.encode_queue()?;
        let n = self.assigned.len();
        // Rows of the head: the tracks due for a shape estimate first, then the rest.
        let every = self.betas_every;
        let due = |c: &TrackCache| c.betas_age == NONE || c.betas_age + 1 >= every;
        self.order.clear();
        self.order
            .extend((0..n).filter(|&k| due(&self.caches[self.assigned[k]])));
        let n_due = self.order.len();
        self.shapes_last = n_due;
        self.order
            .extend((0..n).filter(|&k| !due(&self.caches[self.assigned[k]])));
        let (c_dim, td) = (self.net.feature_dim(), self.net.token_dim() * NUM_FPS);
        for (r, &k) in self.order.iter().enumerate() {
            let c = &self.caches[self.assigned[k]];
            for i in 0..t {
                let s = c.slot_at(i, t);
                self.head_features[(r * t + i) * c_dim..(r * t + i + 1) * c_dim]
                    .copy_from_slice(&c.features[s * c_dim..(s + 1) * c_dim]);
            }
            self.head_tokens[r * td..(r + 1) * td].copy_from_slice(&c.tokens);
        }
        for (from, to, betas) in [(0, n_due, true), (n_due, n, false)] {
            if to > from {
                self.net.head(
                    &self.head_features[from * t * c_dim..to * t * c_dim],
                    &self.head_tokens[from * td..to * td],
                    to - from,
                    betas,
                    &mut self.head_out[from..to],
                )?;
            }
        }
        for (r, &k) in self.order.iter().enumerate() {
            let c = &mut self.caches[self.assigned[k]];
            let mut e = self.head_out[r];
            if e.betas_fresh {
                c.betas = e.betas;
                c.betas_age = 0;
            } else {
                e.betas = c.betas;
                c.betas_age = c.betas_age.saturating_add(1);
            }
            out[k] = e;
        }
        Ok(n)
    }

    /// Encodes the queued frames in the encoder's largest batches.
    fn encode_queue(&mut self) -> Result<(), ModelError> {
        let (c_dim, td) = (self.net.feature_dim(), self.net.token_dim() * NUM_FPS);
        let m = self.net.max_frames();
        self.encoded_last = self.queue.len();
        let mut done = 0;
        while done < self.queue.len() {
            let chunk = &self.queue[done..(done + m).min(self.queue.len())];
            for (j, &(ci, s)) in chunk.iter().enumerate() {
                let c = &self.caches[ci];
                let h = c.heading.unwrap_or(Heading::IDENTITY);
                let src = &c.points[s * NUM_FPS..(s + 1) * NUM_FPS];
                for (d, p) in self.enc_points[j * NUM_FPS..(j + 1) * NUM_FPS]
                    .iter_mut()
                    .zip(src)
                {
                    *d = h.to_canonical(*p);
                }
            }
            let k = chunk.len();
            self.net.encode(
                &self.enc_points[..k * NUM_FPS],
                k,
                &mut self.enc_features[..k * c_dim],
                &mut self.enc_tokens[..k * td],
            )?;
            for (j, &(ci, s)) in chunk.iter().enumerate() {
                let c = &mut self.caches[ci];
                c.features[s * c_dim..(s + 1) * c_dim]
                    .copy_from_slice(&self.enc_features[j * c_dim..(j + 1) * c_dim]);
                c.slots[s].encoded = true;
                if c.window.last() == Some(&s) {
                    c.tokens
                        .copy_from_slice(&self.enc_tokens[j * td..(j + 1) * td]);
                    c.tokens_slot = s;
                }
            }
            done += k;
        }
        Ok(())
    }
}
