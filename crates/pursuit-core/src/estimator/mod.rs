//! Target estimation: from late, noisy, sometimes missing pose measurements to the
//! `r_d, ṙ_d, r̈_d` (and `R_d, ω_d, ω̇_d`) that the pursuit law needs at every controller tick.
//!
//! Real-time grade: fixed-size nalgebra types, no heap allocation in any call after
//! construction, no panics; every update returns an [`UpdateOutcome`] and every estimate a
//! [`TrackStatus`]. Design, equations and defaults: `docs/estimation.md`.
//!
//! # Model
//! - **Position**: constant-acceleration (white-jerk) model per axis, state `[p, v, a]`,
//!   `F(dt) = [[1, dt, dt²/2], [0, 1, dt], [0, 0, 1]]`, process noise
//!   `Q(dt) = q·[[dt⁵/20, dt⁴/8, dt³/6], [dt⁴/8, dt³/3, dt²/2], [dt³/6, dt²/2, dt]]`
//!   (`q` = jerk spectral density `[m²/s⁵]`), measurement `z = p + n`, `n ~ N(0, σ²)`. The three
//!   axes have the same `F`, `Q`, `H`, `R`, so they share one 3×3 covariance (exact, not an
//!   approximation) and the state is a 3×3 matrix (rows p, v, a; columns x, y, z).
//! - **Orientation**: error-state filter on SO(3). Nominal state `R` (`world_from_target`),
//!   `ω`, `ω̇` (base axes); error `δθ` with `R_true = exp(δθ)·R` (left, base-frame error).
//!   Prediction `R ← exp(ω dt + ½ ω̇ dt²)·R`, `ω ← ω + ω̇ dt`; the error `[δθ, δω, δω̇]` follows
//!   the same constant-acceleration model as a position axis (the coupling term `ω × δθ` of
//!   the exact error dynamics is neglected: valid for `|ω|·dt ≪ 1` between updates). Update
//!   with the innovation `r = log(R_meas·R_predᵀ)`, then the error is folded into the nominal
//!   state: `R ← exp(K_θ r)·R_pred`, `ω ← ω + K_ω r`, `ω̇ ← ω̇ + K_ω̇ r`.
//! - **α-β-γ** option: the same prediction with fixed gains `r = z − p̂`, `p ← p̂ + α r`,
//!   `v ← v̂ + (β/T) r`, `a ← â + (2γ/T²) r` (T = nominal sample period), started with the
//!   expanding-memory (least-squares) gains until they fall below the fixed ones.
//!
//! # Latency compensation
//! Each [`Measurement`] carries the time `t_measured` at which the pose was true (sender
//! clock, assumed synchronised with the controller clock). The filter state is kept at the time
//! of the latest accepted measurement; [`Estimator::estimate`] predicts it to the controller
//! tick `t_now`, so a measurement 50 ms late still gives the pose *now*.
//! A measurement not newer than the filter time (out of order, duplicate) is rejected and
//! counted as [`UpdateOutcome::Stale`]; replaying it would need a measurement history.

use crate::check::{self, RangeError};
use crate::math::{so3_exp, so3_log, so3_renormalize};
use crate::target::TargetState;
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::Deserialize;

/// One pose measurement of the target, as a camera (or any tracker) delivers it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Time at which the pose was true `[s]` (sender clock, synchronised with the controller).
    pub t_measured: f64,
    /// Time at which the measurement reached the controller `[s]` (`≥ t_measured`).
    pub t_arrival: f64,
    /// Measured position, base frame `[m]`.
    pub position: Vector3<f64>,
    /// Measured orientation `world_from_target`, if the sensor gives one.
    pub orientation: Option<Rotation3<f64>>,
}

impl Measurement {
    /// A position-only measurement that arrived when it was taken.
    pub fn position_at(t: f64, position: Vector3<f64>) -> Measurement {
        Measurement {
            t_measured: t,
            t_arrival: t,
            position,
            orientation: None,
        }
    }

    /// Transport latency `t_arrival − t_measured` `[s]`.
    pub fn latency(&self) -> f64 {
        self.t_arrival - self.t_measured
    }

