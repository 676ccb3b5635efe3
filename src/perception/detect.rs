//! Which clusters are people, and splitting clusters that hold several.
//!
//! A person stands on the ground (bottom near the local ground), is 0.9-2.3 m tall, has a
//! footprint of at most about a metre, and returns at least a fraction of the points a body
//! gives at that range. Walls fail the footprint, leaves and signs the bottom, small animals
//! and bags the height, far clutter the point count. People touching each other form one
//! cluster: when the tracker predicts two or more people inside a cluster, or the cluster is
//! longer than one person on the ground plane, it is split by k-means on the ground plane
//! (seeded at the predicted positions, or evenly along its long axis), and the split is kept
//! when at least two of the parts pass the person test.

use super::cluster::{Cluster, Clusterer};
use super::config::PerceptionConfig;
use super::geometry::ScanGeometry;
use super::ground::GroundModel;

/// Most parts one cluster is split into.
pub const MAX_SPLIT: usize = 8;
const KMEANS_ITERS: usize = 8;
/// A predicted track position this close to a cluster's footprint counts as inside it.
const SEED_MARGIN_M: f32 = 0.3;
/// How close to the lowest beam's reach a cluster's bottom must be to count as cut off.
const VIEW_FLOOR_TOLERANCE_M: f32 = 0.15;
/// Between two people side by side the top drops at least this much (head to shoulder or
/// to nothing), within this half-width of their boundary.
const HEAD_DIP_M: f32 = 0.15;
const DIP_BAND_M: f32 = 0.08;
/// Closest two people's point centroids come on the ground plane.
const MIN_SEPARATION_M: f32 = 0.4;
/// Fewest returns in the head slice and in the shoulder slice for the head test.
const HEAD_MIN_POINTS: u32 = 3;
/// Leftover clusters whose means are this close on the ground plane are tried as one
/// person (see `pair_pieces`): an upper body and the legs below it.
const PAIR_RADIUS_M: f32 = 0.5;
/// ... and when together they span at least this from bottom to top.
const MIN_PAIR_SPAN_M: f32 = 0.4;
/// Marks a leftover cluster that joins no detection.
const NO_OWNER: u16 = u16::MAX;
/// How far below a detection's ground and above its top a fragment may reach and still be
/// one of its limbs (a foot's lowest returns, a hand raised above the head).
const ATTACH_Z_TOLERANCE_M: f32 = 0.15;
/// A shape's bottom is hidden when, under at least this fraction of its columns, the first
/// return within `OCCLUDER_ROWS` beams below its lowest pixel is nearer than that pixel by
/// `OCCLUDER_MARGIN_M`: something in front (a bench, a car, another person) hides the legs.
const HIDDEN_BOTTOM_FRACTION: f32 = 0.5;
const OCCLUDER_ROWS: usize = 3;
const OCCLUDER_MARGIN_M: f32 = 0.3;
/// The shoulder slice of a resolved strong detection spans at least this many column
/// pitches at its range (at least four columns see it: a head one pitch wide is then a
/// third of the shoulders, two pitches fail the head ratio).
const RESOLVED_SHOULDER_COLUMNS: f32 = 3.0;
/// Legs (shins and thighs, below the hanging hands) and trunk (hips to chest, arms beside it) as
/// fractions of a person's height, for the trunk-wider-than-legs test.
const LEGS_SLICE: [f32; 2] = [0.1, 0.35];
const TRUNK_SLICE: [f32; 2] = [0.5, 0.8];

/// One person candidate: its pixels are `members[start..start + len]` (image order).
#[derive(Debug, Clone, Copy, Default)]
pub struct Detection {
    pub start: u32,
    pub len: u32,
    /// Mean of the points (m, sensor frame).
    pub centroid: [f32; 3],
    /// Ground height under it, and its top above that ground.
    pub ground_z: f32,
    pub height: f32,
    /// Passes the strong person test as well (body-sized, dense, a head narrower than the
    /// shoulders): a track of such detections is confirmed sooner.
    pub strong: bool,
    /// Strong, and sampled finely enough to show a body's parts (several beams across the
    /// head; where the legs are in view, shoulders wider than the legs): believable from
    /// its shape alone, without background evidence (someone standing still since the first
    /// scan).
    pub shape_trusted: bool,
    /// Strong and body-shaped (trunk wider than the legs where they are in view) at the
    /// coarser sampling `static_min_head_beams` allows: what a person standing still, with
    /// no background evidence behind them, must show on every scan for
    /// `static_confirm_scans` before they are reported (see `Tracker::update`).
    pub static_plausible: bool,
    /// Strong, with the shoulder slice at least `RESOLVED_SHOULDER_COLUMNS` column pitches
    /// wide at its range (from the sensor's columns per frame): a head narrower than
    /// shoulders that the columns actually resolve. Such a shape held scan after scan is
    /// evidence for a person standing still (see `Tracker::update`'s `static_run`); a post
    /// one or two columns wide can look strong (the static OS-2-128 capture's post 24 m
    /// out), never resolved.
    pub strong_resolved: bool,
    /// Set by the stage before tracking: a fraction of its pixels moved by a few centimetres
    /// against the same pixels a fraction of a second before (see `micro_motion_*`): a
    /// person in place shifts weight, turns the head, moves the arms; posts, boxes and
    /// benches read the same range scan after scan, to within the sensor's noise.
    pub moving: bool,
    /// Set by the stage before tracking: this detection is evidence for a person (it stands
    /// in front of a known background, or its shape alone convinces). A tentative track is
    /// confirmed only on a believed detection; unbelieved ones keep tentative tracks alive,
    /// and their pixels out of the background.
    pub believed: bool,
}

impl Detection {
    /// Shape evidence for a person standing still, without background evidence: the static
    /// test, or a resolved strong shape. A tentative track whose detections show it scan
    /// after scan (`static_confirm_scans`) is reported.
    pub fn static_evidence(&self) -> bool {
        self.static_plausible || self.strong_resolved
    }
}

/// Shape of a set of points on the ground plane.
#[derive(Debug, Clone, Copy)]
struct Shape {
    n: u32,
    mean: [f32; 3],
    min_z: f32,
    max_z: f32,
    length: f32,
    width: f32,
    axis: [f32; 2],
    min_proj: f32,
}

