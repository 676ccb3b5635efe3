//! Every tunable of the perception stage, with its default. Deserializes with defaults for
//! missing fields so that the daemon's TOML can embed a `[perception]` table that names only
//! what it changes.

use serde::{Deserialize, Serialize};

/// Tunables of segmentation, tracking and track windows. Distances in metres, times in
/// seconds unless named otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    // ---- background model (per pixel of the range image) ----
    /// Scans from the start that only learn the background (no detections). 2 s at 10 Hz:
    /// long enough to see past a person walking through, short enough to start quickly.
    pub bg_learn_scans: u32,
    /// Foreground margin at zero range: a return must be this much nearer than the
    /// background. Covers range noise (a few cm on an OS1) plus mixed pixels at edges.
    pub bg_margin_m: f32,
    /// Extra margin per metre of range (noise and beam footprint grow with range).
    pub bg_margin_per_m: f32,
    /// Consecutive scans a pixel must read farther than its background before the
    /// background moves out to it (a person who stood there during learning has left). More
    /// than one so that a single spurious far return does not punch a hole.
    pub bg_farther_scans: u16,
    /// Consecutive agreeing scans before a pixel's background is trusted; until then every
    /// return of that pixel is a foreground candidate.
    pub bg_settle_scans: u16,
    /// Consecutive scans a nearer return, not covered by any track, must persist before it
    /// becomes background (a parked box, a moved chair). Pixels of tracked people never
    /// count, so a person standing still is never absorbed.
    pub bg_absorb_untracked_scans: u16,
    /// The same for pixels covered by a live track: 10 minutes at 10 Hz, far beyond the
    /// "stands still for a minute" requirement; only a track that never moves for this long
    /// (a mannequin) fades into the background.
    pub bg_absorb_tracked_scans: u16,
    /// When more than this fraction of a scan's returns is foreground, the view itself has
    /// changed (sensor moved or bumped, or a capture of a moving sensor): the background
    /// is learned afresh and nothing is detected until it is. 0 disables.
    pub bg_relearn_fraction: f32,
    /// Weight of a new agreeing observation in the background's running mean.
    pub bg_alpha: f32,
    /// Detect and track people while the background is still being learned, so that people
    /// in view from the first scan (someone standing still from t = 0 included) are tracked
    /// from the first seconds instead of being learned into the background. During learning
    /// a detection counts only when it is a strong person (see `strong_*`) or stands mostly
    /// in front of already settled background; the pixels of tracked people are kept out of
    /// the background statistics. False: the first `bg_learn_scans` only learn.
    pub detect_while_learning: bool,
    /// While learning, strong detections count only while at most this fraction of the
    /// view changes from scan to scan (against the background learned so far): a fixed
    /// sensor watching people changes a few percent, a moving sensor (where every post is
    /// new each scan) a fifth or more.
    pub learn_steady_fraction: f32,
    /// While learning, also believe detections whose shape alone is convincing (strong,
    /// and resolved finely: see `trust_*`) with no background evidence behind them: this is
    /// what finds someone standing still from the first scan (the court scene's coach).
    pub trust_shape_while_learning: bool,
    /// Shape is trusted only with at least this many beams across the head slice
    /// (`strong_head_m`) at the detection's range.
    pub trust_min_head_beams: f32,
    /// ... and, where the legs are in view, a trunk slice at least this many times as wide
    /// (across the line of sight) as the legs slice. On the static OS-2-128 capture of
    /// ../shared/captures a post 24 m out passes the strong test and is as wide at its
    /// base as at its top.
    pub trust_trunk_leg_ratio: f32,
    /// A person standing still from before the first scan has no background evidence
    /// behind them and, farther out, is too coarsely sampled for `trust_min_head_beams`.
    /// Person-shaped clusters without evidence are kept as tentative tracks whose pixels the
    /// background never learns (a person in view from the start is never absorbed, however
    /// still). Such a track is reported once its detections have shown static evidence
    /// (`Detection::static_evidence`) on `static_confirm_scans` of the last twice that many
    /// scans: the static test below, or a strong shape whose shoulders span at least four
    /// columns (`Detection::strong_resolved`). The static test: the strong test's size and point
    /// count, the whole body in view, at least this many beams *and* columns across the
    /// head slice (`strong_head_m`), a trunk `trust_trunk_leg_ratio` times as wide as the
    /// legs and a head at most `strong_head_ratio` as wide as the trunk (widths across the
    /// line of sight). Posts, bins and pillars are one width from foot to top, trees and
    /// signs widest at the top; on the static captures of ../shared nothing is reported
    /// (tests/perception_static_captures.rs), the only passes there being single scans of
    /// the moving-sensor capture.
    pub static_min_head_beams: f32,
    /// Scans of static evidence (above), among the last twice as many, before reporting (1 s
    /// at 10 Hz when every scan shows it): a person standing still passes on most scans, not
    /// all (the beams fall on the swaying body a little differently each scan); clutter of
    /// the random scenes and the static captures on hardly any. 0 turns the static path off:
    /// a person without background evidence is reported only by the trusted shape test or
    /// by micro-motion.
    pub static_confirm_scans: u16,
    /// Micro-motion: a detection is evidence for a person (`Detection::moving`, believed)
    /// when at least `micro_motion_min_fraction` of its pixels read more than
    /// `micro_motion_min_m` (a few times the sensor's range noise: about 1 cm on an OS1 at
    /// short range) and at most `micro_motion_max_m` from the same pixels
    /// `micro_motion_lag_s` to twice that before (in scans from the metadata's frame rate),
    /// in a steady view. People in place shift their weight, turn, move their arms; posts,
    /// boxes, benches and parked things read the same range scan after scan. A return more
    /// than `micro_motion_max_m` nearer or farther is something else in the pixel (an edge
    /// that moved, an object put down), not a surface that shifted. 0 fraction: off.
    pub micro_motion_min_m: f32,
    pub micro_motion_max_m: f32,
    pub micro_motion_min_fraction: f32,
    pub micro_motion_lag_s: f32,

    // ---- ground ----
    /// Largest slope between consecutive beams of a column still called ground (degrees).
    /// Ramps and uneven ground stay under it; walls, bodies and poles are far over it.
    pub ground_max_slope_deg: f32,
    /// A point at most this far above the local ground map counts as ground even when the
    /// slope test is inconclusive (isolated points, curbs).
    pub ground_clearance_m: f32,
    /// Polar ground-map cells: azimuth sectors around the sensor.
    pub ground_sectors: usize,
    /// Polar ground-map cells: radial bin size.
    pub ground_bin_m: f32,
    /// Farthest range the ground map covers.
    pub ground_max_range_m: f32,

    // ---- clustering ----
    /// Two neighbouring pixels join a cluster when their points are closer than this plus
    /// `cluster_dist_per_m` times their range (beam spacing grows with range). Across rows,
    /// also when they are within 1.5 beam spacings (the metadata's mean) at the range and
    /// their ranges differ by at most that threshold: a 16- or 32-beam sensor's rows are
    /// farther apart on a body than the threshold (0.39 m at 8 m for an OS1-16).
    pub cluster_dist_m: f32,
    pub cluster_dist_per_m: f32,
    /// Columns to look across on each side when joining (bridges single missing returns).
    pub cluster_col_reach: usize,
    /// Clusters with fewer points are dropped before classification (noise, leaves).
    pub cluster_min_points: u32,
    /// Upper bound on clusters per scan (preallocated); smaller ones beyond it are dropped.
    pub max_clusters: usize,

    // ---- person test ----
    /// Height of the cluster's top above the local ground.
    pub person_min_height_m: f32,
    pub person_max_height_m: f32,
    /// The cluster's bottom must be at most this far above the local ground (people stand;
    /// leaves and signs float).
    pub person_max_bottom_m: f32,
    /// ... or, when something nearer covers the cluster's lower edge (a bench, a car,
    /// another person in front: see `detect::bottom_hidden`), at most this far: a person
    /// whose legs are out of view shows the upper body only.
    pub person_max_hidden_bottom_m: f32,
    /// Clusters that fail the person test but lie, whole, within this distance (ground
    /// plane) of a person detection's centroid, between its ground and top, and within
    /// `attach_gap_m` (plus `cluster_dist_per_m` per metre of range) of one of its points
    /// join it: a limb the clusterer cut off the body (a swinging arm, a runner's trailing
    /// leg). 0 disables.
    pub attach_radius_m: f32,
    pub attach_gap_m: f32,
    /// Footprint: the long side of the cluster on the ground plane, after splitting. A
    /// runner's stride with swinging arms reaches about 1.5 m.
    pub person_max_length_m: f32,
    /// Footprint: the short side.
    pub person_max_width_m: f32,
    /// Clusters whose footprint is longer than this are split into several people.
    pub split_length_m: f32,
    /// The footprint width of one person, used to guess how many a long cluster holds.
    pub person_width_m: f32,
    /// Visible body area (m^2) used for the expected point count at a range.
    pub person_area_m2: f32,
    /// A person cluster needs at least this fraction of the expected point count (people
    /// are partly occluded; the tracker bridges the rest).
    pub person_min_point_fraction: f32,
    /// And at least this many points, whatever the range.
    pub person_min_points: u32,

    // ---- carried objects (see `carried`) ----
    /// Split what a person carries hanging from a hand (a bag, a case) off their points.
    pub carry_split: bool,
    /// The object is looked for below this fraction of the person's height (the hips: the
    /// hands hang at about half the height, and what hangs from them below).
    pub carry_hip_fraction: f32,
    /// Neighbouring returns below the hips are one part when their ranges differ by at most
    /// `carry_join_m` plus `carry_join_steps` times the spacing of the two rays at that
    /// range: a smooth surface, seen at up to about 35 degrees off face-on. An object in front
    /// of the body steps by more (measured: 8-30 cm between the walkway's bag and the leg
    /// behind it).
    pub carry_join_m: f32,
    pub carry_join_steps: f32,
    /// A part that is an object hangs: its lowest return is at least this far above the
    /// person's lowest (legs reach the feet; the walkway's bag ends 0.55-0.65 m up).
    pub carry_min_hang_m: f32,
    /// ... shows more than a hand (m^2 of surface facing the sensor: a hand with the wrist
    /// is about 0.02, the walkway's bag 0.04-0.1 depending on the view) ...
    pub carry_min_area_m2: f32,
    /// ... and no more than a bag across the line of sight (a thigh and hip cut from the
    /// leg below at the knee, which passes the other tests now and then, are wider).
    pub carry_max_width_m: f32,
    /// ... lies at least this far off the body's axis (the head's centre), across the line
    /// of sight: it hangs beside the body, where the hand is, not under it ...
    pub carry_min_offset_m: f32,
    /// ... and stands at least this much nearer than the person's median range: on the side
    /// of the body the sensor sees. One behind the body is mostly hidden by it.
    pub carry_min_front_m: f32,
    /// Consecutive scans showing such a part before the track carries an object and its
    /// points are split off (measured on the bundled scenes: body parts of people without
    /// objects pass for single scans, never two in a row; the walkway's bag for up to 7).
    pub carry_confirm_scans: u16,
    /// While carrying, scans without such a part (the object touching a leg at its depth,
    /// or too near the sensor to see below it) before the track carries nothing. Meanwhile
    /// the points in the object's box (the median of its last boxes in the body frame) are
    /// split off.
    pub carry_hold_scans: u16,
    /// How far along the heading the object may have swung (with the arm) from its median
    /// place; its place is read from its outer half each scan.
    pub carry_swing_m: f32,
    /// The box reaches this much below the object's lowest return, and along the heading
    /// this much beyond its median place when its outer half shows nothing.
    pub carry_margin_m: f32,
    /// ... and this fraction of the person's height above the hip cut (the object's top at
    /// the hand).
    pub carry_top_fraction: f32,
    /// The heading (the body frame's axis) is the track's velocity when it is at least this
    /// fast; slower, the last one.
    pub carry_min_speed_m_s: f32,

    // ---- strong person test ----
    // A stricter test than the one above, for what has no background evidence: a cluster
    // seen before its pixels' background is known (during learning, a person standing
    // still from the first scan) can be told from static clutter only by its shape. Posts,
    // bushes and furniture of real scenes pass the loose test; a strong person must also
    // be body-sized, densely sampled and show a head narrower than the shoulders.
    /// Fraction of the expected point count (`person_area_m2` at the range) required.
    pub strong_min_point_fraction: f32,
    /// Height range above the local ground.
    pub strong_min_height_m: f32,
    pub strong_max_height_m: f32,
    /// Footprint limits (long and short side on the ground plane).
    pub strong_max_length_m: f32,
    pub strong_max_width_m: f32,
    /// The head slice (top `strong_head_m`) must be at most this fraction as wide, seen
    /// from the sensor, as the shoulder slice below it.
    pub strong_head_m: f32,
    pub strong_head_ratio: f32,
    /// Hits that confirm a track whose detections were all strong (fewer than
    /// `birth_hits`: a strong detection is less likely to be clutter).
    pub strong_birth_hits: u16,
    /// Sensors whose mean beam spacing exceeds this (degrees) never give strong
    /// detections: their heads are a couple of beams at any range (128-beam OS1 and OS2
    /// are about 0.35 and 0.18 degrees; 64-beam OS1 0.53-0.71 and 128-beam OS0 0.7 are
    /// admitted, the per-range beam counts of the head tests deciding; 32-beam OS1 is 1.4,
    /// 0.9 with gradient beams, and its static street capture shows a person-shaped thing
    /// a few metres out, scan after scan). Was 0.5, which left every 64-beam OS1 without a
    /// shape test: two people standing together from the first scan were never found.
    pub strong_max_beam_step_deg: f32,

    // ---- the sensor's mount (see `mount`) ----
    /// The mount measured at the site (`[sensor] mount` of the config file; not a key of
    /// this table). When set, it is used as it is and nothing is estimated.
    #[serde(skip)]
    pub mount: Option<super::mount::MountSpec>,
    /// Estimate the mount from the ground and the IMU when none is configured. False: the
    /// sensor frame is taken as level (the stage before mounts were estimated).
    pub mount_estimate: bool,
    /// A ground fit is trusted (and its height used) only while the RMS distance of its
    /// inliers from the plane is at most this (m): flat ground with range noise reads 1-3 cm.
    pub mount_max_rms_m: f32,
    /// A new estimate replaces the one in use when pitch or roll moved by more than this
    /// (degrees) or the height by more than `mount_update_m`: the ground map and the tracks
    /// move with it.
    pub mount_update_deg: f32,
    pub mount_update_m: f32,

    // ---- tracker ----
    /// Most tracks alive at once (preallocated).
    pub max_tracks: usize,
    /// Most person detections per scan fed to the assignment (preallocated).
    pub max_detections: usize,
    /// Hits before a tentative track is confirmed (reported).
    pub birth_hits: u16,
    /// Misses before a tentative track is dropped.
    pub tentative_max_misses: u16,
    /// Consecutive hits without evidence (a detection neither believed nor showing static
    /// evidence, see `static_min_head_beams`) before a tentative track is dropped: static
    /// clutter of the first scans then no longer holds its pixels out of the background
    /// (they are learned a few scans later) nor a track slot, while a person whose evidence
    /// lapses for a while keeps theirs. 3 s at 10 Hz: a person in view from the first scan
    /// who moves in place only now and then (looking around, a gesture) or passes the
    /// static test on some scans only needs that long to show it (measured on the random
    /// scenes: tracked share of people moving in place 0.28 with 3 hits, 0.44 with 30; no
    /// false track more). Hits before the micro-motion test can run do not count. Such
    /// detections also start no track (after the first scan). 0: neither.
    pub tentative_evidence_hits: u16,
    /// Misses before a confirmed track is dropped: long enough to bridge an occlusion of a
    /// few seconds and re-identify the person when they reappear.
    pub max_misses: u16,
    /// Association gate on the ground plane around the predicted position.
    pub gate_m: f32,
    /// The gate grows by this much per second of missed detections (the person may have
    /// turned or stopped while hidden), up to `gate_max_m`.
    pub gate_growth_m_per_s: f32,
    pub gate_max_m: f32,
    /// Kalman process noise: white acceleration (m/s^2, standard deviation).
    pub kf_accel_sigma: f32,
    /// Kalman measurement noise of a cluster centroid (m, standard deviation).
    pub kf_meas_sigma: f32,
    /// Velocity is multiplied by this per missed scan, so a hidden track slows down rather
    /// than running off.
    pub coast_velocity_decay: f32,
    /// Scan period used when timestamps are missing or not increasing.
    pub default_dt_s: f32,

    // ---- track windows (what the network reads) ----
    /// Frames per window (the network's T).
    pub window_frames: usize,
    /// Most points kept per frame; more are downsampled evenly.
    pub window_points: usize,
    /// A frame with fewer points is flagged `too_few`.
    pub window_min_points: usize,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            bg_learn_scans: 20,
            bg_margin_m: 0.2,
            bg_margin_per_m: 0.01,
            bg_farther_scans: 3,
            bg_settle_scans: 5,
            bg_absorb_untracked_scans: 100,
            bg_absorb_tracked_scans: 6000,
            bg_relearn_fraction: 0.3,
            bg_alpha: 0.1,
            detect_while_learning: true,
            learn_steady_fraction: 0.1,
            trust_shape_while_learning: true,
            trust_min_head_beams: 4.0,
            trust_trunk_leg_ratio: 1.2,
            static_min_head_beams: 2.5,
            static_confirm_scans: 10,
            micro_motion_min_m: 0.05,
            micro_motion_max_m: 0.3,
            micro_motion_min_fraction: 0.1,
            micro_motion_lag_s: 0.4,
            ground_max_slope_deg: 20.0,
            ground_clearance_m: 0.05,
            ground_sectors: 360,
            ground_bin_m: 0.5,
            ground_max_range_m: 80.0,
            cluster_dist_m: 0.2,
            cluster_dist_per_m: 0.012,
            cluster_col_reach: 2,
            cluster_min_points: 4,
            max_clusters: 2048,
            person_min_height_m: 0.9,
            person_max_height_m: 2.3,
            person_max_bottom_m: 0.6,
            person_max_hidden_bottom_m: 1.2,
            attach_radius_m: 1.0,
            attach_gap_m: 0.4,
            person_max_length_m: 1.8,
            person_max_width_m: 1.0,
            split_length_m: 1.1,
            person_width_m: 0.55,
            person_area_m2: 0.5,
            person_min_point_fraction: 0.1,
            person_min_points: 8,
            carry_split: true,
            carry_hip_fraction: 0.5,
            carry_join_m: 0.03,
            carry_join_steps: 0.7,
            carry_min_hang_m: 0.3,
            carry_min_area_m2: 0.03,
            carry_max_width_m: 0.42,
            carry_min_offset_m: 0.12,
            carry_min_front_m: 0.03,
            carry_confirm_scans: 3,
            carry_hold_scans: 12,
            carry_swing_m: 0.25,
            carry_margin_m: 0.03,
            carry_top_fraction: 0.02,
            carry_min_speed_m_s: 0.3,
            strong_min_point_fraction: 0.5,
            strong_min_height_m: 1.2,
            strong_max_height_m: 2.1,
            strong_max_length_m: 1.0,
            strong_max_width_m: 0.8,
            strong_head_m: 0.25,
            strong_head_ratio: 0.65,
            strong_birth_hits: 2,
            strong_max_beam_step_deg: 0.8,
            mount: None,
            mount_estimate: true,
            mount_max_rms_m: 0.06,
            mount_update_deg: 0.1,
            mount_update_m: 0.02,
            max_tracks: 64,
            max_detections: 64,
            birth_hits: 3,
            tentative_max_misses: 2,
            tentative_evidence_hits: 30,
            max_misses: 30,
            gate_m: 1.0,
            gate_growth_m_per_s: 0.5,
            gate_max_m: 2.0,
            kf_accel_sigma: 2.0,
            kf_meas_sigma: 0.1,
            coast_velocity_decay: 0.9,
            default_dt_s: 0.1,
            window_frames: 32,
            window_points: 512,
            window_min_points: 16,
        }
    }
}

