//! The scan seen as a picture: pixels in image order (destaggered, so that a pixel's
//! neighbours in the array are its neighbours in space), each with its ray and its point.
//!
//! Scans arrive staggered (columns in measurement order, each beam at its own azimuth
//! offset). Clustering needs true neighbours, so every per-pixel array of the perception
//! stage is in image order; `staggered[i]` maps back to the scan's index, which is what the
//! outputs (`pixels` of a track) and the simulator's labels use.

use super::mount::Pose;
use crate::ouster::lut::XyzLut;
use crate::ouster::metadata::SensorInfo;

/// Azimuth sectors of the view-floor table (see `ScanGeometry::view_floor`).
const FLOOR_SECTORS: usize = 720;

/// Per-pixel rays in image order, and the scan's points projected into them.
pub struct ScanGeometry {
    pub w: usize,
    pub h: usize,
    /// Image-order pixel -> staggered index into the scan's images.
    pub staggered: Vec<u32>,
    direction: Vec<[f32; 3]>,
    offset: Vec<[f32; 3]>,
    /// The current scan: points (metres; zero for no return), ranges (metres; 0 = none).
    pub points: Vec<[f32; 3]>,
    pub range: Vec<f32>,
    /// Mean angular step between beams (radians), for range-dependent distance tests.
    pub beam_step_rad: f32,
    /// Angular step between columns (radians).
    pub col_step_rad: f32,
    /// Slope (dz per metre outwards) of the lowest beam, sensor frame (the least over the
    /// azimuths of the world frame: see `view_floor`).
    pub lowest_beam_tan: f32,
    /// Sensor frame -> the frame `points` are in (the world frame of docs/frames.md once
    /// the mount is known; identity for the level assumption).
    pub to_world: Pose,
    /// Per azimuth sector (world frame, about the sensor): the least slope of any ray.
    floor_tan: Vec<f32>,
}

impl ScanGeometry {
    /// Rays from the metadata (the user extrinsic applied). Points go into the frame of
    /// `set_mount` (identity until then).
    pub fn new(info: &SensorInfo) -> ScanGeometry {
        let lut = XyzLut::new(info, true);
        let (w, h) = (lut.w, lut.h);
        let mut staggered = Vec::with_capacity(w * h);
        let mut direction = Vec::with_capacity(w * h);
        let mut offset = Vec::with_capacity(w * h);
        for r in 0..h {
            let shift = info.pixel_shift_by_row.get(r).copied().unwrap_or(0);
            for c in 0..w {
                // destagger: image column c holds staggered column c - shift (mod w).
                let sc = (c as i64 - shift as i64).rem_euclid(w as i64) as usize;
                staggered.push((r * w + sc) as u32);
                direction.push(lut.direction(r, sc));
                offset.push(lut.offset(r, sc));
            }
        }
        let alt = &info.beam_altitude_angles;
        let span = match (alt.first(), alt.last()) {
            (Some(a), Some(b)) if h > 1 => (a - b).abs().to_radians() as f32 / (h - 1) as f32,
            _ => 0.01,
        };
        let lowest_beam_tan = direction
            .iter()
            .step_by(w.max(1))
            .map(|d| d[2] / (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-6))
            .fold(f32::INFINITY, f32::min);
        let mut g = ScanGeometry {
            to_world: Pose::IDENTITY,
            floor_tan: vec![0.0; FLOOR_SECTORS],
            lowest_beam_tan: if lowest_beam_tan.is_finite() {
                lowest_beam_tan
            } else {
                -1.0
            },
            w,
            h,
            staggered,
            direction,
            offset,
            points: vec![[0.0; 3]; w * h],
            range: vec![0.0; w * h],
            beam_step_rad: span.max(1e-4),
            col_step_rad: std::f32::consts::TAU / w.max(1) as f32,
        };
        g.fill_floor();
        g
    }

    /// Puts the points in the frame of `to_world` from now on (the current scan's points
    /// too). Allocates nothing.
    pub fn set_mount(&mut self, to_world: Pose) {
        self.to_world = to_world;
        self.fill_floor();
        for i in 0..self.w * self.h {
            let m = self.range[i];
            self.points[i] = if m > 0.0 {
                to_world.apply(self.sensor_point(i))
            } else {
                [0.0; 3]
            };
        }
    }