fn shape(points: &[[f32; 3]], pixels: impl Iterator<Item = u32> + Clone) -> Shape {
    let (mut n, mut s) = (0u32, [0.0f64; 3]);
    let (mut min_z, mut max_z) = (f32::INFINITY, f32::NEG_INFINITY);
    for i in pixels.clone() {
        let p = points[i as usize];
        n += 1;
        for k in 0..3 {
            s[k] += p[k] as f64;
        }
        min_z = min_z.min(p[2]);
        max_z = max_z.max(p[2]);
    }
    let nn = n.max(1) as f64;
    let mean = [(s[0] / nn) as f32, (s[1] / nn) as f32, (s[2] / nn) as f32];
    let (mut sxx, mut sxy, mut syy) = (0.0f32, 0.0f32, 0.0f32);
    for i in pixels.clone() {
        let p = points[i as usize];
        let (dx, dy) = (p[0] - mean[0], p[1] - mean[1]);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    // Principal axis of the 2x2 covariance.
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let axis = [theta.cos(), theta.sin()];
    let (mut a0, mut a1, mut b0, mut b1) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    for i in pixels {
        let p = points[i as usize];
        let a = p[0] * axis[0] + p[1] * axis[1];
        let b = -p[0] * axis[1] + p[1] * axis[0];
        a0 = a0.min(a);
        a1 = a1.max(a);
        b0 = b0.min(b);
        b1 = b1.max(b);
    }
    Shape {
        n,
        mean,
        min_z,
        max_z,
        length: (a1 - a0).max(0.0),
        width: (b1 - b0).max(0.0),
        axis,
        min_proj: a0,
    }
}

pub struct PersonDetector {
    pub detections: Vec<Detection>,
    /// Pixels of every detection, grouped by detection.
    pub members: Vec<u32>,
    /// Per pixel of the cluster being split: its part.
    part: Vec<u8>,
    /// Scratch for merging pieces of one person (see `merge_pieces`): the merged lists are
    /// built here and swapped in.
    spare_members: Vec<u32>,
    spare_detections: Vec<Detection>,
    group: Vec<u16>,
    /// Clusters that failed the person test this scan (indices into the clusterer's list):
    /// candidates for limbs cut off a person (see `attach_fragments`).
    leftover: Vec<u32>,
    /// Per leftover cluster: the detection it joins (`NO_OWNER` for none).
    owner: Vec<u16>,
    /// Per leftover cluster: the mean of its points on the ground plane, and whether a pair
    /// test used it (see `pair_pieces`).
    leftover_xy: Vec<[f32; 2]>,
    leftover_used: Vec<bool>,
    /// Per image column: the lowest row of the shape being checked for a hidden bottom (see
    /// `bottom_hidden`), `u32::MAX` where none; and the columns set, to reset them.
    col_low: Vec<u32>,
    cols_used: Vec<u32>,
    max_detections: usize,
    /// Candidates rejected this scan, and detections that did not fit (stats).
    pub rejected: u32,
    pub overflow: u32,
}

struct Test<'a> {
    cfg: &'a PerceptionConfig,
    /// Solid angle of one pixel (sr).
    pixel_sr: f32,
    beam_step_rad: f32,
    col_step_rad: f32,
    /// The sensor's place and the rays' reach (`ScanGeometry::view_floor`).
    geom: &'a ScanGeometry,
}

