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
/// `drop_probability`, and every sample taken inside a burst is lost.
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
    /// `drop_probability` outside `[0, 1]`.
    #[error("drop_probability = {0} must be in [0, 1]")]
    Probability(f64),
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
}

impl MeasurementError {
    /// The scenario key the error is about (`dropouts` for `dropouts.start`, `latency` for too
    /// many samples in flight).
    pub fn key(&self) -> &'static str {
        match self {
            MeasurementError::NotPositive { name, .. }
            | MeasurementError::Negative { name, .. }
            | MeasurementError::NotFinite { name, .. } => name.split('.').next().unwrap_or(name),
            MeasurementError::Probability(_) => "drop_probability",
            MeasurementError::TooManyInFlight(_) => "latency",
            MeasurementError::BadDirection => "direction",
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
        if !(0.0..=1.0).contains(&self.drop_probability) {
            return Err(MeasurementError::Probability(self.drop_probability));
        }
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

/// A camera-like measurement stream over a true target motion.
#[derive(Debug, Clone)]
pub struct MeasurementStream {
    params: MeasurementParams,
    rng: ChaCha8Rng,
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
    /// 3 position, 3 orientation normals), so the noise of a sample does not depend on
    /// whether others were dropped.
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
        let mut np = Vector3::zeros();
        let mut nr = Vector3::zeros();
        for i in 0..3 {
            np[i] = self.rng.sample(StandardNormal);
        }
        for i in 0..3 {
            nr[i] = self.rng.sample(StandardNormal);
        }
        let dropped = u_drop < p.drop_probability || self.in_burst(t);
        if dropped {
            self.stats.dropped += 1;
            return;
        }
        let s = truth(t);
        let mut arrival = t + delay;
        if p.keep_order {
            arrival = arrival.max(self.last_arrival);
        }
        self.last_arrival = self.last_arrival.max(arrival);
        let m = Measurement {
            t_measured: t,
            t_arrival: arrival,
            position: s.position + np * p.noise_pos,
            orientation: p
                .orientation
                .then(|| so3_exp(&(nr * p.noise_rot)) * s.orientation),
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

/// Speed law of the belt.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum BeltSpeed {
    /// Constant speed `[m/s]`.
    Constant(f64),
    /// `v(t) = mean + amplitude·sin(2π·frequency·t)` `[m/s]`, travel from 0 at `t = 0`.
    Sine {
        /// Mean speed `[m/s]`.
        mean: f64,
        /// Amplitude `[m/s]`.
        amplitude: f64,
        /// Frequency `[Hz]`.
        frequency: f64,
    },
}

impl BeltSpeed {
    /// Travel `s(t)` `[m]`, speed `ṡ` `[m/s]` and acceleration `s̈` `[m/s²]`, `s(0) = 0`.
    pub fn travel(&self, t: f64) -> (f64, f64, f64) {
        match *self {
            BeltSpeed::Constant(v) => (v * t, v, 0.0),
            BeltSpeed::Sine {
                mean,
                amplitude,
                frequency,
            } => {
                let w = 2.0 * std::f64::consts::PI * frequency;
                if w == 0.0 {
                    return (mean * t, mean, 0.0);
                }
                (
                    mean * t + amplitude / w * (1.0 - (w * t).cos()),
                    mean + amplitude * (w * t).sin(),
                    amplitude * w * (w * t).cos(),
                )
            }
        }
    }
}

/// The `[conveyor]` table of a scenario: a part carried by a belt, seen once by the camera at a
/// trigger, and a belt encoder.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConveyorParams {
    /// Belt direction, base frame (normalised; default +x).
    #[serde(default = "default_direction")]
    pub direction: [f64; 3],
    /// Belt speed law: a number (constant `[m/s]`) or `{ mean, amplitude, frequency }`.
    pub speed: BeltSpeed,
    /// Encoder resolution `[m/count]` (default 1e-5).
    #[serde(default = "default_resolution")]
    pub encoder_resolution: f64,
    /// Encoder reading rate `[Hz]` (default 1000).
    #[serde(default = "default_encoder_rate")]
    pub encoder_rate: f64,
    /// Encoder transport latency `[s]` (default 0).
    #[serde(default)]
    pub encoder_latency: f64,
    /// Time at which the camera is triggered `[s]` (default 0).
    #[serde(default)]
    pub trigger_time: f64,
    /// Camera latency: the trigger pose arrives at `trigger_time + camera_latency` (default 0.05).
    #[serde(default = "default_latency")]
    pub camera_latency: f64,
    /// Camera position noise σ `[m]` (default 0.001).
    #[serde(default = "default_noise_pos")]
    pub noise_pos: f64,
    /// Camera orientation noise σ `[rad]` (default 0).
    #[serde(default)]
    pub noise_rot: f64,
    /// Seed (default 1).
    #[serde(default = "default_seed")]
    pub seed: u64,
}

fn default_direction() -> [f64; 3] {
    [1.0, 0.0, 0.0]
}
fn default_resolution() -> f64 {
    1e-5
}
fn default_encoder_rate() -> f64 {
    1000.0
}

/// An event of the conveyor source.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConveyorEvent {
    /// The camera's (noisy) pose of the part at the trigger, with the encoder count latched
    /// by the trigger (for [`pursuit_core::estimator::BeltTracker::trigger`]).
    Trigger {
        /// The pose measurement (`t_measured` = trigger time).
        measurement: Measurement,
        /// Encoder count at the trigger time.
        count: i64,
    },
    /// An encoder reading.
    Encoder {
        /// Time of the reading `[s]`.
        t_measured: f64,
        /// Arrival time `[s]`.
        t_arrival: f64,
        /// Count `floor(s(t)/resolution)`.
        count: i64,
    },
}

/// A conveyor: the part's true motion (`pose at t = 0` carried by the belt), its encoder
/// stream and the single camera measurement at the trigger.
#[derive(Debug, Clone)]
pub struct ConveyorSource {
    params: ConveyorParams,
    dir: Vector3<f64>,
    position0: Vector3<f64>,
    orientation: Rotation3<f64>,
    trigger: Option<ConveyorEvent>,
    /// The trigger event as drawn at construction (for [`ConveyorSource::rewind`]).
    trigger_drawn: Option<ConveyorEvent>,
    next_k: u64,
}

impl ConveyorSource {
    /// A conveyor carrying a part that is at `position0` with `orientation` at `t = 0`.
    pub fn new(
        params: ConveyorParams,
        position0: Vector3<f64>,
        orientation: Rotation3<f64>,
    ) -> Result<ConveyorSource, MeasurementError> {
        let d = Vector3::from(params.direction);
        let n = d.norm();
        if !(n.is_finite() && n > 1e-12) {
            return Err(MeasurementError::BadDirection);
        }
        match params.speed {
            BeltSpeed::Constant(v) => finite("speed", v)?,
            BeltSpeed::Sine {
                mean,
                amplitude,
                frequency,
            } => {
                finite("speed.mean", mean)?;
                finite("speed.amplitude", amplitude)?;
                non_negative("speed.frequency", frequency)?;
            }
        }
        positive("encoder_resolution", params.encoder_resolution)?;
        positive("encoder_rate", params.encoder_rate)?;
        non_negative("encoder_latency", params.encoder_latency)?;
        finite("trigger_time", params.trigger_time)?;
        non_negative("camera_latency", params.camera_latency)?;
        non_negative("noise_pos", params.noise_pos)?;
        non_negative("noise_rot", params.noise_rot)?;
        let mut src = ConveyorSource {
            params,
            dir: d / n,
            position0,
            orientation,
            trigger: None,
            trigger_drawn: None,
            next_k: 0,
        };
        // The one camera measurement, drawn now (seeded) so that the stream is reproducible.
        let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
        let mut np = Vector3::zeros();
        let mut nr = Vector3::zeros();
        for i in 0..3 {
            np[i] = rng.sample(StandardNormal);
        }
        for i in 0..3 {
            nr[i] = rng.sample(StandardNormal);
        }
        let tt = params.trigger_time;
        let truth = src.truth(tt);
        src.trigger = Some(ConveyorEvent::Trigger {
            measurement: Measurement {
                t_measured: tt,
                t_arrival: tt + params.camera_latency,
                position: truth.position + np * params.noise_pos,
                orientation: Some(so3_exp(&(nr * params.noise_rot)) * truth.orientation),
            },
            count: src.count(tt),
        });
        src.trigger_drawn = src.trigger;
        Ok(src)
    }

