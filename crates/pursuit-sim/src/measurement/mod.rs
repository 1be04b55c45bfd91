//! Measurement models: what a camera or a conveyor encoder would deliver of a true target
//! motion — sampled, late, jittered, noisy, sometimes missing. Seeded (`ChaCha8Rng`): the same
//! parameters and seed give bit-identical streams.
//!
//! Both sources are polled from a simulation loop at the controller rate and never allocate
//! after construction: call `poll(t_now, …)` repeatedly until it returns `None` to get every
//! measurement that has arrived by `t_now`, in arrival order. See `docs/estimation.md`.

use nalgebra::{Rotation3, Vector3};
use pursuit_core::check::{self, RangeError};
use pursuit_core::estimator::Measurement;
use pursuit_core::math::so3_exp;
use pursuit_core::TargetState;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Deserialize;

/// Most measurements in flight (taken, not yet arrived) at once.
pub const MAX_IN_FLIGHT: usize = 64;

/// Gaussian jitter is clipped at this many standard deviations.
pub const GAUSSIAN_JITTER_CLIP: f64 = 4.0;

/// A burst of dropped samples: every sample taken in `[start, start + duration)` is lost.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Burst {
    /// Start `[s]`.
    pub start: f64,
    /// Duration `[s]`.
    pub duration: f64,
}

/// Distribution of the random part of the delay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum JitterModel {
    /// Delay `= latency + U(0, jitter)`: `latency` is the minimum (a pipeline is never faster).
    #[default]
    Uniform,
    /// Delay `= max(0, latency + jitter·N(0, 1))`, the normal clipped at ±4: `latency` is the
    /// mean, `jitter` the standard deviation.
    Gaussian,
}

/// The `[measurement]` table of a scenario: a camera-like pose sensor.
///
/// Sample `k` is taken at `t_k = start + k/rate` (pose true at `t_k`), delayed by
/// `latency + jitter` (see [`JitterModel`]), and arrives at `t_k + delay`. With `keep_order`
/// (default) the link is FIFO: a sample never arrives before the previous one
/// (`arrival_k = max(t_k + delay_k, arrival_{k−1})`); without it, jitter larger than the
/// sample period reorders arrivals (the estimator then rejects the stale ones).
/// Noise: position `+ noise_pos·N(0, I₃)`, orientation `exp(noise_rot·N(0, I₃))·R_true`
/// (a random rotation vector in base axes). Dropouts: each sample is lost with probability
/// `drop_probability`, and every sample taken inside a burst is lost. Outliers (gross errors: a
/// wrong detection, a reflection): each sample is, with probability `outlier_probability`,
/// moved by `outlier_pos` in a uniformly random direction and turned by `outlier_rot` about a
/// uniformly random axis, on top of its noise (drawn from a random stream of its own, so that
/// outliers do not change the other samples).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasurementParams {
    /// Sample rate `[Hz]` (> 0; default 30).
    #[serde(default = "default_rate")]
    pub rate: f64,
    /// Fixed latency `[s]` (default 0.05).
    #[serde(default = "default_latency")]
    pub latency: f64,
    /// Jitter `[s]` (default 0): the width (uniform) or standard deviation (gaussian).
    #[serde(default)]
    pub jitter: f64,
    /// Jitter distribution (default uniform).
    #[serde(default)]
    pub jitter_model: JitterModel,
    /// FIFO link: arrivals never reordered (default true).
    #[serde(default = "default_true")]
    pub keep_order: bool,
    /// Position noise σ `[m]` per axis (default 0.001).
    #[serde(default = "default_noise_pos")]
    pub noise_pos: f64,
    /// Orientation noise σ `[rad]` per axis of the rotation vector (default 0).
    #[serde(default)]
    pub noise_rot: f64,
    /// Whether the orientation is measured (default true).
    #[serde(default = "default_true")]
    pub orientation: bool,
    /// Seed of the random stream (default 1).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Dropout bursts (default none).
    #[serde(default)]
    pub dropouts: Vec<Burst>,
    /// Probability that a sample is lost, independently of the others (default 0).
    #[serde(default)]
    pub drop_probability: f64,
    /// Time of the first sample `[s]` (default 0).
    #[serde(default)]
    pub start: f64,
    /// Probability that a sample is an outlier, independently of the others (default 0).
    #[serde(default)]
    pub outlier_probability: f64,
    /// An outlier's position error `[m]` (default 0.02: 20σ of the default noise).
    #[serde(default = "default_outlier_pos")]
    pub outlier_pos: f64,
    /// An outlier's orientation error `[rad]` (default 0.1).
    #[serde(default = "default_outlier_rot")]
    pub outlier_rot: f64,
}

