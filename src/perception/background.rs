//! Per-pixel background range model on the range image.
//!
//! Each pixel keeps the range of the static world behind it. A return is foreground when it
//! is nearer than that by a margin that grows with range. The model is asymmetric on
//! purpose: it moves *farther* after a few consecutive scans that read the same farther
//! range (whatever stood there has left, revealing what is behind), but *nearer* only after
//! a long streak, counted separately for
//! pixels covered by a tracked person (minutes) and for uncovered ones (seconds), so a person
//! standing still is never absorbed while a parked box eventually is. Missing returns carry
//! no information and change nothing; a pixel that has never returned has an infinite
//! background, so anything appearing there (a head against the sky) is foreground.

use super::config::PerceptionConfig;

/// Consecutive scans without a return after which a pixel's finite background is forgotten
/// (it is empty now). Long enough that random dropouts and pixels that return every other
/// scan (dark surfaces far out) keep theirs.
const EMPTY_AFTER_MISSING: u16 = 10;

/// Per pixel, image order (see `geometry`).
pub struct BackgroundModel {
    /// Background range (m); infinite until a return is seen.
    range: Vec<f32>,
    /// Consecutive scans reading farther than the background.
    farther: Vec<u16>,
    /// Consecutive scans reading nearer, while not covered by a track.
    nearer: Vec<u16>,
    /// Consecutive scans reading nearer while covered by a track.
    nearer_tracked: Vec<u16>,
    /// Consecutive observations agreeing with the background within the noise: the
    /// pixel's confidence. Under `settle` the pixel is unsettled.
    hits: Vec<u16>,
    /// The first range of the current farther streak.
    farther_ref: Vec<f32>,
    /// Never learned because a tracked person covered it during learning.
    held: Vec<bool>,
    /// Consecutive scans without a return.
    missing: Vec<u16>,
    settle: u16,
    detect_while_learning: bool,
    scans: u32,
    learn_scans: u32,
    pub(crate) margin: f32,
    margin_per_m: f32,
    farther_scans: u16,
    absorb_untracked: u16,
    absorb_tracked: u16,
    alpha: f32,
}

impl BackgroundModel {
    pub fn new(pixels: usize, cfg: &PerceptionConfig) -> BackgroundModel {
        BackgroundModel {
            range: vec![f32::INFINITY; pixels],
            farther: vec![0; pixels],
            nearer: vec![0; pixels],
            nearer_tracked: vec![0; pixels],
            hits: vec![0; pixels],
            farther_ref: vec![0.0; pixels],
            held: vec![false; pixels],
            missing: vec![0; pixels],
            settle: cfg.bg_settle_scans,
            detect_while_learning: cfg.detect_while_learning,
            scans: 0,
            learn_scans: cfg.bg_learn_scans,
            margin: cfg.bg_margin_m,
            margin_per_m: cfg.bg_margin_per_m,
            farther_scans: cfg.bg_farther_scans.max(1),
            absorb_untracked: cfg.bg_absorb_untracked_scans.max(1),
            absorb_tracked: cfg.bg_absorb_tracked_scans.max(1),
            alpha: cfg.bg_alpha,
        }
    }

    /// Takes new thresholds and rates without forgetting what was learned (SIGHUP).
    pub fn set_tunables(&mut self, cfg: &PerceptionConfig) {
        self.settle = cfg.bg_settle_scans;
        self.detect_while_learning = cfg.detect_while_learning;
        self.learn_scans = cfg.bg_learn_scans;
        self.margin = cfg.bg_margin_m;
        self.margin_per_m = cfg.bg_margin_per_m;
        self.farther_scans = cfg.bg_farther_scans.max(1);
        self.absorb_untracked = cfg.bg_absorb_untracked_scans.max(1);
        self.absorb_tracked = cfg.bg_absorb_tracked_scans.max(1);
        self.alpha = cfg.bg_alpha;
    }

    /// Forgets everything and learns again from the next scan.
    pub fn relearn(&mut self) {
        self.range.fill(f32::INFINITY);
        self.farther.fill(0);
        self.nearer.fill(0);
        self.nearer_tracked.fill(0);
        self.hits.fill(0);
        self.held.fill(false);
        self.missing.fill(0);
        self.scans = 0;
    }

