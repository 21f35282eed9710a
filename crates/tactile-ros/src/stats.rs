//! Latency percentiles.

/// Latency samples in nanoseconds: those since the last report (a vector, bounded by the
/// input rate times the report period, its capacity kept), and every sample since the start
/// as a fixed histogram ([`Histogram`]), so that hours of frames take no more memory than
/// one.
#[derive(Debug, Clone)]
pub struct Latencies {
    period: Vec<u64>,
    all: Histogram,
}

impl Default for Latencies {
    fn default() -> Self {
        Latencies {
            period: Vec::with_capacity(4096),
            all: Histogram::new(),
        }
    }
}

impl Latencies {
    pub fn push(&mut self, ns: u64) {
        self.period.push(ns);
        self.all.record(ns);
    }
    /// p50, p99, max and count of the samples since the last call, then forgets them.
    pub fn take_period(&mut self) -> Summary {
        let s = Summary::of(&mut self.period);
        self.period.clear();
        s
    }
    /// p50, p99, max and count of every sample so far: the percentiles to within 1/64 of
    /// their value (see [`Histogram`]), the count and the maximum exact.
    pub fn total(&self) -> Summary {
        self.all.summary()
    }
}

/// Counts of values in buckets exact below 128 and 1/64 of an octave wide above (so a
/// bucket's width is at most 1/64 of its lower edge): about 30 KB, whatever is recorded.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Vec<u64>,
    count: u64,
    max: u64,
}

/// Sub-buckets per octave, as a power of two.
const SUB_BITS: u32 = 6;
const SUB: u64 = 1 << SUB_BITS;
const BUCKETS: usize = (2 * SUB + (64 - SUB_BITS as u64 - 1) * SUB) as usize;

impl Default for Histogram {
    fn default() -> Self {
        Histogram::new()
    }
}

impl Histogram {
    pub fn new() -> Histogram {
        Histogram {
            counts: vec![0; BUCKETS],
            count: 0,
            max: 0,
        }
    }

    fn bucket(v: u64) -> usize {
        if v < 2 * SUB {
            return v as usize;
        }
        let msb = 63 - v.leading_zeros();
        let shift = msb - SUB_BITS;
        let top = v >> shift; // in SUB..2*SUB
        (2 * SUB + u64::from(shift - 1) * SUB + (top - SUB)) as usize
    }

    /// The largest value of bucket `i`.
    fn upper(i: usize) -> u64 {
        let i = i as u64;
        if i < 2 * SUB {
            return i;
        }
        let shift = (i - 2 * SUB) / SUB + 1;
        let top = (i - 2 * SUB) % SUB + SUB;
        ((top + 1) << shift).wrapping_sub(1)
    }

    pub fn record(&mut self, v: u64) {
        if let Some(c) = self.counts.get_mut(Self::bucket(v)) {
            *c += 1;
        }
        self.count += 1;
        self.max = self.max.max(v);
    }

    /// Nearest-rank percentile: the upper edge of the bucket holding it (never above the
    /// maximum recorded).
    pub fn percentile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Self::upper(i).min(self.max);
            }
        }
        self.max
    }

    pub fn summary(&self) -> Summary {
        Summary {
            count: self.count as usize,
            p50_ns: self.percentile(0.50),
            p99_ns: self.percentile(0.99),
            max_ns: self.max,
        }
    }
}

/// Percentiles of a set of latencies.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Summary {
    pub count: usize,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}

impl Summary {
    pub fn of(v: &mut [u64]) -> Summary {
        if v.is_empty() {
            return Summary::default();
        }
        v.sort_unstable();
        Summary {
            count: v.len(),
            p50_ns: percentile(v, 0.50),
            p99_ns: percentile(v, 0.99),
            max_ns: v[v.len() - 1],
        }
    }
}

/// Nearest-rank percentile of sorted values.
pub fn percentile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles() {
        let mut l = Latencies::default();
        for i in 1..=100 {
            l.push(i);
        }
        let p = l.take_period();
        assert_eq!((p.count, p.p50_ns, p.p99_ns, p.max_ns), (100, 50, 99, 100));
        assert_eq!(l.take_period().count, 0);
        // Below 128 the histogram is exact.
        let t = l.total();
        assert_eq!((t.count, t.p50_ns, t.p99_ns, t.max_ns), (100, 50, 99, 100));
    }

    #[test]
    fn histogram_percentiles_within_a_64th() {
        let mut h = Histogram::new();
        let mut exact = Vec::new();
        // Latencies from 1 µs to ~1 s, spread over many octaves.
        let mut x = 12_345u64;
        for _ in 0..20_000 {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let v = 1_000 + (x >> 40) % 1_000_000 * ((x >> 20) % 1000 + 1);
            h.record(v);
            exact.push(v);
        }
        h.record(u64::MAX);
        exact.push(u64::MAX);
        exact.sort_unstable();
        for q in [0.01, 0.5, 0.9, 0.99, 0.999] {
            let e = percentile(&exact, q);
            let got = h.percentile(q);
            assert!(
                got >= e && got - e <= e / 64,
                "q {q}: exact {e}, histogram {got}"
            );
        }
        assert_eq!(h.summary().max_ns, u64::MAX);
        assert_eq!(h.summary().count, 20_001);
        // Every value lands in a bucket whose edges hold it.
        for v in [0, 1, 127, 128, 129, 255, 256, 1 << 40, u64::MAX] {
            let b = Histogram::bucket(v);
            assert!(
                Histogram::upper(b) >= v && (b == 0 || Histogram::upper(b - 1) < v),
                "{v}"
            );
        }
        assert_eq!(Histogram::bucket(u64::MAX), BUCKETS - 1);
    }
}