fn default_outlier_pos() -> f64 {
    0.02
}
fn default_outlier_rot() -> f64 {
    0.1
}

fn default_rate() -> f64 {
    30.0
}
fn default_latency() -> f64 {
    0.05
}
fn default_noise_pos() -> f64 {
    0.001
}
fn default_seed() -> u64 {
    1
}
fn default_true() -> bool {
    true
}

impl Default for MeasurementParams {
    fn default() -> Self {
        MeasurementParams {
            rate: default_rate(),
            latency: default_latency(),
            jitter: 0.0,
            jitter_model: JitterModel::Uniform,
            keep_order: true,
            noise_pos: default_noise_pos(),
            noise_rot: 0.0,
            orientation: true,
            seed: default_seed(),
            dropouts: Vec::new(),
            drop_probability: 0.0,
            start: 0.0,
            outlier_probability: 0.0,
            outlier_pos: default_outlier_pos(),
            outlier_rot: default_outlier_rot(),
        }
    }
}

/// Errors of measurement parameters.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MeasurementError {
    /// A parameter that must be positive and finite is not.
    #[error("{name} = {value} must be positive and finite")]
    NotPositive {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A parameter that must be non-negative and finite is not.
    #[error("{name} = {value} must be non-negative and finite")]
    Negative {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A probability outside `[0, 1]`.
    #[error("{name} = {value} must be in [0, 1]")]
    Probability {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A time that must be finite is not.
    #[error("{name} = {value} must be finite")]
    NotFinite {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// More than [`MAX_IN_FLIGHT`] samples could be in flight at once.
    #[error("(latency + jitter) x rate = {0:.1} samples in flight: at most {MAX_IN_FLIGHT} - 2")]
    TooManyInFlight(f64),
    /// The belt direction is zero or not finite.
    #[error("belt direction must be a non-zero finite vector")]
    BadDirection,
    /// The part's pose on the belt (the `[target]` law's at the trigger time) is not finite.
    #[error("the part's pose (the [target] law at the trigger time) is not finite")]
    PartPose,
}

impl MeasurementError {
    /// The scenario key the error is about (`dropouts` for `dropouts.start`, `latency` for too
    /// many samples in flight).
    pub fn key(&self) -> &'static str {
        match self {
            MeasurementError::NotPositive { name, .. }
            | MeasurementError::Negative { name, .. }
            | MeasurementError::NotFinite { name, .. }
            | MeasurementError::Probability { name, .. } => name.split('.').next().unwrap_or(name),
            MeasurementError::TooManyInFlight(_) => "latency",
            MeasurementError::BadDirection => "direction",
            MeasurementError::PartPose => "trigger_time",
        }
    }
}

impl RangeError for MeasurementError {
    fn not_positive(name: &'static str, value: f64) -> Self {
        MeasurementError::NotPositive { name, value }
    }
    fn negative(name: &'static str, value: f64) -> Self {
        MeasurementError::Negative { name, value }
    }
}

fn positive(name: &'static str, value: f64) -> Result<(), MeasurementError> {
    check::positive(name, value)
}

fn non_negative(name: &'static str, value: f64) -> Result<(), MeasurementError> {
    check::non_negative(name, value)
}

fn finite(name: &'static str, value: f64) -> Result<(), MeasurementError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(MeasurementError::NotFinite { name, value })
    }
}

impl MeasurementParams {
    /// Check every parameter.
    pub fn validate(&self) -> Result<(), MeasurementError> {
        positive("rate", self.rate)?;
        non_negative("latency", self.latency)?;
        non_negative("jitter", self.jitter)?;
        non_negative("noise_pos", self.noise_pos)?;
        non_negative("noise_rot", self.noise_rot)?;
        finite("start", self.start)?;
        for (name, value) in [
            ("drop_probability", self.drop_probability),
            ("outlier_probability", self.outlier_probability),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return Err(MeasurementError::Probability { name, value });
            }
        }
        non_negative("outlier_pos", self.outlier_pos)?;
        non_negative("outlier_rot", self.outlier_rot)?;
        for b in &self.dropouts {
            finite("dropouts.start", b.start)?;
            non_negative("dropouts.duration", b.duration)?;
        }
        let max_jitter = match self.jitter_model {
            JitterModel::Uniform => self.jitter,
            JitterModel::Gaussian => GAUSSIAN_JITTER_CLIP * self.jitter,
        };
        let in_flight = (self.latency + max_jitter) * self.rate;
        if in_flight + 2.0 > MAX_IN_FLIGHT as f64 {
            return Err(MeasurementError::TooManyInFlight(in_flight));
        }
        Ok(())
    }

    /// The maximum delay `[s]` a sample can have (before FIFO ordering).
    pub fn max_delay(&self) -> f64 {
        match self.jitter_model {
            JitterModel::Uniform => self.latency + self.jitter,
            JitterModel::Gaussian => self.latency + GAUSSIAN_JITTER_CLIP * self.jitter,
        }
    }
}

