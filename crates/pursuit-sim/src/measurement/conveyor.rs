//! The conveyor source: a belt (constant or sinusoidal speed) carrying the part, its encoder
//! and the camera at the trigger.

#[allow(unused_imports)]
use super::*;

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

pub(super) fn default_direction() -> [f64; 3] {
    [1.0, 0.0, 0.0]
}
pub(super) fn default_resolution() -> f64 {
    1e-5
}
pub(super) fn default_encoder_rate() -> f64 {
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
    pub(super) params: ConveyorParams,
    pub(super) dir: Vector3<f64>,
    pub(super) position0: Vector3<f64>,
    pub(super) orientation: Rotation3<f64>,
    pub(super) trigger: Option<ConveyorEvent>,
    /// The trigger event as drawn at construction (for [`ConveyorSource::rewind`]).
    pub(super) trigger_drawn: Option<ConveyorEvent>,
    pub(super) next_k: u64,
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
        // The part's pose: the [target] law's at the trigger time.
        if !position0
            .iter()
            .chain(orientation.matrix().iter())
            .all(|v| v.is_finite())
        {
            return Err(MeasurementError::PartPose);
        }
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
