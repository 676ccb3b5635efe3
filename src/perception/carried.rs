//! Carried objects: splitting a bag or case that hangs from a person's hand off their points.
//!
//! A bag touches the hand that holds it and often the thigh beside it (within a few cm in
//! 3D), so the clusterer, rightly joining a body's parts, joins it to the person. The body
//! below the hips is two legs standing on the ground; a hanging object is not: in the range
//! image, its returns below hip height form a patch that
//! - ends well above the person's lowest point (it hangs; legs reach the feet, or the lowest
//!   beam near the sensor),
//! - stands in front of the body (nearer than the person's median range): the side of the
//!   body the sensor sees; a bag on the far side is mostly hidden and left alone,
//! - is set off from the body by a depth step on every side but where the hand holds it
//!   (a tight join on range differences, `carry_join_*`),
//! - is off the body's vertical axis (the head's centre) across the line of sight, bigger
//!   than a hand and no wider than a bag (`carry_min_area_m2`, `carry_max_width_m`).
//!
//! One scan's patch is not evidence enough: a thigh swinging forward, cut from the shin by a
//! depth step at the knee, passes these tests for a scan now and then (measured on the
//! bundled scenes: single scans for people without objects, never two in a row; runs of up
//! to 7 for the walkway's bag, 6 for the demo scene's). And in many
//! scans the bag is not set off at all: a leg swinging level with it touches it at the same
//! depth. So the cue is temporal. Each track keeps the boxes, in a body frame (origin at the
//! head's centre, axes along the heading and across it, heights above the ground), of its
//! last few patches; after `carry_confirm_scans` consecutive scans with one, the track
//! carries something, and while it does (until `carry_hold_scans` pass without a patch) the
//! points inside the median box are split off every scan, the patch or not: the object is
//! rigid and hangs where the hand holds it. Only along the heading does it move, swinging
//! with the arm; its current place along the heading is read from the box's outer half
//! (farther from the body's axis than the legs reach), where only the object returns.
//!
//! Split-off points leave the detection after tracking (the track's position this scan was
//! updated with them in; they move its centroid by a few cm), so they never make a
//! detection of their own, and the person test never sees them.
//!
//! All scratch buffers are allocated in [`CarrySplitter::new`]; a split allocates nothing.

use super::config::PerceptionConfig;
use super::detect::Detection;
use super::geometry::ScanGeometry;

/// Boxes kept per track (the median of these is the object's box).
const BOXES: usize = 5;
/// The head slice (below the top) whose centre is the body's vertical axis.
const HEAD_SLICE_M: f32 = 0.15;
/// Most components of one person's lower body considered per scan (a body shows a few
/// dozen at most; more are ignored).
const MAX_PARTS: usize = 256;
/// Fewest points in a detection worth looking at, and fewest returns on the object's outer
/// half to read its place along the heading from.
const MIN_POINTS: usize = 16;
const MIN_OUTER_POINTS: u32 = 3;
/// Neighbours joined by the tight test: right (1 and 2 columns), below (1 and 2 rows), and
/// the two diagonals below.
const OFFSETS: [(usize, isize); 6] = [(0, 1), (0, 2), (1, 0), (1, 1), (1, -1), (2, 0)];
const NO_INDEX: u32 = u32::MAX;

/// A box in a track's body frame: along the heading (a), across it (b, left positive), and
/// heights above the ground (z), metres.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BodyBox {
    pub a: [f32; 2],
    pub b: [f32; 2],
    pub z: [f32; 2],
}

/// Per track: the evidence of a carried object.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CarriedState {
    /// Unit heading (the track's velocity when it last moved fast enough), if ever known.
    pub heading: Option<[f32; 2]>,
    /// Consecutive scans with a patch.
    pub run: u16,
    /// Scans since the last patch.
    pub since: u16,
    /// Carrying something: points in the median box are split off.
    pub active: bool,
    boxes: [BodyBox; BOXES],
    n_boxes: u8,
    next: u8,
}