impl Test<'_> {
    /// Whether a shape looks like a person; returns (ground z, height) when it does.
    /// `bottom_hidden`: something nearer covers the shape's lower edge (see
    /// `bottom_hidden`), so a bottom up to `person_max_hidden_bottom_m` is a person's legs
    /// out of view rather than a thing floating.
    fn person(&self, s: &Shape, ground: &GroundModel, bottom_hidden: bool) -> Option<(f32, f32)> {
        let c = self.cfg;
        let gz = ground.height_at(s.mean[0], s.mean[1]).unwrap_or(s.min_z);
        let height = s.max_z - gz;
        let bottom = s.min_z - gz;
        let hidden = bottom_hidden && bottom > c.person_max_bottom_m;
        let d2 = self.geom.sensor_dist2(s.mean);
        // Near the sensor the lowest beam passes over the feet: a bottom at the edge of
        // the field of view is as low as could be seen, and only the part of the body above
        // it returns points.
        let view_floor = self.geom.view_floor(s.mean[0], s.mean[1]);
        // With the legs hidden only what shows above the occluder returns points.
        let floor = if hidden { s.min_z } else { gz.max(view_floor) };
        let visible = ((s.max_z - floor) / height.max(1e-3)).clamp(0.0, 1.0);
        let expected = visible * c.person_area_m2 / (d2.max(1.0) * self.pixel_sr);
        let min_points = (c.person_min_point_fraction * expected).max(c.person_min_points as f32);
        let stands = bottom <= c.person_max_bottom_m
            || s.min_z <= view_floor + VIEW_FLOOR_TOLERANCE_M
            || (hidden && bottom <= c.person_max_hidden_bottom_m);
        let ok = (s.n as f32) >= min_points
            && height >= c.person_min_height_m
            && height <= c.person_max_height_m
            && stands
            // The principal axis is that of the points' spread, which a runner's limbs can
            // leave across the longer extent: the footprint's long side is the larger one.
            && s.length.max(s.width) <= c.person_max_length_m
            && s.length.min(s.width) <= c.person_max_width_m;
        ok.then_some((gz, height))
    }

    /// The strong person test on a shape that passed `person` (ground `gz`): see the
    /// `strong_*` config. `pixels` are the shape's own. Returns (strong, shape trusted,
    /// static plausible): see `Detection`.
    fn strong(
        &self,
        g: &ScanGeometry,
        pixels: impl Iterator<Item = u32> + Clone,
        s: &Shape,
        gz: f32,
    ) -> (bool, bool, bool, bool) {
        let c = self.cfg;
        let height = s.max_z - gz;
        let d2 = self.geom.sensor_dist2(s.mean);
        // Near the sensor the beams see only the upper body: expect points for the part
        // above the lowest beam's reach only.
        let rxy = (s.mean[0] * s.mean[0] + s.mean[1] * s.mean[1])
            .sqrt()
            .max(1e-3);
        let floor = gz.max(self.geom.view_floor(s.mean[0], s.mean[1]));
        let visible = ((s.max_z - floor) / height.max(1e-3)).clamp(0.0, 1.0);
        let expected = visible * c.person_area_m2 / (d2.max(1.0) * self.pixel_sr);
        // The head test needs at least three beams across the head slice; coarser sampling
        // (far away, or a sensor with few beams) makes posts and bushes of real scenes look
        // like they had a head (measured on the static captures: with two beams, a 32-beam
        // OS1 street scene shows three).
        // Sensors with coarse beams are left out altogether: at the few metres where a
        // 32-beam OS1 puts three beams on a head, its static street capture still shows two
        // person-shaped things.
        // The static test (`static_plausible`) allows somewhat coarser sampling
        // (`static_min_head_beams`), only ever together with the trunk-wider-than-legs test
        // and persistence over many scans.
        let beam_spacing = self.beam_step_rad * d2.sqrt();
        let head_beams_ok = beam_spacing <= c.strong_head_m / 3.0;
        // The static test compares widths, so it needs as many columns as beams across the
        // head slice (a 1024-column sensor 30 m out puts 18 cm between columns: a post with
        // a sign on it then shows "legs" one column wide under a wider "trunk").
        let static_pitch = c.strong_head_m / c.static_min_head_beams.max(1.0);
        let static_beams_ok =
            beam_spacing <= static_pitch && self.col_step_rad * d2.sqrt() <= static_pitch;
        if !(head_beams_ok || static_beams_ok)
            || self.beam_step_rad > c.strong_max_beam_step_deg.to_radians()
        {
            return (false, false, false, false);
        }
        if (s.n as f32) < c.strong_min_point_fraction * expected
            || height < c.strong_min_height_m
            || height > c.strong_max_height_m
            || s.length > c.strong_max_length_m
            || s.width > c.strong_max_width_m
        {
            return (false, false, false, false);
        }
        // Widths across the line of sight (what the sensor resolves best) of the head
        // slice and of the shoulder slice below it. Posts, bins and trunks are as wide at
        // the top as below; a sign or a bush is wider.
        let u = [-s.mean[1] / rxy, s.mean[0] / rxy];
        let head_lo = s.max_z - c.strong_head_m;
        let (sh_lo, sh_hi) = (
            s.max_z - 2.2 * c.strong_head_m,
            s.max_z - 1.2 * c.strong_head_m,
        );
        // Legs and trunk slices, as fractions of the height above the ground.
        let (legs_lo, legs_hi) = (gz + LEGS_SLICE[0] * height, gz + LEGS_SLICE[1] * height);
        let (trunk_lo, trunk_hi) = (gz + TRUNK_SLICE[0] * height, gz + TRUNK_SLICE[1] * height);
        let (mut h0, mut h1, mut hn) = (f32::INFINITY, f32::NEG_INFINITY, 0u32);
        let (mut s0, mut s1, mut sn) = (f32::INFINITY, f32::NEG_INFINITY, 0u32);
        let (mut l0, mut l1, mut ln) = (f32::INFINITY, f32::NEG_INFINITY, 0u32);
        let (mut t0, mut t1, mut tn) = (f32::INFINITY, f32::NEG_INFINITY, 0u32);
        for i in pixels {
            let p = g.points[i as usize];
            let a = p[0] * u[0] + p[1] * u[1];
            if p[2] >= head_lo {
                (h0, h1, hn) = (h0.min(a), h1.max(a), hn + 1);
            } else if p[2] >= sh_lo && p[2] <= sh_hi {
                (s0, s1, sn) = (s0.min(a), s1.max(a), sn + 1);
            }
            if p[2] >= legs_lo && p[2] <= legs_hi {
                (l0, l1, ln) = (l0.min(a), l1.max(a), ln + 1);
            } else if p[2] >= trunk_lo && p[2] <= trunk_hi {
                (t0, t1, tn) = (t0.min(a), t1.max(a), tn + 1);
            }
        }
        // A head is several returns, and so are the shoulders.
        let head_shape = hn >= HEAD_MIN_POINTS
            && sn >= HEAD_MIN_POINTS
            && (h1 - h0) <= c.strong_head_ratio * (s1 - s0);
        // Shape alone is trusted only where the body's parts are resolved: enough beams
        // across the head, and a trunk (with the arms beside it) wider than the legs below
        // it wherever the legs are in view. Posts, pillars and bins with something on top
        // are as wide at the legs as at the trunk (measured: the one strong detection of the
        // static OS-2-128 street capture, 24 m out, is 0.31 m wide from its foot to 80% of
        // its height; people standing in the scenes are 1.3-1.5 times wider at the trunk).
        let fine = beam_spacing <= c.strong_head_m / c.trust_min_head_beams;
        let legs_seen = floor <= legs_lo && ln >= HEAD_MIN_POINTS;
        let body = !legs_seen
            || (tn >= HEAD_MIN_POINTS && (t1 - t0) >= c.trust_trunk_leg_ratio * (l1 - l0));
        let strong = head_shape && head_beams_ok;
        // The static test: the whole body in view (legs included), the trunk wider than
        // the legs below it and the head narrower than the trunk. Against the trunk rather
        // than the shoulder slice: a person seen side-on is as deep at the shoulders as at
        // the head (measured: 0.19 and 0.18 m, 14.6 m out in the crowd scene), but the
        // trunk with the arms beside it is twice the legs and the head. Posts, bins and
        // pillars are one width from foot to top; a tree or a sign is widest at the top.
        let plausible = static_beams_ok
            && legs_seen
            && hn >= HEAD_MIN_POINTS
            && tn >= HEAD_MIN_POINTS
            && (t1 - t0) >= c.trust_trunk_leg_ratio * (l1 - l0)
            && (h1 - h0) <= c.strong_head_ratio * (t1 - t0);
        let resolved =
            strong && (s1 - s0) >= RESOLVED_SHOULDER_COLUMNS * self.col_step_rad * d2.sqrt();
        (strong, strong && fine && body, plausible, resolved)
    }
}

