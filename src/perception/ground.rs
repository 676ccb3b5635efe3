//! Ground removal that follows slopes and uneven ground, plus a polar elevation map that
//! tells each cluster how high it stands.
//!
//! Per image column, walking up from the lowest beam, a point is ground when the step from
//! the previous ground point of that column is flat enough (slope under the limit), or when
//! it lies within the clearance of the remembered ground height (gravel, grass, noise). A ramp is a sequence of gentle steps and stays
//! ground; a body, wall or pole is a steep step and stops it. Columns interrupted by an
//! object resume above it where a point lies on the remembered ground map. The map (azimuth
//! sector x range bin, ground height) is a running mean of ground points, so ground hidden
//! under a person this scan is still known from earlier scans.

use super::config::PerceptionConfig;
use super::mount::Pose;

pub struct GroundModel {
    sectors: usize,
    bin_m: f32,
    bins: usize,
    /// Ground height per cell (m, the points' frame: see `ScanGeometry::to_world`); NaN
    /// where never seen.
    height: Vec<f32>,
    tan_max_slope: f32,
    clearance: f32,
    /// Per image column: the last ground point seen walking up (or NaN x when none yet).
    last: Vec<[f32; 3]>,
    /// Per image-order pixel: its ray's sector (the ray's azimuth is fixed for a mount, so
    /// no atan2 per pixel and scan).
    px_sector: Vec<u16>,
    /// The sensor's height in the points' frame (0 in the sensor frame).
    sensor_z: f32,
    /// Mean ground height near the sensor, and the points behind it.
    mean_z: f32,
    mean_n: u32,
}

/// Weight of a new ground point in its cell's running mean.
const MAP_ALPHA: f32 = 0.2;
/// Cells searched around a cluster when its own cell has no ground yet.
const SEARCH_CELLS: isize = 3;
/// With no map yet, a column's first point this far below the sensor seeds the ground walk.
const SEED_BELOW_SENSOR_M: f32 = -0.3;
/// ... and within this of the mean ground height near the sensor, once that is known.
const SEED_TOLERANCE_M: f32 = 0.35;
/// Ground points nearer than this feed the mean ground height.
const MEAN_RANGE_M: f32 = 15.0;

impl GroundModel {
    /// `w` image columns; `pixel_azimuth(i)`: the azimuth (radians, points' frame) of
    /// image-order pixel `i`'s ray, for `pixels` pixels.
    pub fn new(
        w: usize,
        pixels: usize,
        pixel_azimuth: impl Fn(usize) -> f32,
        cfg: &PerceptionConfig,
    ) -> GroundModel {
        let bins = (cfg.ground_max_range_m / cfg.ground_bin_m).ceil() as usize;
        let sectors = cfg.ground_sectors;
        let px_sector = (0..pixels)
            .map(|i| sector_of(pixel_azimuth(i), sectors) as u16)
            .collect();
        GroundModel {
            px_sector,
            sensor_z: 0.0,
            mean_z: 0.0,
            mean_n: 0,
            sectors: cfg.ground_sectors,
            bin_m: cfg.ground_bin_m,
            bins,
            height: vec![f32::NAN; cfg.ground_sectors * bins],
            tan_max_slope: cfg.ground_max_slope_deg.to_radians().tan(),
            clearance: cfg.ground_clearance_m,
            last: vec![[f32::NAN; 3]; w],
        }
    }

    /// Takes a new slope limit and clearance (SIGHUP); the grid stays.
    pub fn set_tunables(&mut self, cfg: &PerceptionConfig) {
        self.tan_max_slope = cfg.ground_max_slope_deg.to_radians().tan();
        self.clearance = cfg.ground_clearance_m;
    }