    /// True if the time, the position and the orientation (if any) are finite.
    pub fn is_finite(&self) -> bool {
        self.t_measured.is_finite()
            && self.position.iter().all(|v| v.is_finite())
            && self
                .orientation
                .is_none_or(|r| r.matrix().iter().all(|v| v.is_finite()))
    }
}

/// Tracking state reported with every estimate.
///
/// With `age = t_now − t_last` (time since the pose of the latest accepted measurement):
/// `age ≤ timeout` → `Tracking`; `timeout < age ≤ timeout + hold` → `Extrapolating` (the model
/// is still predicted forward); `age > timeout + hold` → `Lost` (pose frozen, rates zero: the
/// caller brings the robot to rest). The next valid measurement after a loss re-initialises
/// the filter ([`UpdateOutcome::Reacquired`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackStatus {
    /// No measurement accepted yet: the estimate is meaningless.
    NotInitialised,
    /// Measurements are arriving; the estimate is predicted to `t_now`.
    Tracking,
    /// No accepted measurement for longer than `timeout`: still extrapolating the model.
    Extrapolating,
    /// No accepted measurement for longer than `timeout + hold`: pose frozen, rates zero.
    Lost,
}

/// What [`Estimator::update`] did with one measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpdateOutcome {
    /// First measurement: the filter was initialised from it.
    Initialised,
    /// Passed the gate and was fused.
    Accepted,
    /// Failed the outlier gate; discarded and counted.
    Rejected,
    /// Kalman: failed the outlier gate and held; the next measurement decides whether it was
    /// a manoeuvre (then it is fused just before that one, and counted as accepted) or an
    /// outlier (then counted as rejected).
    Held,
    /// The `reinit_after`-th consecutive gate failure: the target is taken to have really
    /// jumped and the filter was re-initialised from this measurement.
    Reinitialised,
    /// First measurement after the target was lost: the filter was re-initialised from it.
    Reacquired,
    /// Not newer than the filter time (out of order or duplicate); discarded and counted.
    Stale,
    /// Non-finite time or pose (or, for [`BeltTracker::trigger`], no travel known at the
    /// trigger); discarded and counted.
    Invalid,
}

impl UpdateOutcome {
    /// True if the measurement was used (fused or used to (re-)initialise).
    pub fn is_used(self) -> bool {
        matches!(
            self,
            UpdateOutcome::Initialised
                | UpdateOutcome::Accepted
                | UpdateOutcome::Reinitialised
                | UpdateOutcome::Reacquired
        )
    }
}

/// Counters of what happened to the measurements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counters {
    /// Measurements used (fused or used to initialise, re-initialise or re-acquire).
    pub accepted: u64,
    /// Outliers rejected by the gate (not counting the one that triggered a re-initialisation).
    pub rejected: u64,
    /// Re-initialisations after `reinit_after` consecutive gate failures.
    pub reinitialised: u64,
    /// Re-initialisations after a loss.
    pub reacquired: u64,
    /// Measurements not newer than the filter time.
    pub stale: u64,
    /// Measurements with non-finite values.
    pub invalid: u64,
}

/// An estimate of the target at a controller tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Position, velocity, acceleration, orientation and angular rates at `t_now` (see
    /// [`TrackStatus`] for what they mean when not tracking).
    pub target: TargetState,
    /// Tracking status at `t_now`.
    pub status: TrackStatus,
    /// `t_now − t_last` `[s]`: age of the latest accepted measurement (0 if none).
    pub age: f64,
    /// True if an orientation has been measured (otherwise the orientation is the identity
    /// and the angular rates are zero).
    pub has_orientation: bool,
    /// Variance of each axis's estimated velocity at `t_now` `[m²/s²]` (the Kalman covariance
    /// predicted to `t_now`; with interacting models, the mixture's, spread included); `None`
    /// where the estimator keeps no covariance (α-β-γ, belt) or when lost.
    pub velocity_var: Option<f64>,
    /// Variance of each axis's estimated acceleration at `t_now` `[m²/s⁴]`, as `velocity_var`.
    pub acceleration_var: Option<f64>,
    /// Variance of each axis's estimated angular velocity at `t_now` `[rad²/s²]`, as
    /// `velocity_var`.
    pub angular_velocity_var: Option<f64>,
    /// Variance of each axis's estimated angular acceleration at `t_now` `[rad²/s⁴]`, as
    /// `velocity_var`.
    pub angular_acceleration_var: Option<f64>,
}

