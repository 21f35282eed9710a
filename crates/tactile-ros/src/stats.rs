//! Latency percentiles.

/// Latency samples in nanoseconds: those since the last report, and a bounded history.
#[derive(Debug, Default, Clone)]
pub struct Latencies {
    period: Vec<u64>,
    all: Vec<u64>,
    max_all: u64,
}

/// Most samples kept for the totals (about 30 min at 100 Hz); later ones replace older ones.
const KEEP: usize = 200_000;

impl Latencies {
    pub fn push(&mut self, ns: u64) {
        self.period.push(ns);
        if self.all.len() < KEEP {
            self.all.push(ns);
        } else {
            let i = (ns as usize) % KEEP;
            self.all[i] = ns;
        }
        self.max_all = self.max_all.max(ns);
    }
    /// p50, p99, max and count of the samples since the last call, then forgets them.
    pub fn take_period(&mut self) -> Summary {
        let s = Summary::of(&mut self.period);
        self.period.clear();
        s
    }
    /// p50, p99, max and count of all samples kept.
    pub fn total(&self) -> Summary {
        let mut v = self.all.clone();
        let mut s = Summary::of(&mut v);
        s.max_ns = self.max_all;
        s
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
        assert_eq!(l.total().count, 100);
    }
}