impl PersonDetector {
    /// `pixels` of the scan, `w` of them per row.
    pub fn new(pixels: usize, w: usize, cfg: &PerceptionConfig) -> PersonDetector {
        PersonDetector {
            leftover: Vec::with_capacity(cfg.max_clusters),
            leftover_xy: Vec::with_capacity(cfg.max_clusters),
            leftover_used: Vec::with_capacity(cfg.max_clusters),
            owner: Vec::with_capacity(cfg.max_clusters),
            col_low: vec![u32::MAX; w],
            cols_used: Vec::with_capacity(w),
            detections: Vec::with_capacity(cfg.max_detections),
            members: Vec::with_capacity(pixels),
            part: Vec::with_capacity(pixels),
            spare_members: Vec::with_capacity(pixels),
            spare_detections: Vec::with_capacity(cfg.max_detections),
            group: Vec::with_capacity(cfg.max_detections),
            max_detections: cfg.max_detections,
            rejected: 0,
            overflow: 0,
        }
    }

    /// Finds the people among `clusters`. `predicted` holds the ground-plane positions the
    /// tracker expects its confirmed tracks at this scan.
    pub fn run(
        &mut self,
        g: &ScanGeometry,
        clusters: &Clusterer,
        ground: &GroundModel,
        predicted: &[[f32; 2]],
        cfg: &PerceptionConfig,
    ) {
        self.detections.clear();
        self.members.clear();
        self.rejected = 0;
        self.overflow = 0;
        self.leftover.clear();
        let test = Test {
            cfg,
            pixel_sr: g.beam_step_rad * g.col_step_rad,
            beam_step_rad: g.beam_step_rad,
            col_step_rad: g.col_step_rad,
            geom: g,
        };
        for (k, c) in clusters.clusters.iter().enumerate() {
            // A person's top is at least min_height above the ground and the bottom at most
            // max_bottom: a cluster (or any part of it) shorter than the difference cannot
            // pass, so skip the shape work (most clusters of a scene are clutter). Unless
            // its bottom is at the lowest beam's reach: near the sensor only a head and
            // shoulders are in view.
            if c.max_z - c.min_z < cfg.person_min_height_m - cfg.person_max_bottom_m {
                let p = g.points[clusters.pixels(c)[0] as usize];
                let view_floor = g.view_floor(p[0], p[1]);
                if c.min_z > view_floor + VIEW_FLOOR_TOLERANCE_M {
                    self.rejected += 1;
                    self.leftover.push(k as u32);
                    continue;
                }
            }
            if !self.one_cluster(g, clusters, c, ground, predicted, &test) {
                self.leftover.push(k as u32);
            }
        }
        self.pair_pieces(g, clusters, ground, &test);
        self.merge_pieces();
        self.attach_fragments(g, clusters, cfg);
    }

    /// Tests pairs of leftover clusters as one person: a body the clusterer cut in two
    /// (the upper body and a runner's legs, or two halves of a body behind a thin
    /// occluder), where neither piece alone passes. A pair is tried when the pieces' means
    /// are within `PAIR_RADIUS_M` on the ground plane and they touch within `attach_gap_m`
    /// (plus `cluster_dist_per_m` per metre of range); it counts when the union passes the
    /// person test, and no detection's centroid is within `attach_radius_m` of the pair.
    /// Pieces of clutter that together make a person-shaped thing are what any single
    /// cluster could be too: the same evidence rules apply to them afterwards.
    fn pair_pieces(
        &mut self,
        g: &ScanGeometry,
        clusters: &Clusterer,
        ground: &GroundModel,
        test: &Test<'_>,
    ) {
        let cfg = test.cfg;
        if self.leftover.len() < 2 || cfg.attach_radius_m <= 0.0 {
            return;
        }
        self.leftover_xy.clear();
        self.leftover_used.clear();
        for &k in &self.leftover {
            let px = clusters.pixels(&clusters.clusters[k as usize]);
            let mut m = [0.0f32; 2];
            for &i in px {
                let p = g.points[i as usize];
                m[0] += p[0];
                m[1] += p[1];
            }
            let n = px.len().max(1) as f32;
            self.leftover_xy.push([m[0] / n, m[1] / n]);
            self.leftover_used.push(false);
        }
        // The least a person shows from bottom to top: the minimum height over the highest
        // bottom allowed (legs hidden), and never under a head and shoulders.
        let lift = (cfg.person_min_height_m
            - cfg.person_max_hidden_bottom_m.max(cfg.person_max_bottom_m))
        .max(MIN_PAIR_SPAN_M);
        let mut any = false;
        for a in 0..self.leftover.len() {
            for b in a + 1..self.leftover.len() {
                if self.leftover_used[a] || self.leftover_used[b] {
                    continue;
                }
                let (ka, kb) = (self.leftover[a] as usize, self.leftover[b] as usize);
                let (ca, cb) = (&clusters.clusters[ka], &clusters.clusters[kb]);
                let (xa, xb) = (self.leftover_xy[a], self.leftover_xy[b]);
                if (xa[0] - xb[0]).powi(2) + (xa[1] - xb[1]).powi(2) > PAIR_RADIUS_M * PAIR_RADIUS_M
                    || ca.max_z.max(cb.max_z) - ca.min_z.min(cb.min_z) < lift
                {
                    continue;
                }
                // Pieces within reach of a person found whole are that person's limbs, or a
                // half of them cut off by a post in front: `attach_fragments` and
                // `merge_pieces` decide those (a pair here would be a second track).
                let mid = [0.5 * (xa[0] + xb[0]), 0.5 * (xa[1] + xb[1])];
                let r2 = cfg.attach_radius_m * cfg.attach_radius_m;
                if self.detections.iter().any(|d| {
                    (d.centroid[0] - mid[0]).powi(2) + (d.centroid[1] - mid[1]).powi(2) <= r2
                }) {
                    continue;
                }
                let (pa, pb) = (clusters.pixels(ca), clusters.pixels(cb));
                let union = pa.iter().chain(pb).copied();
                let s = shape(&g.points, union.clone());
                let hidden = self.bottom_hidden(g, union.clone());
                let Some((gz, h)) = test.person(&s, ground, hidden) else {
                    continue;
                };
                let range = (s.mean[0].powi(2) + s.mean[1].powi(2)).sqrt();
                let thr = cfg.attach_gap_m + cfg.cluster_dist_per_m * range;
                if min_gap2(&g.points, pa, pb, thr * thr) > thr * thr {
                    continue;
                }
                self.push(g, test, union, &s, gz, h);
                self.leftover_used[a] = true;
                self.leftover_used[b] = true;
                any = true;
            }
        }
        if any {
            let used = &self.leftover_used;
            let mut j = 0;
            self.leftover.retain(|_| {
                j += 1;
                !used[j - 1]
            });
        }
    }

