//! Pictures of a simulated frame for the docs: points from above and the sensor's own view
//! (the destaggered range image), coloured by person.

use super::caster::NONE;
use super::frame::{CARRIED_BASE, GROUND, PERSON_BASE, SceneSim};
use crate::viz::canvas::write_png;
use std::path::Path;

const PALETTE: [[u8; 3]; 10] = [
    [230, 25, 75],
    [60, 180, 75],
    [255, 225, 25],
    [0, 130, 200],
    [245, 130, 48],
    [145, 30, 180],
    [70, 240, 240],
    [240, 50, 230],
    [210, 245, 60],
    [250, 190, 190],
];

fn colour(label: u32, shade: f32) -> [u8; 3] {
    if (PERSON_BASE..CARRIED_BASE).contains(&label) {
        PALETTE[(label - PERSON_BASE) as usize % PALETTE.len()]
    } else if label >= CARRIED_BASE && label != NONE {
        [255, 255, 255]
    } else if label == GROUND {
        let g = (50.0 + 60.0 * shade) as u8;
        [g, g, g]
    } else {
        let g = (90.0 + 110.0 * shade) as u8;
        [g, g, (g as f32 * 0.9) as u8]
    }
}

/// Writes the last simulated frame: `top` (x-y plane over `extent` = [xmin, xmax, ymin,
/// ymax] world metres around the sensor's ground point, `px_per_m`) and `view` (the range
/// image, destaggered, each row drawn `row_scale` times).
pub fn render_frame(
    sim: &SceneSim,
    top: &Path,
    view: &Path,
    extent: [f32; 4],
    px_per_m: f32,
    row_scale: usize,
) -> Result<(), String> {
    let (w, h) = (sim.info.columns_per_frame, sim.info.pixels_per_column);
    let s2w = sim.w2s.inverse();
    let (tw, th) = (
        ((extent[1] - extent[0]) * px_per_m) as usize,
        ((extent[3] - extent[2]) * px_per_m) as usize,
    );
    let mut img = vec![12u8; tw * th * 3];
    // People last so that they draw over the ground.
    for pass in 0..2 {
        for p in 0..w * h {
            let l = sim.returns.label[p];
            let r = sim.returns.pixels[p].range;
            if l == NONE || r == 0 || ((PERSON_BASE..).contains(&l) != (pass == 1)) {
                continue;
            }
            let m = r as f32 * 1e-3;
            let (d, o) = (sim.rays.dir[p], sim.rays.origin[p]);
            let q = s2w.apply([m * d[0] + o[0], m * d[1] + o[1], m * d[2] + o[2]]);
            let x = ((q[0] - extent[0]) * px_per_m) as isize;
            let y = ((extent[3] - q[1]) * px_per_m) as isize;
            let c = colour(l, (q[2] / 3.0).clamp(0.0, 1.0));
            let rad = if pass == 1 { 1 } else { 0 };
            for dy in -rad..=rad {
                for dx in -rad..=rad {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx >= 0 && yy >= 0 && (xx as usize) < tw && (yy as usize) < th {
                        let i = (yy as usize * tw + xx as usize) * 3;
                        img[i..i + 3].copy_from_slice(&c);
                    }
                }
            }
        }
    }
    write_png(top, tw, th, &img)?;
    // The sensor's view: destagger so that a column is one azimuth.
    let shift = &sim.info.pixel_shift_by_row;
    let (vh, mut view_img) = (h * row_scale, vec![0u8; w * h * row_scale * 3]);
    for row in 0..h {
        let s = shift.get(row).copied().unwrap_or(0) as i64;
        for col in 0..w {
            let src = row * w + ((col as i64 - s).rem_euclid(w as i64)) as usize;
            let (l, r) = (sim.returns.label[src], sim.returns.pixels[src].range);
            let c = if l == NONE || r == 0 {
                [0, 0, 0]
            } else {
                colour(l, 1.0 - (r as f32 / 40_000.0).clamp(0.0, 1.0))
            };
            for k in 0..row_scale {
                let i = ((row * row_scale + k) * w + col) * 3;
                view_img[i..i + 3].copy_from_slice(&c);
            }
        }
    }
    write_png(view, w, vh, &view_img)
}
