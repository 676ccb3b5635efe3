//! Multi-person tracker: a constant-velocity Kalman filter per person on the ground plane,
//! gated Hungarian assignment of detections (confirmed tracks first, so a fresh tentative
//! track never steals a known person's detection), birth after `birth_hits`, death after
//! `max_misses`. A hidden person's track coasts with a widening gate and slowing velocity,
//! and takes the person back under the same id when they reappear near the prediction.

use super::carried::CarriedState;
use super::config::PerceptionConfig;
use super::detect::Detection;
use super::hungarian::{FORBIDDEN, Hungarian};
use super::kalman::Kalman;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackState {
    /// Seen fewer than `birth_hits` times; not reported as a person yet.
    Tentative,
    /// A person.
    Confirmed,
}

/// A live track after this scan.
#[derive(Debug, Clone, Copy)]
pub struct Track {
    /// Stable id, given at confirmation (0 while tentative).
    pub id: u32,
    pub state: TrackState,
    /// Index of this scan's detection (into the detector's list), or None when missed.
    pub detection: Option<u32>,
    pub kf: Kalman,
    /// Points this scan (0 when missed).
    pub num_points: u32,
    /// Mean of this scan's points, or the last one seen when missed.
    pub centroid: [f32; 3],
    pub height: f32,
    pub hits: u32,
    /// Whether every detection so far passed the strong person test (such a track is
    /// confirmed after `strong_birth_hits`).
    pub all_strong: bool,
    /// Static evidence (`Detection::static_evidence`) of the last 32 scans, one bit each
    /// (bit 0: this scan; a missed scan is a 0).
    pub static_hits: u32,
    /// Scans with static evidence among the last `static_window(cfg)` (from `static_hits`):
    /// a tentative track is reported once it reaches `static_confirm_scans`. A person
    /// standing still passes the shape tests on most scans, not all (the beams and columns
    /// fall on the body a little differently as it sways); clutter passes on hardly any.
    pub static_run: u16,
    /// Hits since the last one that was evidence (a believed or static-plausible
    /// detection): a tentative track without evidence for `tentative_evidence_hits` is
    /// dropped, so static clutter does not hold its pixels out of the background.
    pub hits_without_evidence: u16,
    /// Consecutive scans without a detection.
    pub misses: u16,
    /// Scans since birth.
    pub age: u32,
    /// Window slot in the pool.
    pub slot: u16,
    /// Evidence of a carried object (see `carried`).
    pub carried: CarriedState,
    /// Where the track was born (ground plane), to tell whether it ever moved.
    pub origin: [f32; 2],
    /// Evidence beyond "something appeared": the track moved more than `MOVED_M` from where
    /// it was born (someone walked in), or one of its detections showed a body's shape
    /// (strong, or the static test). A confirmed track with it keeps its pixels out of the
    /// background for `bg_absorb_tracked_scans` (a person standing for minutes); one
    /// without it (a bench or a box put down, believed only because it stands nearer than
    /// what was there) is absorbed at the untracked rate, and its track then ends.
    pub person_evidence: bool,
}

/// How far (m, ground plane) a track must move from where it was born to count as having
/// walked in: more than a body's footprint, so the centroid of a static object, which shifts
/// by centimetres with noise and partial occlusion, never does.
pub const MOVED_M: f32 = 1.0;

/// Extra assignment cost per missed scan, up to a few scans.
const COAST_PENALTY_M: f32 = 0.05;
const COAST_PENALTY_MAX_SCANS: u16 = 5;

pub struct Tracker {
    pub tracks: Vec<Track>,
    free_slots: Vec<u16>,
    hungarian: Hungarian,
    /// Scratch: detection taken this scan.
    taken: Vec<bool>,
    /// Scratch: indices of the tracks in one assignment round.
    round: Vec<usize>,
    next_id: u32,
    last_time_ns: Option<u64>,
    /// Seconds since the previous scan (as used by the last `predict`).
    pub dt: f32,
}

