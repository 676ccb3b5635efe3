//! `replay --png DIR`: a picture every N scans, the scan seen from above (plan) over the
//! same ground seen from the side (elevation, looking along +y), sharing the x axis. Points
//! are grey by what perception made of them (background, ground, other foreground) and in
//! a darker shade of their track's colour for people; each published person's skeleton is
//! drawn in its track's full colour with its id over the head and its recent path on the ground; the sensor is
//! a white cross (plan) and a white dot with its forward axis (elevation, so a pitched mount
//! shows).

use super::canvas::{Canvas, Rgb, track_colour};
use super::scene::{PointKind, SceneView};
use crate::body::{NUM_JOINTS, SMPL_PARENTS};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Width of the picture in pixels.
const WIDTH: usize = 900;
/// Heights shown in the elevation (metres): a little below the ground to above a tall head.
const Z_MIN: f32 = -0.3;
const Z_MAX: f32 = 2.4;
/// Smallest plan side (metres), and the margin around the people.
const MIN_SIDE_M: f32 = 8.0;
const MARGIN_M: f32 = 2.5;
/// Scans a gone track's path stays on the pictures.
const TRAIL_KEEP_SCANS: u64 = 100;
/// Points kept per trail.
const TRAIL_LEN: usize = 300;
const HEAD: usize = 15;

const BACKGROUND: Rgb = [120, 120, 140];
const GROUND: Rgb = [75, 75, 75];
const FOREGROUND: Rgb = [170, 170, 170];
const GRID: Rgb = [26, 26, 30];
const GRID_5M: Rgb = [46, 46, 54];

struct Trail {
    last_scan: u64,
    path: Vec<[f32; 3]>,
}

pub struct ScanPictures {
    dir: PathBuf,
    every: u64,
    trails: BTreeMap<u32, Trail>,
    /// The files written so far.
    pub written: Vec<PathBuf>,
}

impl ScanPictures {
    /// Pictures into `dir` (created if missing), one every `every` scans.
    pub fn new(dir: &Path, every: u64) -> Result<ScanPictures, String> {
        if every == 0 {
            return Err("--png-every 0: give 1 or more scans".into());
        }
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("{}: cannot create the picture folder: {e}", dir.display()))?;
        Ok(ScanPictures {
            dir: dir.to_path_buf(),
            every,
            trails: BTreeMap::new(),
            written: Vec::new(),
        })
    }

    /// Follows the persons of every scan; draws and writes `scan-NNNNNN.png` (the scan's
    /// number from 1) every `every` scans.
    pub fn scan(&mut self, v: &SceneView) -> Result<(), String> {
        for p in &v.persons {
            let t = self.trails.entry(p.track_id).or_insert(Trail {
                last_scan: v.scan,
                path: Vec::new(),
            });
            t.last_scan = v.scan;
            if t.path.len() == TRAIL_LEN {
                t.path.remove(0);
            }
            t.path.push(p.joints[0]);
        }
        self.trails
            .retain(|_, t| v.scan.saturating_sub(t.last_scan) <= TRAIL_KEEP_SCANS);
        if v.scan % self.every != 0 {
            return Ok(());
        }
        self.write(v)
    }

    /// At the end of a capture: the last scan too, unless it was just drawn (so that a
    /// capture shorter than `every` scans still leaves a picture).
    pub fn finish(&mut self, v: &SceneView) -> Result<(), String> {
        if v.scan == 0 || v.scan % self.every == 0 {
            return Ok(());
        }
        self.write(v)
    }

    fn write(&mut self, v: &SceneView) -> Result<(), String> {
        let path = self.dir.join(format!("scan-{:06}.png", v.scan));
        draw(v, &self.trails).save(&path)?;
        self.written.push(path);
        Ok(())
    }
}