impl CarriedState {
    fn observe(&mut self, patch: Option<BodyBox>, cfg: &PerceptionConfig) {
        match patch {
            Some(b) => {
                self.boxes[self.next as usize] = b;
                self.next = (self.next + 1) % BOXES as u8;
                self.n_boxes = (self.n_boxes + 1).min(BOXES as u8);
                self.run = self.run.saturating_add(1);
                self.since = 0;
                self.active |= self.run >= cfg.carry_confirm_scans;
            }
            None => self.missed(cfg),
        }
    }

    /// A scan without a patch (or without a detection).
    pub fn missed(&mut self, cfg: &PerceptionConfig) {
        self.run = 0;
        self.since = self.since.saturating_add(1);
        if self.since > cfg.carry_hold_scans {
            self.active = false;
            self.n_boxes = 0;
        }
    }

    /// The median of the kept boxes, bound by bound.
    fn median_box(&self) -> Option<BodyBox> {
        let n = self.n_boxes as usize;
        if n == 0 {
            return None;
        }
        let med = |f: fn(&BodyBox) -> f32| {
            let mut v = [0.0f32; BOXES];
            for (o, b) in v.iter_mut().zip(&self.boxes[..n]) {
                *o = f(b);
            }
            let v = &mut v[..n];
            v.sort_unstable_by(f32::total_cmp);
            v[n / 2]
        };
        Some(BodyBox {
            a: [med(|b| b.a[0]), med(|b| b.a[1])],
            b: [med(|b| b.b[0]), med(|b| b.b[1])],
            z: [med(|b| b.z[0]), med(|b| b.z[1])],
        })
    }
}

/// One tight component of a lower body.
#[derive(Debug, Clone, Copy)]
struct Part {
    n: u32,
    sum_range: f32,
    min_z: f32,
    min_u: f32,
    max_u: f32,
    sum_u: f32,
    area: f32,
    body: BodyBox,
    patch: bool,
}

/// Scratch for splitting carried objects off detections.
pub struct CarrySplitter {
    /// Per image pixel: its index in the detection being split (`NO_INDEX` otherwise).
    local: Vec<u32>,
    parent: Vec<u32>,
    /// Per local index: its part (`NO_INDEX` above the hip cut or beyond `MAX_PARTS`).
    part_of: Vec<u32>,
    parts: Vec<Part>,
    ranges: Vec<f32>,
    remove: Vec<bool>,
}

impl CarrySplitter {
    pub fn new(pixels: usize) -> CarrySplitter {
        CarrySplitter {
            local: vec![NO_INDEX; pixels],
            parent: Vec::with_capacity(pixels),
            part_of: Vec::with_capacity(pixels),
            parts: Vec::with_capacity(MAX_PARTS),
            ranges: Vec::with_capacity(pixels),
            remove: Vec::with_capacity(pixels),
        }
    }

