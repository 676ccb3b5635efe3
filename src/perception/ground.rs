//! Ground removal that follows slopes and uneven ground, plus a polar elevation map that
//! tells each cluster how high it stands.
//!
//! Per image column, walking up from the lowest beam, a point is ground when the step from
//! the previous ground point of that column is flat enough (slope under the limit) or tiny
//! (under the clearance: gravel, grass). A ramp is a sequence of gentle steps and stays
//! ground; a body, wall or pole is a steep step and stops it. Columns interrupted by an
//! object resume above it where a point lies on the remembered ground map. The map (azimuth
//! sector x range bin, ground height) is a running mean of ground points, so ground hidden
//! under a person this scan is still known from earlier scans.

use super::config::PerceptionConfig;

pub struct GroundModel {
    sectors: usize,
    bin_m: f32,
    bins: usize,
    /// Ground height per cell (m, sensor frame); NaN where never seen.
    height: Vec<f32>,
    tan_max_slope: f32,
    clearance: f32,
    /// Per image column: the last ground point seen walking up (or NaN x when none yet).
    last: Vec<[f32; 3]>,
    /// Per image column: its sector (the column's azimuth is fixed, so no atan2 per pixel).
    col_sector: Vec<u16>,
}

/// Weight of a new ground point in its cell's running mean.
const MAP_ALPHA: f32 = 0.2;
/// Cells searched around a cluster when its own cell has no ground yet.
const SEARCH_CELLS: isize = 3;
/// With no map yet, a column's first point this far below the sensor seeds the ground walk.
const SEED_BELOW_SENSOR_M: f32 = -0.3;

impl GroundModel {
    /// `col_azimuth(c)`: the azimuth (radians) of image column `c`.
    pub fn new(w: usize, col_azimuth: impl Fn(usize) -> f32, cfg: &PerceptionConfig) -> GroundModel {
        let bins = (cfg.ground_max_range_m / cfg.ground_bin_m).ceil() as usize;
        let sectors = cfg.ground_sectors;
        let col_sector = (0..w).map(|c| sector_of(col_azimuth(c), sectors) as u16).collect();
        GroundModel {
            col_sector,
            sectors: cfg.ground_sectors,
            bin_m: cfg.ground_bin_m,
            bins,
            height: vec![f32::NAN; cfg.ground_sectors * bins],
            tan_max_slope: cfg.ground_max_slope_deg.to_radians().tan(),
            clearance: cfg.ground_clearance_m,
            last: vec![[f32::NAN; 3]; w],
        }
    }

    fn cell(&self, x: f32, y: f32) -> Option<(usize, usize)> {
        let r = (x * x + y * y).sqrt();
        let bin = (r / self.bin_m) as usize;
        if bin >= self.bins || !r.is_finite() {
            return None;
        }
        Some((sector_of(y.atan2(x), self.sectors), bin))
    }

    fn bin(&self, x: f32, y: f32) -> Option<usize> {
        let bin = ((x * x + y * y).sqrt() / self.bin_m) as usize;
        (bin < self.bins).then_some(bin)
    }

    /// The ground height under (x, y): its cell, or the nearest known cell within a few.
    pub fn height_at(&self, x: f32, y: f32) -> Option<f32> {
        let (s, b) = self.cell(x, y)?;
        let h = self.height[s * self.bins + b];
        if h.is_finite() {
            return Some(h);
        }
        for d in 1..=SEARCH_CELLS {
            for (ds, db) in [(0, -d), (0, d), (-d, 0), (d, 0), (-d, -d), (d, -d), (-d, d), (d, d)] {
                let ss = (s as isize + ds).rem_euclid(self.sectors as isize) as usize;
                let bb = b as isize + db;
                if bb < 0 || bb >= self.bins as isize {
                    continue;
                }
                let h = self.height[ss * self.bins + bb as usize];
                if h.is_finite() {
                    return Some(h);
                }
            }
        }
        None
    }

    /// Labels ground pixels of an image-order scan (`points`, h x w, zero = no return) into
    /// `ground`, and updates the elevation map with them.
    pub fn label(&mut self, w: usize, h: usize, points: &[[f32; 3]], ground: &mut [bool]) {
        self.last.fill([f32::NAN; 3]);
        ground.fill(false);
        // Rows bottom-up (row 0 is the highest beam), columns inner: cache-friendly, with
        // each column's walk kept in `last`.
        for r in (0..h).rev() {
            for c in 0..w {
                let i = r * w + c;
                let p = points[i];
                if p == [0.0; 3] {
                    continue;
                }
                let prev = self.last[c];
                let steps_flat = !prev[0].is_nan() && {
                    let dz = (p[2] - prev[2]).abs();
                    let dxy = ((p[0] - prev[0]).powi(2) + (p[1] - prev[1]).powi(2)).sqrt();
                    dz <= self.clearance || dz <= self.tan_max_slope * dxy
                };
                // The map is consulted only when the walk cannot decide (its cell lookup
                // costs a square root per pixel).
                let is_ground = steps_flat || {
                    let sector = self.col_sector[c] as usize;
                    let map = self.bin(p[0], p[1]).map(|b| self.height[sector * self.bins + b]);
                    match map {
                        Some(z) if z.is_finite() => (p[2] - z).abs() <= self.clearance,
                        // No map here yet: the first point of a column below the sensor
                        // seeds the walk.
                        _ => prev[0].is_nan() && p[2] < SEED_BELOW_SENSOR_M,
                    }
                };
                if is_ground {
                    ground[i] = true;
                    self.last[c] = p;
                    if let Some(b) = self.bin(p[0], p[1]) {
                        let cell = &mut self.height[self.col_sector[c] as usize * self.bins + b];
                        *cell = if cell.is_finite() { *cell + MAP_ALPHA * (p[2] - *cell) } else { p[2] };
                    }
                }
            }
        }
    }
}

fn sector_of(azimuth: f32, sectors: usize) -> usize {
    let a = (azimuth + std::f32::consts::PI) / std::f32::consts::TAU;
    ((a * sectors as f32) as usize).min(sectors - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A column of points: ground along a slope up to `x_obj`, then a vertical object.
    fn column(slope: f32, x_obj: f32) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        let mut x = 1.0f32;
        while x < x_obj {
            pts.push([x, 0.0, -1.5 + slope * x]);
            x *= 1.15;
        }
        for k in 0..6 {
            pts.push([x_obj, 0.0, -1.5 + slope * x_obj + 0.3 * k as f32]);
        }
        pts
    }

    #[test]
    fn ramp_is_ground_and_the_object_on_it_is_not() {
        let cfg = PerceptionConfig::default();
        // A 15% ramp (8.5 degrees) rising away from the sensor; the object at 8 m.
        let col = column(0.15, 8.0);
        let h = col.len();
        // One column wide image: rows top-down, so reverse the bottom-up column.
        let pts: Vec<[f32; 3]> = col.iter().rev().copied().collect();
        let mut g = GroundModel::new(1, |_| 0.0, &cfg);
        let mut ground = vec![false; h];
        g.label(1, h, &pts, &mut ground);
        let n_obj = 6;
        for (k, is_g) in ground.iter().rev().enumerate() {
            if k < h - n_obj {
                assert!(*is_g, "ramp point {k} not ground");
            } else if k > h - n_obj {
                // The lowest object point touches the ground and may go either way.
                assert!(!*is_g, "object point {k} called ground");
            }
        }
        // The map knows the ramp's height at 5 m: -1.5 + 0.75.
        let z = g.height_at(5.0, 0.0).unwrap();
        assert!((z - (-0.75)).abs() < 0.1, "{z}");
    }
}