/// The plan's square (x0, y0, side) in metres: around the people and their paths, or
/// around the sensor when there are none.
fn extent(v: &SceneView, trails: &BTreeMap<u32, Trail>) -> (f32, f32, f32) {
    let mut lo = [f32::INFINITY; 2];
    let mut hi = [f32::NEG_INFINITY; 2];
    let mut add = |p: [f32; 3]| {
        if p[0].is_finite() && p[1].is_finite() {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    };
    for p in &v.persons {
        p.joints.iter().for_each(|&j| add(j));
    }
    trails.values().flat_map(|t| &t.path).for_each(|&p| add(p));
    if lo[0] > hi[0] {
        let s = v.sensor_position();
        lo = [s[0], s[1]];
        hi = lo;
    }
    let side = ((hi[0] - lo[0]).max(hi[1] - lo[1]) + 2.0 * MARGIN_M).max(MIN_SIDE_M);
    let c = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    (c[0] - side / 2.0, c[1] - side / 2.0, side)
}

fn draw(v: &SceneView, trails: &BTreeMap<u32, Trail>) -> Canvas {
    let (x0, y0, side) = extent(v, trails);
    let s = WIDTH as f32 / side;
    let plan_h = WIDTH;
    let elev_h = ((Z_MAX - Z_MIN) * s).ceil() as usize;
    let mut cv = Canvas::new(WIDTH, plan_h + 2 + elev_h, [10, 10, 12]);
    let plan = |p: [f32; 3]| ((p[0] - x0) * s, (y0 + side - p[1]) * s);
    let elev = |p: [f32; 3]| ((p[0] - x0) * s, (plan_h + 2) as f32 + (Z_MAX - p[2]) * s);
    let in_plan = |p: [f32; 3]| p[1] >= y0 && p[1] <= y0 + side;

    // Metre grid on the plan, 5 m lines brighter; the elevation's ground and 1 m lines.
    let (m0, m1) = (x0.floor() as i64, (x0 + side).ceil() as i64);
    for m in m0..=m1 {
        let c = if m % 5 == 0 { GRID_5M } else { GRID };
        let x = (m as f32 - x0) * s;
        cv.line((x, 0.0), (x, plan_h as f32), c, 1);
        cv.line((x, (plan_h + 2) as f32), (x, cv.h as f32), c, 1);
    }
    for m in y0.floor() as i64..=(y0 + side).ceil() as i64 {
        let c = if m % 5 == 0 { GRID_5M } else { GRID };
        let y = (y0 + side - m as f32) * s;
        cv.line((0.0, y), (WIDTH as f32, y), c, 1);
    }
    for z in [1.0f32, 2.0] {
        let y = elev([0.0, 0.0, z]).1;
        cv.line((0.0, y), (WIDTH as f32, y), GRID, 1);
    }
    cv.line(
        (0.0, (plan_h + 1) as f32),
        (WIDTH as f32, (plan_h + 1) as f32),
        [90; 3],
        1,
    );

    // Points: the scene in grey first, people over it.
    for pass in 0..2 {
        for (p, k) in v.points.iter().zip(&v.kinds) {
            let (c, r) = match (*k, pass) {
                (PointKind::Background, 0) => (BACKGROUND, 0),
                (PointKind::Ground, 0) => (GROUND, 0),
                (PointKind::Foreground, 0) => (FOREGROUND, 0),
                // People's points a darker shade of the track's colour, so that the
                // skeleton drawn over them in the full colour stands out.
                (PointKind::Person(id), 1) => {
                    (track_colour(id).map(|v| (v as u16 * 5 / 9) as u8), 1)
                }
                _ => continue,
            };
            let (x, y) = plan(*p);
            cv.dot(x, y, r, c);
            if in_plan(*p) {
                let (x, y) = elev(*p);
                cv.dot(x, y, r, c);
            }
        }
    }
    let gy = elev([0.0, 0.0, 0.0]).1;
    cv.line((0.0, gy), (WIDTH as f32, gy), [130; 3], 1);

    // Paths on the ground, then skeletons and ids.
    for (id, t) in trails {
        let c = track_colour(*id).map(|v| v / 2);
        for w in t.path.windows(2) {
            cv.line(plan(w[0]), plan(w[1]), c, 2);
        }
    }
    for p in &v.persons {
        let c = track_colour(p.track_id);
        for j in 1..NUM_JOINTS {
            let a = p.joints[SMPL_PARENTS[j] as usize];
            let b = p.joints[j];
            cv.line(plan(a), plan(b), c, 3);
            if in_plan(a) || in_plan(b) {
                cv.line(elev(a), elev(b), c, 3);
            }
        }
        for j in &p.joints {
            let (x, y) = plan(*j);
            cv.dot(x, y, 0, [255; 3]);
            if in_plan(*j) {
                let (x, y) = elev(*j);
                cv.dot(x, y, 0, [255; 3]);
            }
        }
        let (hx, hy) = plan(p.joints[HEAD]);
        cv.text(hx as i64 + 6, hy as i64 - 14, &p.track_id.to_string(), 2, c);
        let (ex, ey) = elev(p.joints[HEAD]);
        cv.text(ex as i64 - 4, ey as i64 - 22, &p.track_id.to_string(), 2, c);
    }

    // The sensor.
    let sp = v.sensor_position();
    let (sx, sy) = plan(sp);
    cv.line((sx - 8.0, sy), (sx + 8.0, sy), [255; 3], 2);
    cv.line((sx, sy - 8.0), (sx, sy + 8.0), [255; 3], 2);
    if in_plan(sp) {
        let f = v.sensor_forward();
        let tip = [sp[0] + 0.8 * f[0], sp[1], sp[2] + 0.8 * f[2]];
        cv.line(elev(sp), elev(tip), [255; 3], 2);
        let (ex, ey) = elev(sp);
        cv.dot(ex, ey, 3, [255; 3]);
    }
    cv.text(8, 8, &format!("#{}", v.scan), 3, [220; 3]);
    cv.text(WIDTH as i64 - 60, plan_h as i64 - 20, "1m", 2, [150; 3]);
    cv.line(
        (WIDTH as f32 - 60.0, plan_h as f32 - 26.0),
        (WIDTH as f32 - 60.0 + s, plan_h as f32 - 26.0),
        [150; 3],
        2,
    );
    cv
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::Person;

    fn standing(id: u32, x: f32, y: f32) -> Person {
        let mut p = Person::ZERO;
        p.track_id = id;
        for (j, q) in p.joints.iter_mut().enumerate() {
            // A stick figure: joints stacked from the pelvis (0.9 m) to the head (1.6 m).
            *q = [x, y, 0.9 + 0.7 * j as f32 / 23.0];
        }
        p.joints[HEAD] = [x, y, 1.6];
        p
    }

    fn pixel(c: &Canvas, x: f32, y: f32) -> [u8; 3] {
        let i = (y as usize * c.w + x as usize) * 3;
        [c.rgb[i], c.rgb[i + 1], c.rgb[i + 2]]
    }

    #[test]
    fn people_are_drawn_where_their_points_are_in_plan_and_elevation() {
        let mut v = SceneView::new();
        v.scan = 5;
        v.persons = vec![standing(3, 4.0, 1.0), standing(8, 6.0, -2.0)];
        v.points = vec![[4.1, 1.0, 1.2], [6.0, -2.1, 0.4], [9.0, 9.0, 0.0]];
        v.kinds = vec![
            PointKind::Person(3),
            PointKind::Person(8),
            PointKind::Ground,
        ];
        let trails = BTreeMap::new();
        let c = draw(&v, &trails);
        let (x0, y0, side) = extent(&v, &trails);
        let s = WIDTH as f32 / side;
        // Both people inside the plan with the margin.
        assert!(x0 <= 4.0 - MARGIN_M && x0 + side >= 6.0 + MARGIN_M);
        assert!(y0 <= -2.0 - MARGIN_M && y0 + side >= 1.0 + MARGIN_M);
        // A person's pelvis, seen from above, is in their colour (the skeleton is over it).
        let px = |p: [f32; 3]| ((p[0] - x0) * s, (y0 + side - p[1]) * s);
        let (x, y) = px([6.0, -2.0, 0.0]);
        let near: Vec<[u8; 3]> = (-2..=2)
            .flat_map(|d| [pixel(&c, x + d as f32, y), pixel(&c, x, y + d as f32)])
            .collect();
        assert!(near.contains(&track_colour(8)) || near.contains(&[255; 3]));
        // In the elevation, the head is 1.6 m above the drawn ground line.
        let ground_y = (WIDTH + 2) as f32 + Z_MAX * s;
        let head_y = (WIDTH + 2) as f32 + (Z_MAX - 1.6) * s;
        assert_eq!(pixel(&c, (4.0 - x0) * s, ground_y), [130; 3]);
        let col: Vec<[u8; 3]> = (-1..=1)
            .map(|d| pixel(&c, (4.0 - x0) * s + d as f32, head_y))
            .collect();
        assert!(col.iter().any(|&p| p == track_colour(3) || p == [255; 3]));
    }

    #[test]
    fn every_nth_scan_is_written_and_paths_follow_the_pelvis() {
        let dir = std::env::temp_dir().join(format!("livehps-pics-{}", std::process::id()));
        let mut pics = ScanPictures::new(&dir, 2).unwrap();
        let mut v = SceneView::new();
        for k in 1..=5u64 {
            v.scan = k;
            v.persons = vec![standing(1, k as f32 * 0.3, 0.0)];
            pics.scan(&v).unwrap();
        }
        assert_eq!(pics.written.len(), 2);
        assert!(pics.written[1].ends_with("scan-000004.png"));
        pics.finish(&v).unwrap();
        assert!(pics.written[2].ends_with("scan-000005.png"));
        assert!(pics.written.iter().all(|p| p.exists()));
        assert_eq!(pics.trails[&1].path.len(), 5);
        assert!(ScanPictures::new(&dir, 0).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
