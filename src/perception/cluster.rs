//! Connected components of foreground pixels on the range image, joined by a 3D distance
//! test. Neighbours in the image are near in angle; the distance test separates what is
//! near in angle but far in depth (a person in front of another). The threshold grows with
//! range because neighbouring beams spread apart. One flood fill per component with a
//! preallocated stack: every pixel is visited a bounded number of times, so 2048 x 128 costs
//! a few milliseconds at most.

use super::config::PerceptionConfig;
use super::geometry::ScanGeometry;

/// One component: its pixels are `members[start..start + len]` (image-order indices).
#[derive(Debug, Clone, Copy, Default)]
pub struct Cluster {
    pub start: u32,
    pub len: u32,
    pub min_z: f32,
    pub max_z: f32,
}

/// Rows join across up to this many beam spacings at the range (when that is more than the
/// distance threshold), with depths within the threshold.
const ROW_JOIN_STEPS: f32 = 1.5;

pub struct Clusterer {
    labels: Vec<u32>,
    stack: Vec<u32>,
    /// Pixels of every kept cluster, grouped by cluster.
    pub members: Vec<u32>,
    pub clusters: Vec<Cluster>,
    pub(crate) dist: f32,
    dist_per_m: f32,
    reach: usize,
    min_points: u32,
    max_clusters: usize,
    /// Components found this scan that did not fit in `max_clusters` (reported in stats).
    pub dropped: u32,
}

impl Clusterer {
    /// Takes new distance and size thresholds (SIGHUP); capacities stay.
    pub fn set_tunables(&mut self, cfg: &PerceptionConfig) {
        self.dist = cfg.cluster_dist_m;
        self.dist_per_m = cfg.cluster_dist_per_m;
        self.reach = cfg.cluster_col_reach.max(1);
        self.min_points = cfg.cluster_min_points;
    }

    pub fn new(pixels: usize, cfg: &PerceptionConfig) -> Clusterer {
        Clusterer {
            labels: vec![0; pixels],
            stack: Vec::with_capacity(pixels),
            members: Vec::with_capacity(pixels),
            clusters: Vec::with_capacity(cfg.max_clusters),
            dist: cfg.cluster_dist_m,
            dist_per_m: cfg.cluster_dist_per_m,
            reach: cfg.cluster_col_reach.max(1),
            min_points: cfg.cluster_min_points,
            max_clusters: cfg.max_clusters,
            dropped: 0,
        }
    }

    /// Clusters the pixels with `fg[i]` set.
    pub fn run(&mut self, g: &ScanGeometry, fg: &[bool]) {
        let (w, h) = (g.w, g.h);
        let n = w * h;
        self.labels.fill(0);
        self.members.clear();
        self.clusters.clear();
        self.dropped = 0;
        if fg.len() < n {
            return;
        }
        let mut next_label = 1u32;
        for seed in 0..n {
            if !fg[seed] || self.labels[seed] != 0 {
                continue;
            }
            let label = next_label;
            next_label = next_label.wrapping_add(1).max(1);
            let start = self.members.len();
            self.labels[seed] = label;
            self.stack.clear();
            self.stack.push(seed as u32);
            let (mut min_z, mut max_z) = (f32::INFINITY, f32::NEG_INFINITY);
            while let Some(i) = self.stack.pop() {
                let i = i as usize;
                self.members.push(i as u32);
                let p = g.points[i];
                min_z = min_z.min(p[2]);
                max_z = max_z.max(p[2]);
                let thr = self.dist + self.dist_per_m * g.range[i];
                let thr2 = thr * thr;
                // Across rows the gap between neighbouring beams on a surface facing the
                // sensor is the beam spacing (metadata) at the range: with coarse beams (16
                // or 32 over a wide field of view) more than `thr`, and a body would fall
                // apart into rows. Such a gap joins when the depths differ by at most `thr`.
                let row_thr = thr.max(ROW_JOIN_STEPS * g.beam_step_rad * g.range[i]);
                let rows = [(thr2, row_thr * row_thr), (thr2, 4.0 * row_thr * row_thr)];
                let (r, c) = (i / w, i % w);
                // Same row, up to `reach` columns either side (wrapping: the scan is a
                // full circle); rows above and below, one column either side; two rows
                // away in the same column (bridges a beam with no return).
                let ri = g.range[i];
                let same_row = (thr2, thr2);
                for dc in 1..=self.reach {
                    self.visit(g, fg, label, r * w + (c + dc) % w, p, ri, thr, same_row);
                    self.visit(g, fg, label, r * w + (c + w - dc) % w, p, ri, thr, same_row);
                }
                for dr in [-2isize, -1, 1, 2] {
                    let rr = r as isize + dr;
                    if rr < 0 || rr >= h as isize {
                        continue;
                    }
                    let base = rr as usize * w;
                    let t = rows[(dr.abs() - 1) as usize];
                    self.visit(g, fg, label, base + c, p, ri, thr, t);
                    if dr.abs() == 1 {
                        self.visit(g, fg, label, base + (c + 1) % w, p, ri, thr, t);
                        self.visit(g, fg, label, base + (c + w - 1) % w, p, ri, thr, t);
                    }
                }
            }
            let len = self.members.len() - start;
            if (len as u32) < self.min_points {
                self.members.truncate(start);
            } else if self.clusters.len() >= self.max_clusters {
                self.members.truncate(start);
                self.dropped += 1;
            } else {
                self.clusters.push(Cluster {
                    start: start as u32,
                    len: len as u32,
                    min_z,
                    max_z,
                });
            }
        }
    }