impl Estimate {
    /// Nothing received yet: at rest at the origin.
    fn not_initialised() -> Estimate {
        Estimate {
            target: TargetState::at_rest(Vector3::zeros()),
            status: TrackStatus::NotInitialised,
            age: 0.0,
            has_orientation: false,
            velocity_var: None,
            acceleration_var: None,
            angular_velocity_var: None,
            angular_acceleration_var: None,
        }
    }
}

/// Errors of estimator parameters.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EstimatorError {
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
    /// α-β-γ gains for which the error dynamics are not stable.
    #[error("alpha-beta-gamma gains ({alpha}, {beta}, {gamma}) are not stable")]
    UnstableGains {
        /// α.
        alpha: f64,
        /// β.
        beta: f64,
        /// γ.
        gamma: f64,
    },
    /// `reinit_after` must be at least 1.
    #[error("reinit_after must be at least 1")]
    ReinitAfterZero,
    /// A configuration key that belongs to the other estimator kind.
    #[error("key {key} does not apply to estimator kind {kind}")]
    KeyForOtherKind {
        /// The key.
        key: &'static str,
        /// The configured kind.
        kind: &'static str,
    },
    /// Only some of `alpha`, `beta`, `gamma` given, or given together with `bandwidth`.
    #[error("give either bandwidth or all of alpha, beta, gamma")]
    AmbiguousGains,
    /// The belt direction is zero or not finite.
    #[error("belt direction must be a non-zero finite vector")]
    BadDirection,
}

impl RangeError for EstimatorError {
    fn not_positive(name: &'static str, value: f64) -> Self {
        EstimatorError::NotPositive { name, value }
    }
    fn negative(name: &'static str, value: f64) -> Self {
        EstimatorError::Negative { name, value }
    }
}

fn positive(name: &'static str, value: f64) -> Result<(), EstimatorError> {
    check::positive(name, value)
}

fn non_negative(name: &'static str, value: f64) -> Result<(), EstimatorError> {
    check::non_negative(name, value)
}

/// Tuning of the constant-acceleration Kalman filter. Defaults: a 30 Hz camera with 1 mm
/// position noise and 5 mrad orientation noise (see `docs/estimation.md`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KalmanParams {
    /// Jerk spectral density `q` `[m²/s⁵]` (default 1e-3: bandwidth ≈ (q/σ²)^(1/6) ≈ 3 rad/s
    /// at σ = 1 mm; larger follows faster-changing accelerations, smaller smooths more; see
    /// the sweep in `docs/estimation.md`).
    pub q: f64,
    /// Position measurement noise σ `[m]` (default 0.001).
    pub noise_pos: f64,
    /// Angular-jerk spectral density `[rad²/s⁵]` (default 0.025: the same ≈ 3 rad/s bandwidth
    /// for `noise_rot` = 5 mrad).
    pub q_rot: f64,
    /// Orientation measurement noise σ `[rad]` per axis of the rotation vector (default 0.005).
    pub noise_rot: f64,
    /// Initial velocity standard deviation `[m/s]` (default 1.0).
    pub init_vel_std: f64,
    /// Initial acceleration standard deviation `[m/s²]` (default 3.0).
    pub init_acc_std: f64,
    /// Initial angular-velocity standard deviation `[rad/s]` (default 2.0).
    pub init_ang_vel_std: f64,
    /// Initial angular-acceleration standard deviation `[rad/s²]` (default 5.0).
    pub init_ang_acc_std: f64,
    /// Gate: a measurement is rejected if the squared Mahalanobis distance of its 3-D
    /// innovation (position, or orientation) exceeds this (default 16.27 = χ²₃ at 99.9 %).
    pub gate_chi2: f64,
    /// Upper bound of the adaptive process-noise multiplier (default 1000; 1 or less turns
    /// the adaptation off: a plain constant-acceleration filter with a fixed `q`). The multiplier
    /// follows the normalised innovations (`m ← m·min(0.9·(0.7 + 0.3ε), 1.5)²`, ε = |y|²/(3S),
    /// within
    /// [1, `adapt_max`]): near 1 while the model fits, growing during a manoeuvre. A gate failure
    /// is held until the next measurement; if that one confirms it as a manoeuvre, it is fused
    /// with the multiplier at its bound (see [`Estimator::update`]).
    pub adapt_max: f64,
    /// Jerk spectral densities `[m²/s⁵]` of the interacting multiple models (the first
    /// `n_models`; default 1e-3, 3e-2, 1, 30: a smooth target (the single model's `q`), one
    /// that turns, one that stops and starts, one that is thrown). With `n_models` = 1 the filter is one constant-acceleration
    /// model with the density `q` and the adaptation above; with more, the position is the
    /// models' mixture (IMM, Blom & Bar-Shalom) and `q`, `adapt_max` do not apply to it.
    pub models: [f64; MAX_MODELS],
    /// How many of `models` are used (1..=4; default 4).
    pub n_models: usize,
    /// Rate of switching between the models `[1/s]` (default 0.125: a model is kept 8 s on
    /// average; per measurement the probability of staying is `exp(−rate·dt)`).
    pub switch_rate: f64,
}