    /// Joins leftover clusters to the detection they are limbs of. The clusterer cuts a
    /// swinging arm or a runner's trailing leg off the body where the gap between them
    /// spans more than its reach in the image (measured on the scenes: up to a tenth of a
    /// runner's points at 10 m, in pieces of 10-60 returns, a few scans in ten, 0.1-0.45 m
    /// from the nearest point of the body). A leftover joins a detection with more points
    /// than itself when it lies between the detection's ground and top, wholly within
    /// `attach_radius_m` of its centroid on the ground plane (the reach of a body's limbs),
    /// and within `attach_gap_m` (plus `cluster_dist_per_m` per metre of range) of one of
    /// its points; of several such detections, the nearest. Static clutter is background
    /// and never a leftover once the background is learned; what moves beside a person
    /// within their limbs' reach is another person, whose own detection is nearer.
    fn attach_fragments(&mut self, g: &ScanGeometry, clusters: &Clusterer, cfg: &PerceptionConfig) {
        if self.detections.is_empty() || self.leftover.is_empty() || cfg.attach_radius_m <= 0.0 {
            return;
        }
        let r2 = cfg.attach_radius_m * cfg.attach_radius_m;
        self.owner.clear();
        let mut any = false;
        for &k in &self.leftover {
            let c = &clusters.clusters[k as usize];
            let px = clusters.pixels(c);
            let mut own = (f32::INFINITY, NO_OWNER);
            for (di, d) in self.detections.iter().enumerate() {
                if c.len >= d.len
                    || c.min_z < d.ground_z - ATTACH_Z_TOLERANCE_M
                    || c.max_z > d.ground_z + d.height + ATTACH_Z_TOLERANCE_M
                {
                    continue;
                }
                let within = px.iter().all(|&i| {
                    let p = g.points[i as usize];
                    (p[0] - d.centroid[0]).powi(2) + (p[1] - d.centroid[1]).powi(2) <= r2
                });
                if !within {
                    continue;
                }
                let range = (d.centroid[0].powi(2) + d.centroid[1].powi(2)).sqrt();
                let thr = cfg.attach_gap_m + cfg.cluster_dist_per_m * range;
                let gap2 = min_gap2(
                    &g.points,
                    px,
                    &self.members[d.start as usize..(d.start + d.len) as usize],
                    thr * thr,
                );
                if gap2 <= thr * thr && gap2 < own.0 {
                    own = (gap2, di as u16);
                }
            }
            any |= own.1 != NO_OWNER;
            self.owner.push(own.1);
        }
        if !any {
            return;
        }
        self.spare_members.clear();
        for (di, d) in self.detections.iter_mut().enumerate() {
            let start = self.spare_members.len();
            self.spare_members
                .extend_from_slice(&self.members[d.start as usize..(d.start + d.len) as usize]);
            for (&k, _) in self
                .leftover
                .iter()
                .zip(&self.owner)
                .filter(|(_, o)| **o as usize == di)
            {
                self.spare_members
                    .extend_from_slice(clusters.pixels(&clusters.clusters[k as usize]));
            }
            let added = &self.spare_members[start + d.len as usize..];
            if added.is_empty() {
                d.start = start as u32;
                continue;
            }
            let mut sum = d.centroid.map(|v| v as f64 * d.len as f64);
            let mut top = d.ground_z + d.height;
            for &i in added {
                let p = g.points[i as usize];
                for k in 0..3 {
                    sum[k] += p[k] as f64;
                }
                top = top.max(p[2]);
            }
            let len = self.spare_members.len() - start;
            d.start = start as u32;
            d.len = len as u32;
            d.centroid = sum.map(|v| (v / len as f64) as f32);
            d.height = top - d.ground_z;
        }
        std::mem::swap(&mut self.members, &mut self.spare_members);
    }

    /// Whether the lower edge of a shape is covered by something nearer: under at least
    /// `HIDDEN_BOTTOM_FRACTION` of its columns, the first return within `OCCLUDER_ROWS`
    /// beams below its lowest pixel is `OCCLUDER_MARGIN_M` nearer than that pixel. A person
    /// behind a bench, a car or another person shows only the upper body, whose bottom
    /// floats above the ground like a sign's; a sign's lower edge has the ground or a
    /// wall behind it below, farther away, never something in front.
    fn bottom_hidden(&mut self, g: &ScanGeometry, pixels: impl Iterator<Item = u32>) -> bool {
        let w = g.w;
        if self.col_low.len() != w {
            return false;
        }
        for i in pixels {
            let (r, c) = (i as usize / w, i as usize % w);
            let low = &mut self.col_low[c];
            if *low == u32::MAX {
                self.cols_used.push(c as u32);
                *low = r as u32;
            } else {
                *low = (*low).max(r as u32);
            }
        }
        let (mut cols, mut hidden) = (0u32, 0u32);
        for &c in &self.cols_used {
            let c = c as usize;
            let r = self.col_low[c] as usize;
            self.col_low[c] = u32::MAX;
            cols += 1;
            let own = g.range[r * w + c];
            let nearer = (r + 1..(r + 1 + OCCLUDER_ROWS).min(g.h)).any(|rr| {
                let q = g.range[rr * w + c];
                q > 0.0 && q < own - OCCLUDER_MARGIN_M
            });
            hidden += u32::from(nearer);
        }
        self.cols_used.clear();
        cols > 0 && hidden as f32 >= HIDDEN_BOTTOM_FRACTION * cols as f32
    }