    fn fill_floor(&mut self) {
        let fallback = self.lowest_beam_tan;
        self.floor_tan.fill(f32::INFINITY);
        for i in 0..self.direction.len() {
            let d = self.to_world.rotate(self.direction[i]);
            let rxy = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-6);
            let s = floor_sector(d[1].atan2(d[0]));
            self.floor_tan[s] = self.floor_tan[s].min(d[2] / rxy);
        }
        // Sectors no ray falls in (a column window) take the nearest one's.
        if self.floor_tan.iter().all(|v| !v.is_finite()) {
            self.floor_tan.fill(fallback);
            return;
        }
        for _ in 0..FLOOR_SECTORS {
            if self.floor_tan.iter().all(|v| v.is_finite()) {
                break;
            }
            for s in 0..FLOOR_SECTORS {
                if !self.floor_tan[s].is_finite() {
                    let l = self.floor_tan[(s + FLOOR_SECTORS - 1) % FLOOR_SECTORS];
                    let r = self.floor_tan[(s + 1) % FLOOR_SECTORS];
                    let v = l.min(r);
                    if v.is_finite() {
                        self.floor_tan[s] = v;
                    }
                }
            }
        }
    }

    /// The sensor's position in the points' frame.
    #[inline(always)]
    pub fn sensor_pos(&self) -> [f32; 3] {
        self.to_world.t
    }

    /// The lowest height (points' frame) a ray reaches at ground position (x, y): below it
    /// nothing is seen, so a near person's legs may be out of view.
    pub fn view_floor(&self, x: f32, y: f32) -> f32 {
        let t = self.to_world.t;
        let (dx, dy) = (x - t[0], y - t[1]);
        let rxy = (dx * dx + dy * dy).sqrt();
        t[2] + rxy * self.floor_tan[floor_sector(dy.atan2(dx))]
    }

    /// Squared distance of a point (points' frame) from the sensor.
    #[inline(always)]
    pub fn sensor_dist2(&self, p: [f32; 3]) -> f32 {
        let t = self.to_world.t;
        let d = [p[0] - t[0], p[1] - t[1], p[2] - t[2]];
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    }

    /// This scan's point of an image-order pixel in the sensor frame (zero range: the ray's
    /// origin).
    #[inline(always)]
    pub fn sensor_point(&self, i: usize) -> [f32; 3] {
        let (m, d, o) = (self.range[i], self.direction[i], self.offset[i]);
        [m * d[0] + o[0], m * d[1] + o[1], m * d[2] + o[2]]
    }

    /// Projects a staggered range image (mm) into image-order points and ranges. A range
    /// image of the wrong size leaves no returns rather than panicking.
    pub fn project(&mut self, range_mm: &[u32]) {
        let n = self.w * self.h;
        if range_mm.len() < n {
            self.range.fill(0.0);
            self.points.fill([0.0; 3]);
            return;
        }
        let identity = self.to_world == Pose::IDENTITY;
        for i in 0..n {
            let r = range_mm[self.staggered[i] as usize];
            if r == 0 {
                self.range[i] = 0.0;
                self.points[i] = [0.0; 3];
            } else {
                let m = r as f32 * 1e-3;
                let (d, o) = (self.direction[i], self.offset[i]);
                self.range[i] = m;
                let p = [m * d[0] + o[0], m * d[1] + o[1], m * d[2] + o[2]];
                self.points[i] = if identity { p } else { self.to_world.apply(p) };
            }
        }
    }

    /// The unit ray of an image-order pixel (sensor frame).
    pub fn direction(&self, i: usize) -> [f32; 3] {
        self.direction[i]
    }

    /// The ray origin of an image-order pixel (sensor frame).
    pub fn origin(&self, i: usize) -> [f32; 3] {
        self.offset[i]
    }
}

fn floor_sector(azimuth: f32) -> usize {
    let a = (azimuth + std::f32::consts::PI) / std::f32::consts::TAU;
    ((a * FLOOR_SECTORS as f32) as usize).min(FLOOR_SECTORS - 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::LidarProfile;

    #[test]
    fn image_order_neighbours_share_azimuth() {
        let info = synthetic_sensor("OS-1-64", 64, "1024x10", LidarProfile::Legacy).unwrap();
        let g = ScanGeometry::new(&info);
        // Same image column, different beams: the same azimuth within a column step, which
        // is what destaggering is for (staggered columns differ by several steps).
        let az = |i: usize| {
            let d = g.direction(i);
            d[1].atan2(d[0])
        };
        for c in [0usize, 100, 700] {
            for r in 1..4 {
                let a = az(c);
                let b = az(r * g.w + c);
                let diff = (a - b + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU)
                    - std::f32::consts::PI;
                assert!(diff.abs() < g.col_step_rad, "col {c} row {r}: {diff}");
            }
        }
    }

    #[test]
    fn projection_matches_the_lut() {
        let info = synthetic_sensor("OS-1-32", 32, "512x10", LidarProfile::Legacy).unwrap();
        let mut g = ScanGeometry::new(&info);
        let lut = XyzLut::new(&info, true);
        let range: Vec<u32> = (0..g.w * g.h).map(|i| 1000 + i as u32).collect();
        g.project(&range);
        for i in [0usize, 17, 5000, g.w * g.h - 1] {
            let s = g.staggered[i] as usize;
            let want = lut.point(s / g.w, s % g.w, range[s]);
            assert_eq!(g.points[i], want);
        }
        g.project(&range[..10]);
        assert!(g.range.iter().all(|r| *r == 0.0));
    }
}