impl Default for KalmanParams {
    fn default() -> Self {
        KalmanParams {
            q: 1e-3,
            noise_pos: 0.001,
            q_rot: 0.025,
            noise_rot: 0.005,
            init_vel_std: 1.0,
            init_acc_std: 3.0,
            init_ang_vel_std: 2.0,
            init_ang_acc_std: 5.0,
            gate_chi2: 16.27,
            adapt_max: 1e3,
            models: [1e-3, 3e-2, 1.0, 30.0],
            n_models: 4,
            switch_rate: 0.125,
        }
    }
}

impl KalmanParams {
    /// Check every parameter (all positive and finite).
    pub fn validate(&self) -> Result<(), EstimatorError> {
        positive("q", self.q)?;
        positive("noise_pos", self.noise_pos)?;
        positive("q_rot", self.q_rot)?;
        positive("noise_rot", self.noise_rot)?;
        positive("init_vel_std", self.init_vel_std)?;
        positive("init_acc_std", self.init_acc_std)?;
        positive("init_ang_vel_std", self.init_ang_vel_std)?;
        positive("init_ang_acc_std", self.init_ang_acc_std)?;
        positive("gate_chi2", self.gate_chi2)?;
        positive("adapt_max", self.adapt_max)?;
        if !(1..=MAX_MODELS).contains(&self.n_models) {
            return Err(EstimatorError::NotPositive {
                name: "models",
                value: self.n_models as f64,
            });
        }
        for &q in &self.models[..self.n_models] {
            positive("models", q)?;
        }
        non_negative("switch_rate", self.switch_rate)
    }
}

/// Fixed α-β-γ gains (update `p += α r`, `v += (β/T) r`, `a += (2γ/T²) r`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AbgGains {
    /// Position gain α.
    pub alpha: f64,
    /// Velocity gain β.
    pub beta: f64,
    /// Acceleration gain γ.
    pub gamma: f64,
}

impl AbgGains {
    /// Critically damped gains: all three poles of the error dynamics at `θ = exp(−ω_b·T)`
    /// (the fading-memory polynomial filter): `α = 1 − θ³`, `β = 1.5·(1 − θ²)(1 − θ)`,
    /// `γ = 0.5·(1 − θ)³`. Input: bandwidth `ω_b` `[rad/s]` and sample period `T` `[s]`.
    pub fn from_bandwidth(omega: f64, period: f64) -> Result<AbgGains, EstimatorError> {
        positive("bandwidth", omega)?;
        positive("period", period)?;
        let th = (-omega * period).exp();
        let g = AbgGains {
            alpha: 1.0 - th * th * th,
            beta: 1.5 * (1.0 - th * th) * (1.0 - th),
            gamma: 0.5 * (1.0 - th).powi(3),
        };
        g.validate()?;
        Ok(g)
    }