    /// Joins detections whose centroids are closer on the ground plane than two people's
    /// ever come (`MIN_SEPARATION_M`): they are pieces of one person cut apart by something
    /// in front (a pole, a sign post), which would otherwise be two tracks, one of them
    /// false (measured: a walker passing behind the walkway's pole).
    fn merge_pieces(&mut self) {
        let n = self.detections.len();
        if n < 2 {
            return;
        }
        self.group.clear();
        self.group.extend(0..n as u16);
        let mut merged = false;
        for a in 0..n {
            for b in a + 1..n {
                let (da, db) = (&self.detections[a], &self.detections[b]);
                let d2 = (da.centroid[0] - db.centroid[0]).powi(2)
                    + (da.centroid[1] - db.centroid[1]).powi(2);
                let (ga, gb) = (self.group[a], self.group[b]);
                if d2 < MIN_SEPARATION_M * MIN_SEPARATION_M && ga != gb {
                    for g in self.group.iter_mut().filter(|g| **g == gb) {
                        *g = ga;
                    }
                    merged = true;
                }
            }
        }
        if !merged {
            return;
        }
        self.spare_members.clear();
        self.spare_detections.clear();
        for root in 0..n {
            if self.group[root] as usize != root {
                continue;
            }
            let start = self.spare_members.len();
            let mut out = self.detections[root];
            let (mut sum, mut top) = ([0.0f32; 3], f32::NEG_INFINITY);
            for j in (0..n).filter(|&j| self.group[j] as usize == root) {
                let d = self.detections[j];
                self.spare_members
                    .extend_from_slice(&self.members[d.start as usize..(d.start + d.len) as usize]);
                for k in 0..3 {
                    sum[k] += d.centroid[k] * d.len as f32;
                }
                top = top.max(d.ground_z + d.height);
                out.strong |= d.strong;
                out.shape_trusted |= d.shape_trusted;
                out.static_plausible |= d.static_plausible;
            }
            let len = self.spare_members.len() - start;
            out.start = start as u32;
            out.len = len as u32;
            out.centroid = sum.map(|v| v / len.max(1) as f32);
            out.height = top - out.ground_z;
            self.spare_detections.push(out);
        }
        std::mem::swap(&mut self.members, &mut self.spare_members);
        std::mem::swap(&mut self.detections, &mut self.spare_detections);
    }

    fn one_cluster(
        &mut self,
        g: &ScanGeometry,
        clusters: &Clusterer,
        c: &Cluster,
        ground: &GroundModel,
        predicted: &[[f32; 2]],
        test: &Test<'_>,
    ) -> bool {
        let px = clusters.pixels(c);
        let whole = shape(&g.points, px.iter().copied());
        let mut seeds = [[0.0f32; 2]; MAX_SPLIT];
        let mut k = 0;
        // Tracks predicted within the cluster's footprint (an oriented box).
        for p in predicted {
            let a = p[0] * whole.axis[0] + p[1] * whole.axis[1] - whole.min_proj;
            let b = -p[0] * whole.axis[1] + p[1] * whole.axis[0]
                - (-whole.mean[0] * whole.axis[1] + whole.mean[1] * whole.axis[0]);
            if k < MAX_SPLIT
                && a >= -SEED_MARGIN_M
                && a <= whole.length + SEED_MARGIN_M
                && b.abs() <= 0.5 * whole.width + SEED_MARGIN_M
            {
                seeds[k] = *p;
                k += 1;
            }
        }
        let seeds_from_tracks = k;
        if k < 2 && whole.length > test.cfg.split_length_m {
            k = ((whole.length / test.cfg.person_width_m).round() as usize).clamp(2, MAX_SPLIT);
            for (j, s) in seeds.iter_mut().enumerate().take(k) {
                let a = whole.min_proj + (j as f32 + 0.5) * whole.length / k as f32;
                let b = -whole.mean[0] * whole.axis[1] + whole.mean[1] * whole.axis[0];
                *s = [
                    a * whole.axis[0] - b * whole.axis[1],
                    a * whole.axis[1] + b * whole.axis[0],
                ];
            }
        }
        // Splits guessed from length alone must show heads: a dip in height between parts
        // (a hedge or a bench is as tall at every point along it).
        let need_dip = k >= 2 && seeds_from_tracks < 2;
        if k >= 2
            && self.split(
                g,
                px,
                &mut seeds[..k],
                ground,
                test,
                need_dip.then_some(&whole),
            )
        {
            return true;
        }
        let hidden = self.bottom_hidden(g, px.iter().copied());
        match test.person(&whole, ground, hidden) {
            Some((gz, h)) => {
                self.push(g, test, px.iter().copied(), &whole, gz, h);
                true
            }
            None => {
                self.rejected += 1;
                false
            }
        }
    }

