//! The one accumulator of a tool-error series: the statistics the simulator's summary
//! ([`crate::sim::Summary`]) and the RSI server's stats ([`crate::rsi_server::ServerStats`])
//! report.

/// Running statistics of |e| (the tool's distance to the target) over a run's samples: count,
/// RMS, maximum, last value, and the same after settling.
///
/// Settling: a sample with `e >= threshold` restarts the after-settle window (and is its
/// `last_above` time); a sample below it joins the window. The run settled if some sample was
/// below the threshold and the last one is ([`ErrorStats::settle_time`]); the simulator further
/// requires that the run did not diverge, which it checks itself.
#[derive(Debug, Clone, Copy)]
pub struct ErrorStats {
    threshold: f64,
    n: u64,
    sum_sq: f64,
    max: f64,
    last: f64,
    last_above: Option<f64>,
    settled_once: bool,
    n_after: u64,
    sum_sq_after: f64,
    max_after: f64,
}

impl ErrorStats {
    /// Empty statistics with the settling threshold `threshold` `[m]`.
    pub fn new(threshold: f64) -> ErrorStats {
        ErrorStats {
            threshold,
            n: 0,
            sum_sq: 0.0,
            max: 0.0,
            last: f64::NAN,
            last_above: None,
            settled_once: false,
            n_after: 0,
            sum_sq_after: 0.0,
            max_after: 0.0,
        }
    }

    /// The settling threshold `[m]`.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// Adds the sample `e` `[m]` at time `t` `[s]`.
    pub fn record(&mut self, t: f64, e: f64) {
        self.n += 1;
        self.sum_sq += e * e;
        self.max = self.max.max(e);
        self.last = e;
        if e >= self.threshold {
            self.last_above = Some(t);
            self.n_after = 0;
            self.sum_sq_after = 0.0;
            self.max_after = 0.0;
        } else {
            self.settled_once = true;
            self.n_after += 1;
            self.sum_sq_after += e * e;
            self.max_after = self.max_after.max(e);
        }
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// RMS of all samples `[m]` (`None` before the first).
    pub fn rms(&self) -> Option<f64> {
        (self.n > 0).then(|| (self.sum_sq / self.n as f64).sqrt())
    }

    /// Largest sample `[m]` (0 before the first; a NaN sample does not count).
    pub fn max(&self) -> f64 {
        self.max
    }

    /// The last sample `[m]` (NaN before the first).
    pub fn last(&self) -> f64 {
        self.last
    }

    /// The time after which |e| stayed below the threshold `[s]` (0 if it never was above):
    /// `Some` if a sample was below the threshold and the last one is.
    pub fn settle_time(&self) -> Option<f64> {
        (self.settled_once && self.last < self.threshold).then(|| self.last_above.unwrap_or(0.0))
    }

    /// Largest sample of the after-settle window `[m]` (0 if empty).
    pub fn max_after_settle(&self) -> f64 {
        self.max_after
    }

    /// RMS of the after-settle window `[m]` (`None` if empty).
    pub fn rms_after_settle(&self) -> Option<f64> {
        (self.n_after > 0).then(|| (self.sum_sq_after / self.n_after as f64).sqrt())
    }
}