    /// Back to the start: the same encoder readings and trigger again from `t = 0`.
    pub fn rewind(&mut self) {
        self.trigger = self.trigger_drawn;
        self.next_k = 0;
    }

    /// The parameters.
    pub fn params(&self) -> &ConveyorParams {
        &self.params
    }

    /// Unit belt direction.
    pub fn direction(&self) -> Vector3<f64> {
        self.dir
    }

    /// True belt travel, speed and acceleration at `t`.
    pub fn travel(&self, t: f64) -> (f64, f64, f64) {
        self.params.speed.travel(t)
    }

    /// Encoder count at `t`: `floor(s(t)/resolution)` (saturating).
    pub fn count(&self, t: f64) -> i64 {
        (self.travel(t).0 / self.params.encoder_resolution).floor() as i64
    }

    /// The true part motion: `p(t) = p₀ + d·s(t)`, `ṗ = d·ṡ`, `p̈ = d·s̈`, orientation constant.
    pub fn truth(&self, t: f64) -> TargetState {
        let (s, v, a) = self.travel(t);
        TargetState {
            position: self.position0 + self.dir * s,
            velocity: self.dir * v,
            acceleration: self.dir * a,
            orientation: self.orientation,
            angular_velocity: Vector3::zeros(),
            angular_acceleration: Vector3::zeros(),
        }
    }