    /// Still in the initial learning period (no foreground is reported).
    pub fn learning(&self) -> bool {
        self.scans < self.learn_scans
    }

    /// The background range of a pixel (infinite where none has been seen).
    pub fn range(&self, i: usize) -> f32 {
        self.range[i]
    }

    /// Marks foreground pixels of `range` (m, 0 = no return) into `fg`, and into `backed`
    /// those of them that are nearer than what the pixel returned before, or in front of a
    /// pixel known to be empty (evidence that something moved into view, as opposed to a
    /// pixel whose background is not known yet, or that has always read this). While
    /// learning nothing is foreground unless `detect_while_learning` is set.
    ///
    /// Returns how much of the view changed: the fraction of the returns with a known
    /// background that read more than the margin away from it (None when none has one, as
    /// on the first scan). A fixed sensor watching people changes a few percent of its pixels
    /// per scan; a moving one a fifth or more.
    pub fn foreground(&self, range: &[f32], fg: &mut [bool], backed: &mut [bool]) -> Option<f32> {
        if self.learning() && !self.detect_while_learning {
            fg.fill(false);
            backed.fill(false);
            return None;
        }
        let (mut compared, mut changed) = (0u32, 0u32);
        for (i, ((f, b), &r)) in fg.iter_mut().zip(backed.iter_mut()).zip(range).enumerate() {
            let bg = self.range[i];
            let m = self.margin_at(bg);
            let nearer = r > 0.0 && r < bg - m;
            let settled = self.hits[i] >= self.settle;
            if r > 0.0 && bg.is_finite() {
                compared += 1;
                changed += u32::from((r - bg).abs() > m);
            }
            // An unsettled pixel (its background has not read the same for a while) cannot
            // vouch for anything: a person walking straight away from the sensor during
            // learning drags the background out with them. Its returns are candidates;
            // ground removal and the person test sort them.
            *f = r > 0.0 && (nearer || !settled);
            // Nearer than anything this pixel has returned before (settled or not) is
            // something that moved into view since: what stood there from the first scan is
            // the background it is compared with, never nearer than itself. A pixel that
            // never returned counts once it is known empty (settled).
            *b = nearer && (settled || bg.is_finite());
        }
        (compared > 0).then(|| changed as f32 / compared as f32)
    }

    /// Whether a pixel is held: covered by a track while learning, its background not yet
    /// seen (learned once what is behind shows, see `update`).
    pub fn held(&self, i: usize) -> bool {
        self.held[i]
    }

    /// Whether a pixel's background has read the same for `bg_settle_scans`.
    pub fn settled(&self, i: usize) -> bool {
        self.hits[i] >= self.settle
    }

    fn margin_at(&self, bg: f32) -> f32 {
        // An infinite background gets the zero-range margin: any return is nearer.
        self.margin
            + if bg.is_finite() {
                self.margin_per_m * bg
            } else {
                0.0
            }
    }

    /// Range noise tolerance for "reads the same" (a third of the foreground margin).
    fn agree_at(&self, bg: f32) -> f32 {
        self.margin_at(bg) / 3.0
    }

