//! Segmentation and tracking metrics against the simulator's truth: CLEAR MOT (MOTA, MOTP,
//! ID switches) with people matched by ground-plane centroid distance, and per-person point
//! precision and recall from per-pixel labels. Offline only (allocates freely).
//!
//! Truth people with fewer than `min_points` returns are "don't care": nobody can be
//! expected to see them, so a track on them is neither a hit nor a false positive, and
//! missing them is not a miss.

use super::hungarian::{FORBIDDEN, Hungarian};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};

#[derive(Debug, Clone, Copy, Serialize)]
pub struct EvalOptions {
    /// Largest ground-plane distance (m) between a track and a person for a match.
    pub match_dist_m: f32,
    /// Truth people with fewer returns are don't-care.
    pub min_points: u32,
    /// Point precision/recall covers people within this range (m, ground plane).
    pub seg_max_range_m: f32,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            match_dist_m: 1.0,
            min_points: 10,
            seg_max_range_m: 25.0,
        }
    }
}

/// One true person in one frame.
#[derive(Debug, Clone)]
pub struct TruthPerson {
    pub id: u32,
    pub pos: [f32; 2],
    pub num_points: u32,
    /// Sorted pixel indices (staggered), when labels are known.
    pub pixels: Option<Vec<u32>>,
}

/// One reported person (track) in one frame.
#[derive(Debug, Clone)]
pub struct HypPerson {
    pub id: u32,
    pub pos: [f32; 2],
    /// Sorted pixel indices (staggered).
    pub pixels: Vec<u32>,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct PersonReport {
    pub id: u32,
    /// Frames where the person was visible (not don't-care), and where a track matched.
    pub visible_frames: u64,
    pub tracked_frames: u64,
    pub tracked_fraction: f64,
    /// Distinct track ids that matched this person.
    pub track_ids: usize,
    /// Point counts within `seg_max_range_m`, and precision/recall from them (None when
    /// there were no labelled points in range).
    pub tp_points: u64,
    pub fp_points: u64,
    pub fn_points: u64,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct TrackingReport {
    pub frames: u64,
    /// Visible truth person-frames (the MOTA denominator).
    pub gt: u64,
    pub matches: u64,
    pub false_positives: u64,
    pub misses: u64,
    pub id_switches: u64,
    pub mota: f64,
    /// Mean ground-plane distance of matches (m).
    pub motp_m: f64,
    pub id_switches_per_100_track_frames: f64,
    /// People tracked in at least 80% of their visible frames.
    pub mostly_tracked: usize,
    pub people: usize,
    /// Point precision/recall over all people in range (None without labels).
    pub point_precision: Option<f64>,
    pub point_recall: Option<f64>,
    /// The worst person's precision and recall.
    pub min_person_precision: Option<f64>,
    pub min_person_recall: Option<f64>,
    pub per_person: Vec<PersonReport>,
}

#[derive(Default)]
struct PersonAcc {
    visible: u64,
    tracked: u64,
    ids: Vec<u32>,
    tp: u64,
    fp: u64,
    fn_: u64,
    labelled: bool,
}

pub struct MotAccumulator {
    opt: EvalOptions,
    last_match: HashMap<u32, u32>,
    people: BTreeMap<u32, PersonAcc>,
    frames: u64,
    gt: u64,
    matches: u64,
    fp: u64,
    misses: u64,
    idsw: u64,
    dist_sum: f64,
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Size of the intersection of two sorted lists.
fn intersection(a: &[u32], b: &[u32]) -> u64 {
    let (mut i, mut j, mut n) = (0, 0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                n += 1;
                i += 1;
                j += 1;
            }
        }
    }
    n
}

impl MotAccumulator {
    pub fn new(opt: EvalOptions) -> MotAccumulator {
        MotAccumulator {
            opt,
            last_match: HashMap::new(),
            people: BTreeMap::new(),
            frames: 0,
            gt: 0,
            matches: 0,
            fp: 0,
            misses: 0,
            idsw: 0,
            dist_sum: 0.0,
        }
    }

