//! Perception: scans in, people with stable ids and their recent points out.
//!
//! Per scan (all buffers allocated in [`Perception::new`]; steady state allocates nothing):
//! 0. the sensor's mount ([`mount`]): configured, or estimated from the ground and the IMU
//!    ([`Perception::imu`]); until an estimate is confident, what is known (the IMU's
//!    pitch and roll, or the level assumption);
//! 1. project the range image into image-order points ([`geometry`]), in the world frame of
//!    docs/frames.md once the mount is known (z up, ground at z = 0);
//! 2. foreground = nearer than the per-pixel background ([`background`]);
//! 3. drop ground pixels found by a slope walk up each column ([`ground`]);
//! 4. connected components with a 3D distance test ([`cluster`]);
//! 5. person test, splitting merged people ([`detect`]);
//! 6. Kalman + Hungarian tracking ([`tracker`]), carried objects split off their carrier's
//!    points ([`carried`]), and per-track point windows ([`window`]);
//! 7. background update, with tracked pixels protected from absorption.
//!
//! Detection runs during the background's learning period too (`detect_while_learning`):
//! people in view from the first scan are tracked from the second, and their pixels are
//! kept out of the background, so someone standing still from t = 0 is never learned into
//! it. A tentative track is confirmed only on a believed detection: one that stands mostly
//! nearer than what its pixels returned before (something moved into view; while learning,
//! in a steady view only), or whose shape alone is convincing (`trust_shape_while_learning`:
//! strong, and resolved finely enough to show head, shoulders and legs). A person standing
//! still since before the first scan, too far out for the trusted shape, has neither: a
//! tentative track that passes the static test (`static_*`: whole body, trunk wider than
//! legs, head narrower than trunk; or a strong shape resolved by at least four columns)
//! lives on, its pixels kept out of the background, and is reported once the test has held
//! on `static_confirm_scans` of the last twice as many scans. Someone moving in place (looking
//! around, gesturing, swaying) is believed on micro-motion (`micro_motion_*`: a fraction of
//! the detection's pixels moved by a few centimetres against a snapshot of a fraction of a
//! second before); posts, boxes and benches do not move. Clutter without any evidence
//! loses its track after `tentative_evidence_hits` and is learned. The first scan alone
//! cannot tell a fixed sensor from a moving one: nobody is reported in it, and its
//! `ScanStats::detecting` is false.

pub mod background;
pub mod carried;
pub mod cluster;
pub mod config;
pub mod detect;
pub mod geometry;
pub mod ground;
pub mod hungarian;
pub mod kalman;
pub mod metrics;
pub mod mount;
pub mod synth;
pub mod tracker;
pub mod window;

pub use config::{ConfigError, PerceptionConfig};
pub use mount::{Mount, MountSource, MountSpec};
pub use tracker::{Track, TrackState};
pub use window::{TrackWindow, WindowFrame};

use crate::ouster::metadata::SensorInfo;
use crate::ouster::scan::LidarScan;
use background::BackgroundModel;
use carried::CarrySplitter;
use cluster::Clusterer;
use detect::PersonDetector;
use geometry::ScanGeometry;
use ground::GroundModel;
use mount::{MountEstimator, MountTunables};
use tracker::Tracker;
use window::WindowPool;

/// Counts of what one scan went through (for logs and the stats service).
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct ScanStats {
    pub frame_id: u32,
    pub timestamp_ns: u64,
    /// Still learning the background.
    pub learning: bool,
    /// People could be reported this scan (false on a relearn scan, on the first scan of
    /// learning, and while learning when `detect_while_learning` is off): evaluation skips
    /// scans without.
    pub detecting: bool,
    /// Fraction of the returns with a known background that read away from it (see
    /// `BackgroundModel::foreground`); negative when none had one.
    pub view_change: f32,
    /// The view changed wholesale this scan and the background is learned afresh.
    pub relearned: bool,
    pub returns: u32,
    pub foreground: u32,
    pub ground_removed: u32,
    pub clusters: u32,
    pub clusters_dropped: u32,
    pub detections: u32,
    /// Detections passing the strong person test.
    pub strong_detections: u32,
    /// Detections that are evidence for a person (`Detection::believed`); the others only
    /// keep tentative tracks alive.
    pub believed_detections: u32,
    pub rejected: u32,
    /// Points split off people this scan as carried objects (see `carried`).
    pub carried_points: u32,
    pub confirmed_tracks: u32,
    /// The mount in use this scan (see `Perception::mount`).
    pub mount: Mount,
}