impl Tracker {
    pub fn new(cfg: &PerceptionConfig) -> Tracker {
        let n = cfg.max_tracks.min(u16::MAX as usize);
        Tracker {
            tracks: Vec::with_capacity(n),
            free_slots: (0..n as u16).rev().collect(),
            hungarian: Hungarian::new(n.max(cfg.max_detections)),
            taken: Vec::with_capacity(cfg.max_detections),
            round: Vec::with_capacity(n),
            next_id: 1,
            last_time_ns: None,
            dt: cfg.default_dt_s,
        }
    }

    /// Takes a new default frame interval (SIGHUP); gates and counts are read from the config
    /// on every scan.
    pub fn set_tunables(&mut self, cfg: &PerceptionConfig) {
        self.dt = cfg.default_dt_s;
    }

    /// Moves every track to the scan time. Timestamps that go backwards, jump by more
    /// than a second or are missing fall back to the nominal scan period.
    pub fn predict(&mut self, time_ns: u64, cfg: &PerceptionConfig) {
        let dt = match self.last_time_ns {
            Some(t) if time_ns > t && time_ns - t < 1_000_000_000 => (time_ns - t) as f32 * 1e-9,
            _ => cfg.default_dt_s,
        };
        self.last_time_ns = Some(time_ns);
        self.dt = dt;
        for t in &mut self.tracks {
            t.kf.predict(dt, cfg.kf_accel_sigma);
        }
    }

    /// Moves every track into a new frame (`delta`: old frame -> new, a new mount): positions,
    /// centroids, velocities and headings. Allocates nothing.
    pub fn transform(&mut self, delta: &super::mount::Pose) {
        for t in &mut self.tracks {
            let p = delta.apply([t.kf.pos[0], t.kf.pos[1], t.centroid[2]]);
            t.kf.pos = [p[0], p[1]];
            let v = delta.rotate([t.kf.vel[0], t.kf.vel[1], 0.0]);
            t.kf.vel = [v[0], v[1]];
            t.centroid = delta.apply(t.centroid);
            let o = delta.apply([t.origin[0], t.origin[1], t.centroid[2]]);
            t.origin = [o[0], o[1]];
            if let Some(h) = t.carried.heading {
                let v = delta.rotate([h[0], h[1], 0.0]);
                let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
                if n > 1e-6 {
                    t.carried.heading = Some([v[0] / n, v[1] / n]);
                }
            }
        }
    }

    /// Predicted ground-plane positions of confirmed tracks (for splitting merged people).
    pub fn predicted_confirmed(&self, out: &mut Vec<[f32; 2]>) {
        out.clear();
        out.extend(
            self.tracks
                .iter()
                .filter(|t| t.state == TrackState::Confirmed)
                .map(|t| t.kf.pos),
        );
    }