    /// Adds one frame. Matching follows CLEAR MOT: last frame's pairs are kept while still
    /// within the distance, the rest are assigned by minimum total distance.
    pub fn frame(&mut self, truth: &[TruthPerson], hyp: &[HypPerson]) {
        self.frames += 1;
        let gate = self.opt.match_dist_m;
        let mut t_match = vec![usize::MAX; truth.len()];
        let mut h_used = vec![false; hyp.len()];
        for (ti, t) in truth.iter().enumerate() {
            if let Some(&hid) = self.last_match.get(&t.id) {
                if let Some(hi) = hyp.iter().position(|h| h.id == hid) {
                    if !h_used[hi] && dist(t.pos, hyp[hi].pos) <= gate {
                        t_match[ti] = hi;
                        h_used[hi] = true;
                    }
                }
            }
        }
        let rows: Vec<usize> = (0..truth.len())
            .filter(|&i| t_match[i] == usize::MAX)
            .collect();
        let cols: Vec<usize> = (0..hyp.len()).filter(|&j| !h_used[j]).collect();
        if !rows.is_empty() && !cols.is_empty() {
            let mut h = Hungarian::new(rows.len().max(cols.len()));
            let a = h.solve(rows.len(), cols.len(), |r, c| {
                let d = dist(truth[rows[r]].pos, hyp[cols[c]].pos);
                if d <= gate { d } else { FORBIDDEN }
            });
            for (r, &c) in a.iter().enumerate() {
                if c != usize::MAX {
                    t_match[rows[r]] = cols[c];
                    h_used[cols[c]] = true;
                }
            }
        }
        for (ti, t) in truth.iter().enumerate() {
            let care = t.num_points >= self.opt.min_points;
            let acc = self.people.entry(t.id).or_default();
            let hi = t_match[ti];
            if !care {
                continue;
            }
            self.gt += 1;
            acc.visible += 1;
            if hi == usize::MAX {
                self.misses += 1;
            } else {
                let h = &hyp[hi];
                self.matches += 1;
                acc.tracked += 1;
                self.dist_sum += dist(t.pos, h.pos) as f64;
                if self.last_match.get(&t.id).is_some_and(|&prev| prev != h.id) {
                    self.idsw += 1;
                }
                self.last_match.insert(t.id, h.id);
                if !acc.ids.contains(&h.id) {
                    acc.ids.push(h.id);
                }
            }
            if let Some(px) = &t.pixels {
                if (t.pos[0].powi(2) + t.pos[1].powi(2)).sqrt() <= self.opt.seg_max_range_m {
                    acc.labelled = true;
                    let (hp, inter) = match hi {
                        usize::MAX => (0, 0),
                        _ => (
                            hyp[hi].pixels.len() as u64,
                            intersection(px, &hyp[hi].pixels),
                        ),
                    };
                    acc.tp += inter;
                    acc.fp += hp - inter;
                    acc.fn_ += px.len() as u64 - inter;
                }
            }
        }
        // Unmatched tracks are false positives; one matched to a don't-care person is not
        // (it was used in the matching above, so it never reaches this count).
        self.fp += h_used.iter().filter(|u| !**u).count() as u64;
    }