    /// Joins pixel `j` to the cluster when its point is within `thr2.0` (squared) of `p`,
    /// or within `thr2.1` with a range within `depth` of `range_i` (see `ROW_JOIN_STEPS`).
    #[inline]
    #[allow(clippy::too_many_arguments)]
    fn visit(
        &mut self,
        g: &ScanGeometry,
        fg: &[bool],
        label: u32,
        j: usize,
        p: [f32; 3],
        range_i: f32,
        depth: f32,
        thr2: (f32, f32),
    ) {
        if !fg[j] || self.labels[j] != 0 {
            return;
        }
        let q = g.points[j];
        let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
        if d2 <= thr2.0 || (d2 <= thr2.1 && (g.range[j] - range_i).abs() <= depth) {
            self.labels[j] = label;
            self.stack.push(j as u32);
        }
    }

    /// The pixels of a cluster.
    pub fn pixels(&self, c: &Cluster) -> &[u32] {
        &self.members[c.start as usize..(c.start + c.len) as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::LidarProfile;

    /// Two objects at the same azimuth but 2 m apart in depth, and one across the 0/360
    /// seam: three clusters.
    #[test]
    fn depth_separates_and_the_seam_wraps() {
        let info = synthetic_sensor("OS-1-32", 32, "512x10", LidarProfile::Legacy).unwrap();
        let mut g = ScanGeometry::new(&info);
        let (w, h) = (g.w, g.h);
        let mut range = vec![0u32; w * h];
        let mut fg = vec![false; w * h];
        let set = |g: &ScanGeometry,
                   r: usize,
                   c: usize,
                   mm: u32,
                   range: &mut Vec<u32>,
                   fg: &mut Vec<bool>| {
            let i = r * w + c;
            range[g.staggered[i] as usize] = mm;
            fg[i] = true;
        };
        for r in 10..20 {
            for c in 100..106 {
                set(&g, r, c, 5000, &mut range, &mut fg);
            }
            for c in 106..112 {
                set(&g, r, c, 7000, &mut range, &mut fg);
            }
            for c in (0..3).chain(w - 3..w) {
                set(&g, r, c, 6000, &mut range, &mut fg);
            }
        }
        g.project(&range);
        let mut cl = Clusterer::new(w * h, &PerceptionConfig::default());
        cl.run(&g, &fg);
        let mut sizes: Vec<u32> = cl.clusters.iter().map(|c| c.len).collect();
        sizes.sort();
        assert_eq!(sizes, vec![60, 60, 60]);
    }

    /// A 16-beam OS1 puts its beams 2.8 degrees apart: 0.39 m at 8 m, more than the
    /// distance threshold there (0.3 m). A body-sized board 8 m out is still one cluster,
    /// and a wall 1.5 m behind it, seen in the rows above, stays another.
    #[test]
    fn coarse_beams_join_across_rows_but_not_across_depth() {
        let info = synthetic_sensor("OS-1-16", 16, "1024x10", LidarProfile::Legacy).unwrap();
        let mut g = ScanGeometry::new(&info);
        let (w, h) = (g.w, g.h);
        let mut range = vec![0u32; w * h];
        let mut fg = vec![false; w * h];
        // Rows 7..11 (about -2 to -13 degrees): the board; rows 3..7 above it: the wall.
        for r in 3..11 {
            for c in 500..504 {
                let i = r * w + c;
                range[g.staggered[i] as usize] = if r < 7 { 9500 } else { 8000 };
                fg[i] = true;
            }
        }
        g.project(&range);
        let cfg = PerceptionConfig::default();
        let thr = cfg.cluster_dist_m + cfg.cluster_dist_per_m * 8.0;
        assert!(g.beam_step_rad * 8.0 > thr, "the rows are not apart");
        let mut cl = Clusterer::new(w * h, &cfg);
        cl.run(&g, &fg);
        let mut sizes: Vec<u32> = cl.clusters.iter().map(|c| c.len).collect();
        sizes.sort();
        assert_eq!(sizes, vec![16, 16]);
    }
}
