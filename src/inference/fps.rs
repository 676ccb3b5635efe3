//! Per-frame preprocessing, identical to training (training/livehps_train/data.py and the
//! "Preprocessing" section of training/README.md): subtract the frame's point mean, then take
//! 256 points by farthest point sampling, or tile when there are fewer.
//!
//! Exactly, for a frame with n points p[0..n):
//! - n == 0: 256 zeros; the frame's mean (`loc`) is copied from the nearest non-empty frame of
//!   the window (earlier first, then later; zeros if every frame is empty);
//! - mean = (sum of the points in stored order, in f64) / n, cast to f32; q[i] = p[i] - mean;
//! - n <= 256: point i is q[i mod n];
//! - n > 256: the first index is 0, d[i] = +inf, and each next index is the argmax of d after
//!   d[i] = min(d[i], (dx*dx + dy*dy) + dz*dz) in f32 against the last index; ties go to the
//!   lowest index.
//!
//! Scratch memory is preallocated for the largest frame; nothing allocates per call.

pub const NUM_FPS: usize = 256;
/// Longest window (frames) the preprocessing handles.
pub const MAX_WINDOW: usize = 256;

/// Scratch for frames of up to `capacity` points.
pub struct FpsScratch {
    q: Vec<[f32; 3]>,
    d: Vec<f32>,
}

impl FpsScratch {
    pub fn new(capacity: usize) -> FpsScratch {
        FpsScratch {
            q: vec![[0.0; 3]; capacity],
            d: vec![0.0; capacity],
        }
    }

    pub fn capacity(&self) -> usize {
        self.q.len()
    }
}

/// The frame's mean, computed as training does.
pub fn frame_mean(points: &[[f32; 3]]) -> [f32; 3] {
    let mut s = [0f64; 3];
    for p in points {
        for k in 0..3 {
            s[k] += p[k] as f64;
        }
    }
    let n = points.len() as f64;
    [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
}

/// Centres and samples one non-empty frame into `out` (256 x 3, row-major); returns the mean.
/// Frames larger than the scratch are truncated to its capacity (the window stage already
/// bounds frames, so this only guards the contract).
pub fn sample_frame(
    points: &[[f32; 3]],
    scratch: &mut FpsScratch,
    out: &mut [[f32; 3]],
) -> Option<[f32; 3]> {
    let n = points.len().min(scratch.capacity());
    if n == 0 {
        return None;
    }
    let points = &points[..n];
    let mean = frame_mean(points);
    let q = &mut scratch.q[..n];
    for (qi, p) in q.iter_mut().zip(points) {
        *qi = [p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]];
    }
    let out = &mut out[..NUM_FPS];
    if n <= NUM_FPS {
        for (i, o) in out.iter_mut().enumerate() {
            *o = q[i % n];
        }
        return Some(mean);
    }
    let d = &mut scratch.d[..n];
    d.fill(f32::INFINITY);
    let mut last = 0usize;
    out[0] = q[0];
    for o in out.iter_mut().skip(1) {
        let c = q[last];
        let mut best = 0usize;
        let mut best_d = f32::NEG_INFINITY;
        for (i, (di, qi)) in d.iter_mut().zip(q.iter()).enumerate() {
            let dx = qi[0] - c[0];
            let dy = qi[1] - c[1];
            let dz = qi[2] - c[2];
            let dd = (dx * dx + dy * dy) + dz * dz;
            if dd < *di {
                *di = dd;
            }
            // Strictly greater: the first maximum wins, as numpy's argmax.
            if *di > best_d {
                best_d = *di;
                best = i;
            }
        }
        last = best;
        *o = q[last];
    }
    Some(mean)
}

/// Preprocesses a window of T frames (oldest first) into `points` (T x 256 x 3) and `loc`
/// (T means). Returns how many frames were non-empty.
pub fn sample_window<'a>(
    frames: impl Iterator<Item = &'a [[f32; 3]]>,
    scratch: &mut FpsScratch,
    points: &mut [[f32; 3]],
    loc: &mut [[f32; 3]],
) -> usize {
    let t = loc.len().min(MAX_WINDOW);
    let mut valid = 0usize;
    let mut have = [false; MAX_WINDOW];
    let mut k = 0;
    for (i, f) in frames.take(t).enumerate() {
        let out = &mut points[i * NUM_FPS..(i + 1) * NUM_FPS];
        match sample_frame(f, scratch, out) {
            Some(m) => {
                loc[i] = m;
                have[i] = true;
                valid += 1;
            }
            None => {
                out.fill([0.0; 3]);
                loc[i] = [0.0; 3];
            }
        }
        k = i + 1;
    }
    // Frames past the iterator's end are empty too.
    for i in k..t {
        points[i * NUM_FPS..(i + 1) * NUM_FPS].fill([0.0; 3]);
        loc[i] = [0.0; 3];
    }
    fill_empty_locs(&mut loc[..t], &have[..t]);
    valid
}

