//! A top view of tracks over time: each track's centroid path in its own colour, on a grid
//! with 1 m and 10 m lines, the sensor at a white cross.

use crate::cli::CliError;
use crate::viz::canvas::{Canvas, track_colour};
use std::collections::BTreeMap;
use std::path::Path;

/// Pixels per metre, and the largest image side.
const SCALE: f32 = 20.0;
const MAX_SIDE: usize = 2000;

#[derive(Default)]
pub struct TopView {
    paths: BTreeMap<u32, Vec<[f32; 2]>>,
}

impl TopView {
    pub fn add(&mut self, id: u32, xy: [f32; 2]) {
        self.paths.entry(id).or_default().push(xy);
    }

    pub fn write(&self, path: &Path) -> Result<(), CliError> {
        let pts = self.paths.values().flatten();
        let extent = pts.fold(5.0f32, |m, p| m.max(p[0].abs()).max(p[1].abs())) + 2.0;
        let side = ((2.0 * extent * SCALE) as usize).clamp(200, MAX_SIDE);
        let scale = side as f32 / (2.0 * extent);
        let mut cv = Canvas::new(side, side, [16; 3]);
        // x forward is up, y left is left (a map seen from above).
        let to_px = |p: [f32; 2]| {
            (
                (side as f32 / 2.0 - p[1] * scale) as i64,
                (side as f32 / 2.0 - p[0] * scale) as i64,
            )
        };
        let metres = extent as i64;
        for m in -metres..=metres {
            let c = if m % 10 == 0 {
                [70, 70, 70]
            } else {
                [34, 34, 34]
            };
            for k in 0..side as i64 {
                let (x, _) = to_px([0.0, m as f32]);
                let (_, y) = to_px([m as f32, 0.0]);
                cv.put(x, k, c);
                cv.put(k, y, c);
            }
        }
        for (id, path) in &self.paths {
            let c = track_colour(*id);
            let px = |p: [f32; 2]| {
                let (x, y) = to_px(p);
                (x as f32, y as f32)
            };
            for w in path.windows(2) {
                cv.line(px(w[0]), px(w[1]), c, 2);
            }
            if let Some(&first) = path.first() {
                let (x, y) = px(first);
                cv.dot(x, y, 3, c);
            }
        }
        let (cx, cy) = to_px([0.0, 0.0]);
        for d in -6..=6 {
            cv.put(cx + d, cy, [255; 3]);
            cv.put(cx, cy + d, [255; 3]);
        }
        cv.save(path).map_err(CliError)
    }
}