/// During learning, the fraction of a detection's pixels that must be nearer than their
/// background (`BackgroundModel::foreground`'s `backed`) for it to count without its shape
/// being trusted.
const BACKED_FRACTION: f32 = 0.5;
/// ... or this fraction for a detection that passes the strong test: on the second scan a
/// runner has moved only part of their body onto pixels that returned farther before
/// (measured: 0.49 of a runner 12 m out in the court scene), where static clutter, strong
/// or not, shows none.
const STRONG_BACKED_FRACTION: f32 = 0.25;
/// Consecutive steady scans (see `learn_steady_fraction`) before detections count while
/// learning. One is not enough: a view that jumps between a few poses (a sensor swinging,
/// or a looped capture of a moving one) reads the same as a pose seen before now and then.
/// On the second scan of learning there is only one pose before it to compare with, so its
/// one comparison is all the steadiness there can be (a repeat needs two poses before).
const LEARN_STEADY_SCANS: u32 = 2;
/// Scans at the start of learning that may confirm no one: one scan alone cannot tell a
/// fixed sensor from a moving one.
const LEARN_UNDECIDED_SCANS: u32 = 1;
/// Fewest pixels that must have moved for the micro-motion test (see `moved_a_little`).
const MOTION_MIN_PIXELS: u32 = 3;

pub struct Perception {
    cfg: PerceptionConfig,
    geom: ScanGeometry,
    background: BackgroundModel,
    ground: GroundModel,
    clusterer: Clusterer,
    detector: PersonDetector,
    carry: CarrySplitter,
    tracker: Tracker,
    windows: WindowPool,
    /// Estimates the mount; consulted only while `estimating` (no mount configured, and
    /// `mount_estimate`).
    mount_estimator: MountEstimator,
    estimating: bool,
    /// The mount the points are in.
    mount: Mount,
    fg: Vec<bool>,
    /// Foreground nearer than a settled background (see `BackgroundModel::foreground`).
    backed: Vec<bool>,
    /// Pixels the ground map must not learn from this scan.
    keep_out: Vec<bool>,
    is_ground: Vec<bool>,
    tracked: Vec<bool>,
    predicted: Vec<[f32; 2]>,
    /// Consecutive scans whose view changed by at most `learn_steady_fraction`.
    steady_scans: u32,
    /// Scans since the background started learning (from the first scan, or a relearn).
    learn_scan: u32,
    /// Range images (image order) for the micro-motion test: `motion_old` is between
    /// `motion_lag` and twice that many scans old, `motion_new` younger (see
    /// `micro_motion_*`); `motion_age` counts scans since `motion_new` was taken, and
    /// `motion_snaps` snapshots taken (none compared before two).
    motion_old: Vec<f32>,
    motion_new: Vec<f32>,
    motion_lag: u32,
    /// The sensor's frame rate (metadata), for `motion_lag`.
    fps: u32,
    motion_age: u32,
    motion_snaps: u32,
    stats: ScanStats,
}