    /// Coefficients `[c2, c1, c0]` of the characteristic polynomial `z³ + c2 z² + c1 z + c0`
    /// of the error dynamics `(I − K H)·F(T)` (independent of T).
    pub fn characteristic_polynomial(&self) -> [f64; 3] {
        let (a, b, g) = (self.alpha, self.beta, self.gamma);
        // With T = 1: F = [[1,1,½],[0,1,1],[0,0,1]], K = [α, β, 2γ], A = (I − K e₁ᵀ) F.
        let f = transition(1.0);
        let k = Vector3::new(a, b, 2.0 * g);
        let mut m: Matrix3<f64> = Matrix3::identity();
        for i in 0..3 {
            m[(i, 0)] -= k[i];
        }
        let am: Matrix3<f64> = m * f;
        let tr = am.trace();
        let minors = am[(0, 0)] * am[(1, 1)] - am[(0, 1)] * am[(1, 0)] + am[(0, 0)] * am[(2, 2)]
            - am[(0, 2)] * am[(2, 0)]
            + am[(1, 1)] * am[(2, 2)]
            - am[(1, 2)] * am[(2, 1)];
        [-tr, minors, -am.determinant()]
    }

    /// Check that the gains are finite and the error dynamics stable (Jury test).
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let bad = EstimatorError::UnstableGains {
            alpha: self.alpha,
            beta: self.beta,
            gamma: self.gamma,
        };
        if !(self.alpha.is_finite() && self.beta.is_finite() && self.gamma.is_finite()) {
            return Err(bad);
        }
        let [c2, c1, c0] = self.characteristic_polynomial();
        let stable = c0.abs() < 1.0
            && 1.0 + c2 + c1 + c0 > 0.0
            && 1.0 - c2 + c1 - c0 > 0.0
            && (c0 * c0 - 1.0).abs() > (c0 * c2 - c1).abs();
        if stable {
            Ok(())
        } else {
            Err(bad)
        }
    }
}

/// Tuning of the α-β-γ filter. Defaults: 30 Hz camera, 1 mm / 5 mrad noise, bandwidth 4 rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AbgParams {
    /// Fixed gains (default `AbgGains::from_bandwidth(4.0, 1/30)`).
    pub gains: AbgGains,
    /// Nominal sample period `T` `[s]` the gains are scaled with (default 1/30).
    pub period: f64,
    /// Position measurement noise σ `[m]`, for the gate (default 0.001).
    pub noise_pos: f64,
    /// Orientation measurement noise σ `[rad]`, for the gate (default 0.005).
    pub noise_rot: f64,
    /// Gate: a measurement is rejected if `|r| > N·σ·max(1, gap/T)` (default N = 6), where
    /// `gap` is the time since the last accepted measurement (the gate widens linearly with
    /// the number of periods without an accepted measurement). Not applied while the
    /// expanding-memory start-up gains are in use.
    pub gate_sigmas: f64,
}

/// Default α-β-γ bandwidth `[rad/s]`.
pub const ABG_DEFAULT_BANDWIDTH: f64 = 4.0;

impl Default for AbgParams {
    fn default() -> Self {
        let period = 1.0 / 30.0;
        let th = (-ABG_DEFAULT_BANDWIDTH * period).exp();
        AbgParams {
            gains: AbgGains {
                alpha: 1.0 - th * th * th,
                beta: 1.5 * (1.0 - th * th) * (1.0 - th),
                gamma: 0.5 * (1.0 - th).powi(3),
            },
            period,
            noise_pos: 0.001,
            noise_rot: 0.005,
            gate_sigmas: 6.0,
        }
    }
}

impl AbgParams {
    /// Check every parameter.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        self.gains.validate()?;
        positive("period", self.period)?;
        positive("noise_pos", self.noise_pos)?;
        positive("noise_rot", self.noise_rot)?;
        positive("gate_sigmas", self.gate_sigmas)
    }
}

/// Which filter runs inside the [`Estimator`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FilterParams {
    /// Constant-acceleration Kalman filter (position) + error-state filter (orientation).
    Kalman(KalmanParams),
    /// Fixed-gain α-β-γ filter on the same state.
    Abg(AbgParams),
}