    /// Associates this scan's detections, updates, confirms, ages and deletes tracks, and
    /// starts tentative tracks from what is left. Calls `on_slot_reset` for each window slot
    /// handed to a new track. With `may_confirm` false, tracks gather hits but none is
    /// confirmed this scan (the evidence cannot be judged yet: see `Perception::process`).
    /// With `judged` false, a hit without evidence does not count against a tentative track
    /// (`tentative_evidence_hits`), nor keeps a detection from starting one: the evidence
    /// tests cannot all run yet (the micro-motion test's first snapshot is not old enough).
    pub fn update(
        &mut self,
        dets: &[Detection],
        cfg: &PerceptionConfig,
        may_confirm: bool,
        judged: bool,
        mut on_slot_reset: impl FnMut(usize),
    ) {
        self.taken.clear();
        self.taken.resize(dets.len(), false);
        for t in &mut self.tracks {
            t.detection = None;
        }
        for confirmed in [true, false] {
            self.round.clear();
            for (k, t) in self.tracks.iter().enumerate() {
                if (t.state == TrackState::Confirmed) == confirmed {
                    self.round.push(k);
                }
            }
            if self.round.is_empty() || dets.is_empty() {
                continue;
            }
            let (tracks, taken, round, dt) = (&self.tracks, &self.taken, &self.round, self.dt);
            let assignment = self.hungarian.solve(round.len(), dets.len(), |r, c| {
                let t = &tracks[round[r]];
                if taken[c] {
                    return FORBIDDEN;
                }
                let d = dets[c].centroid;
                let dist = ((d[0] - t.kf.pos[0]).powi(2) + (d[1] - t.kf.pos[1]).powi(2)).sqrt();
                // A track seen last scan is preferred over one coasting at the same
                // distance, so a stale duplicate does not take over a person.
                let stale = COAST_PENALTY_M * t.misses.min(COAST_PENALTY_MAX_SCANS) as f32;
                if dist <= gate(t, dt, cfg) {
                    dist + stale
                } else {
                    FORBIDDEN
                }
            });
            for (r, &c) in assignment.iter().enumerate() {
                if c != usize::MAX {
                    let k = round[r];
                    self.tracks[k].detection = Some(c as u32);
                    self.taken[c] = true;
                }
            }
        }
        // Update or age every track.
        for t in &mut self.tracks {
            t.age += 1;
            match t.detection {
                Some(c) => {
                    let d = &dets[c as usize];
                    t.kf.update([d.centroid[0], d.centroid[1]], cfg.kf_meas_sigma);
                    t.num_points = d.len;
                    t.centroid = d.centroid;
                    t.height = d.height;
                    t.hits += 1;
                    t.misses = 0;
                    t.all_strong &= d.strong;
                    let moved2 =
                        (t.kf.pos[0] - t.origin[0]).powi(2) + (t.kf.pos[1] - t.origin[1]).powi(2);
                    t.person_evidence |=
                        d.strong || d.static_plausible || d.moving || moved2 > MOVED_M * MOVED_M;
                    t.static_hits = (t.static_hits << 1) | u32::from(d.static_evidence());
                    t.static_run = static_count(t.static_hits, cfg);
                    t.hits_without_evidence = if d.believed || d.static_evidence() {
                        0
                    } else if !judged {
                        t.hits_without_evidence
                    } else {
                        t.hits_without_evidence.saturating_add(1)
                    };
                    // A detection whose shape alone convinces (see `Detection::shape_trusted`)
                    // is as good as a track of strong ones.
                    let need = if t.all_strong || d.shape_trusted {
                        cfg.strong_birth_hits.min(cfg.birth_hits)
                    } else {
                        cfg.birth_hits
                    };
                    // Confirmed on evidence only: a believed detection, or the static test
                    // passed on every scan of the last `static_confirm_scans`.
                    let evidence = d.believed
                        || (cfg.static_confirm_scans > 0
                            && t.static_run >= cfg.static_confirm_scans);
                    if may_confirm
                        && evidence
                        && t.state == TrackState::Tentative
                        && t.hits >= need as u32
                    {
                        t.state = TrackState::Confirmed;
                        t.id = self.next_id;
                        self.next_id = self.next_id.wrapping_add(1).max(1);
                    }
                }
                None => {
                    t.num_points = 0;
                    t.static_hits <<= 1;
                    t.static_run = static_count(t.static_hits, cfg);
                    t.misses = t.misses.saturating_add(1);
                    for v in &mut t.kf.vel {
                        *v *= cfg.coast_velocity_decay;
                    }
                }
            }
        }
        let free = &mut self.free_slots;
        self.tracks.retain(|t| {
            let keep = match t.state {
                // Hits gathered while nothing may be confirmed (the first scan) are no
                // evidence either way.
                TrackState::Tentative => {
                    t.misses <= cfg.tentative_max_misses
                        && (!may_confirm
                            || cfg.tentative_evidence_hits == 0
                            || t.hits_without_evidence < cfg.tentative_evidence_hits)
                }
                TrackState::Confirmed => t.misses <= cfg.max_misses,
            };
            if !keep {
                free.push(t.slot);
            }
            keep
        });
        for (c, d) in dets.iter().enumerate() {
            // A detection without evidence starts no track once tracks may be confirmed
            // (it may extend one: see `tentative_evidence_hits`), so the clutter of a real
            // scene takes no track slots and is learned into the background.
            let evidence = d.believed || d.static_evidence() || cfg.tentative_evidence_hits == 0;
            if self.taken[c] || (may_confirm && judged && !evidence) {
                continue;
            }
            let Some(slot) = self.free_slots.pop() else {
                break;
            };
            on_slot_reset(slot as usize);
            let need = if d.strong {
                cfg.strong_birth_hits.min(cfg.birth_hits)
            } else {
                cfg.birth_hits
            };
            let confirm = may_confirm && d.believed && need <= 1;
            self.tracks.push(Track {
                id: 0,
                all_strong: d.strong,
                static_hits: u32::from(d.static_evidence()),
                static_run: u16::from(d.static_evidence()),
                hits_without_evidence: 0,
                state: if confirm {
                    TrackState::Confirmed
                } else {
                    TrackState::Tentative
                },
                detection: Some(c as u32),
                kf: Kalman::new([d.centroid[0], d.centroid[1]], cfg.kf_meas_sigma),
                num_points: d.len,
                centroid: d.centroid,
                height: d.height,
                hits: 1,
                misses: 0,
                age: 0,
                slot,
                carried: CarriedState::default(),
                origin: [d.centroid[0], d.centroid[1]],
                person_evidence: d.strong || d.static_plausible || d.moving,
            });
            if confirm {
                if let Some(t) = self.tracks.last_mut() {
                    t.id = self.next_id;
                    self.next_id = self.next_id.wrapping_add(1).max(1);
                }
            }
        }
    }
}