/// The means of empty frames (`have[i]` false): the nearest earlier non-empty frame's, else
/// the first later one's; untouched when every frame or none is empty.
pub fn fill_empty_locs(loc: &mut [[f32; 3]], have: &[bool]) {
    let t = loc.len().min(have.len());
    let valid = have[..t].iter().filter(|h| **h).count();
    if valid > 0 && valid < t {
        let first_valid = (0..t).find(|&i| have[i]).unwrap_or(0);
        let mut last_valid: Option<usize> = None;
        for i in 0..t {
            if have[i] {
                last_valid = Some(i);
            } else {
                loc[i] = loc[last_valid.unwrap_or(first_valid)];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn few_points_are_centred_and_tiled_in_order() {
        let pts = [[1.0, 2.0, 3.0], [3.0, 2.0, 1.0], [2.0, 5.0, 2.0]];
        let mut s = FpsScratch::new(16);
        let mut out = vec![[9.0; 3]; NUM_FPS];
        let m = sample_frame(&pts, &mut s, &mut out).unwrap();
        assert_eq!(m, [2.0, 3.0, 2.0]);
        assert_eq!(out[0], [-1.0, -1.0, 1.0]);
        assert_eq!(out[1], [1.0, -1.0, -1.0]);
        assert_eq!(out[2], [0.0, 2.0, 0.0]);
        assert_eq!(out[3], out[0]);
        assert_eq!(out[255], out[0]); // 255 mod 3 == 0
    }

    #[test]
    fn fps_picks_the_farthest_point_each_time_with_lowest_index_ties() {
        // 300 points on a line: after index 0 (x=0), the farthest is the far end (x=299), then
        // the middle, and so on; all distinct, so the result must be a permutation prefix.
        let pts: Vec<[f32; 3]> = (0..300).map(|i| [i as f32, 0.0, 0.0]).collect();
        let mut s = FpsScratch::new(512);
        let mut out = vec![[0.0; 3]; NUM_FPS];
        let m = sample_frame(&pts, &mut s, &mut out).unwrap();
        assert_eq!(m[0], 149.5);
        let xs: Vec<f32> = out.iter().map(|p| p[0] + 149.5).collect();
        assert_eq!(&xs[..3], &[0.0, 299.0, 149.0]);
        let mut sorted = xs.clone();
        sorted.sort_by(f32::total_cmp);
        sorted.dedup();
        assert_eq!(sorted.len(), NUM_FPS, "no point is taken twice");
        // Ties: two points equally far from index 0: the lower index wins.
        let mut pts = vec![[0.0f32, 0.0, 0.0]; 257];
        pts[5] = [1.0, 0.0, 0.0];
        pts[9] = [-1.0, 0.0, 0.0];
        sample_frame(&pts, &mut s, &mut out).unwrap();
        let m = frame_mean(&pts);
        assert_eq!(out[1], [1.0 - m[0], -m[1], -m[2]]);
    }

    #[test]
    fn empty_frames_borrow_the_nearest_earlier_mean() {
        let a = [[1.0f32, 1.0, 1.0]];
        let b = [[3.0f32, 3.0, 3.0]];
        let empty: [[f32; 3]; 0] = [];
        let frames: [&[[f32; 3]]; 4] = [&empty, &a, &empty, &b];
        let mut s = FpsScratch::new(8);
        let mut pts = vec![[0.0; 3]; 4 * NUM_FPS];
        let mut loc = vec![[0.0; 3]; 4];
        assert_eq!(
            sample_window(frames.into_iter(), &mut s, &mut pts, &mut loc),
            2
        );
        assert_eq!(loc, vec![[1.0; 3], [1.0; 3], [1.0; 3], [3.0; 3]]);
        assert!(pts[..NUM_FPS].iter().all(|p| *p == [0.0; 3]));
    }
}
