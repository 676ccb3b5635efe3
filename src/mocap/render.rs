//! Contact sheets of retargeted clips: a row of front views over a row of side views of
//! evenly spaced frames. The body's vertices are grey dots, its skeleton red, the BVH
//! skeleton (scaled and placed like the body) blue, the ground a grey line. The views are
//! fixed by the body's heading in the first frame, so turns show.

use super::retarget::Motion;
use crate::body::rotation::mat_vec;
use crate::body::{BodyModel, NUM_JOINTS, SMPL_PARENTS};
use crate::viz::canvas::Canvas;
use std::path::Path;

const CELL_W: usize = 200;
const CELL_H: usize = 300;
/// Pixels per metre: a 2.1 m tall cell above a 20 px margin.
const SCALE: f32 = 130.0;
const GROUND_PX: usize = 20;

/// Draws `columns` evenly spaced frames of `motion` and writes a PNG to `path`.
pub fn contact_sheet(
    model: &BodyModel,
    motion: &Motion,
    columns: usize,
    path: &Path,
) -> Result<(), String> {
    let n = motion.frames.len();
    if n == 0 {
        return Err("the clip has no frames".into());
    }
    let columns = columns.clamp(1, n);
    let mut cv = Canvas::new(CELL_W * columns, CELL_H * 2, [255; 3]);
    // Heading of frame 0: the model's +Z (forward) and +X (left) in the world, flattened.
    let flat = |v: [f32; 3]| {
        let n = (v[0] * v[0] + v[1] * v[1]).sqrt().max(1e-6);
        [v[0] / n, v[1] / n, 0.0]
    };
    let fwd = flat(mat_vec(&motion.frames[0].pose[0], [0.0, 0.0, 1.0]));
    let left = [-fwd[1], fwd[0], 0.0];
    let mut out = model.new_output(true);
    for col in 0..columns {
        let f = if columns == 1 {
            0
        } else {
            col * (n - 1) / (columns - 1)
        };
        let fr = &motion.frames[f];
        model.forward(&fr.pose, &motion.betas, fr.trans, &mut out);
        // Row 0: front view (the body's left on the right); row 1: seen from its left side.
        for (row, axis) in [(0usize, left), (1, fwd)].into_iter() {
            let x0 = (col * CELL_W) as f32 + CELL_W as f32 / 2.0;
            let y0 = ((row + 1) * CELL_H - GROUND_PX) as f32;
            let centre = out.joints[0][0] * axis[0] + out.joints[0][1] * axis[1];
            let px = |p: [f32; 3]| {
                (
                    x0 + (p[0] * axis[0] + p[1] * axis[1] - centre) * SCALE,
                    y0 - p[2] * SCALE,
                )
            };
            for v in &out.vertices {
                let (x, y) = px(*v);
                cv.put(x as i64, y as i64, [170, 170, 190]);
            }
            cv.line(
                (x0 - CELL_W as f32 / 2.0, y0),
                (x0 + CELL_W as f32 / 2.0 - 1.0, y0),
                [120, 120, 120],
                1,
            );
            for j in 1..NUM_JOINTS {
                let p = SMPL_PARENTS[j] as usize;
                cv.line(px(out.joints[p]), px(out.joints[j]), [220, 30, 30], 3);
            }
            let r = &motion.reference[f];
            for j in 1..NUM_JOINTS {
                let p = SMPL_PARENTS[j] as usize;
                cv.line(px(r[p]), px(r[j]), [20, 60, 200], 1);
            }
        }
        // Cell borders.
        let x = (col * CELL_W) as f32;
        cv.line((x, 0.0), (x, (2 * CELL_H) as f32), [200, 200, 200], 1);
    }
    cv.line(
        (0.0, CELL_H as f32),
        ((columns * CELL_W) as f32, CELL_H as f32),
        [200, 200, 200],
        1,
    );
    cv.save(path)
}