/// What happened to the samples so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StreamStats {
    /// Samples taken.
    pub taken: u64,
    /// Samples dropped (random or burst).
    pub dropped: u64,
    /// Samples delivered by `poll`.
    pub delivered: u64,
    /// Samples that arrived before an earlier-taken one (only without `keep_order`).
    pub reordered: u64,
    /// Samples made outliers (`outlier_probability`; not counting dropped ones).
    pub outliers: u64,
}

/// Fixed-capacity set of measurements in flight.
#[derive(Debug, Clone)]
struct InFlight {
    items: [Measurement; MAX_IN_FLIGHT],
    len: usize,
}

impl InFlight {
    fn new() -> InFlight {
        InFlight {
            items: [Measurement::position_at(0.0, Vector3::zeros()); MAX_IN_FLIGHT],
            len: 0,
        }
    }

    /// Index of the earliest arrival (ties: earliest taken).
    fn earliest(&self) -> Option<usize> {
        let mut best: Option<usize> = None;
        for (i, m) in self.items[..self.len].iter().enumerate() {
            let better = match best {
                None => true,
                Some(b) => {
                    let o = &self.items[b];
                    m.t_arrival < o.t_arrival
                        || (m.t_arrival == o.t_arrival && m.t_measured < o.t_measured)
                }
            };
            if better {
                best = Some(i);
            }
        }
        best
    }

    fn push(&mut self, m: Measurement) -> bool {
        if self.len < MAX_IN_FLIGHT {
            self.items[self.len] = m;
            self.len += 1;
            true
        } else {
            false
        }
    }

    fn remove(&mut self, i: usize) -> Measurement {
        let m = self.items[i];
        self.items[i] = self.items[self.len - 1];
        self.len -= 1;
        m
    }
}

/// Three standard normal draws, x first.
fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let x = rng.sample(StandardNormal);
    let y = rng.sample(StandardNormal);
    let z = rng.sample(StandardNormal);
    Vector3::new(x, y, z)
}

/// The outliers' random stream: the same seed, ChaCha stream 1 (the noise's is stream 0).
fn outlier_rng(seed: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(1);
    r
}

/// A camera-like measurement stream over a true target motion.
#[derive(Debug, Clone)]
pub struct MeasurementStream {
    params: MeasurementParams,
    rng: ChaCha8Rng,
    /// The outliers' own random stream (so that they do not change the other draws).
    outlier_rng: ChaCha8Rng,
    next_k: u64,
    last_arrival: f64,
    last_delivered_t: f64,
    in_flight: InFlight,
    stats: StreamStats,
}

impl MeasurementStream {
    /// A new stream (validates the parameters; the random stream starts from `seed`).
    pub fn new(params: MeasurementParams) -> Result<MeasurementStream, MeasurementError> {
        params.validate()?;
        let mut s = MeasurementStream {
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            outlier_rng: outlier_rng(params.seed),
            params,
            next_k: 0,
            last_arrival: 0.0,
            last_delivered_t: 0.0,
            in_flight: InFlight::new(),
            stats: StreamStats::default(),
        };
        s.rewind();
        Ok(s)
    }

    /// Back to the start: the same samples, noise and dropouts again from `t = 0`, the
    /// counters zeroed (allocation-free).
    pub fn rewind(&mut self) {
        self.rng = ChaCha8Rng::seed_from_u64(self.params.seed);
        self.outlier_rng = outlier_rng(self.params.seed);
        self.next_k = 0;
        self.last_arrival = f64::NEG_INFINITY;
        self.last_delivered_t = f64::NEG_INFINITY;
        self.in_flight.len = 0;
        self.stats = StreamStats::default();
    }

    /// The parameters.
    pub fn params(&self) -> &MeasurementParams {
        &self.params
    }

