//! The conveyor-belt tracker: the belt encoder and a trigger per part.

#[allow(unused_imports)]
use super::*;

/// Tuning of the conveyor (belt-synchronous) tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeltParams {
    /// Belt travel direction, base frame (normalised on construction; default +x).
    pub direction: Vector3<f64>,
    /// Encoder resolution `[m/count]` (default 1e-5).
    pub resolution: f64,
    /// Spectral density of the belt's jerk `[m²/s⁵]` for the travel filter (default 0.1).
    pub q: f64,
    /// Encoder age `[s]` beyond which the status is `Extrapolating` (default 0.05).
    pub timeout: f64,
    /// Extrapolation time after the timeout before `Lost` `[s]` (default 0.5).
    pub hold: f64,
}

impl Default for BeltParams {
    fn default() -> Self {
        BeltParams {
            direction: Vector3::x(),
            resolution: 1e-5,
            q: 0.1,
            timeout: 0.05,
            hold: 0.5,
        }
    }
}

/// The pose of a part measured once by the camera, latched with the belt travel at that time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Trigger {
    pub(super) position: Vector3<f64>,
    pub(super) orientation: Option<Rotation3<f64>>,
    pub(super) travel: f64,
}

/// Belt-synchronous target: `p(t) = p_trigger + d·(s(t) − s_trigger)`, `ṗ = d·ṡ`, `p̈ = d·s̈`,
/// orientation constant (the measured one), where the belt travel `s` is estimated from the
/// encoder counts by a one-axis constant-acceleration Kalman filter (measurement noise: the
/// quantisation, `σ = resolution/√12`).
#[derive(Debug, Clone, PartialEq)]
pub struct BeltTracker {
    pub(super) params: BeltParams,
    pub(super) dir: Vector3<f64>,
    /// Travel state `[s, ṡ, s̈]` at time `t`.
    pub(super) x: Vector3<f64>,
    pub(super) cov: Matrix3<f64>,
    pub(super) t: f64,
    pub(super) encoder_started: bool,
    pub(super) trigger: Option<Trigger>,
    pub(super) counters: Counters,
}

impl BeltTracker {
    /// A new tracker (validates the parameters).
    pub fn new(params: BeltParams) -> Result<BeltTracker, EstimatorError> {
        let n = params.direction.norm();
        if !(n.is_finite() && n > 1e-12) {
            return Err(EstimatorError::BadDirection);
        }
        positive("resolution", params.resolution)?;
        positive("q", params.q)?;
        non_negative("timeout", params.timeout)?;
        non_negative("hold", params.hold)?;
        Ok(BeltTracker {
            params,
            dir: params.direction / n,
            x: Vector3::zeros(),
            cov: Matrix3::zeros(),
            t: 0.0,
            encoder_started: false,
            trigger: None,
            counters: Counters::default(),
        })
    }

    /// The counters (encoder readings and triggers together).
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Fuse one encoder reading: `count` at time `t_measured`.
    pub fn encoder(&mut self, t_measured: f64, count: i64) -> UpdateOutcome {
        if !t_measured.is_finite() {
            self.counters.invalid += 1;
            return UpdateOutcome::Invalid;
        }
        let z = count as f64 * self.params.resolution;
        let sigma2 = self.params.resolution * self.params.resolution / 12.0;
        if !self.encoder_started {
            self.x = Vector3::new(z, 0.0, 0.0);
            self.cov = Matrix3::from_diagonal(&Vector3::new(sigma2, 1.0, 1.0));
            self.t = t_measured;
            self.encoder_started = true;
            self.counters.accepted += 1;
            return UpdateOutcome::Initialised;
        }
        let dt = t_measured - self.t;
        if dt <= 0.0 {
            self.counters.stale += 1;
            return UpdateOutcome::Stale;
        }
        let f = transition(dt);
        let x_pred = f * self.x;
        let cov_pred = f * self.cov * f.transpose() + process_noise(self.params.q, dt);
        let s = cov_pred[(0, 0)] + sigma2;
        let gain = cov_pred.column(0) / s;
        self.x = x_pred + gain * (z - x_pred[0]);
        self.cov = symmetrise(cov_pred - gain * cov_pred.row(0));
        self.t = t_measured;
        self.counters.accepted += 1;
        UpdateOutcome::Accepted
    }

    /// Estimated belt travel, speed and acceleration at `t` (predicted from the latest
    /// encoder reading), if the encoder has started.
    pub fn travel(&self, t: f64) -> Option<Vector3<f64>> {
        self.encoder_started
            .then(|| transition(t - self.t) * self.x)
    }

    /// A camera measurement of a (new) part at `m.t_measured`. `count_at_trigger`: the encoder
    /// count latched by the trigger, if the hardware gives one; otherwise the travel at
    /// `m.t_measured` is taken from the travel filter. Replaces any previous part.
    /// Returns `Initialised`, or `Invalid` for a non-finite pose or an unknown travel.
    pub fn trigger(&mut self, m: &Measurement, count_at_trigger: Option<i64>) -> UpdateOutcome {
        let travel = match count_at_trigger {
            Some(c) => Some(c as f64 * self.params.resolution),
            None => self.travel(m.t_measured).map(|x| x[0]),
        };
        match travel {
            Some(travel) if m.is_finite() && travel.is_finite() => {
                self.trigger = Some(Trigger {
                    position: m.position,
                    orientation: m.orientation,
                    travel,
                });
                self.counters.accepted += 1;
                UpdateOutcome::Initialised
            }
            _ => {
                self.counters.invalid += 1;
                UpdateOutcome::Invalid
            }
        }
    }

    /// The belt-synchronous target at `t_now`; status from the encoder age (Lost: frozen at
    /// `t_last + timeout + hold` with rates zero). NotInitialised until both a trigger and an
    /// encoder reading have been received.
    pub fn estimate(&self, t_now: f64) -> Estimate {
        let (Some(trig), true) = (self.trigger, self.encoder_started) else {
            return Estimate::not_initialised();
        };
        let (age, status) = age_and_status(t_now, self.t, self.params.timeout, self.params.hold);
        let dt = if status == TrackStatus::Lost {
            self.params.timeout + self.params.hold
        } else {
            age
        };
        let s = transition(dt) * self.x;
        let mut target = TargetState {
            position: trig.position + self.dir * (s[0] - trig.travel),
            velocity: self.dir * s[1],
            acceleration: self.dir * s[2],
            orientation: trig.orientation.unwrap_or_else(Rotation3::identity),
            angular_velocity: Vector3::zeros(),
            angular_acceleration: Vector3::zeros(),
        };
        if status == TrackStatus::Lost {
            target.velocity = Vector3::zeros();
            target.acceleration = Vector3::zeros();
        }
        Estimate {
            target,
            status,
            age,
            has_orientation: trig.orientation.is_some(),
            velocity_var: None,
            acceleration_var: None,
            angular_velocity_var: None,
            angular_acceleration_var: None,
        }
    }
}