impl Perception {
    pub fn new(info: &SensorInfo, cfg: PerceptionConfig) -> Result<Perception, ConfigError> {
        cfg.validate()?;
        let mut geom = ScanGeometry::new(info);
        let n = geom.w * geom.h;
        let mount = match &cfg.mount {
            Some(m) => m.to_mount(),
            None => Mount::level(),
        };
        if mount.source == MountSource::Configured {
            geom.set_mount(mount.pose());
        }
        let mount_estimator = MountEstimator::new(info, &geom, mount_tunables(&cfg));
        let estimating = cfg.mount.is_none() && cfg.mount_estimate;
        let mut ground = GroundModel::new(geom.w, n, |i| pixel_azimuth(&geom, i), &cfg);
        ground.set_mount(
            |i| pixel_azimuth(&geom, i),
            geom.sensor_pos()[2],
            &mount::Pose::IDENTITY,
        );
        Ok(Perception {
            mount_estimator,
            estimating,
            mount,
            background: BackgroundModel::new(n, &cfg),
            ground,
            clusterer: Clusterer::new(n, &cfg),
            detector: PersonDetector::new(n, geom.w, &cfg),
            carry: CarrySplitter::new(n),
            tracker: Tracker::new(&cfg),
            windows: WindowPool::new(
                cfg.max_tracks,
                cfg.window_frames,
                cfg.window_points,
                cfg.window_min_points,
            ),
            fg: vec![false; n],
            backed: vec![false; n],
            keep_out: vec![false; n],
            is_ground: vec![false; n],
            tracked: vec![false; n],
            predicted: Vec::with_capacity(cfg.max_tracks),
            steady_scans: 0,
            learn_scan: 0,
            motion_old: vec![0.0; n],
            motion_new: vec![0.0; n],
            motion_lag: motion_lag(&cfg, info.fps),
            fps: info.fps,
            motion_age: 0,
            motion_snaps: 0,
            stats: ScanStats::default(),
            geom,
            cfg,
        })
    }

    pub fn config(&self) -> &PerceptionConfig {
        &self.cfg
    }

    /// Applies new tunables in place, keeping the learned background and the tracks (what
    /// SIGHUP wants). Changes to sizes and capacities (tracks, windows, clusters, detections,
    /// the ground grid) cannot be applied to a running stage: they are an error naming the
    /// key, and the caller rebuilds the stage instead.
    pub fn set_config(&mut self, cfg: PerceptionConfig) -> Result<(), ConfigError> {
        cfg.validate()?;
        let c = &self.cfg;
        let fixed = [
            ("max_tracks", c.max_tracks == cfg.max_tracks),
            ("window_frames", c.window_frames == cfg.window_frames),
            ("window_points", c.window_points == cfg.window_points),
            (
                "window_min_points",
                c.window_min_points == cfg.window_min_points,
            ),
            ("max_clusters", c.max_clusters == cfg.max_clusters),
            ("max_detections", c.max_detections == cfg.max_detections),
            ("ground_sectors", c.ground_sectors == cfg.ground_sectors),
            ("ground_bin_m", c.ground_bin_m == cfg.ground_bin_m),
            (
                "ground_max_range_m",
                c.ground_max_range_m == cfg.ground_max_range_m,
            ),
        ];
        if let Some((field, _)) = fixed.iter().find(|(_, same)| !same) {
            return Err(ConfigError {
                field,
                problem: "changes a capacity: needs a rebuild of the stage".into(),
            });
        }
        self.background.set_tunables(&cfg);
        self.clusterer.set_tunables(&cfg);
        self.ground.set_tunables(&cfg);
        self.tracker.set_tunables(&cfg);
        self.mount_estimator.set_tunables(mount_tunables(&cfg));
        self.motion_lag = motion_lag(&cfg, self.fps);
        let mount_changed =
            cfg.mount != self.cfg.mount || cfg.mount_estimate != self.cfg.mount_estimate;
        self.cfg = cfg;
        if mount_changed {
            // A new configured mount (or none any more): use it from the next scan, or
            // estimate afresh.
            self.estimating = self.cfg.mount.is_none() && self.cfg.mount_estimate;
            self.mount_estimator.reset();
            let m = match self.cfg.mount.as_ref() {
                Some(m) => m.to_mount(),
                None => Mount::level(),
            };
            self.apply_mount(m);
        }
        Ok(())
    }

    /// The mount the points are in (configured, estimated, or the level assumption): pitch,
    /// roll, height, `sensor_to_world`, where it came from and how sure it is.
    pub fn mount(&self) -> &Mount {
        &self.mount
    }

    /// One IMU sample of this sensor (feeds the mount estimate's gravity).
    pub fn imu(&mut self, s: &crate::ouster::packet::ImuRepr) {
        if self.estimating {
            self.mount_estimator.imu(s);
        }
    }