    /// Counters of taken, dropped, delivered and reordered samples.
    pub fn stats(&self) -> StreamStats {
        self.stats
    }

    /// Time of sample `k` `[s]`.
    pub fn sample_time(&self, k: u64) -> f64 {
        self.params.start + k as f64 / self.params.rate
    }

    /// True if a sample taken at `t` falls in a dropout burst.
    pub fn in_burst(&self, t: f64) -> bool {
        self.params
            .dropouts
            .iter()
            .any(|b| t >= b.start && t < b.start + b.duration)
    }

    /// Take the next sample of `truth`: random draws always in the same order (drop, delay,
    /// 3 position, 3 orientation normals; on the outliers' stream: outlier, 3 + 3 normals for
    /// the directions), so the noise of a sample does not depend on whether others were
    /// dropped or outliers.
    fn take<F: Fn(f64) -> TargetState + ?Sized>(&mut self, truth: &F) {
        let p = &self.params;
        let t = p.start + self.next_k as f64 / p.rate;
        self.next_k += 1;
        self.stats.taken += 1;
        let u_drop: f64 = self.rng.random();
        let delay = match p.jitter_model {
            JitterModel::Uniform => {
                let u: f64 = self.rng.random();
                p.latency + p.jitter * u
            }
            JitterModel::Gaussian => {
                let n: f64 = self.rng.sample(StandardNormal);
                let n = n.clamp(-GAUSSIAN_JITTER_CLIP, GAUSSIAN_JITTER_CLIP);
                (p.latency + p.jitter * n).max(0.0)
            }
        };
        let np = normal3(&mut self.rng);
        let nr = normal3(&mut self.rng);
        let u_out: f64 = self.outlier_rng.random();
        let dp = normal3(&mut self.outlier_rng);
        let dr = normal3(&mut self.outlier_rng);
        let dropped = u_drop < p.drop_probability || self.in_burst(t);
        if dropped {
            self.stats.dropped += 1;
            return;
        }
        let outlier = u_out < p.outlier_probability;
        let (out_pos, out_rot) = if outlier {
            self.stats.outliers += 1;
            (
                dp.try_normalize(0.0).unwrap_or(Vector3::x()) * p.outlier_pos,
                dr.try_normalize(0.0).unwrap_or(Vector3::x()) * p.outlier_rot,
            )
        } else {
            (Vector3::zeros(), Vector3::zeros())
        };
        let s = truth(t);
        let mut arrival = t + delay;
        if p.keep_order {
            arrival = arrival.max(self.last_arrival);
        }
        self.last_arrival = self.last_arrival.max(arrival);
        let m = Measurement {
            t_measured: t,
            t_arrival: arrival,
            position: s.position + np * p.noise_pos + out_pos,
            orientation: p.orientation.then(|| {
                let r = so3_exp(&(nr * p.noise_rot)) * s.orientation;
                if outlier {
                    so3_exp(&out_rot) * r
                } else {
                    r
                }
            }),
        };
        if !self.in_flight.push(m) {
            // Cannot happen with validated parameters; counted as a drop, never a panic.
            self.stats.dropped += 1;
        }
    }

    /// The next measurement that has arrived by `t_now`, in arrival order, or `None`. Call
    /// repeatedly at each tick until `None`. `truth(t)`: the true target at `t` (called only
    /// for `t ≤ t_now`, once per sample, in increasing `t`).
    pub fn poll<F: Fn(f64) -> TargetState + ?Sized>(
        &mut self,
        t_now: f64,
        truth: &F,
    ) -> Option<Measurement> {
        if !t_now.is_finite() {
            return None;
        }
        loop {
            let t_next = self.sample_time(self.next_k);
            // A sample not yet taken arrives at or after t_next: anything in flight that
            // arrives before it can be delivered first.
            if let Some(i) = self.in_flight.earliest() {
                let a = self.in_flight.items[i].t_arrival;
                if a <= t_now && a <= t_next {
                    let m = self.in_flight.remove(i);
                    if m.t_measured < self.last_delivered_t {
                        self.stats.reordered += 1;
                    }
                    self.last_delivered_t = self.last_delivered_t.max(m.t_measured);
                    self.stats.delivered += 1;
                    return Some(m);
                }
            }
            if t_next <= t_now {
                self.take(truth);
            } else {
                return None;
            }
        }
    }
}

mod conveyor;
#[cfg(test)]
mod tests;

pub use conveyor::*;