/// Scans of static evidence a tentative track's last `static_confirm_scans` times
/// `STATIC_WINDOW_FACTOR` scans (at most 32) must show to be reported.
const STATIC_WINDOW_FACTOR: u32 = 2;

/// Static evidence among the last scans of `hits` (see `Track::static_run`).
fn static_count(hits: u32, cfg: &PerceptionConfig) -> u16 {
    let w = (cfg.static_confirm_scans as u32 * STATIC_WINDOW_FACTOR).clamp(1, 32);
    let mask = if w >= 32 { u32::MAX } else { (1u32 << w) - 1 };
    (hits & mask).count_ones() as u16
}

/// The association radius of a track: wider the longer it has been hidden.
fn gate(t: &Track, dt: f32, cfg: &PerceptionConfig) -> f32 {
    let hidden_s = t.misses as f32 * dt;
    (cfg.gate_m + cfg.gate_growth_m_per_s * hidden_s).min(cfg.gate_max_m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(x: f32, y: f32) -> Detection {
        Detection {
            start: 0,
            len: 100,
            centroid: [x, y, 0.0],
            ground_z: -1.5,
            height: 1.7,
            strong: false,
            shape_trusted: false,
            static_plausible: false,
            strong_resolved: false,
            moving: false,
            believed: true,
        }
    }

    fn step(tr: &mut Tracker, k: u64, dets: &[Detection], cfg: &PerceptionConfig) {
        tr.predict(k * 100_000_000, cfg);
        tr.update(dets, cfg, true, true, |_| {});
    }

    fn confirmed(tr: &Tracker) -> Vec<(u32, f32)> {
        let mut v: Vec<(u32, f32)> = tr
            .tracks
            .iter()
            .filter(|t| t.state == TrackState::Confirmed)
            .map(|t| (t.id, t.kf.pos[1]))
            .collect();
        v.sort_by_key(|a| a.0);
        v
    }

    #[test]
    fn two_people_crossing_keep_their_ids() {
        let cfg = PerceptionConfig::default();
        let mut tr = Tracker::new(&cfg);
        // Person A walks +x along y = 0.4 -> -0.4 diagonal, B the mirror; they cross at x = 5.
        for k in 0..60u64 {
            let x = k as f32 * 0.15;
            let ya = 0.8 - 1.6 * (k as f32 / 60.0);
            let mut dets = vec![det(x, ya), det(10.0 - x, -ya)];
            // At the crossing they merge into one cluster in between for 3 scans.
            if (29..32).contains(&k) {
                dets = vec![det(5.0, 0.0)];
            }
            step(&mut tr, k, &dets, &cfg);
        }
        let c = confirmed(&tr);
        assert_eq!(c.len(), 2, "{c:?}");
        // Track 1 was born on A (the first detection) and A ends at y < 0.
        let a = c.iter().find(|t| t.0 == 1).unwrap();
        assert!(a.1 < 0.0, "track 1 ended on the wrong person: {c:?}");
    }

    #[test]
    fn occlusion_gap_keeps_the_id_and_birth_needs_hits() {
        let cfg = PerceptionConfig::default();
        let mut tr = Tracker::new(&cfg);
        step(&mut tr, 0, &[det(5.0, 0.0)], &cfg);
        step(&mut tr, 1, &[det(5.1, 0.0)], &cfg);
        assert!(confirmed(&tr).is_empty(), "confirmed before birth_hits");
        for k in 2..10 {
            step(&mut tr, k, &[det(5.0 + 0.1 * k as f32, 0.0)], &cfg);
        }
        assert_eq!(confirmed(&tr).len(), 1);
        // Hidden for 20 scans (2 s), reappears where walking would take them.
        for k in 10..30 {
            step(&mut tr, k, &[], &cfg);
        }
        step(&mut tr, 30, &[det(6.8, 0.0)], &cfg);
        let c = confirmed(&tr);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].0, 1);
        assert!(tr.tracks.iter().all(|t| t.detection.is_some()));
        // Gone for good: dropped after max_misses.
        for k in 31..31 + cfg.max_misses as u64 + 2 {
            step(&mut tr, k, &[], &cfg);
        }
        assert!(tr.tracks.is_empty());
    }

    #[test]
    fn hits_gathered_while_undecided_confirm_at_the_first_decided_scan() {
        let cfg = PerceptionConfig::default();
        let mut tr = Tracker::new(&cfg);
        for k in 0..5u64 {
            tr.predict(k * 100_000_000, &cfg);
            tr.update(&[det(5.0 + 0.1 * k as f32, 0.0)], &cfg, false, true, |_| {});
            assert!(confirmed(&tr).is_empty(), "confirmed while undecided");
        }
        assert_eq!(tr.tracks.len(), 1);
        step(&mut tr, 5, &[det(5.5, 0.0)], &cfg);
        assert_eq!(confirmed(&tr).len(), 1);
    }

    #[test]
    fn a_one_scan_blip_never_becomes_a_person() {
        let cfg = PerceptionConfig::default();
        let mut tr = Tracker::new(&cfg);
        step(&mut tr, 0, &[det(3.0, 3.0)], &cfg);
        for k in 1..10 {
            step(&mut tr, k, &[], &cfg);
        }
        assert!(tr.tracks.is_empty());
    }

    #[test]
    fn unbelieved_detections_confirm_only_once_the_static_test_holds_on_most_scans() {
        let cfg = PerceptionConfig::default();
        let n = cfg.static_confirm_scans as u64;
        assert!(n >= 2);
        let still = |plausible: bool| Detection {
            believed: false,
            static_plausible: plausible,
            ..det(12.0, 4.0)
        };
        // A post: person-shaped for the loose test only. Seen from the first (undecided)
        // scan, it keeps a tentative track for `tentative_evidence_hits` hits, then none:
        // its pixels are learned into the background.
        let mut tr = Tracker::new(&cfg);
        tr.predict(0, &cfg);
        tr.update(&[still(false)], &cfg, false, true, |_| {});
        assert_eq!(tr.tracks.len(), 1);
        for k in 1..600u64 {
            step(&mut tr, k, &[still(false)], &cfg);
            assert!(confirmed(&tr).is_empty());
        }
        assert!(tr.tracks.is_empty(), "a post keeps a track");
        // Someone standing still: the static evidence must show on n of the last 2n scans;
        // a post that passes now and then (fewer than half the scans) never gets there.
        let mut tr = Tracker::new(&cfg);
        let mut k = 0u64;
        for j in 0..600u64 {
            step(&mut tr, k, &[still(j % 3 == 0)], &cfg);
            k += 1;
        }
        assert!(confirmed(&tr).is_empty(), "a third of the scans confirmed");
        let mut tr = Tracker::new(&cfg);
        let mut k = 0u64;
        for j in 0..2 * n - 2 {
            step(&mut tr, k, &[still(j % 2 == 0)], &cfg);
            k += 1;
            assert!(confirmed(&tr).is_empty(), "confirmed before n passes");
        }
        step(&mut tr, k, &[still(true)], &cfg);
        assert_eq!(confirmed(&tr).len(), 1, "every other scan, n passes");
        // With the static path off, never.
        let off = PerceptionConfig {
            static_confirm_scans: 0,
            ..PerceptionConfig::default()
        };
        let mut tr = Tracker::new(&off);
        for k in 0..100u64 {
            step(&mut tr, k, &[still(true)], &off);
        }
        assert!(confirmed(&tr).is_empty());
    }
}