/// A config value that cannot work, named.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("perception config: {field}: {problem}")]
pub struct ConfigError {
    pub field: &'static str,
    pub problem: String,
}

impl PerceptionConfig {
    /// Rejects values the stage cannot run with (zero capacities, inverted ranges).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field: &'static str, problem: &str| {
            Err(ConfigError {
                field,
                problem: problem.into(),
            })
        };
        if self.window_frames == 0 {
            return bad("window_frames", "must be at least 1");
        }
        if self.window_points == 0 {
            return bad("window_points", "must be at least 1");
        }
        if self.max_tracks == 0 || self.max_detections == 0 || self.max_clusters == 0 {
            return bad(
                "max_tracks/max_detections/max_clusters",
                "must be at least 1",
            );
        }
        if self.ground_sectors == 0 || self.ground_bin_m <= 0.0 || self.ground_max_range_m <= 0.0 {
            return bad(
                "ground_sectors/ground_bin_m/ground_max_range_m",
                "must be positive",
            );
        }
        if self.person_min_height_m >= self.person_max_height_m {
            return bad("person_min_height_m", "must be below person_max_height_m");
        }
        if self.person_width_m <= 0.0 || self.split_length_m <= 0.0 {
            return bad("person_width_m/split_length_m", "must be positive");
        }
        if !(0.0..=1.0).contains(&self.bg_alpha)
            || !(0.0..=1.0).contains(&self.coast_velocity_decay)
        {
            return bad("bg_alpha/coast_velocity_decay", "must be within 0..=1");
        }
        if self.birth_hits == 0 || self.strong_birth_hits == 0 {
            return bad("birth_hits/strong_birth_hits", "must be at least 1");
        }
        if self.carry_confirm_scans == 0 {
            return bad("carry_confirm_scans", "must be at least 1");
        }
        if let Some(m) = &self.mount {
            if let Err(problem) = m.validate() {
                return Err(ConfigError {
                    field: "sensor.mount",
                    problem: problem
                        .strip_prefix("sensor.mount: ")
                        .unwrap_or(&problem)
                        .to_string(),
                });
            }
        }
        if !(self.mount_max_rms_m > 0.0)
            || !(self.mount_update_deg >= 0.0)
            || !(self.mount_update_m >= 0.0)
        {
            return bad(
                "mount_max_rms_m/mount_update_deg/mount_update_m",
                "must be positive (mount_update_*: 0 or more)",
            );
        }
        if !(self.micro_motion_lag_s > 0.0)
            || !(self.micro_motion_min_m >= 0.0)
            || !(self.micro_motion_max_m > self.micro_motion_min_m)
        {
            return bad(
                "micro_motion_lag_s/micro_motion_min_m/micro_motion_max_m",
                "lag must be positive, and max above min (0 or more)",
            );
        }
        if self.default_dt_s <= 0.0 {
            return bad("default_dt_s", "must be positive");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partial_toml_like_json_keeps_other_defaults() {
        let c: PerceptionConfig =
            serde_json::from_str(r#"{"window_frames": 16, "gate_m": 1.5}"#).unwrap();
        assert_eq!(c.window_frames, 16);
        assert_eq!(c.gate_m, 1.5);
        assert_eq!(c.birth_hits, PerceptionConfig::default().birth_hits);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn unknown_field_is_an_error() {
        assert!(serde_json::from_str::<PerceptionConfig>(r#"{"window_frame": 16}"#).is_err());
    }

    #[test]
    fn zero_window_is_rejected() {
        let c = PerceptionConfig {
            window_frames: 0,
            ..Default::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "window_frames");
    }
}