    /// Looks for a carried object in detection `d` (pixels `px`, image order) of a track
    /// moving at `vel`, updates the track's `state`, and moves the pixels to keep to the
    /// front of `px` (in their order). Returns how many are kept; `d` is updated to them.
    pub fn split(
        &mut self,
        g: &ScanGeometry,
        cfg: &PerceptionConfig,
        state: &mut CarriedState,
        vel: [f32; 2],
        d: &mut Detection,
        px: &mut [u32],
    ) -> usize {
        let n = px.len();
        let speed = (vel[0] * vel[0] + vel[1] * vel[1]).sqrt();
        if speed >= cfg.carry_min_speed_m_s {
            state.heading = Some([vel[0] / speed, vel[1] / speed]);
        }
        if !cfg.carry_split || n < MIN_POINTS || self.local.len() != g.w * g.h {
            state.missed(cfg);
            return n;
        }
        let (w, h) = (g.w, g.h);
        let gz = d.ground_z;
        let top = gz + d.height;
        let cut = gz + cfg.carry_hip_fraction * d.height;
        // Lowest point, the head's centre (the body's axis) and the across-line-of-sight
        // direction at the person.
        let (mut low, mut head, mut head_n) = (f32::INFINITY, [0.0f32; 2], 0u32);
        for &i in px.iter() {
            let p = g.points[i as usize];
            low = low.min(p[2]);
            if p[2] >= top - HEAD_SLICE_M {
                head[0] += p[0];
                head[1] += p[1];
                head_n += 1;
            }
        }
        let rxy = (d.centroid[0] * d.centroid[0] + d.centroid[1] * d.centroid[1]).sqrt();
        if head_n == 0 || rxy < 1e-3 {
            state.missed(cfg);
            return n;
        }
        head = [head[0] / head_n as f32, head[1] / head_n as f32];
        let across = [-d.centroid[1] / rxy, d.centroid[0] / rxy];
        let head_u = head[0] * across[0] + head[1] * across[1];
        let frame = state.heading.map(|hd| Frame { head, hd, gz });

        // Tight components of the part below the hips.
        self.parent.clear();
        self.part_of.clear();
        self.parts.clear();
        self.ranges.clear();
        for (k, &i) in px.iter().enumerate() {
            // Only the part below the hips is joined: pixels above it are not looked up.
            if g.points[i as usize][2] < cut {
                self.local[i as usize] = k as u32;
            }
            self.parent.push(k as u32);
            self.part_of.push(NO_INDEX);
            self.ranges.push(g.range[i as usize]);
        }
        let below = |i: usize| g.points[i][2] < cut;
        // The angle of each neighbour step (a skipped row or column counts as one: it
        // bridges a missing return, not a slope).
        let steps = OFFSETS.map(|(dr, dc)| {
            ((dr.min(1) as f32 * g.beam_step_rad).powi(2)
                + (dc.unsigned_abs().min(1) as f32 * g.col_step_rad).powi(2))
            .sqrt()
        });
        for (k, &i) in px.iter().enumerate() {
            let i = i as usize;
            if !below(i) {
                continue;
            }
            let (r, c, ri) = (i / w, i % w, self.ranges[k]);
            for ((dr, dc), step) in OFFSETS.into_iter().zip(steps) {
                let rr = r + dr;
                if rr >= h {
                    continue;
                }
                let cc = (c as isize + dc).rem_euclid(w as isize) as usize;
                let q = self.local[rr * w + cc];
                if q == NO_INDEX {
                    continue;
                }
                // The depth a smooth surface changes by over one step of the image, plus
                // noise; an object in front of the body, or the body behind it, steps by
                // more.
                let rj = self.ranges[q as usize];
                if (ri - rj).abs() <= cfg.carry_join_m + cfg.carry_join_steps * step * ri.min(rj) {
                    union(&mut self.parent, k as u32, q);
                }
            }
        }
        let pixel_sr = g.beam_step_rad * g.col_step_rad;
        for (k, &i) in px.iter().enumerate() {
            let i = i as usize;
            if !below(i) {
                continue;
            }
            let root = find(&mut self.parent, k as u32) as usize;
            if self.part_of[root] == NO_INDEX {
                if self.parts.len() >= MAX_PARTS {
                    continue;
                }
                self.part_of[root] = self.parts.len() as u32;
                self.parts.push(Part {
                    n: 0,
                    sum_range: 0.0,
                    min_z: f32::INFINITY,
                    min_u: f32::INFINITY,
                    max_u: f32::NEG_INFINITY,
                    sum_u: 0.0,
                    area: 0.0,
                    body: BodyBox {
                        a: [f32::INFINITY, f32::NEG_INFINITY],
                        b: [f32::INFINITY, f32::NEG_INFINITY],
                        z: [f32::INFINITY, f32::NEG_INFINITY],
                    },
                    patch: false,
                });
            }
            let slot = self.part_of[root];
            self.part_of[k] = slot;
            let p = g.points[i];
            let r = self.ranges[k];
            let u = p[0] * across[0] + p[1] * across[1];
            let part = &mut self.parts[slot as usize];
            part.n += 1;
            part.sum_range += r;
            part.min_z = part.min_z.min(p[2]);
            part.min_u = part.min_u.min(u);
            part.max_u = part.max_u.max(u);
            part.sum_u += u;
            part.area += r * r * pixel_sr;
            if let Some(f) = &frame {
                let (a, b, z) = f.coords(p);
                let bb = &mut part.body;
                bb.a = [bb.a[0].min(a), bb.a[1].max(a)];
                bb.b = [bb.b[0].min(b), bb.b[1].max(b)];
                bb.z = [bb.z[0].min(z), bb.z[1].max(z)];
            }
        }
        let mid = n / 2;
        let median = *self.ranges.select_nth_unstable_by(mid, f32::total_cmp).1;
        // This scan's patch: the largest part passing every test.
        let mut patch: Option<(u32, BodyBox)> = None;
        for part in self.parts.iter_mut() {
            let nn = part.n as f32;
            part.patch = part.area >= cfg.carry_min_area_m2
                && part.min_z - low >= cfg.carry_min_hang_m
                && part.sum_range / nn <= median - cfg.carry_min_front_m
                && part.max_u - part.min_u <= cfg.carry_max_width_m
                && (part.sum_u / nn - head_u).abs() >= cfg.carry_min_offset_m;
            if part.patch && frame.is_some() && patch.is_none_or(|(m, _)| part.n > m) {
                patch = Some((part.n, part.body));
            }
        }
        state.observe(patch.map(|(_, b)| b), cfg);
        let model = match (&frame, state.active) {
            (Some(f), true) => state.median_box().map(|b| (f, b)),
            _ => None,
        };
        let Some((f, mut bx)) = model else {
            self.reset(px);
            return n;
        };
        // The object's box: the median of its recent boxes, from a little below their
        // bottom to a little above their top (the part above the hip cut: the patch is
        // found below it, the object may reach a little higher, where the hand is).
        bx.z = [
            bx.z[0] - cfg.carry_margin_m,
            bx.z[1] + cfg.carry_top_fraction * d.height,
        ];
        // Its place along the heading this scan, from its outer half; without returns
        // there, the median place, widened by the margin.
        let mb = 0.5 * (bx.b[0] + bx.b[1]);
        let outer_left = bx.b[1].abs() > bx.b[0].abs();
        let (mut a0, mut a1, mut outer) = (f32::INFINITY, f32::NEG_INFINITY, 0u32);
        for &i in px.iter() {
            let (a, b, z) = f.coords(g.points[i as usize]);
            let in_outer = if outer_left { b >= mb } else { b <= mb };
            if in_outer
                && b >= bx.b[0]
                && b <= bx.b[1]
                && z >= bx.z[0]
                && z <= bx.z[1]
                && a >= bx.a[0] - cfg.carry_swing_m
                && a <= bx.a[1] + cfg.carry_swing_m
            {
                a0 = a0.min(a);
                a1 = a1.max(a);
                outer += 1;
            }
        }
        bx.a = if outer >= MIN_OUTER_POINTS {
            [a0, a1]
        } else {
            [bx.a[0] - cfg.carry_margin_m, bx.a[1] + cfg.carry_margin_m]
        };
        self.remove.clear();
        for (k, &i) in px.iter().enumerate() {
            let (a, b, z) = f.coords(g.points[i as usize]);
            let in_box = a >= bx.a[0]
                && a <= bx.a[1]
                && b >= bx.b[0]
                && b <= bx.b[1]
                && z >= bx.z[0]
                && z <= bx.z[1];
            let slot = self.part_of[k];
            let in_patch = slot != NO_INDEX && self.parts[slot as usize].patch;
            self.remove.push(in_box || in_patch);
        }
        self.reset(px);
        // Keep the rest, in order, and the detection's centroid with them.
        let mut kept = 0;
        let mut sum = [0.0f64; 3];
        for k in 0..n {
            if !self.remove[k] {
                let i = px[k];
                px[kept] = i;
                kept += 1;
                let p = g.points[i as usize];
                for (s, v) in sum.iter_mut().zip(p) {
                    *s += v as f64;
                }
            }
        }
        if kept > 0 && kept < n {
            d.centroid = sum.map(|s| (s / kept as f64) as f32);
            d.len = kept as u32;
        }
        // A detection is never emptied: with nothing left the box was wrong.
        if kept == 0 {
            return n;
        }
        kept
    }