    /// k-means on the ground plane; keeps the split when two or more parts are people, the
    /// other parts' points going to the nearest person part.
    fn split(
        &mut self,
        g: &ScanGeometry,
        px: &[u32],
        seeds: &mut [[f32; 2]],
        ground: &GroundModel,
        test: &Test<'_>,
        dip_along: Option<&Shape>,
    ) -> bool {
        let k = seeds.len();
        self.part.clear();
        self.part.resize(px.len(), 0);
        for _ in 0..KMEANS_ITERS {
            let mut sum = [[0.0f32; 3]; MAX_SPLIT];
            for (j, &i) in px.iter().enumerate() {
                let p = g.points[i as usize];
                let best = nearest(seeds, [p[0], p[1]]);
                self.part[j] = best as u8;
                sum[best][0] += p[0];
                sum[best][1] += p[1];
                sum[best][2] += 1.0;
            }
            for (s, a) in seeds.iter_mut().zip(&sum) {
                if a[2] > 0.0 {
                    *s = [a[0] / a[2], a[1] / a[2]];
                }
            }
        }
        let mut ok = [None; MAX_SPLIT];
        let mut shapes = [None; MAX_SPLIT];
        for q in 0..k {
            let part = &self.part;
            let s = shape(
                &g.points,
                px.iter()
                    .zip(part)
                    .filter(|(_, p)| **p as usize == q)
                    .map(|(i, _)| *i),
            );
            if s.n > 0 {
                let part = std::mem::take(&mut self.part);
                let hidden = self.bottom_hidden(
                    g,
                    px.iter()
                        .zip(&part)
                        .filter(|(_, p)| **p as usize == q)
                        .map(|(i, _)| *i),
                );
                self.part = part;
                ok[q] = test.person(&s, ground, hidden);
                shapes[q] = Some(s);
            }
        }
        let people = ok.iter().filter(|o| o.is_some()).count();
        if people < 2 {
            return false;
        }
        // Two people's centres are never closer than their bodies allow: parts closer than
        // that are halves of one person (two tracks that drifted onto the same body).
        for a in 0..k {
            for b in a + 1..k {
                if let (Some(sa), Some(sb), Some(_), Some(_)) = (shapes[a], shapes[b], ok[a], ok[b])
                {
                    let d2 = (sa.mean[0] - sb.mean[0]).powi(2) + (sa.mean[1] - sb.mean[1]).powi(2);
                    if d2 < MIN_SEPARATION_M * MIN_SEPARATION_M {
                        return false;
                    }
                }
            }
        }
        if let Some(whole) = dip_along {
            if !heads_apart(g, px, &shapes[..k], whole) {
                return false;
            }
        }
        // Non-person parts join the nearest person part.
        for j in 0..px.len() {
            let q = self.part[j] as usize;
            if ok[q].is_none() {
                let p = g.points[px[j] as usize];
                let mut best = (f32::INFINITY, q);
                for (r, s) in shapes.iter().enumerate() {
                    if let (Some(s), Some(_)) = (s, ok[r]) {
                        let d = (s.mean[0] - p[0]).powi(2) + (s.mean[1] - p[1]).powi(2);
                        if d < best.0 {
                            best = (d, r);
                        }
                    }
                }
                self.part[j] = best.1 as u8;
            }
        }
        for q in 0..k {
            if let (Some((gz, h)), Some(_)) = (ok[q], shapes[q]) {
                let part = std::mem::take(&mut self.part);
                let it = px
                    .iter()
                    .zip(&part)
                    .filter(|(_, p)| **p as usize == q)
                    .map(|(i, _)| *i);
                let s = shape(&g.points, it.clone());
                self.push(g, test, it, &s, gz, h);
                self.part = part;
            }
        }
        true
    }

    fn push(
        &mut self,
        g: &ScanGeometry,
        test: &Test<'_>,
        px: impl Iterator<Item = u32> + Clone,
        s: &Shape,
        ground_z: f32,
        height: f32,
    ) {
        if self.detections.len() >= self.max_detections {
            self.overflow += 1;
            return;
        }
        let (strong, shape_trusted, static_plausible, strong_resolved) =
            test.strong(g, px.clone(), s, ground_z);
        let start = self.members.len();
        self.members.extend(px);
        let len = self.members.len() - start;
        self.detections.push(Detection {
            start: start as u32,
            len: len as u32,
            centroid: s.mean,
            ground_z,
            height,
            strong,
            shape_trusted,
            static_plausible,
            strong_resolved,
            moving: false,
            believed: true,
        });
    }

    /// Keeps only the detections `keep` accepts (given the detection and its pixels);
    /// their pixels stay where they are in `members`.
    pub fn retain(&mut self, mut keep: impl FnMut(&Detection, &[u32]) -> bool) {
        let members = &self.members;
        let before = self.detections.len();
        self.detections
            .retain(|d| keep(d, &members[d.start as usize..(d.start + d.len) as usize]));
        self.rejected += (before - self.detections.len()) as u32;
    }

    /// The pixels of a detection.
    pub fn pixels(&self, d: &Detection) -> &[u32] {
        &self.members[d.start as usize..(d.start + d.len) as usize]
    }

    /// Detection `k` and its pixels, to shrink in place (see `carried`): a detection whose
    /// `len` is lowered keeps the first `len` of them.
    pub(crate) fn detection_mut(&mut self, k: usize) -> Option<(&mut Detection, &mut [u32])> {
        let d = self.detections.get_mut(k)?;
        let px = self
            .members
            .get_mut(d.start as usize..(d.start + d.len) as usize)?;
        Some((d, px))
    }
}

/// Whether the height drops by `HEAD_DIP_M` between every two neighbouring parts along the
/// cluster's long axis (heads and shoulders, or a gap), rather than staying level.
fn heads_apart(g: &ScanGeometry, px: &[u32], parts: &[Option<Shape>], whole: &Shape) -> bool {
    // Parts' positions along the axis, sorted; the boundaries are midway between them.
    let mut along = [(0.0f32, 0.0f32); MAX_SPLIT];
    let mut n = 0;
    for s in parts.iter().flatten() {
        along[n] = (
            s.mean[0] * whole.axis[0] + s.mean[1] * whole.axis[1],
            s.max_z,
        );
        n += 1;
    }
    let along = &mut along[..n];
    along.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut band_top = [f32::NEG_INFINITY; MAX_SPLIT];
    for &i in px {
        let p = g.points[i as usize];
        let a = p[0] * whole.axis[0] + p[1] * whole.axis[1];
        for j in 0..n.saturating_sub(1) {
            let b = 0.5 * (along[j].0 + along[j + 1].0);
            if (a - b).abs() <= DIP_BAND_M {
                band_top[j] = band_top[j].max(p[2]);
            }
        }
    }
    (0..n.saturating_sub(1)).all(|j| band_top[j] <= along[j].1.min(along[j + 1].1) - HEAD_DIP_M)
}

/// Smallest squared 3D distance between a point of `a` and a point of `b` (pixels into
/// `points`), stopping early once one is at most `enough`.
fn min_gap2(points: &[[f32; 3]], a: &[u32], b: &[u32], enough: f32) -> f32 {
    let mut best = f32::INFINITY;
    for &i in a {
        let p = points[i as usize];
        for &j in b {
            let q = points[j as usize];
            let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
            if d2 < best {
                best = d2;
                if best <= enough {
                    return best;
                }
            }
        }
    }
    best
}