    /// Learns from one scan. `tracked[i]` says the pixel belongs to a live person track this
    /// scan; such pixels are absorbed only after `bg_absorb_tracked_scans`.
    pub fn update(&mut self, range: &[f32], tracked: &[bool]) {
        let learning = self.learning();
        for i in 0..self.range.len().min(range.len()).min(tracked.len()) {
            let r = range[i];
            let bg = self.range[i];
            if r <= 0.0 {
                // Missing returns carry no information about a known background (a dropout),
                // but where nothing has ever returned they are what the pixel always reads
                // (open sky, ground beyond the range): after `settle` such scans in a row the
                // pixel is known empty, and whatever appears in it later is evidence that
                // something moved into view (a person walking in front of the sky).
                // A finite background that stops returning for long (a person walked through
                // the open sky during learning and was adopted) goes back to empty.
                self.missing[i] = self.missing[i].saturating_add(1);
                if bg.is_finite() && self.missing[i] >= EMPTY_AFTER_MISSING {
                    self.adopt(i, f32::INFINITY);
                    self.hits[i] = self.missing[i];
                } else if !bg.is_finite() && !self.held[i] {
                    self.hits[i] = self.hits[i].saturating_add(1);
                }
                continue;
            }
            self.missing[i] = 0;
            if !bg.is_finite() && (learning || self.held[i]) {
                if tracked[i] {
                    // A person tracked during learning hides what is behind them: adopting
                    // their range would learn them into the background (someone standing
                    // still from the first scan would never be found again). The pixel is
                    // held, to be learned once they leave.
                    self.held[i] |= learning;
                } else if learning {
                    self.adopt(i, r);
                } else {
                    // Held and now uncovered: what reads the same for `farther_scans` is
                    // what stood behind the person (unlike a never-seen pixel, where a
                    // return is something new against the sky).
                    let tol = self.agree_at(r);
                    if self.farther[i] > 0 && (r - self.farther_ref[i]).abs() <= tol {
                        self.farther[i] = self.farther[i].saturating_add(1);
                    } else {
                        self.farther[i] = 1;
                        self.farther_ref[i] = r;
                    }
                    if self.farther[i] >= self.farther_scans {
                        self.adopt(i, r);
                        self.held[i] = false;
                    }
                }
                continue;
            }
            let (m, tol) = (self.margin_at(bg.min(r)), self.agree_at(bg.min(r)));
            let d = r - bg;
            if d > tol {
                // Farther: adopted once it reads the same for `farther_scans` in a row, so a
                // person receding along the ray (never the same range twice) is not.
                self.nearer[i] = 0;
                self.nearer_tracked[i] = 0;
                self.hits[i] = 0;
                if self.farther[i] > 0 && (r - self.farther_ref[i]).abs() <= tol {
                    self.farther[i] = self.farther[i].saturating_add(1);
                } else {
                    self.farther[i] = 1;
                    self.farther_ref[i] = r;
                }
                if self.farther[i] >= self.farther_scans {
                    self.adopt(i, r);
                }
            } else if d < -m {
                self.farther[i] = 0;
                let absorb = if tracked[i] {
                    self.nearer_tracked[i] = self.nearer_tracked[i].saturating_add(1);
                    self.nearer_tracked[i] >= self.absorb_tracked
                } else {
                    self.nearer[i] = self.nearer[i].saturating_add(1);
                    self.nearer[i] >= self.absorb_untracked
                };
                if absorb {
                    self.adopt(i, r);
                }
            } else {
                self.farther[i] = 0;
                self.nearer[i] = 0;
                self.nearer_tracked[i] = 0;
                self.range[i] = bg + self.alpha * d;
                // Only a reading within the noise counts as agreement; the band between
                // noise and margin (something moving slowly along the ray) does not.
                // A tracked person reading the same range as their pixel's (unsettled)
                // background is a person standing still on a background learned from
                // them, not evidence of a static world: it never settles the pixel.
                if d.abs() <= tol {
                    if !tracked[i] {
                        self.hits[i] = self.hits[i].saturating_add(1);
                    }
                } else {
                    self.hits[i] = 0;
                }
            }
        }
        self.scans = self.scans.saturating_add(1);
    }