    /// Puts the points, the ground map and the tracks in the frame of `m`.
    fn apply_mount(&mut self, m: Mount) {
        let new = m.pose();
        let old = self.geom.to_world;
        let delta = new.after(&old.inverse());
        if new != old {
            self.geom.set_mount(new);
            let geom = &self.geom;
            self.ground
                .set_mount(|i| pixel_azimuth(geom, i), new.t[2], &delta);
            self.tracker.transform(&delta);
        }
        if m.source != self.mount.source || m.moved_from(&self.mount, 0.5, 0.1) {
            tracing::info!(
                "mount: {} height {:.2} m, pitch {:.2} deg, roll {:.2} deg",
                m.source.name(),
                m.height_m,
                m.pitch_deg,
                m.roll_deg
            );
        }
        self.mount = m;
    }

    /// Feeds the estimator this scan (projected, sensor frame available through the
    /// rays) and takes its estimate when it moved enough.
    fn update_mount(&mut self) {
        if !self.estimating {
            return;
        }
        let e = &mut self.mount_estimator;
        e.observe(&self.geom);
        let m = e.estimate();
        let (deg, metres) = (self.cfg.mount_update_deg, self.cfg.mount_update_m);
        if m.source != self.mount.source || m.moved_from(&self.mount, deg, metres) {
            self.apply_mount(m);
        } else {
            // The same frame; fresher confidence numbers.
            self.mount.confidence = m.confidence;
        }
    }

    pub fn geometry(&self) -> &ScanGeometry {
        &self.geom
    }

