//! The latency histogram: 1 µs bins allocated once, an exact maximum, recording
//! allocation-free.

/// Latencies in 1 µs bins (allocated once), with an exact maximum: the reply latencies of
/// `pursuit rsi` and `rsi-sim`, the wake-ups and stalls of the host check (`pursuit rt-check`), the tick timing of `pursuit
/// live`. One histogram and one quantile rule for every latency the project reports.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    bins: Vec<u32>,
    overflow: u64,
    count: u64,
    max_ns: u64,
    sum_ns: u128,
    late: u64,
    cycle_ns: u64,
}

impl LatencyHistogram {
    /// Bins up to `max_us` µs; latencies above `cycle_ns` count as late.
    pub fn new(max_us: usize, cycle_ns: u64) -> LatencyHistogram {
        LatencyHistogram {
            bins: vec![0; max_us.max(1)],
            overflow: 0,
            count: 0,
            max_ns: 0,
            sum_ns: 0,
            late: 0,
            cycle_ns,
        }
    }

    /// Record one latency `[ns]` (allocation-free).
    pub fn record(&mut self, ns: u64) {
        self.count += 1;
        self.max_ns = self.max_ns.max(ns);
        self.sum_ns += u128::from(ns);
        if ns > self.cycle_ns {
            self.late += 1;
        }
        match self.bins.get_mut((ns / 1000) as usize) {
            Some(b) => *b = b.saturating_add(1),
            None => self.overflow += 1,
        }
    }

    /// Latencies recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Latencies longer than the cycle.
    pub fn late(&self) -> u64 {
        self.late
    }

    /// Largest latency `[µs]`.
    pub fn max_us(&self) -> f64 {
        self.max_ns as f64 / 1000.0
    }

    /// Mean latency `[µs]`.
    pub fn mean_us(&self) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        self.sum_ns as f64 / self.count as f64 / 1000.0
    }

    /// Latencies of at least `ns` (the bin holding `ns` counted whole: conservative by under
    /// 1 µs; beyond the bins, every overflow).
    pub fn at_least(&self, ns: u64) -> u64 {
        let from = ((ns / 1000) as usize).min(self.bins.len());
        self.bins[from..].iter().map(|&b| u64::from(b)).sum::<u64>() + self.overflow
    }

    /// The `p`-quantile (0 < p ≤ 1) `[µs]`: the upper edge of the bin holding it (so never
    /// below the true value by more than 1 µs), capped at the maximum; 0 when empty.
    pub fn quantile_us(&self, p: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((p.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &b) in self.bins.iter().enumerate() {
            seen += u64::from(b);
            if seen >= rank {
                return ((i + 1) as f64).min(self.max_us());
            }
        }
        self.max_us()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_quantiles() {
        let mut h = LatencyHistogram::new(1000, 4_000_000);
        for us in 1..=100u64 {
            h.record(us * 1000 - 500);
        }
        assert_eq!(h.count(), 100);
        assert_eq!(h.quantile_us(0.5), 50.0);
        assert_eq!(h.quantile_us(0.99), 99.0);
        assert!((h.max_us() - 99.5).abs() < 1e-9);
        h.record(5_000_000);
        assert_eq!(h.late(), 1);
        assert_eq!(h.max_us(), 5000.0);
        assert_eq!(h.quantile_us(1.0), 5000.0);
        assert_eq!(LatencyHistogram::new(10, 1).quantile_us(0.5), 0.0);
    }

    #[test]
    fn histogram_quantiles_and_counts() {
        let mut h = LatencyHistogram::new(20_000, 4_000_000);
        for us in 1..=100u64 {
            h.record(us * 1_000 + 500);
        }
        h.record(30_000_000); // 30 ms: overflow, exact max
        assert_eq!(h.count(), 101);
        assert_eq!(h.quantile_us(0.5), 52.0); // upper edge of the 51.5 µs bucket
        assert_eq!(h.quantile_us(1.0), 30_000.0);
        assert_eq!(h.at_least(4_000_000), 1);
        assert_eq!(h.at_least(50_000), 52); // 50.5 … 100.5 µs and the 30 ms one
        assert_eq!(h.at_least(400_000), 1); // a tenth of a 4 ms cycle
        assert_eq!(h.max_us(), 30_000.0);
    }
}