    pub fn report(&self) -> TrackingReport {
        let ratio = |a: u64, b: u64| {
            if b == 0 {
                None
            } else {
                Some(a as f64 / b as f64)
            }
        };
        let mut per_person = Vec::new();
        let (mut tp, mut fp, mut fn_, mut labelled) = (0, 0, 0, false);
        for (&id, a) in &self.people {
            if a.visible == 0 {
                continue;
            }
            tp += a.tp;
            fp += a.fp;
            fn_ += a.fn_;
            labelled |= a.labelled;
            per_person.push(PersonReport {
                id,
                visible_frames: a.visible,
                tracked_frames: a.tracked,
                tracked_fraction: a.tracked as f64 / a.visible as f64,
                track_ids: a.ids.len(),
                tp_points: a.tp,
                fp_points: a.fp,
                fn_points: a.fn_,
                precision: if a.labelled {
                    ratio(a.tp, a.tp + a.fp)
                } else {
                    None
                },
                recall: if a.labelled {
                    ratio(a.tp, a.tp + a.fn_)
                } else {
                    None
                },
            });
        }
        let min =
            |f: fn(&PersonReport) -> Option<f64>| per_person.iter().filter_map(f).reduce(f64::min);
        TrackingReport {
            frames: self.frames,
            gt: self.gt,
            matches: self.matches,
            false_positives: self.fp,
            misses: self.misses,
            id_switches: self.idsw,
            mota: if self.gt == 0 {
                0.0
            } else {
                1.0 - (self.misses + self.fp + self.idsw) as f64 / self.gt as f64
            },
            motp_m: if self.matches == 0 {
                0.0
            } else {
                self.dist_sum / self.matches as f64
            },
            id_switches_per_100_track_frames: if self.matches == 0 {
                0.0
            } else {
                100.0 * self.idsw as f64 / self.matches as f64
            },
            mostly_tracked: per_person
                .iter()
                .filter(|p| p.tracked_fraction >= 0.8)
                .count(),
            people: per_person.len(),
            point_precision: if labelled { ratio(tp, tp + fp) } else { None },
            point_recall: if labelled { ratio(tp, tp + fn_) } else { None },
            min_person_precision: min(|p| p.precision),
            min_person_recall: min(|p| p.recall),
            per_person,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(id: u32, x: f32, px: &[u32]) -> TruthPerson {
        TruthPerson {
            id,
            pos: [x, 0.0],
            num_points: px.len().max(50) as u32,
            pixels: Some(px.to_vec()),
        }
    }
    fn h(id: u32, x: f32, px: &[u32]) -> HypPerson {
        HypPerson {
            id,
            pos: [x, 0.0],
            pixels: px.to_vec(),
        }
    }

    #[test]
    fn counts_misses_false_positives_switches_and_points() {
        let mut m = MotAccumulator::new(EvalOptions::default());
        // Frame 1: both found; track 10 has one extra pixel, track 11 misses one.
        m.frame(
            &[t(1, 5.0, &[1, 2, 3]), t(2, 9.0, &[7, 8])],
            &[h(10, 5.1, &[1, 2, 3, 4]), h(11, 9.0, &[7])],
        );
        // Frame 2: person 1 now matched by another track (switch), person 2 missed, one ghost.
        m.frame(
            &[t(1, 5.2, &[1, 2, 3]), t(2, 9.0, &[7, 8])],
            &[h(12, 5.2, &[1, 2, 3]), h(13, 20.0, &[])],
        );
        let r = m.report();
        assert_eq!(
            (r.gt, r.matches, r.misses, r.false_positives, r.id_switches),
            (4, 3, 1, 1, 1)
        );
        assert!((r.mota - (1.0 - 3.0 / 4.0)).abs() < 1e-9);
        let p1 = &r.per_person[0];
        assert_eq!(
            (p1.tp_points, p1.fp_points, p1.fn_points, p1.track_ids),
            (6, 1, 0, 2)
        );
        let p2 = &r.per_person[1];
        assert_eq!((p2.tp_points, p2.fn_points), (1, 3));
        assert_eq!(r.min_person_recall, Some(0.25));
    }

    #[test]
    fn dont_care_people_are_neither_hits_nor_false_positives() {
        let mut m = MotAccumulator::new(EvalOptions::default());
        let hidden = TruthPerson {
            id: 3,
            pos: [4.0, 0.0],
            num_points: 2,
            pixels: None,
        };
        m.frame(&[hidden.clone()], &[h(20, 4.1, &[])]);
        m.frame(&[hidden], &[]);
        let r = m.report();
        assert_eq!((r.gt, r.false_positives, r.misses), (0, 0, 0));
    }
}