    /// Runs one scan through the stage; returns the live tracks (tentative ones included:
    /// filter on `state` for people).
    pub fn process(&mut self, scan: &LidarScan) -> &[Track] {
        let time_ns = scan_time(scan, self.stats.timestamp_ns, self.cfg.default_dt_s);
        self.geom.project(&scan.range);
        self.update_mount();
        let learning = self.background.learning();
        let changed = self
            .background
            .foreground(&self.geom.range, &mut self.fg, &mut self.backed);
        let returns = self.geom.range.iter().filter(|r| **r > 0.0).count() as u32;
        let foreground = self.fg.iter().filter(|f| **f).count() as u32;
        let relearn = !learning
            && self.cfg.bg_learn_scans > 0
            && self.cfg.bg_relearn_fraction > 0.0
            && foreground as f32 > self.cfg.bg_relearn_fraction * returns as f32;
        if relearn {
            // The whole view changed: no detection can be trusted this scan.
            self.background.relearn();
            self.learn_scan = 0;
            self.fg.fill(false);
            self.backed.fill(false);
        }
        self.steady_scans = match changed {
            Some(c) if !relearn && c <= self.cfg.learn_steady_fraction => {
                self.steady_scans.saturating_add(1)
            }
            _ => 0,
        };
        let detecting = !relearn
            && (!learning || self.cfg.detect_while_learning)
            && !(learning
                && self.cfg.bg_learn_scans > 0
                && self.learn_scan < LEARN_UNDECIDED_SCANS);
        // Without a background model (no learning) nothing is known to be static, so every
        // ground point may feed the map. While learning, most pixels are unsettled (and so
        // foreground) at first: keeping all of them out would leave the map empty for the
        // whole period, so only what is known to stand in front of the background, and last
        // scan's people (their feet), is kept out.
        let keep_out = if self.cfg.bg_learn_scans == 0 {
            None
        } else if learning {
            for ((k, b), t) in self
                .keep_out
                .iter_mut()
                .zip(&self.backed)
                .zip(&self.tracked)
            {
                *k = *b || *t;
            }
            Some(&self.keep_out[..])
        } else {
            Some(&self.fg[..])
        };
        self.ground.label(
            self.geom.w,
            self.geom.h,
            &self.geom.points,
            keep_out,
            &mut self.is_ground,
        );
        let mut ground_removed = 0u32;
        for (f, g) in self.fg.iter_mut().zip(&self.is_ground) {
            if *f && *g {
                *f = false;
                ground_removed += 1;
            }
        }
        // Micro-motion snapshots: `motion_old` becomes the one taken `motion_lag` scans ago
        // (then ages up to twice that), `motion_new` this scan's range.
        self.motion_age = self.motion_age.saturating_add(1);
        if self.motion_snaps == 0 || self.motion_age >= self.motion_lag {
            std::mem::swap(&mut self.motion_old, &mut self.motion_new);
            self.motion_new.copy_from_slice(&self.geom.range);
            self.motion_age = 0;
            self.motion_snaps = self.motion_snaps.saturating_add(1);
        }
        self.clusterer.run(&self.geom, &self.fg);
        self.tracker.predict(time_ns, &self.cfg);
        self.tracker.predicted_confirmed(&mut self.predicted);
        self.detector.run(
            &self.geom,
            &self.clusterer,
            &self.ground,
            &self.predicted,
            &self.cfg,
        );
        // The first scan of learning cannot tell a steady view from a moving one (there is
        // nothing to compare it with): its detections start and feed tentative tracks,
        // which confirm no one until a later scan believes a detection of theirs. Someone in
        // view from the first scan is reported from the second, when that scan read like the
        // first (see `LEARN_STEADY_SCANS`); a moving sensor's clutter is never believed and
        // its tracks die tentative. Scan 0 is reported as not detecting (`ScanStats`), so
        // evaluation leaves it out.
        let undecided =
            learning && self.cfg.bg_learn_scans > 0 && self.learn_scan < LEARN_UNDECIDED_SCANS;
        if self.cfg.bg_learn_scans > 0 {
            // A detection is evidence for a person when its shape alone is convincing, or
            // when it stands mostly nearer than what its pixels returned before (something
            // moved into view); while learning, only in a steady view: with nothing to
            // compare yet or a view that keeps changing (a moving sensor) every post and
            // bush of the scene is new each scan, and "nearer than before" means nothing.
            // Unbelieved person-shaped clusters still extend tentative tracks, whose pixels
            // are kept out of the background while learning; a track is confirmed on a
            // believed detection or on the static test passed scan after scan
            // (`static_confirm_scans`), and dropped after `tentative_evidence_hits` hits
            // with neither (see `Tracker::update`). So the background never learns a person
            // in view from the start who shows a body's shape, however still.
            let steady =
                !learning || self.steady_scans >= LEARN_STEADY_SCANS.min(self.learn_scan).max(1);
            let (backed, trust_shape) = (&self.backed, self.cfg.trust_shape_while_learning);
            // Micro-motion needs a snapshot old enough, and a steady view (a moving
            // sensor's clutter moves everywhere).
            let motion = self.cfg.micro_motion_min_fraction > 0.0 && self.motion_snaps >= 2;
            let (range, old) = (&self.geom.range, &self.motion_old);
            let cfg = &self.cfg;
            let det = &mut self.detector;
            for d in det.detections.iter_mut() {
                let px = &det.members[d.start as usize..(d.start + d.len) as usize];
                let backed_px = px.iter().filter(|&&i| backed[i as usize]).count();
                let backed_frac = backed_px as f32 / px.len().max(1) as f32;
                d.moving = motion && steady && moved_a_little(px, range, old, cfg);
                d.believed = !undecided
                    && steady
                    && ((d.shape_trusted && trust_shape)
                        || d.moving
                        || backed_frac >= BACKED_FRACTION
                        || (d.strong && backed_frac >= STRONG_BACKED_FRACTION));
            }
        }
        self.learn_scan = self.learn_scan.saturating_add(1);
        let windows = &mut self.windows;
        // Until the micro-motion test can run (a snapshot `motion_lag` old), a hit without
        // evidence is no evidence against a person either: someone moving in place from
        // the first scan keeps their tentative track until it can.
        let judged = self.cfg.micro_motion_min_fraction <= 0.0 || self.motion_snaps >= 2;
        self.tracker.update(
            &self.detector.detections,
            &self.cfg,
            !undecided,
            judged,
            |slot| windows.reset(slot),
        );
        // Carried objects leave their carrier's detection (see `carried`): after the
        // assignment, because the evidence is kept per track.
        let mut carried_points = 0u32;
        for t in self.tracker.tracks.iter_mut() {
            let Some((d, px)) = t
                .detection
                .and_then(|k| self.detector.detection_mut(k as usize))
            else {
                t.carried.missed(&self.cfg);
                continue;
            };
            let before = px.len();
            let kept = self
                .carry
                .split(&self.geom, &self.cfg, &mut t.carried, t.kf.vel, d, px);
            if kept < before {
                carried_points += (before - kept) as u32;
                t.num_points = d.len;
                t.centroid = d.centroid;
            }
        }
        let (detector, geom, windows) = (&self.detector, &self.geom, &mut self.windows);
        // Windows, and the pixels the background must not absorb quickly.
        // Tentative tracks protect their pixels while learning, and afterwards those held
        // since learning (a person standing still from the start, not yet reported): a new
        // static thing that appears later and is never confirmed is absorbed at the
        // untracked rate (`bg_absorb_untracked_scans`), as before.
        self.tracked.fill(false);
        let background = &self.background;
        for t in &self.tracker.tracks {
            let px: &[u32] = match t.detection {
                Some(d) => detector.pixels(&detector.detections[d as usize]),
                None => &[],
            };
            // A confirmed track protects its pixels only with evidence of a person beyond
            // having appeared (`Track::person_evidence`): a bench put down is believed (it
            // stands nearer than the wall behind) but never moves and shows no body, and is
            // absorbed like any new static thing.
            let confirmed = t.state == TrackState::Confirmed && t.person_evidence;
            for &i in px {
                self.tracked[i as usize] = confirmed || learning || background.held(i as usize);
            }
            windows.push(t.slot as usize, scan.frame_id, time_ns, px.len(), |k| {
                geom.points[px[k] as usize]
            });
        }
        self.background.update(&self.geom.range, &self.tracked);
        if relearn {
            // The view changed: the snapshots are of another one.
            self.motion_snaps = 0;
        }
        self.stats = ScanStats {
            frame_id: scan.frame_id,
            timestamp_ns: time_ns,
            learning: learning || relearn,
            detecting,
            view_change: changed.unwrap_or(-1.0),
            relearned: relearn,
            returns,
            foreground,
            ground_removed,
            clusters: self.clusterer.clusters.len() as u32,
            clusters_dropped: self.clusterer.dropped,
            detections: self.detector.detections.len() as u32,
            strong_detections: self.detector.detections.iter().filter(|d| d.strong).count() as u32,
            believed_detections: self
                .detector
                .detections
                .iter()
                .filter(|d| d.believed)
                .count() as u32,
            rejected: self.detector.rejected,
            carried_points,
            confirmed_tracks: self
                .tracker
                .tracks
                .iter()
                .filter(|t| t.state == TrackState::Confirmed)
                .count() as u32,
            mount: self.mount,
        };
        &self.tracker.tracks
    }