    fn reset(&mut self, px: &[u32]) {
        for &i in px {
            self.local[i as usize] = NO_INDEX;
        }
    }
}

/// A track's body frame this scan.
struct Frame {
    head: [f32; 2],
    hd: [f32; 2],
    gz: f32,
}

impl Frame {
    fn coords(&self, p: [f32; 3]) -> (f32, f32, f32) {
        let (dx, dy) = (p[0] - self.head[0], p[1] - self.head[1]);
        (
            dx * self.hd[0] + dy * self.hd[1],
            -dx * self.hd[1] + dy * self.hd[0],
            p[2] - self.gz,
        )
    }
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let up = parent[parent[i as usize] as usize];
        parent[i as usize] = up;
        i = up;
    }
    i
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        parent[ra as usize] = rb;
    }
}

#[cfg(test)]
mod tests {
    use super::super::synth::{SynthCarried, SynthPerson, SynthScene};
    use super::super::{Perception, PerceptionConfig};
    use crate::ouster::lut::XyzLut;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::LidarProfile;
    use crate::ouster::scan::LidarScan;

    const PERSON: u32 = 1;
    const BAG: u32 = 99;

    /// Over scans 20..50 of a person walking towards the sensor with a case hanging beside
    /// them, touching them (as a bag touches the hand and thigh): of the case's returns and
    /// of the person's, the fractions in the person's track; and the most people reported
    /// in one scan.
    fn walk_with_case(split: bool) -> (f32, f32, usize) {
        let info = synthetic_sensor("OS-1-128", 128, "2048x10", LidarProfile::Legacy).unwrap();
        let lut = XyzLut::new(&info, false);
        let mut scene = SynthScene::yard(15.0);
        scene.people.push(SynthPerson {
            id: PERSON,
            pos: [11.0, 1.5],
            vel: [-1.2, 0.0],
            radius: 0.2,
            height: 1.75,
        });
        // On the side facing the sensor, 0.5-0.9 m up, its face 10 cm before the body's and
        // overlapping the body's outline by 5 cm: clustered with it.
        scene.carried.push(SynthCarried {
            carrier: 0,
            min: [-0.3, -0.45, 0.5],
            max: [-0.05, -0.15, 0.9],
            label: BAG,
        });
        let cfg = PerceptionConfig {
            carry_split: split,
            ..PerceptionConfig::default()
        };
        let mut p = Perception::new(&info, cfg).unwrap();
        let mut scan = LidarScan::new(lut.w, lut.h, LidarProfile::Legacy);
        let mut labels = vec![0u32; lut.w * lut.h];
        let (mut bag, mut bag_in, mut own, mut own_in, mut most) = (0, 0, 0, 0, 0);
        for k in 0..50u32 {
            scene.render(&lut, k as f32 * 0.1, k, &mut scan, &mut labels);
            p.process(&scan);
            if k < 20 {
                continue;
            }
            most = most.max(p.people().count());
            bag += labels.iter().filter(|&&l| l == BAG).count();
            own += labels.iter().filter(|&&l| l == PERSON).count();
            for t in p.people() {
                for i in p.track_pixels(t) {
                    match labels[i as usize] {
                        BAG => bag_in += 1,
                        PERSON => own_in += 1,
                        _ => {}
                    }
                }
            }
        }
        assert!(bag > 1000 && own > 10000, "{bag} {own}");
        (bag_in as f32 / bag as f32, own_in as f32 / own as f32, most)
    }

    #[test]
    fn a_case_touching_a_walker_is_split_off_and_their_points_are_kept() {
        let (bag_joined, own_joined, _) = walk_with_case(false);
        assert!(
            bag_joined > 0.9,
            "without the split the case is the person's: {bag_joined}"
        );
        let (bag_kept, own_kept, most) = walk_with_case(true);
        eprintln!(
            "case in track {bag_joined:.3} -> {bag_kept:.3}, own {own_joined:.3} -> {own_kept:.3}"
        );
        assert!(
            bag_kept < 0.15,
            "case returns left in the track: {bag_kept}"
        );
        assert!(
            own_kept >= own_joined - 0.01 && own_kept > 0.95,
            "person's returns in the track: {own_kept} (without the split {own_joined})"
        );
        assert_eq!(most, 1, "the case became a person of its own");
    }
}
