//! A top view of tracks over time: each track's centroid path in its own colour, on a grid
//! with 1 m and 10 m lines, the sensor at a white cross.

use crate::cli::CliError;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

/// Pixels per metre, and the largest image side.
const SCALE: f32 = 20.0;
const MAX_SIDE: usize = 2000;

#[derive(Default)]
pub struct TopView {
    paths: BTreeMap<u32, Vec<[f32; 2]>>,
}

fn colour(id: u32) -> [u8; 3] {
    // Hues spread by the golden angle so neighbours in id differ.
    let h = (id as f32 * 137.508).rem_euclid(360.0) / 60.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [
        (55.0 + 200.0 * r) as u8,
        (55.0 + 200.0 * g) as u8,
        (55.0 + 200.0 * b) as u8,
    ]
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
        let mut rgb = vec![16u8; side * side * 3];
        let put = |x: i64, y: i64, c: [u8; 3], rgb: &mut Vec<u8>| {
            if x >= 0 && y >= 0 && (x as usize) < side && (y as usize) < side {
                let i = (y as usize * side + x as usize) * 3;
                rgb[i..i + 3].copy_from_slice(&c);
            }
        };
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
                put(x, k, c, &mut rgb);
                put(k, y, c, &mut rgb);
            }
        }
        for (id, path) in &self.paths {
            let c = colour(*id);
            for w in path.windows(2) {
                let (a, b) = (to_px(w[0]), to_px(w[1]));
                let steps = (a.0 - b.0).abs().max((a.1 - b.1).abs()).max(1);
                for s in 0..=steps {
                    let x = a.0 + (b.0 - a.0) * s / steps;
                    let y = a.1 + (b.1 - a.1) * s / steps;
                    for d in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        put(x + d.0, y + d.1, c, &mut rgb);
                    }
                }
            }
            if let Some(&first) = path.first() {
                let (x, y) = to_px(first);
                for dx in -3..=3 {
                    for dy in -3..=3 {
                        put(x + dx, y + dy, c, &mut rgb);
                    }
                }
            }
        }
        let (cx, cy) = to_px([0.0, 0.0]);
        for d in -6..=6 {
            put(cx + d, cy, [255; 3], &mut rgb);
            put(cx, cy + d, [255; 3], &mut rgb);
        }
        let err = |e: String| CliError(format!("{}: {e}", path.display()));
        let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
        let mut enc = png::Encoder::new(BufWriter::new(file), side as u32, side as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().map_err(|e| err(e.to_string()))?;
        w.write_image_data(&rgb).map_err(|e| err(e.to_string()))
    }
}