    fn adopt(&mut self, i: usize, r: f32) {
        self.range[i] = r;
        self.hits[i] = 0;
        self.farther[i] = 0;
        self.nearer[i] = 0;
        self.nearer_tracked[i] = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(learn: u32) -> BackgroundModel {
        let cfg = PerceptionConfig {
            bg_learn_scans: learn,
            ..Default::default()
        };
        BackgroundModel::new(4, &cfg)
    }

    fn fg(m: &BackgroundModel, r: &[f32]) -> Vec<bool> {
        let mut f = vec![false; r.len()];
        let mut b = vec![false; r.len()];
        m.foreground(r, &mut f, &mut b);
        f
    }

    #[test]
    fn person_nearer_than_wall_is_foreground_with_range_margin() {
        let mut m = model(8);
        let wall = [10.0, 10.0, 30.0, 0.0];
        for _ in 0..8 {
            m.update(&wall, &[false; 4]);
        }
        // 10 m wall: margin 0.2 + 0.1 = 0.3 m; 30 m: 0.5 m. Pixel 3 never returned.
        let f = fg(&m, &[9.6, 9.8, 29.6, 5.0]);
        assert_eq!(f, vec![true, false, false, true]);
        // A missing return is never foreground.
        assert_eq!(fg(&m, &[0.0; 4]), vec![false; 4]);
    }

    #[test]
    fn learning_sees_past_a_person_walking_through() {
        let mut m = model(10);
        // A person covers pixel 0 for the first 3 scans, then the wall at 10 m shows.
        for k in 0..10 {
            let r = if k < 3 { 4.0 } else { 10.0 };
            m.update(&[r, 10.0, 10.0, 10.0], &[false; 4]);
        }
        assert!((m.range(0) - 10.0).abs() < 0.05, "{}", m.range(0));
    }

    #[test]
    fn tracked_person_standing_a_minute_is_not_absorbed_but_a_box_is() {
        let mut m = model(8);
        for _ in 0..8 {
            m.update(&[10.0; 4], &[false; 4]);
        }
        // 60 s at 10 Hz: pixel 0 a tracked person, pixel 1 an untracked box.
        for _ in 0..600 {
            m.update(&[5.0, 5.0, 10.0, 10.0], &[true, false, false, false]);
        }
        assert_eq!(
            fg(&m, &[5.0, 5.0, 10.0, 10.0]),
            vec![true, false, false, false]
        );
        // The person leaves: the wall reappears and is background again at once (pixel 1,
        // where the box was absorbed, re-learns the wall within a second).
        m.update(&[10.0; 4], &[false; 4]);
        assert!(!fg(&m, &[10.0; 4])[0]);
        for _ in 0..10 {
            m.update(&[10.0; 4], &[false; 4]);
        }
        assert_eq!(fg(&m, &[10.0; 4]), vec![false; 4]);
    }

    #[test]
    fn a_single_far_outlier_does_not_move_the_background() {
        let mut m = model(8);
        for _ in 0..8 {
            m.update(&[10.0; 4], &[false; 4]);
        }
        m.update(&[50.0, 10.0, 10.0, 10.0], &[false; 4]);
        m.update(&[10.0; 4], &[false; 4]);
        assert!((m.range(0) - 10.0).abs() < 0.01);
    }

    #[test]
    fn a_person_walking_away_along_the_ray_from_the_start_is_not_learned() {
        // Pixel 0 sees a person receding at 1.3 m/s from 5 m for the whole learning time
        // and after; the wall behind is never seen. The other pixels see a wall at 20 m.
        let mut m = model(20);
        for k in 0..40 {
            let r = 5.0 + 0.13 * k as f32;
            let f = fg(&m, &[r, 20.0, 20.0, 20.0]);
            if k >= 20 {
                assert_eq!(f, vec![true, false, false, false], "scan {k}");
            }
            m.update(&[r, 20.0, 20.0, 20.0], &[k >= 20, false, false, false]);
        }
    }

    #[test]
    fn a_person_tracked_from_the_first_scan_is_never_learned_into_the_background() {
        // Pixel 0 holds someone standing still at 4 m from the first scan, tracked during
        // learning (detection runs while learning); the rest is a wall at 10 m.
        let mut m = model(20);
        for _ in 0..200 {
            m.update(&[4.0, 10.0, 10.0, 10.0], &[true, false, false, false]);
        }
        assert!(!m.learning());
        assert_eq!(
            fg(&m, &[4.0, 10.0, 10.0, 10.0]),
            vec![true, false, false, false]
        );
        // They walk off: the wall behind them is learned and settled within a second
        // (3 scans to adopt it, 5 to settle), not the 10 s a new untracked object takes.
        for _ in 0..10 {
            m.update(&[10.0; 4], &[false; 4]);
        }
        assert!(!fg(&m, &[10.0; 4])[0]);
    }
}