/// All estimator parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorParams {
    /// The filter and its tuning (default Kalman with its defaults).
    pub filter: FilterParams,
    /// Age `[s]` of the latest accepted measurement beyond which the status is
    /// `Extrapolating` (default 0.2: six missed frames of a 30 Hz camera with 50 ms latency).
    pub timeout: f64,
    /// Extrapolation time `[s]` after the timeout before the status is `Lost` (default 0.8:
    /// a dropout of up to ~0.9 s is bridged).
    pub hold: f64,
    /// Consecutive gate failures after which the filter is re-initialised from the latest
    /// measurement (default 5).
    pub reinit_after: u32,
}

impl Default for EstimatorParams {
    fn default() -> Self {
        EstimatorParams {
            filter: FilterParams::Kalman(KalmanParams::default()),
            timeout: 0.2,
            hold: 0.8,
            reinit_after: 5,
        }
    }
}

impl EstimatorParams {
    /// The defaults with the α-β-γ filter.
    pub fn abg_default() -> EstimatorParams {
        EstimatorParams {
            filter: FilterParams::Abg(AbgParams::default()),
            ..EstimatorParams::default()
        }
    }

    /// Check every parameter.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        match &self.filter {
            FilterParams::Kalman(k) => k.validate()?,
            FilterParams::Abg(a) => a.validate()?,
        }
        non_negative("timeout", self.timeout)?;
        non_negative("hold", self.hold)?;
        if self.reinit_after == 0 {
            return Err(EstimatorError::ReinitAfterZero);
        }
        Ok(())
    }
}

/// Estimator kind in a configuration file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorKind {
    /// [`FilterParams::Kalman`].
    #[default]
    Kalman,
    /// [`FilterParams::Abg`].
    Abg,
}

/// The jerk densities of the interacting multiple models, as a scenario gives them: an array of
/// one to [`MAX_MODELS`] values `[m²/s⁵]` (one value: a single model with that `q`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelList {
    /// The densities (the first `n`).
    pub q: [f64; MAX_MODELS],
    /// How many.
    pub n: usize,
}

impl<'de> Deserialize<'de> for ModelList {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<f64>::deserialize(d)?;
        if v.is_empty() || v.len() > MAX_MODELS {
            return Err(serde::de::Error::custom(format!(
                "1 to {MAX_MODELS} jerk densities, got {}",
                v.len()
            )));
        }
        let mut q = [0.0; MAX_MODELS];
        q[..v.len()].copy_from_slice(&v);
        Ok(ModelList { q, n: v.len() })
    }
}

/// The `[estimator]` table of a scenario: `kind = "kalman" | "abg"` plus tuning keys, each
/// optional (missing = the default of [`EstimatorParams`]).
///
/// Keys: common `noise_pos`, `noise_rot`, `timeout`, `hold`, `reinit_after`; Kalman `q`,
/// `q_rot`, `gate_chi2`, `adapt_max`, `models`, `switch_rate`; α-β-γ `bandwidth` \[rad/s\] or `alpha`, `beta`, `gamma`, `period`
/// \[s\], `gate_sigmas`. A key of the other kind is an error.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Filter kind (default Kalman).
    #[serde(default)]
    pub kind: EstimatorKind,
    /// See [`KalmanParams::q`].
    pub q: Option<f64>,
    /// See [`KalmanParams::q_rot`].
    pub q_rot: Option<f64>,
    /// See [`KalmanParams::noise_pos`].
    pub noise_pos: Option<f64>,
    /// See [`KalmanParams::noise_rot`].
    pub noise_rot: Option<f64>,
    /// See [`KalmanParams::gate_chi2`].
    pub gate_chi2: Option<f64>,
    /// See [`KalmanParams::adapt_max`].
    pub adapt_max: Option<f64>,
    /// See [`KalmanParams::models`] (one value: a single model with that `q`).
    pub models: Option<ModelList>,
    /// See [`KalmanParams::switch_rate`].
    pub switch_rate: Option<f64>,
    /// See [`AbgGains::from_bandwidth`].
    pub bandwidth: Option<f64>,
    /// See [`AbgGains::alpha`].
    pub alpha: Option<f64>,
    /// See [`AbgGains::beta`].
    pub beta: Option<f64>,
    /// See [`AbgGains::gamma`].
    pub gamma: Option<f64>,
    /// See [`AbgParams::period`].
    pub period: Option<f64>,
    /// See [`AbgParams::gate_sigmas`].
    pub gate_sigmas: Option<f64>,
    /// See [`EstimatorParams::timeout`].
    pub timeout: Option<f64>,
    /// See [`EstimatorParams::hold`].
    pub hold: Option<f64>,
    /// See [`EstimatorParams::reinit_after`].
    pub reinit_after: Option<u32>,
}

