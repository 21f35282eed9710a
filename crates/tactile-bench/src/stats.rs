//! Small measuring tools: percentiles, timed calls, random frames, the process's RSS.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use tactile_layout::Layout;

use tactile_alloc::allocations;

/// candle reads `RAYON_NUM_THREADS` on every matmul; set it before any work starts.
pub fn set_threads(threads: usize) {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // Called at the start of the command, before this process starts any other thread
        // (`set_var` races with threads reading the environment).
        std::env::set_var("RAYON_NUM_THREADS", threads.max(1).to_string());
    }
}

/// Peak and current resident set of this process, kB (Linux; 0 elsewhere).
pub fn rss_kb() -> (u64, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    (field("VmHWM:"), field("VmRSS:"))
}

/// `count` frames of `layout` of seeded random values in 0..0.6, end to end.
pub fn random_frames(layout: &Layout, count: usize, seed: u64) -> Vec<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..count * layout.len())
        .map(|_| rng.random::<f32>() * 0.6)
        .collect()
}

/// The `q` quantile of `sorted` (nearest rank; 0 for none).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

/// The median of `v`, which it sorts.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    percentile(v, 0.5)
}

/// Appends the per-call latencies (µs) of `f` over `iters` calls after `warmup` calls to
/// `us`; returns the heap allocations made by those `iters` calls (`us` has room reserved
/// first, so its pushes allocate nothing).
pub fn time_calls<E>(
    warmup: usize,
    iters: usize,
    us: &mut Vec<f64>,
    mut f: impl FnMut(usize) -> Result<(), E>,
) -> Result<u64, E> {
    for i in 0..warmup {
        f(i)?;
    }
    us.reserve(iters);
    let before = allocations();
    for i in 0..iters {
        let t = Instant::now();
        f(i)?;
        us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    Ok(allocations() - before)
}

/// Latency figures of a number of calls, µs.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LatencyFigures {
    pub p50_us: f64,
    pub p99_us: f64,
    pub mean_us: f64,
    pub calls: usize,
}

impl LatencyFigures {
    /// The figures of the per-call latencies `us`.
    pub fn of(mut us: Vec<f64>) -> LatencyFigures {
        us.sort_by(f64::total_cmp);
        LatencyFigures {
            p50_us: percentile(&us, 0.5),
            p99_us: percentile(&us, 0.99),
            mean_us: us.iter().sum::<f64>() / us.len().max(1) as f64,
            calls: us.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&v, 0.5), 50.0);
        assert_eq!(percentile(&v, 0.99), 99.0);
        assert_eq!(percentile(&v, 1.0), 100.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&[], 0.5), 0.0);
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
    }

    #[test]
    fn latency_figures_are_ordered() {
        let f = LatencyFigures::of(vec![5.0, 1.0, 3.0, 2.0, 4.0]);
        assert_eq!(f.calls, 5);
        assert_eq!(f.p50_us, 3.0);
        assert_eq!(f.p99_us, 5.0);
        assert_eq!(f.mean_us, 3.0);
    }
}
