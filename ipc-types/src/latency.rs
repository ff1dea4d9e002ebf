//! The project's one percentile convention, for latencies measured on the contract's stamps and
//! every other benchmark figure: nearest rank (the smallest value with at least a share `q` of
//! the values at or below it, as HdrHistogram and nuPlan's reports read a percentile). The
//! launcher's latency report, the stage benchmarks and the tests that print timings all use it.
//!
//! ```
//! use ipc_types::latency::{LatencyStats, nearest_rank};
//! let v: Vec<f64> = (1..=100).map(f64::from).collect();
//! assert_eq!(nearest_rank(&v, 0.99), Some(99.0));
//! assert_eq!(LatencyStats::of(&v).map(|s| s.p50_ms), Some(50.0));
//! ```

use serde::Serialize;

/// The nearest-rank `q`-quantile (`q` in [0, 1]) of `sorted` (ascending); `None` when empty.
/// `q` = 0 gives the smallest value, 1 the largest.
pub fn nearest_rank<T: Copy>(sorted: &[T], q: f64) -> Option<T> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let rank = ((q.clamp(0.0, 1.0) * n as f64).ceil() as usize).clamp(1, n);
    Some(sorted[rank - 1])
}

/// Percentiles of one quantity, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyStats {
    pub n: usize,
    pub p50_ms: f64,
    pub p95_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl LatencyStats {
    /// Nearest-rank percentiles of `values_ms` (in any order); `None` when empty.
    pub fn of(values_ms: &[f64]) -> Option<Self> {
        let mut v = values_ms.to_vec();
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| nearest_rank(&v, q);
        Some(Self {
            n: v.len(),
            p50_ms: rank(0.50)?,
            p95_ms: rank(0.95)?,
            p99_ms: rank(0.99)?,
            max_ms: rank(1.0)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = LatencyStats::of(&v).expect("non-empty");
        assert_eq!(
            (s.p50_ms, s.p95_ms, s.p99_ms, s.max_ms),
            (50.0, 95.0, 99.0, 100.0)
        );
        assert!(LatencyStats::of(&[]).is_none());
    }

    #[test]
    fn nearest_rank_at_the_ends_and_between() {
        let v = [10u64, 20, 30];
        assert_eq!(nearest_rank(&v, 0.0), Some(10));
        assert_eq!(nearest_rank(&v, 0.34), Some(20));
        assert_eq!(nearest_rank(&v, 0.5), Some(20));
        assert_eq!(nearest_rank(&v, 0.67), Some(30));
        assert_eq!(nearest_rank(&v, 1.0), Some(30));
        assert_eq!(nearest_rank::<u64>(&[], 0.5), None);
        // unsorted input is the caller's error, but out-of-range q is clamped
        assert_eq!(nearest_rank(&v, 7.0), Some(30));
    }
}