impl EstimatorConfig {
    /// Parameters from the configuration (missing keys take the defaults), validated.
    pub fn to_params(&self) -> Result<EstimatorParams, EstimatorError> {
        let d = EstimatorParams::default();
        let filter = match self.kind {
            EstimatorKind::Kalman => {
                for (key, v) in [
                    ("bandwidth", self.bandwidth),
                    ("alpha", self.alpha),
                    ("beta", self.beta),
                    ("gamma", self.gamma),
                    ("period", self.period),
                    ("gate_sigmas", self.gate_sigmas),
                ] {
                    if v.is_some() {
                        return Err(EstimatorError::KeyForOtherKind {
                            key,
                            kind: "kalman",
                        });
                    }
                }
                let k = KalmanParams::default();
                FilterParams::Kalman(KalmanParams {
                    q: self
                        .q
                        .or(self.models.filter(|m| m.n == 1).map(|m| m.q[0]))
                        .unwrap_or(k.q),
                    noise_pos: self.noise_pos.unwrap_or(k.noise_pos),
                    q_rot: self.q_rot.unwrap_or(k.q_rot),
                    noise_rot: self.noise_rot.unwrap_or(k.noise_rot),
                    gate_chi2: self.gate_chi2.unwrap_or(k.gate_chi2),
                    adapt_max: self.adapt_max.unwrap_or(k.adapt_max),
                    models: self.models.map_or(k.models, |m| m.q),
                    n_models: self.models.map_or(k.n_models, |m| m.n),
                    switch_rate: self.switch_rate.unwrap_or(k.switch_rate),
                    ..k
                })
            }
            EstimatorKind::Abg => {
                for (key, v) in [
                    ("q", self.q),
                    ("q_rot", self.q_rot),
                    ("gate_chi2", self.gate_chi2),
                    ("adapt_max", self.adapt_max),
                    ("models", self.models.map(|m| m.q[0])),
                    ("switch_rate", self.switch_rate),
                ] {
                    if v.is_some() {
                        return Err(EstimatorError::KeyForOtherKind { key, kind: "abg" });
                    }
                }
                let a = AbgParams::default();
                let period = self.period.unwrap_or(a.period);
                positive("period", period)?;
                let gains = match (self.bandwidth, self.alpha, self.beta, self.gamma) {
                    (None, None, None, None) => {
                        AbgGains::from_bandwidth(ABG_DEFAULT_BANDWIDTH, period)?
                    }
                    (Some(w), None, None, None) => AbgGains::from_bandwidth(w, period)?,
                    (None, Some(alpha), Some(beta), Some(gamma)) => AbgGains { alpha, beta, gamma },
                    _ => return Err(EstimatorError::AmbiguousGains),
                };
                FilterParams::Abg(AbgParams {
                    gains,
                    period,
                    noise_pos: self.noise_pos.unwrap_or(a.noise_pos),
                    noise_rot: self.noise_rot.unwrap_or(a.noise_rot),
                    gate_sigmas: self.gate_sigmas.unwrap_or(a.gate_sigmas),
                })
            }
        };
        let p = EstimatorParams {
            filter,
            timeout: self.timeout.unwrap_or(d.timeout),
            hold: self.hold.unwrap_or(d.hold),
            reinit_after: self.reinit_after.unwrap_or(d.reinit_after),
        };
        p.validate()?;
        Ok(p)
    }
}

mod belt;
mod filter;
#[cfg(test)]
mod tests;

pub use belt::*;
pub use filter::*;
