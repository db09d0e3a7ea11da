//! Latency statistics with constant memory: a log-linear histogram of nanosecond values
//! (exact below 64 ns, then 64 buckets per power of two, so a percentile is reported with
//! at most 1/64 = 1.6 % relative error), plus the exact count, minimum, maximum and mean.
//! Recording allocates nothing, so the deadline monitor can keep one per quantity.

/// Sub-buckets per power of two (and the exact range below it).
const SUB_BUCKETS: u64 = 64;
/// log2 of [`SUB_BUCKETS`].
const SUB_BITS: u32 = 6;
/// Buckets: 64 exact ones, then 64 per power of two from 2^6 to 2^63.
const BUCKETS: usize = (SUB_BUCKETS + (64 - SUB_BITS as u64) * SUB_BUCKETS) as usize;

/// A histogram of nanosecond latencies.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    buckets: Box<[u64]>,
    count: u64,
    sum_ns: u128,
    min_ns: u64,
    max_ns: u64,
}

/// The usual figures of a [`LatencyHistogram`], in ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LatencySummary {
    /// Values recorded.
    pub count: u64,
    /// Median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// Largest value (exact).
    pub max_ns: u64,
}

impl core::fmt::Display for LatencySummary {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let us = |ns: u64| ns as f64 / 1_000.0;
        write!(
            f,
            "n={} p50={:.2}us p99={:.2}us p99.9={:.2}us max={:.2}us",
            self.count,
            us(self.p50_ns),
            us(self.p99_ns),
            us(self.p999_ns),
            us(self.max_ns)
        )
    }
}

fn bucket_of(value: u64) -> usize {
    if value < SUB_BUCKETS {
        return value as usize;
    }
    let exponent = 63 - value.leading_zeros(); // >= SUB_BITS
    let shift = exponent - SUB_BITS;
    let sub = (value >> shift) - SUB_BUCKETS; // 0..64
    (SUB_BUCKETS + u64::from(shift) * SUB_BUCKETS + sub) as usize
}

/// Largest value that falls into bucket `index`.
fn bucket_upper(index: usize) -> u64 {
    let i = index as u64;
    if i < SUB_BUCKETS {
        return i;
    }
    let shift = (i - SUB_BUCKETS) / SUB_BUCKETS;
    let sub = (i - SUB_BUCKETS) % SUB_BUCKETS;
    let lower = (SUB_BUCKETS + sub) << shift;
    lower.saturating_add((1 << shift) - 1)
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram (allocates its 30 kB of buckets once, here).
    pub fn new() -> Self {
        Self {
            buckets: vec![0; BUCKETS].into_boxed_slice(),
            count: 0,
            sum_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
        }
    }

    /// Records one value. Never allocates.
    pub fn record(&mut self, value_ns: u64) {
        if let Some(bucket) = self.buckets.get_mut(bucket_of(value_ns)) {
            *bucket += 1;
        }
        self.count += 1;
        self.sum_ns += u128::from(value_ns);
        self.min_ns = self.min_ns.min(value_ns);
        self.max_ns = self.max_ns.max(value_ns);
    }

    /// Adds every value of `other`.
    pub fn merge(&mut self, other: &LatencyHistogram) {
        for (mine, theirs) in self.buckets.iter_mut().zip(other.buckets.iter()) {
            *mine += theirs;
        }
        self.count += other.count;
        self.sum_ns += other.sum_ns;
        self.min_ns = self.min_ns.min(other.min_ns);
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Smallest value (exact), 0 if empty.
    pub fn min_ns(&self) -> u64 {
        if self.count == 0 { 0 } else { self.min_ns }
    }

    /// Largest value (exact), 0 if empty.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Mean (exact), 0 if empty.
    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum_ns as f64 / self.count as f64
        }
    }

    /// The value below or at which a fraction `q` (0..=1) of the values lie: the upper bound
    /// of the bucket holding that rank, never above the maximum. 0 if empty.
    pub fn percentile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (index, &n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return bucket_upper(index).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// Count, p50, p99, p99.9 and max.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count,
            p50_ns: self.percentile_ns(0.5),
            p99_ns: self.percentile_ns(0.99),
            p999_ns: self.percentile_ns(0.999),
            max_ns: self.max_ns(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_cover_every_value_in_order() {
        let mut previous_upper = None;
        for index in 0..BUCKETS {
            let upper = bucket_upper(index);
            if let Some(p) = previous_upper {
                assert!(upper > p, "bucket {index}");
                assert_eq!(bucket_of(p + 1), index, "first value of bucket {index}");
            }
            assert_eq!(bucket_of(upper), index, "last value of bucket {index}");
            previous_upper = Some(upper);
        }
        assert_eq!(previous_upper, Some(u64::MAX));
        assert_eq!(bucket_of(u64::MAX), BUCKETS - 1);
    }

    /// Percentiles against the exact order statistics of a skewed sample (a deterministic
    /// pseudo-random mix of microsecond latencies and millisecond stalls).
    #[test]
    fn percentiles_are_within_one_sixty_fourth() {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut values = Vec::new();
        let mut histogram = LatencyHistogram::new();
        for i in 0..100_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let v = if i % 997 == 0 {
                1_000_000 + state % 5_000_000
            } else {
                800 + state % 4_000
            };
            values.push(v);
            histogram.record(v);
        }
        values.sort_unstable();
        for q in [0.0, 0.1, 0.5, 0.9, 0.99, 0.999, 1.0] {
            let rank = ((q * values.len() as f64).ceil() as usize).max(1);
            let exact = values[rank - 1];
            let reported = histogram.percentile_ns(q);
            assert!(reported >= exact, "q={q}: {reported} < {exact}");
            assert!(
                (reported - exact) as f64 <= exact as f64 / 64.0,
                "q={q}: {reported} vs {exact}"
            );
        }
        assert_eq!(histogram.max_ns(), values[values.len() - 1]);
        assert_eq!(histogram.min_ns(), values[0]);
        let mean = values.iter().map(|&v| v as f64).sum::<f64>() / values.len() as f64;
        assert!((histogram.mean_ns() - mean).abs() < 1e-6 * mean);
    }

    #[test]
    fn merging_equals_recording_everything() {
        let mut a = LatencyHistogram::new();
        let mut b = LatencyHistogram::new();
        let mut all = LatencyHistogram::new();
        for v in 0..5_000_u64 {
            let x = v * v;
            if v % 2 == 0 {
                a.record(x)
            } else {
                b.record(x)
            }
            all.record(x);
        }
        a.merge(&b);
        assert_eq!(a.summary(), all.summary());
        assert_eq!(a.min_ns(), all.min_ns());
    }

    #[test]
    fn an_empty_histogram_reports_zeros() {
        let h = LatencyHistogram::new();
        assert_eq!(h.summary(), LatencySummary::default());
        assert_eq!((h.min_ns(), h.mean_ns()), (0, 0.0));
    }
}
