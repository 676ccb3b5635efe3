//! Latency histograms with fixed log-spaced buckets: recording allocates nothing, and p50/p99
//! come out to within a bucket (about 4%).

/// 25 buckets per decade from 1 us to 1000 s.
const PER_DECADE: usize = 25;
const DECADES: usize = 9;
const BUCKETS: usize = PER_DECADE * DECADES + 1;

#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u64; BUCKETS]>,
    total: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            counts: Box::new([0; BUCKETS]),
            total: 0,
            max_ns: 0,
        }
    }
}

fn bucket(ns: u64) -> usize {
    let us = (ns as f64 / 1e3).max(1.0);
    ((us.log10() * PER_DECADE as f64) as usize).min(BUCKETS - 1)
}

fn bucket_upper_ns(b: usize) -> f64 {
    10f64.powf((b + 1) as f64 / PER_DECADE as f64) * 1e3
}

impl Histogram {
    pub fn record(&mut self, ns: u64) {
        self.counts[bucket(ns)] += 1;
        self.total += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    pub fn count(&self) -> u64 {
        self.total
    }

    /// The q-quantile (0..1) in nanoseconds: the upper edge of its bucket, capped at the
    /// largest value seen.
    pub fn quantile_ns(&self, q: f64) -> f64 {
        if self.total == 0 {
            return 0.0;
        }
        let rank = ((q * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (b, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return bucket_upper_ns(b).min(self.max_ns as f64);
            }
        }
        self.max_ns as f64
    }

    pub fn merge(&mut self, other: &Histogram) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a += b;
        }
        self.total += other.total;
        self.max_ns = self.max_ns.max(other.max_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_a_bucket() {
        let mut h = Histogram::default();
        for i in 1..=1000u64 {
            h.record(i * 1000); // 1..1000 us
        }
        let p50 = h.quantile_ns(0.5) / 1e3;
        let p99 = h.quantile_ns(0.99) / 1e3;
        assert!((500.0..=500.0 * 1.1).contains(&p50), "{p50}");
        assert!((990.0..=1000.0).contains(&p99), "{p99}");
        assert_eq!(Histogram::default().quantile_ns(0.5), 0.0);
    }
}