fn nearest(seeds: &[[f32; 2]], p: [f32; 2]) -> usize {
    let mut best = (f32::INFINITY, 0);
    for (j, s) in seeds.iter().enumerate() {
        let d = (s[0] - p[0]).powi(2) + (s[1] - p[1]).powi(2);
        if d < best.0 {
            best = (d, j);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::LidarProfile;

    /// An upright board facing the sensor: the plane x = `x`, |y - y0| <= half, z0..z1.
    struct Board {
        x: f32,
        y0: f32,
        half: f32,
        z0: f32,
        z1: f32,
    }

    const GROUND_Z: f32 = -1.5;

    /// Ray-casts boards over flat ground at `GROUND_Z` (sensor at the origin) and runs
    /// ground labelling, clustering and the detector on the boards' returns.
    fn detect(boards: &[Board]) -> (ScanGeometry, PersonDetector) {
        let info = synthetic_sensor("OS-1-128", 128, "2048x10", LidarProfile::Legacy).unwrap();
        let mut g = ScanGeometry::new(&info);
        let n = g.w * g.h;
        let cfg = PerceptionConfig::default();
        let mut range = vec![0u32; n];
        let mut fg = vec![false; n];
        for i in 0..n {
            let (d, o) = (g.direction(i), g.origin(i));
            let mut best = (f32::INFINITY, false);
            if d[2] < -1e-3 {
                best = ((GROUND_Z - o[2]) / d[2], false);
            }
            for b in boards {
                if d[0] <= 1e-3 {
                    continue;
                }
                let t = (b.x - o[0]) / d[0];
                let (y, z) = (o[1] + t * d[1], o[2] + t * d[2]);
                if t > 0.0 && t < best.0 && (y - b.y0).abs() <= b.half && z >= b.z0 && z <= b.z1 {
                    best = (t, true);
                }
            }
            if best.0 < 60.0 {
                range[g.staggered[i] as usize] = (best.0 * 1000.0) as u32;
                fg[i] = best.1;
            }
        }
        g.project(&range);
        let mut ground = GroundModel::new(
            g.w,
            n,
            |i| {
                let d = g.direction(i);
                d[1].atan2(d[0])
            },
            &cfg,
        );
        let mut is_ground = vec![false; n];
        ground.label(g.w, g.h, &g.points, None, &mut is_ground);
        for (f, gr) in fg.iter_mut().zip(&is_ground) {
            *f &= !*gr;
        }
        let mut clusters = Clusterer::new(n, &cfg);
        clusters.run(&g, &fg);
        let mut det = PersonDetector::new(n, g.w, &cfg);
        det.run(&g, &clusters, &ground, &[], &cfg);
        (g, det)
    }

    fn body(x: f32, y0: f32, bottom: f32) -> Board {
        Board {
            x,
            y0,
            half: 0.2,
            z0: GROUND_Z + bottom,
            z1: GROUND_Z + 1.75,
        }
    }

    #[test]
    fn a_limb_cut_off_the_body_joins_it() {
        // A forearm-sized piece 12 cm beside the body (5 columns at 8 m: beyond the
        // clusterer's reach), at hip height.
        let arm = Board {
            x: 8.0,
            y0: 0.3,
            half: 0.04,
            z0: GROUND_Z + 0.8,
            z1: GROUND_Z + 1.1,
        };
        let (_, alone) = detect(&[body(8.0, 0.0, 0.0)]);
        let (_, with_arm) = detect(&[body(8.0, 0.0, 0.0), arm]);
        assert_eq!(alone.detections.len(), 1);
        assert_eq!(with_arm.detections.len(), 1);
        let (a, b) = (alone.detections[0].len, with_arm.detections[0].len);
        assert!(b > a + 10, "the arm's returns were not joined: {a} -> {b}");
        // A post 1.5 m beside the person stays out of them.
        let post = Board {
            x: 8.0,
            y0: 1.5,
            half: 0.05,
            z0: GROUND_Z,
            z1: GROUND_Z + 0.8,
        };
        let (_, with_post) = detect(&[body(8.0, 0.0, 0.0), post]);
        assert_eq!(with_post.detections[0].len, a);
    }

    #[test]
    fn a_body_cut_in_two_is_one_person() {
        // Legs up to 0.8 m and the upper body from 1.0 m, 20 cm apart (3 beams at 8 m:
        // beyond the clusterer's reach): the legs are too short for a person, the upper
        // body floats. Together they are one.
        let legs = Board {
            z1: GROUND_Z + 0.8,
            ..body(8.0, 0.0, 0.0)
        };
        let upper = body(8.0, 0.0, 1.0);
        let (_, alone) = detect(&[upper]);
        assert!(alone.detections.is_empty());
        let (_, both) = detect(&[legs, body(8.0, 0.0, 1.0)]);
        assert_eq!(both.detections.len(), 1);
        let d = &both.detections[0];
        assert!((d.height - 1.75).abs() < 0.1, "{}", d.height);
    }

    #[test]
    fn an_upper_body_behind_something_nearer_is_a_person_a_floating_one_is_not() {
        // The legs below 0.7 m hidden by a 2 m wide box 2 m in front of the person; a
        // board of the same shape in the open is a sign.
        let (_, floating) = detect(&[body(8.0, 0.0, 0.7)]);
        assert!(
            floating.detections.is_empty(),
            "a floating board is a person"
        );
        let occluder = Board {
            x: 6.0,
            y0: 0.0,
            half: 1.0,
            z0: GROUND_Z,
            z1: GROUND_Z + 1.0,
        };
        let (g, hidden) = detect(&[body(8.0, 0.0, 0.0), occluder]);
        assert_eq!(
            hidden.detections.len(),
            1,
            "the person behind the box is lost"
        );
        let d = &hidden.detections[0];
        // Only the upper body is in view: nothing below the box's shadow (0.83 m up).
        let low = hidden
            .pixels(d)
            .iter()
            .map(|&i| g.points[i as usize][2])
            .fold(f32::INFINITY, f32::min);
        assert!(low > GROUND_Z + 0.8, "{low}");
        assert!((d.centroid[0] - 8.0).abs() < 0.1, "{:?}", d.centroid);
    }
}