    /// The live tracks after the last scan.
    pub fn tracks(&self) -> &[Track] {
        &self.tracker.tracks
    }

    /// Confirmed tracks: the people.
    pub fn people(&self) -> impl Iterator<Item = &Track> {
        self.tracker
            .tracks
            .iter()
            .filter(|t| t.state == TrackState::Confirmed)
    }

    /// This scan's foreground mask after ground removal (image order: see `geometry`).
    pub fn foreground(&self) -> &[bool] {
        &self.fg
    }

    /// This scan's person detections (after the learning-period filter) and their pixels
    /// (image order).
    pub fn detector(&self) -> &PersonDetector {
        &self.detector
    }

    /// This scan's clusters (before the person test).
    pub fn clusters(&self) -> &Clusterer {
        &self.clusterer
    }

    /// The ground elevation map.
    pub fn ground_model(&self) -> &GroundModel {
        &self.ground
    }

    /// This scan's ground labels (image order).
    pub fn ground(&self) -> &[bool] {
        &self.is_ground
    }

    pub fn stats(&self) -> &ScanStats {
        &self.stats
    }

    /// A track's pixels this scan as indices into the scan's (staggered) images,
    /// `row * w + measurement column`: the indexing of `LidarScan::range`.
    pub fn track_pixels<'a>(&'a self, t: &Track) -> impl Iterator<Item = u32> + 'a {
        self.image_pixels(t)
            .iter()
            .map(|&i| self.geom.staggered[i as usize])
    }

    /// A track's points this scan (metres, the mount's world frame: see `mount`).
    pub fn track_points<'a>(&'a self, t: &Track) -> impl Iterator<Item = [f32; 3]> + 'a {
        self.image_pixels(t)
            .iter()
            .map(|&i| self.geom.points[i as usize])
    }

    /// A track's pixels this scan as image-order indices (those of `geometry().points`).
    pub fn image_pixels(&self, t: &Track) -> &[u32] {
        match t.detection {
            Some(d) => self.detector.pixels(&self.detector.detections[d as usize]),
            None => &[],
        }
    }

    /// The window of a track (what the network reads).
    pub fn window(&self, t: &Track) -> TrackWindow<'_> {
        self.windows.view(t.slot as usize, t.id)
    }

    /// Windows of all confirmed tracks.
    pub fn windows(&self) -> impl Iterator<Item = TrackWindow<'_>> {
        self.people().map(|t| self.window(t))
    }
}

