//! Per-track windows of the last T frames of points: what the network reads. Storage is one
//! preallocated pool (T frames x a fixed point capacity per track slot), reused when a slot's
//! track dies, so pushing a frame never allocates.

/// What is known of one frame of a track's window.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FrameMeta {
    pub frame_id: u32,
    pub timestamp_ns: u64,
    /// Points stored for this frame (at most the capacity).
    pub len: u32,
    /// Points the person had before downsampling.
    pub raw_len: u32,
    /// Fewer than `window_min_points` points (occluded, or missed and coasting).
    pub too_few: bool,
}

/// One frame of a window, as the inference stage reads it.
#[derive(Debug, Clone, Copy)]
pub struct WindowFrame<'a> {
    /// The person's points this frame (metres, sensor frame; not centred).
    pub points: &'a [[f32; 3]],
    pub frame_id: u32,
    pub timestamp_ns: u64,
    pub raw_len: u32,
    pub too_few: bool,
}

/// A read-only view of one track's window, oldest frame first.
#[derive(Debug, Clone, Copy)]
pub struct TrackWindow<'a> {
    pub track_id: u32,
    meta: &'a [FrameMeta],
    points: &'a [[f32; 3]],
    head: usize,
    len: usize,
    cap: usize,
}

impl<'a> TrackWindow<'a> {
    /// Frames held (at most T).
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// T, the frames a full window holds.
    pub fn frames_capacity(&self) -> usize {
        self.meta.len()
    }

    /// Whether T frames are held.
    pub fn is_full(&self) -> bool {
        self.len == self.meta.len()
    }

    /// Most points a frame holds.
    pub fn points_capacity(&self) -> usize {
        self.cap
    }

    /// Frame `i`, 0 the oldest, `len() - 1` the newest.
    pub fn frame(&self, i: usize) -> Option<WindowFrame<'a>> {
        if i >= self.len {
            return None;
        }
        let t = self.meta.len();
        let slot = (self.head + t - self.len + i) % t;
        let m = &self.meta[slot];
        let base = slot * self.cap;
        Some(WindowFrame {
            points: &self.points[base..base + m.len as usize],
            frame_id: m.frame_id,
            timestamp_ns: m.timestamp_ns,
            raw_len: m.raw_len,
            too_few: m.too_few,
        })
    }

    /// All frames, oldest first.
    pub fn frames(&self) -> impl Iterator<Item = WindowFrame<'a>> + '_ {
        (0..self.len).filter_map(|i| self.frame(i))
    }

    /// The newest frame.
    pub fn latest(&self) -> Option<WindowFrame<'a>> {
        self.len.checked_sub(1).and_then(|i| self.frame(i))
    }
}

/// Window storage for `slots` tracks.
pub struct WindowPool {
    frames: usize,
    cap: usize,
    min_points: usize,
    meta: Vec<FrameMeta>,
    points: Vec<[f32; 3]>,
    /// Per slot: next frame to write, and frames held.
    head: Vec<usize>,
    len: Vec<usize>,
}

impl WindowPool {
    pub fn new(slots: usize, frames: usize, cap: usize, min_points: usize) -> WindowPool {
        WindowPool {
            frames,
            cap,
            min_points,
            meta: vec![FrameMeta::default(); slots * frames],
            points: vec![[0.0; 3]; slots * frames * cap],
            head: vec![0; slots],
            len: vec![0; slots],
        }
    }

    /// Empties a slot for a new track.
    pub fn reset(&mut self, slot: usize) {
        self.head[slot] = 0;
        self.len[slot] = 0;
    }

    /// Appends a frame of `n` points given by `point(k)`, k in 0..n; more than the capacity
    /// are downsampled evenly (every n/cap-th, deterministic, so replays are identical).
    pub fn push(
        &mut self,
        slot: usize,
        frame_id: u32,
        timestamp_ns: u64,
        n: usize,
        point: impl Fn(usize) -> [f32; 3],
    ) {
        let f = self.head[slot];
        let m = slot * self.frames + f;
        let base = m * self.cap;
        let keep = n.min(self.cap);
        for j in 0..keep {
            let k = if n > self.cap { j * n / self.cap } else { j };
            self.points[base + j] = point(k);
        }
        self.meta[m] = FrameMeta {
            frame_id,
            timestamp_ns,
            len: keep as u32,
            raw_len: n as u32,
            too_few: n < self.min_points,
        };
        self.head[slot] = (f + 1) % self.frames;
        self.len[slot] = (self.len[slot] + 1).min(self.frames);
    }

    pub fn view(&self, slot: usize, track_id: u32) -> TrackWindow<'_> {
        let t = self.frames;
        TrackWindow {
            track_id,
            meta: &self.meta[slot * t..(slot + 1) * t],
            points: &self.points[slot * t * self.cap..(slot + 1) * t * self.cap],
            head: self.head[slot],
            len: self.len[slot],
            cap: self.cap,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_last_t_frames_oldest_first_and_downsamples() {
        let mut pool = WindowPool::new(2, 4, 8, 3);
        for f in 0..6u32 {
            let n = if f == 5 { 20 } else { f as usize };
            pool.push(1, 100 + f, 1_000 * f as u64, n, |k| {
                [k as f32, f as f32, 0.0]
            });
        }
        let w = pool.view(1, 7);
        assert!(w.is_full());
        let ids: Vec<u32> = w.frames().map(|f| f.frame_id).collect();
        assert_eq!(ids, vec![102, 103, 104, 105]);
        let first = w.frame(0).unwrap();
        assert_eq!(first.points.len(), 2);
        assert!(first.too_few);
        let last = w.latest().unwrap();
        assert_eq!(
            (last.points.len(), last.raw_len, last.too_few),
            (8, 20, false)
        );
        // Even spread over the 20 points: 0, 2, 5, 7, 10, 12, 15, 17.
        assert_eq!(last.points[7][0], 17.0);
        assert_eq!(last.timestamp_ns, 5_000);
        // The other slot is untouched.
        assert!(pool.view(0, 1).is_empty());
        pool.reset(1);
        assert!(pool.view(1, 7).frame(0).is_none());
    }
}