    /// The next event that has arrived by `t_now` (in arrival order), or `None`; call
    /// repeatedly at each tick. Encoder readings at `k/encoder_rate`, delivered after
    /// `encoder_latency`; the trigger pose after `camera_latency`.
    pub fn poll(&mut self, t_now: f64) -> Option<ConveyorEvent> {
        if !t_now.is_finite() {
            return None;
        }
        let p = self.params;
        let t_enc = self.next_k as f64 / p.encoder_rate;
        let enc_arrival = t_enc + p.encoder_latency;
        if let Some(ConveyorEvent::Trigger { measurement, .. }) = self.trigger {
            if measurement.t_arrival <= t_now && measurement.t_arrival <= enc_arrival {
                return self.trigger.take();
            }
        }
        if enc_arrival <= t_now {
            self.next_k += 1;
            return Some(ConveyorEvent::Encoder {
                t_measured: t_enc,
                t_arrival: enc_arrival,
                count: self.count(t_enc),
            });
        }
        None
    }
}

/// Belt-synchronous target from a trigger pose and the belt travel: `p = p_trigger +
/// d·(s_now − s_trigger)`, velocity `d·ṡ`, acceleration `d·s̈`, orientation the measured one.
/// The filtered, real-time version is [`pursuit_core::estimator::BeltTracker`].
pub fn belt_target(
    trigger: &Measurement,
    travel_at_trigger: f64,
    direction: &Vector3<f64>,
    travel_now: (f64, f64, f64),
) -> TargetState {
    let (s, v, a) = travel_now;
    TargetState {
        position: trigger.position + direction * (s - travel_at_trigger),
        velocity: direction * v,
        acceleration: direction * a,
        orientation: trigger.orientation.unwrap_or_else(Rotation3::identity),
        angular_velocity: Vector3::zeros(),
        angular_acceleration: Vector3::zeros(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pursuit_core::estimator::{
        BeltParams, BeltTracker, Estimator, EstimatorParams, FilterParams, KalmanParams,
        TrackStatus, UpdateOutcome,
    };

    fn paper_truth(t: f64) -> TargetState {
        TargetState {
            position: Vector3::new(0.25 * (0.5 * t).sin() + 1.25, -0.3 * t + 1.5, 0.3),
            velocity: Vector3::new(0.125 * (0.5 * t).cos(), -0.3, 0.0),
            acceleration: Vector3::new(-0.0625 * (0.5 * t).sin(), 0.0, 0.0),
            orientation: so3_exp(&Vector3::new(0.0, 0.0, 0.2 * t)),
            angular_velocity: Vector3::new(0.0, 0.0, 0.2),
            angular_acceleration: Vector3::zeros(),
        }
    }

    /// Run the stream at the controller period `h` until `t_end`, collecting everything.
    fn collect(params: MeasurementParams, h: f64, t_end: f64) -> Vec<(f64, Measurement)> {
        let mut s = MeasurementStream::new(params).unwrap();
        let mut out = Vec::new();
        let n = (t_end / h).round() as usize;
        for i in 0..=n {
            let t = i as f64 * h;
            while let Some(m) = s.poll(t, &paper_truth) {
                out.push((t, m));
            }
        }
        out
    }

    #[test]
    fn same_seed_same_stream_other_seed_differs() {
        let p = MeasurementParams {
            jitter: 0.01,
            drop_probability: 0.1,
            noise_rot: 0.01,
            ..MeasurementParams::default()
        };
        let a = collect(p.clone(), 0.004, 5.0);
        let b = collect(p.clone(), 0.004, 5.0);
        assert_eq!(a, b);
        let c = collect(MeasurementParams { seed: 2, ..p }, 0.004, 5.0);
        assert_ne!(a, c);
    }

    #[test]
    fn rate_latency_and_bursts_are_respected() {
        let p = MeasurementParams {
            noise_pos: 0.0,
            dropouts: vec![Burst {
                start: 2.0,
                duration: 0.5,
            }],
            ..MeasurementParams::default()
        };
        let h = 0.001;
        let got = collect(p, h, 4.0);
        // 121 samples in [0, 4], 15 of them in [2, 2.5), the last 2 still in flight.
        assert_eq!(got.len(), 121 - 15 - 2);
        for (k, (tick, m)) in got.iter().enumerate() {
            assert!(!(m.t_measured >= 2.0 && m.t_measured < 2.5));
            assert!((m.latency() - 0.05).abs() < 1e-12);
            assert!(*tick >= m.t_arrival && *tick < m.t_arrival + h + 1e-12);
            assert_eq!(m.position, paper_truth(m.t_measured).position);
            if k > 0 {
                let dt = m.t_measured - got[k - 1].1.t_measured;
                assert!((dt - 1.0 / 30.0).abs() < 1e-9 || (dt - 16.0 / 30.0).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn jitter_keep_order_and_reordering() {
        let p = MeasurementParams {
            jitter: 0.1,
            ..MeasurementParams::default()
        };
        let fifo = collect(p.clone(), 0.002, 10.0);
        for w in fifo.windows(2) {
            assert!(w[1].1.t_arrival >= w[0].1.t_arrival);
            assert!(w[1].1.t_measured > w[0].1.t_measured);
        }
        for (_, m) in &fifo {
            assert!(m.latency() >= 0.05 - 1e-12);
        }
        let mut s = MeasurementStream::new(MeasurementParams {
            keep_order: false,
            ..p
        })
        .unwrap();
        let mut last_arrival = f64::NEG_INFINITY;
        for i in 0..=5000 {
            while let Some(m) = s.poll(i as f64 * 0.002, &paper_truth) {
                assert!(m.t_arrival >= last_arrival);
                assert!((0.05 - 1e-12..=0.15 + 1e-12).contains(&m.latency()));
                last_arrival = m.t_arrival;
            }
        }
        assert!(s.stats().reordered > 10, "{:?}", s.stats());
    }

    #[test]
    fn noise_statistics_match_sigma() {
        let (sp, sr) = (0.002, 0.01);
        let p = MeasurementParams {
            rate: 1000.0,
            latency: 0.0,
            noise_pos: sp,
            noise_rot: sr,
            drop_probability: 0.25,
            ..MeasurementParams::default()
        };
        let mut s = MeasurementStream::new(p).unwrap();
        let (mut n, mut sum, mut sum2, mut rsum2) = (0.0, 0.0, 0.0, 0.0);
        while let Some(m) = s.poll(40.0, &paper_truth) {
            let truth = paper_truth(m.t_measured);
            let e = m.position - truth.position;
            let r = pursuit_core::math::so3_log(
                &(m.orientation.unwrap() * truth.orientation.inverse()),
            );
            for i in 0..3 {
                n += 1.0;
                sum += e[i];
                sum2 += e[i] * e[i];
                rsum2 += r[i] * r[i];
            }
        }
        let mean = sum / n;
        let std = (sum2 / n - mean * mean).sqrt();
        let rstd = (rsum2 / n).sqrt();
        assert!((std / sp - 1.0).abs() < 0.02, "{std}");
        assert!((rstd / sr - 1.0).abs() < 0.02, "{rstd}");
        assert!(mean.abs() < 3.0 * sp / n.sqrt());
        let st = s.stats();
        let drop_rate = st.dropped as f64 / st.taken as f64;
        assert!((drop_rate - 0.25).abs() < 0.01, "{drop_rate}");
        assert_eq!(st.taken, 40_001);
    }

    #[test]
    fn bad_params_are_errors() {
        let bad = [
            MeasurementParams {
                rate: 0.0,
                ..MeasurementParams::default()
            },
            MeasurementParams {
                latency: -0.1,
                ..MeasurementParams::default()
            },
            MeasurementParams {
                drop_probability: 1.5,
                ..MeasurementParams::default()
            },
            MeasurementParams {
                latency: 3.0,
                ..MeasurementParams::default()
            },
        ];
        for p in bad {
            assert!(MeasurementStream::new(p).is_err());
        }
    }

    #[test]
    fn params_deserialize_with_issue_keys() {
        let p: MeasurementParams = toml::from_str(
            "rate = 30.0\nlatency = 0.05\njitter = 0.0\nnoise_pos = 0.001\nnoise_rot = 0.0\n\
             seed = 1\ndropouts = [{ start = 2.0, duration = 0.5 }]",
        )
        .unwrap();
        assert_eq!(
            p,
            MeasurementParams {
                dropouts: vec![Burst {
                    start: 2.0,
                    duration: 0.5
                }],
                ..MeasurementParams::default()
            }
        );
        assert!(toml::from_str::<MeasurementParams>("rte = 30.0").is_err());
        let c: ConveyorParams =
            toml::from_str("speed = { mean = 0.2, amplitude = 0.05, frequency = 0.5 }").unwrap();
        assert!(matches!(c.speed, BeltSpeed::Sine { .. }));
        let c: ConveyorParams = toml::from_str("speed = 0.2\ndirection = [0.0, 1.0, 0.0]").unwrap();
        assert_eq!(c.speed, BeltSpeed::Constant(0.2));
    }

    /// RMS errors at the controller ticks after `settle` seconds, paper law: position of the
    /// latency-compensated estimate, position of the raw latest measurement, orientation of
    /// the estimate `[rad]`, orientation of the raw latest measurement.
    fn rms_errors(mp: MeasurementParams, ep: EstimatorParams, settle: f64) -> [f64; 4] {
        let mut s = MeasurementStream::new(mp).unwrap();
        let mut est = Estimator::new(ep).unwrap();
        let h = 0.004;
        let mut sums = [0.0; 4];
        let mut n = 0.0;
        let mut last: Option<Measurement> = None;
        for i in 0..=5000 {
            let t = i as f64 * h;
            while let Some(m) = s.poll(t, &paper_truth) {
                est.update(&m);
                last = Some(m);
            }
            if t < settle {
                continue;
            }
            let truth = paper_truth(t);
            let e = est.estimate(t);
            let raw = last.unwrap();
            assert_eq!(e.status, TrackStatus::Tracking);
            let rot_err = |r: &Rotation3<f64>| {
                pursuit_core::math::so3_log(&(r * truth.orientation.inverse())).norm_squared()
            };
            sums[0] += (e.target.position - truth.position).norm_squared();
            sums[1] += (raw.position - truth.position).norm_squared();
            sums[2] += rot_err(&e.target.orientation);
            sums[3] += rot_err(&raw.orientation.unwrap());
            n += 1.0;
        }
        sums.map(|x| (x / n).sqrt())
    }

    #[test]
    fn latency_compensated_estimate_beats_raw_measurement() {
        // 30 Hz, 50 ms, 1 mm, 5 mrad.
        let mp = MeasurementParams {
            noise_rot: 0.005,
            ..MeasurementParams::default()
        };
        let [kal, raw, kal_rot, raw_rot] = rms_errors(mp.clone(), EstimatorParams::default(), 2.0);
        let [abg, _, abg_rot, _] = rms_errors(mp, EstimatorParams::abg_default(), 2.0);
        println!("RMS position error: kalman {kal:.6} m, abg {abg:.6} m, raw last {raw:.6} m");
        println!(
            "RMS orientation error: kalman {kal_rot:.6} rad, abg {abg_rot:.6} rad, raw last {raw_rot:.6} rad"
        );
        assert!(kal < 1.5e-3, "{kal}");
        assert!(abg < 1.5e-3, "{abg}");
        assert!(raw > 10.0 * kal, "{raw} vs {kal}");
        assert!(kal_rot < 0.5 * raw_rot && abg_rot < 0.5 * raw_rot);
    }

    #[test]
    fn zero_noise_zero_latency_stream_converges() {
        let mp = MeasurementParams {
            latency: 0.0,
            noise_pos: 0.0,
            ..MeasurementParams::default()
        };
        let mut s = MeasurementStream::new(mp).unwrap();
        // Noise-free data: tell the filter (σ = 1 µm) so that it is fast.
        let ep = EstimatorParams {
            filter: FilterParams::Kalman(KalmanParams {
                noise_pos: 1e-6,
                ..KalmanParams::default()
            }),
            ..EstimatorParams::default()
        };
        let mut est = Estimator::new(ep).unwrap();
        for i in 0..=2500 {
            let t = i as f64 * 0.004;
            while let Some(m) = s.poll(t, &paper_truth) {
                assert!(est.update(&m).is_used());
            }
        }
        let e = est.estimate(10.0);
        let truth = paper_truth(10.0);
        assert!((e.target.position - truth.position).norm() < 1e-6);
        assert!((e.target.velocity - truth.velocity).norm() < 1e-4);
        let r = pursuit_core::math::so3_log(&(e.target.orientation * truth.orientation.inverse()));
        assert!(r.norm() < 1e-6);
    }

    #[test]
    fn dropout_burst_extrapolates_and_reacquires() {
        let mp = MeasurementParams {
            dropouts: vec![Burst {
                start: 2.0,
                duration: 0.5,
            }],
            ..MeasurementParams::default()
        };
        let mut s = MeasurementStream::new(mp).unwrap();
        let mut est = Estimator::new(EstimatorParams::default()).unwrap();
        let mut saw_extrapolating = false;
        let mut worst: f64 = 0.0;
        for i in 0..=1000 {
            let t = i as f64 * 0.004;
            while let Some(m) = s.poll(t, &paper_truth) {
                let o = est.update(&m);
                assert!(matches!(
                    o,
                    UpdateOutcome::Accepted | UpdateOutcome::Initialised
                ));
            }
            let e = est.estimate(t);
            saw_extrapolating |= e.status == TrackStatus::Extrapolating;
            assert_ne!(e.status, TrackStatus::Lost);
            if t > 1.5 {
                worst = worst.max((e.target.position - paper_truth(t).position).norm());
            }
        }
        println!("worst position error around a 0.5 s dropout: {worst:.6} m");
        assert!(saw_extrapolating);
        assert!(worst < 1e-2, "{worst}");
        assert_eq!(est.counters().rejected, 0);
    }

    #[test]
    fn conveyor_source_and_belt_tracker() {
        let cp: ConveyorParams = toml::from_str(
            "direction = [0.0, -1.0, 0.0]\nspeed = { mean = 0.2, amplitude = 0.05, frequency = 0.5 }\n\
             trigger_time = 0.5\nnoise_pos = 0.0005",
        )
        .unwrap();
        let r0 = so3_exp(&Vector3::new(0.0, 0.0, 0.7));
        let mut src = ConveyorSource::new(cp, Vector3::new(0.9, 0.6, 0.05), r0).unwrap();
        let mut bt = BeltTracker::new(BeltParams {
            direction: src.direction(),
            resolution: cp.encoder_resolution,
            ..BeltParams::default()
        })
        .unwrap();
        let mut trig = None;
        let mut worst: f64 = 0.0;
        for i in 0..=1000 {
            let t = i as f64 * 0.004;
            while let Some(ev) = src.poll(t) {
                match ev {
                    ConveyorEvent::Trigger { measurement, count } => {
                        assert!((measurement.t_arrival - 0.55).abs() < 1e-12);
                        assert_eq!(
                            bt.trigger(&measurement, Some(count)),
                            UpdateOutcome::Initialised
                        );
                        trig = Some((measurement, count));
                    }
                    ConveyorEvent::Encoder {
                        t_measured, count, ..
                    } => {
                        bt.encoder(t_measured, count);
                    }
                }
            }
            let e = bt.estimate(t);
            if t < 0.55 {
                assert_eq!(e.status, TrackStatus::NotInitialised);
            } else {
                assert_eq!(e.status, TrackStatus::Tracking);
                let truth = src.truth(t);
                if t > 1.0 {
                    worst = worst.max((e.target.position - truth.position).norm());
                    assert!((e.target.velocity - truth.velocity).norm() < 2e-3);
                }
                // The ideal "pose at trigger + belt travel" with the true travel.
                let (m, c) = trig.unwrap();
                let ideal = belt_target(
                    &m,
                    c as f64 * cp.encoder_resolution,
                    &src.direction(),
                    src.travel(t),
                );
                assert!((ideal.position - truth.position).norm() < 0.0005 * 6.0 + 2e-5);
            }
        }
        // Camera noise (0.5 mm σ) dominates.
        assert!(worst < 3e-3, "{worst}");
    }
}