    /// A new mount: the rays' azimuths (as in `new`), the sensor's height, and the map's
    /// heights moved by `delta` (old frame -> new frame). Each cell keeps its place and
    /// takes the height its centre's ground point has in the new frame: exact for a change
    /// of height, close for the small turns of a refined estimate. Allocates nothing.
    pub fn set_mount(&mut self, pixel_azimuth: impl Fn(usize) -> f32, sensor_z: f32, delta: &Pose) {
        let sectors = self.sectors;
        for (i, s) in self.px_sector.iter_mut().enumerate() {
            *s = sector_of(pixel_azimuth(i), sectors) as u16;
        }
        self.sensor_z = sensor_z;
        let tau = std::f32::consts::TAU;
        for s in 0..self.sectors {
            let az = (s as f32 + 0.5) / self.sectors as f32 * tau - std::f32::consts::PI;
            let (sn, cs) = az.sin_cos();
            for b in 0..self.bins {
                let z = &mut self.height[s * self.bins + b];
                if z.is_finite() {
                    let r = (b as f32 + 0.5) * self.bin_m;
                    *z = delta.apply([r * cs, r * sn, *z])[2];
                }
            }
        }
        if self.mean_n > 0 {
            self.mean_z = delta.apply([0.0, 0.0, self.mean_z])[2];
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

    /// The ground height under (x, y): its cell, the nearest known cell within a few, or
    /// the mean near the sensor.
    pub fn height_at(&self, x: f32, y: f32) -> Option<f32> {
        let (s, b) = self.cell(x, y)?;
        let h = self.height[s * self.bins + b];
        if h.is_finite() {
            return Some(h);
        }
        for d in 1..=SEARCH_CELLS {
            for (ds, db) in [
                (0, -d),
                (0, d),
                (-d, 0),
                (d, 0),
                (-d, -d),
                (d, -d),
                (-d, d),
                (d, d),
            ] {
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
        // Inside the ring the lowest beam never reaches, or nothing seen nearby yet: the
        // mean ground height near the sensor.
        (self.mean_n > 0).then_some(self.mean_z)
    }

    /// Labels ground pixels of an image-order scan (`points`, h x w, zero = no return) into
    /// `ground`, and updates the elevation map with them, except for pixels marked in
    /// `keep_out` (foreground: a person's feet must not raise the map under them).
    pub fn label(
        &mut self,
        w: usize,
        h: usize,
        points: &[[f32; 3]],
        keep_out: Option<&[bool]>,
        ground: &mut [bool],
    ) {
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
                let rxy = (p[0] * p[0] + p[1] * p[1]).sqrt();
                let steps_flat = !prev[0].is_nan() && {
                    // Ground recedes as the beams rise: the step must go outwards, and
                    // gently. A vertical surface (a body, a wall) steps up in place, which
                    // no noise turns into an outward gentle step for long.
                    let dr = rxy - (prev[0] * prev[0] + prev[1] * prev[1]).sqrt();
                    dr > 0.0 && (p[2] - prev[2]).abs() <= self.tan_max_slope * dr
                };
                let bin = ((rxy / self.bin_m) as usize).min(self.bins);
                let cell = self.px_sector[i] as usize * self.bins + bin;
                let map = if bin < self.bins {
                    self.height[cell]
                } else {
                    f32::NAN
                };
                let fg = keep_out.is_some_and(|k| k[i]);
                // A foreground point over known ground is judged by its height alone: far
                // out, beams hit the ground metres apart, so a foot 15 cm up is a "gentle
                // step" from the ground hit in front of it.
                // (Foreground is a few thousand pixels, so the neighbour search is cheap.)
                let fg_ground = if fg { self.height_at(p[0], p[1]) } else { None };
                // No map here: a column's first point seeds the walk if it is below the
                // sensor and near the ground seen elsewhere (not a person's leg where the
                // near ground is out of the beams' reach).
                let seeds = !map.is_finite()
                    && prev[0].is_nan()
                    && p[2] < self.sensor_z + SEED_BELOW_SENSOR_M
                    && (self.mean_n == 0 || (p[2] - self.mean_z).abs() <= SEED_TOLERANCE_M);
                let on_map = map.is_finite() && (p[2] - map).abs() <= self.clearance;
                let is_ground = match fg_ground {
                    Some(z) => (p[2] - z).abs() <= self.clearance,
                    None => steps_flat || seeds || on_map,
                };
                if !is_ground {
                    continue;
                }
                ground[i] = true;
                self.last[c] = p;
                // Only what the walk itself established feeds the map. A point accepted for
                // lying within the clearance of the map would let the map climb a wall or a
                // pole: each accepted point raises the cell a little, which accepts the next
                // beam up (measured: the walkway's wall and pole became "ground" up to 1.8
                // m within a few seconds, and people passing them lost their feet to it).
                if bin < self.bins && !fg && (steps_flat || seeds) {
                    let z = &mut self.height[cell];
                    *z = if z.is_finite() {
                        *z + MAP_ALPHA * (p[2] - *z)
                    } else {
                        p[2]
                    };
                    if rxy < MEAN_RANGE_M {
                        self.mean_n = self.mean_n.saturating_add(1);
                        let a = (1.0 / self.mean_n as f32).max(MAP_ALPHA * 0.01);
                        self.mean_z += a * (p[2] - self.mean_z);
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
        let mut g = GroundModel::new(1, h, |_| 0.0, &cfg);
        let mut ground = vec![false; h];
        g.label(1, h, &pts, None, &mut ground);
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