/// The world-frame azimuth of an image-order pixel's ray.
fn pixel_azimuth(geom: &ScanGeometry, i: usize) -> f32 {
    let d = geom.to_world.rotate(geom.direction(i));
    d[1].atan2(d[0])
}

/// Scans between the micro-motion test's snapshots: `micro_motion_lag_s` at the sensor's
/// frame rate (metadata), at least one.
fn motion_lag(cfg: &PerceptionConfig, fps: u32) -> u32 {
    ((cfg.micro_motion_lag_s * fps.max(1) as f32).round() as u32).max(1)
}

/// Whether a detection's pixels moved a little against the snapshot `old` (see
/// `micro_motion_*`): at least `micro_motion_min_fraction` of those with a return in both,
/// and at least `MOTION_MIN_PIXELS`, read more than `micro_motion_min_m` and at most
/// `micro_motion_max_m` apart (a surface that shifted, not one that appeared in front of
/// what was there).
fn moved_a_little(px: &[u32], range: &[f32], old: &[f32], cfg: &PerceptionConfig) -> bool {
    let (mut both, mut moved) = (0u32, 0u32);
    for &i in px {
        let (r, o) = (range[i as usize], old[i as usize]);
        if r > 0.0 && o > 0.0 {
            both += 1;
            let d = (r - o).abs();
            if d > cfg.micro_motion_min_m && d <= cfg.micro_motion_max_m {
                moved += 1;
            }
        }
    }
    moved >= MOTION_MIN_PIXELS && moved as f32 >= cfg.micro_motion_min_fraction * both as f32
}

fn mount_tunables(cfg: &PerceptionConfig) -> MountTunables {
    MountTunables {
        max_rms_m: cfg.mount_max_rms_m,
    }
}

/// The scan's time: its first received column's timestamp, or, without one, the previous
/// scan's time plus the nominal period.
fn scan_time(scan: &LidarScan, prev_ns: u64, dt_s: f32) -> u64 {
    scan.timestamp
        .iter()
        .zip(&scan.received)
        .find(|(t, r)| **r && **t != 0)
        .map(|(t, _)| *t)
        .unwrap_or(prev_ns + (dt_s as f64 * 1e9) as u64)
}

#[cfg(test)]
mod set_config_tests {
    use super::*;
    use crate::ouster::metadata::synthetic_sensor;
    use crate::ouster::packet::LidarProfile;

    #[test]
    fn tunables_apply_in_place_and_capacity_changes_are_refused() {
        let info = synthetic_sensor(
            "OS-1-32",
            32,
            "512x10",
            LidarProfile::RNG19_RFL8_SIG16_NIR16,
        )
        .unwrap();
        let mut p = Perception::new(&info, PerceptionConfig::default()).unwrap();
        let mut cfg = PerceptionConfig::default();
        cfg.cluster_dist_m *= 1.5;
        cfg.bg_margin_m += 0.05;
        p.set_config(cfg.clone()).unwrap();
        assert_eq!(p.config().cluster_dist_m, cfg.cluster_dist_m);
        assert_eq!(p.background.margin, cfg.bg_margin_m);
        assert_eq!(p.clusterer.dist, cfg.cluster_dist_m);
        let mut bigger = cfg.clone();
        bigger.max_tracks += 1;
        let e = p.set_config(bigger).unwrap_err();
        assert_eq!(e.field, "max_tracks");
        assert_eq!(
            p.config().max_tracks,
            cfg.max_tracks,
            "a refused change leaves the running config"
        );
    }
}
