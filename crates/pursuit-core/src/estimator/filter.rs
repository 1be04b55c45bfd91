//! The filters: constant-acceleration Kalman and α-β-γ per axis, the error-state filter on
//! SO(3), latency compensation, the outlier gate and the loss state machine.

#[allow(unused_imports)]
use super::*;

/// Constant-acceleration transition `F(dt)`.
#[inline]
pub(super) fn transition(dt: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0)
}

/// White-jerk process noise `Q(dt)` for spectral density `q`.
#[inline]
pub(super) fn process_noise(q: f64, dt: f64) -> Matrix3<f64> {
    let d2 = dt * dt;
    let d3 = d2 * dt;
    let d4 = d3 * dt;
    let d5 = d4 * dt;
    Matrix3::new(
        d5 / 20.0,
        d4 / 8.0,
        d3 / 6.0,
        d4 / 8.0,
        d3 / 3.0,
        d2 / 2.0,
        d3 / 6.0,
        d2 / 2.0,
        dt,
    ) * q
}

/// Status for a measurement age (see [`TrackStatus`]).
#[inline]
/// Age of the latest accepted data at `t_now` (0 for a non-finite clock) and the status it
/// implies.
pub(super) fn age_and_status(
    t_now: f64,
    t_last: f64,
    timeout: f64,
    hold: f64,
) -> (f64, TrackStatus) {
    let age = if t_now.is_finite() {
        t_now - t_last
    } else {
        0.0
    };
    (age, status_for_age(age, timeout, hold))
}

pub(super) fn status_for_age(age: f64, timeout: f64, hold: f64) -> TrackStatus {
    if age <= timeout {
        TrackStatus::Tracking
    } else if age <= timeout + hold {
        TrackStatus::Extrapolating
    } else {
        TrackStatus::Lost
    }
}

/// Expanding-memory (least-squares) gains of the second-degree polynomial filter for the
/// `n`-th sample after initialisation (`n ≥ 1`): exact for the first three samples.
#[inline]
pub(super) fn expanding_gains(n: u32) -> AbgGains {
    match n {
        0 | 1 => AbgGains {
            alpha: 1.0,
            beta: 1.0,
            gamma: 0.0,
        },
        _ => {
            let n = f64::from(n);
            let d = (n + 1.0) * (n + 2.0) * (n + 3.0);
            AbgGains {
                alpha: 3.0 * (3.0 * n * n + 3.0 * n + 2.0) / d,
                beta: 18.0 * (2.0 * n + 1.0) / d,
                gamma: 30.0 / d,
            }
        }
    }
}

/// Position part: state rows `[p, v, a]`, columns x, y, z; one shared covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct PosFilter {
    pub(super) x: Matrix3<f64>,
    pub(super) cov: Matrix3<f64>,
    /// Samples since initialisation (α-β-γ start-up).
    pub(super) n: u32,
    /// Adaptive process-noise multiplier (Kalman; 1 = the configured `q`).
    pub(super) adapt: f64,
    /// Innovation of the measurement last fused as a manoeuvre (zero after one that passed
    /// the gate).
    pub(super) manoeuvre_y: Vector3<f64>,
    /// Interacting multiple models ([`KalmanParams::models`] > 1): each model's state and
    /// covariance (rows `p, v, a`, columns x, y, z; one covariance for the three axes) and
    /// probability; `x` and `cov` above are then their mixture.
    pub(super) modes: [ImmMode; MAX_MODELS],
    pub(super) mu: [f64; MAX_MODELS],
}

/// One model of the interacting multiple models.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ImmMode {
    pub(super) x: Matrix3<f64>,
    pub(super) cov: Matrix3<f64>,
}

/// Orientation part: nominal `R`, rows `[0, ω, ω̇]` of `w`, error covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct RotFilter {
    pub(super) r: Rotation3<f64>,
    pub(super) w: Vector3<f64>,
    pub(super) wd: Vector3<f64>,
    pub(super) cov: Matrix3<f64>,
    pub(super) t: f64,
    pub(super) n: u32,
    /// Adaptive process-noise multiplier (Kalman), as the position's.
    pub(super) adapt: f64,
    /// Innovation of the orientation last fused as a manoeuvre (zero after one that passed).
    pub(super) manoeuvre_y: Vector3<f64>,
}

impl RotFilter {
    /// Nominal state predicted by `dt` (any sign).
    #[inline]
    pub(super) fn predicted(&self, dt: f64) -> (Rotation3<f64>, Vector3<f64>, Vector3<f64>) {
        let step = self.w * dt + self.wd * (0.5 * dt * dt);
        (so3_exp(&step) * self.r, self.w + self.wd * dt, self.wd)
    }
}

/// How [`Estimator::kalman_fuse`] treats a measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fuse {
    /// Fused if it passes the gate (or continues the manoeuvre fused last).
    Gated,
    /// Fused as a manoeuvre: the process noise at its bound, no gate.
    Manoeuvre,
    /// Fused with the process noise as it is, no gate (a sample in the noise's tail).
    Tail,
    /// Gated, the measurement after a forced manoeuvre: with interacting models, by the model
    /// that expects it most (the mixture's weights lag the manoeuvre by a measurement).
    Confirm,
}

/// The innovations of a measurement that failed the gate: position `y` and its `|y|²/S`,
/// orientation `r` and its `|r|²/S` (zero if not measured).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Failure {
    pub(super) y: Vector3<f64>,
    pub(super) d: f64,
    pub(super) r: Vector3<f64>,
    pub(super) dr: f64,
}

impl Failure {
    /// The failure of a measurement: position innovation `y` and its `|y|²/S`, and the
    /// orientation's, if predicted and gated.
    fn of(
        y: Vector3<f64>,
        d: f64,
        rot_pred: Option<RotPrediction>,
        rc: Option<Channel>,
    ) -> Failure {
        Failure {
            y,
            d,
            r: rot_pred.map_or_else(Vector3::zeros, |p| p.5),
            dr: rc.map_or(0.0, |c| c.d),
        }
    }

    /// `self` and `other` left the filter the same way: each part that failed the gate in
    /// either has innovations within 60° of each other (two outliers point at random).
    fn same_way(&self, other: &Failure, gate: f64) -> bool {
        let close = |a: &Vector3<f64>, b: &Vector3<f64>| a.dot(b) >= 0.5 * a.norm() * b.norm();
        (self.d.max(other.d) <= gate || close(&self.y, &other.y))
            && (self.dr.max(other.dr) <= gate || close(&self.r, &other.r))
    }

    /// `self` (the next measurement's failure against the same filter as `held`'s) continues
    /// `held` as a motion the filter does not follow would: each part that failed in `held`
    /// points the same way (within 60°) and has grown at least [`STEP_GROWTH`]-fold. A step
    /// of velocity or acceleration makes the miss grow linearly or quadratically with the
    /// time since the step (from a miss of zero: 2× or 4× from one sample to the next; less
    /// while the filter is already behind); two outliers of one size in a row do not grow.
    fn continues_step(&self, held: &Failure, gate: f64) -> bool {
        let grows = |a: &Vector3<f64>, b: &Vector3<f64>| {
            a.dot(b) >= 0.5 * a.norm() * b.norm() && a.norm() >= STEP_GROWTH * b.norm()
        };
        (held.d <= gate || grows(&self.y, &held.y))
            && (held.dr <= gate || grows(&self.r, &held.r))
            && (held.d > gate || held.dr > gate)
    }
}

/// One three-axis channel (position or orientation) of a Kalman update: the predicted
/// covariance, the innovation's variance and distance, whether it is fused as a manoeuvre.
#[derive(Debug, Clone, Copy)]
struct Channel {
    cov_pred: Matrix3<f64>,
    s: f64,
    d: f64,
    adapt: f64,
    eps: f64,
    manoeuvre: bool,
    pass: bool,
}

impl Channel {
    /// Predict `cov` by `dt` with the density `q·adapt` and gate the innovation `y` (noise
    /// `sigma`). A failure is fused as a manoeuvre (the multiplier at `adapt_max`) when `mode`
    /// forces one or when it points the same way as the manoeuvre fused last
    /// (`manoeuvre_y`); `Fuse::Tail` fuses it as it is.
    #[allow(clippy::too_many_arguments)]
    fn gate(
        cov: &Matrix3<f64>,
        dt: f64,
        y: Vector3<f64>,
        q: f64,
        sigma: f64,
        adapt: f64,
        manoeuvre_y: &Vector3<f64>,
        mode: Fuse,
        k: &KalmanParams,
    ) -> Channel {
        let adapt_max = k.adapt_max.max(1.0);
        let f = transition(dt);
        let ff = f * cov * f.transpose();
        let mut cov_pred = ff + process_noise(q * adapt, dt);
        let mut s = cov_pred[(0, 0)] + sigma * sigma;
        let d = y.norm_squared() / s;
        let mut pass = d <= k.gate_chi2;
        let mut adapt = adapt;
        let manoeuvre =
            !pass && adapt_max > 1.0 && (mode == Fuse::Manoeuvre || y.dot(manoeuvre_y) > 0.0);
        if manoeuvre {
            adapt = adapt_max;
            cov_pred = ff + process_noise(q * adapt, dt);
            s = cov_pred[(0, 0)] + sigma * sigma;
            pass = true;
        }
        Channel {
            cov_pred,
            s,
            d,
            adapt,
            eps: y.norm_squared() / (3.0 * s),
            manoeuvre,
            pass: pass || mode == Fuse::Tail,
        }
    }

    /// The multiplier after the update: `m·min(0.9·(0.7 + 0.3ε), 1.5)²` within
    /// `[1, adapt_max]`.
    fn adapted(&self, adapt_max: f64) -> f64 {
        let grow = ((0.7 + 0.3 * self.eps) * 0.9).min(1.5);
        (self.adapt * grow * grow).clamp(1.0, adapt_max)
    }

    /// `|y|²/S + 3 ln S` with the covariance fused with.
    fn score(&self) -> f64 {
        3.0 * self.eps + 3.0 * self.s.ln()
    }
}

/// The orientation filter predicted to a measurement: the filter, `dt`, `R⁻`, `ω⁻`, `ω̇⁻`,
/// the innovation.
pub(super) type RotPrediction = (
    RotFilter,
    f64,
    Rotation3<f64>,
    Vector3<f64>,
    Vector3<f64>,
    Vector3<f64>,
);

/// Most models of the interacting multiple models.
pub const MAX_MODELS: usize = 4;

/// A held gate failure whose `|y|²/S` is within this many gates may be the noise's own tail
/// (χ²₃ beyond 99.9 % happens once in 1000 samples; a 20σ outlier is ≈ 16 gates out).
const TAIL_GATES: f64 = 4.0;

/// The noise tail is preferred to the outlier while `h`'s distance plus the rise of `m`'s
/// score that fusing `h` causes stays within this many gates.
const TAIL_EVIDENCE: f64 = 2.0;

/// How much a second miss must exceed the first, the same way, to be a step of velocity
/// or acceleration rather than two outliers ([`Failure::continues_step`]). 2 (a step from
/// a miss of zero) lets a throw whose filter is already behind lose a run of samples and
/// re-initialise (docs/estimation.md).
const STEP_GROWTH: f64 = 1.25;

/// The filter's state at one time (for a roll-back).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Checkpoint {
    pub(super) t: f64,
    pub(super) pos: Option<PosFilter>,
    pub(super) rot: Option<RotFilter>,
}

/// Target estimator: filter + outlier gate + target-loss state machine.
///
/// Use: [`Estimator::update`] with each measurement as it arrives (in arrival order), then
/// [`Estimator::estimate`] at each controller tick. Both are allocation-free and never panic.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    pub(super) params: EstimatorParams,
    /// Time of the position state = pose time of the latest accepted measurement.
    pub(super) t: f64,
    pub(super) pos: Option<PosFilter>,
    pub(super) rot: Option<RotFilter>,
    pub(super) consecutive_rejections: u32,
    /// A Kalman gate failure waiting for the next measurement's verdict, and its innovations.
    pub(super) held: Option<(Measurement, Failure)>,
    /// The filter before the last two measurements, a held one and the one that decided to
    /// keep it (as a manoeuvre, the noise's tail or a step): restored if the next measurement
    /// agrees with it and not with them (they were two outliers in a row).
    pub(super) rollback: Option<Checkpoint>,
    pub(super) counters: Counters,
    /// The stream's sampling interval `[s]`: a running mean (weight 0.2) of the pose-time
    /// intervals between accepted measurements (intervals longer than `timeout` — dropouts —
    /// left out); `None` until two have been accepted.
    pub(super) interval: Option<f64>,
}

impl Estimator {
    /// A new estimator (validates the parameters).
    pub fn new(params: EstimatorParams) -> Result<Estimator, EstimatorError> {
        params.validate()?;
        Ok(Estimator {
            params,
            t: 0.0,
            pos: None,
            rot: None,
            consecutive_rejections: 0,
            held: None,
            rollback: None,
            counters: Counters::default(),
            interval: None,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &EstimatorParams {
        &self.params
    }

    /// The counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Pose time of the latest accepted measurement, if any.
    pub fn last_time(&self) -> Option<f64> {
        self.pos.map(|_| self.t)
    }

    /// Forget everything except the counters (next measurement initialises).
    pub fn reset(&mut self) {
        self.pos = None;
        self.rot = None;
        self.consecutive_rejections = 0;
        self.held = None;
        self.rollback = None;
    }

    pub(super) fn noise(&self) -> (f64, f64) {
        match &self.params.filter {
            FilterParams::Kalman(k) => (k.noise_pos, k.noise_rot),
            FilterParams::Abg(a) => (a.noise_pos, a.noise_rot),
        }
    }

    pub(super) fn init_cov(&self) -> (Matrix3<f64>, Matrix3<f64>) {
        let (sp, sr) = self.noise();
        let (v, a, w, wd) = match &self.params.filter {
            FilterParams::Kalman(k) => (
                k.init_vel_std,
                k.init_acc_std,
                k.init_ang_vel_std,
                k.init_ang_acc_std,
            ),
            FilterParams::Abg(_) => (1.0, 1.0, 1.0, 1.0),
        };
        (
            Matrix3::from_diagonal(&Vector3::new(sp * sp, v * v, a * a)),
            Matrix3::from_diagonal(&Vector3::new(sr * sr, w * w, wd * wd)),
        )
    }

    pub(super) fn init_rot(&self, t: f64, r: Rotation3<f64>) -> RotFilter {
        RotFilter {
            r,
            w: Vector3::zeros(),
            wd: Vector3::zeros(),
            cov: self.init_cov().1,
            t,
            n: 0,
            adapt: 1.0,
            manoeuvre_y: Vector3::zeros(),
        }
    }

    /// (Re-)initialise from one measurement: `p = z`, `v = a = 0`, `R = R_meas`, `ω = ω̇ = 0`,
    /// covariance `diag(σ², σ_v0², σ_a0²)`.
    pub(super) fn initialise(&mut self, m: &Measurement) {
        let (pc, _) = self.init_cov();
        let mut x = Matrix3::zeros();
        x.set_row(0, &m.position.transpose());
        let n_models = match &self.params.filter {
            FilterParams::Kalman(k) => k.n_models.clamp(1, MAX_MODELS),
            FilterParams::Abg(_) => 1,
        };
        let mut mu = [0.0; MAX_MODELS];
        mu[..n_models].fill(1.0 / n_models as f64);
        self.pos = Some(PosFilter {
            x,
            cov: pc,
            n: 0,
            adapt: 1.0,
            manoeuvre_y: Vector3::zeros(),
            modes: [ImmMode { x, cov: pc }; MAX_MODELS],
            mu,
        });
        self.rot = m.orientation.map(|r| self.init_rot(m.t_measured, r));
        self.t = m.t_measured;
        self.consecutive_rejections = 0;
        self.held = None;
        self.rollback = None;
        self.counters.accepted += 1;
    }

    /// Fuse one measurement (call in arrival order). Returns what was done with it.
    ///
    /// Steps: reject non-finite (`Invalid`); initialise if empty; reject if not newer than the
    /// filter time or the held measurement (`Stale`); re-initialise if older than
    /// `timeout + hold` (`Reacquired`); predict the filter to `t_measured`; gate position (and
    /// orientation, if measured and filtered).
    ///
    /// Kalman: a gate failure is *held* (`Held`) and the next measurement decides what it was
    /// — a manoeuvre or the noise's tail if the next one agrees with the filter that fused it
    /// (both are then fused, in order), an outlier (counted as rejected) if the next one agrees
    /// with the filter without it, neither (rejected; the next one is held in its place)
    /// otherwise; see `update_kalman`. The `reinit_after`-th consecutive failure re-initialises
    /// the filter instead. α-β-γ: a gate failure is rejected at once.
    pub fn update(&mut self, m: &Measurement) -> UpdateOutcome {
        if !m.is_finite() {
            self.counters.invalid += 1;
            return UpdateOutcome::Invalid;
        }
        if self.pos.is_none() {
            self.initialise(m);
            return UpdateOutcome::Initialised;
        }
        let newest = self.held.map_or(self.t, |(h, ..)| h.t_measured);
        if m.t_measured <= newest {
            self.counters.stale += 1;
            return UpdateOutcome::Stale;
        }
        if m.t_measured - self.t > self.params.timeout + self.params.hold {
            if self.held.take().is_some() {
                self.counters.rejected += 1;
            }
            self.initialise(m);
            self.counters.reacquired += 1;
            return UpdateOutcome::Reacquired;
        }
        match self.params.filter {
            FilterParams::Kalman(k) => self.update_kalman(m, &k),
            FilterParams::Abg(a) => self.update_abg(m, &a),
        }
    }

    /// The Kalman path of [`Estimator::update`]: the held measurement decided by `m`.
    ///
    /// The explanations of the held measurement `h` are tried on copies (estimators are plain
    /// data, on the stack): *manoeuvre* — `h` fused with the process noise at its bound (IMM:
    /// without the gate), then `m`; *noise tail* (only within [`TAIL_GATES`] gates) — `h` fused
    /// as it is, then `m`; *outlier* — `m` alone. Where the outlier explains `m`, the manoeuvre
    /// beats it by `m`'s likelihood (the smaller `|y|²/S + 3 ln S`: the forced fusion's wider
    /// covariance is paid for) and the tail by the whole evidence (`h`'s distance plus the rise
    /// of `m`'s score, within [`TAIL_EVIDENCE`] gates). Where it does not, the tail wins, or a
    /// manoeuvre that has taken `h` and `m` away from the filter the same way (innovations
    /// within 60° of each other). A pair kept so is fused at once, and rolled back at the next
    /// measurement if that one agrees with the filter before the pair and not with the pair
    /// (two outliers in a row). Holding the pair for that third measurement instead costs
    /// every real manoeuvre 40 ms at 25 Hz (measured: docs/estimation.md). Where no
    /// explanation lets `m` through (a step of acceleration beyond what the agile model
    /// follows in a sample: a throw), `m` may still continue `h`
    /// ([`Failure::continues_step`]): the two are then fused as a manoeuvre, with the same
    /// roll-back; otherwise `h` is rejected and `m` held in its place.
    fn update_kalman(&mut self, m: &Measurement, k: &KalmanParams) -> UpdateOutcome {
        let Some((h, f_h)) = self.held.take() else {
            let rollback = self.rollback.take();
            return match self.kalman_fuse(m, k, Fuse::Gated) {
                Ok(_) => UpdateOutcome::Accepted,
                Err(fail) => {
                    if let Some(cp) = rollback {
                        let mut before = self.clone();
                        before.t = cp.t;
                        before.pos = cp.pos;
                        before.rot = cp.rot;
                        if before.kalman_fuse(m, k, Fuse::Gated).is_ok() {
                            *self = before;
                            self.counters.accepted = self.counters.accepted.saturating_sub(2);
                            self.counters.rejected += 2;
                            return UpdateOutcome::Accepted;
                        }
                    }
                    self.hold(m, fail)
                }
            };
        };
        let checkpoint = Checkpoint {
            t: self.t,
            pos: self.pos,
            rot: self.rot,
        };
        // Each explanation of `h`: the filter with it, and `m`'s score there.
        let with = |mode: Fuse| {
            let mut e = self.clone();
            match e.kalman_fuse(&h, k, mode) {
                Ok(_) => e
                    .kalman_fuse(
                        m,
                        k,
                        if mode == Fuse::Manoeuvre {
                            Fuse::Confirm
                        } else {
                            Fuse::Gated
                        },
                    )
                    .ok()
                    .map(|s| (s, e)),
                Err(_) => None,
            }
        };
        let manoeuvre = with(Fuse::Manoeuvre);
        let tail = if f_h.d.max(f_h.dr) <= TAIL_GATES * k.gate_chi2 {
            with(Fuse::Tail)
        } else {
            None
        };
        let mut outlier = self.clone();
        let outlier_score = outlier.kalman_fuse(m, k, Fuse::Gated);
        // The explanations that keep `h`, each against the outlier's: the manoeuvre by `m`'s
        // likelihood; the noise tail by the whole evidence, `h`'s own distance plus what
        // fusing it costs `m`, within [`TAIL_EVIDENCE`] gates; where the outlier does not
        // explain `m`, the tail, or the manoeuvre if `h` and `m` left the filter the same way.
        // Either is rolled back if the next measurement agrees with the filter before `h`
        // and not with `h` and `m`.
        let d_h = f_h.d.max(f_h.dr);
        let tail = tail.filter(|(ts, _)| {
            outlier_score
                .as_ref()
                .map_or(true, |os| d_h + (ts - os) <= TAIL_EVIDENCE * k.gate_chi2)
        });
        let manoeuvre = manoeuvre.filter(|(ms, _)| match &outlier_score {
            Ok(os) => ms < os,
            Err(fail) => tail.is_some() || fail.same_way(&f_h, k.gate_chi2),
        });
        let kept = match (manoeuvre, tail) {
            (Some((ms, me)), Some((ts, te))) => Some(if ms < ts { me } else { te }),
            (Some((_, e)), None) | (None, Some((_, e))) => Some(e),
            (None, None) => None,
        };
        if let Some(e) = kept {
            *self = e;
            self.rollback = Some(checkpoint);
            return UpdateOutcome::Accepted;
        }
        let fail = match outlier_score {
            Ok(_) => {
                *self = outlier;
                self.counters.rejected += 1;
                return UpdateOutcome::Accepted;
            }
            Err(fail) => fail,
        };
        // A step beyond the agile model: no explanation lets `m` through, but `m` continues
        // `h` as a step of velocity or acceleration would (the same way, further): both are
        // fused as a manoeuvre, to be rolled back like a pair.
        if fail.continues_step(&f_h, k.gate_chi2) {
            let mut e = self.clone();
            if e.kalman_fuse(&h, k, Fuse::Manoeuvre).is_ok()
                && e.kalman_fuse(m, k, Fuse::Manoeuvre).is_ok()
            {
                *self = e;
                self.rollback = Some(checkpoint);
                return UpdateOutcome::Accepted;
            }
        }
        self.counters.rejected += 1;
        self.consecutive_rejections = self.consecutive_rejections.saturating_add(1);
        self.hold(m, fail)
    }

    /// Hold a gate failure until the next measurement, or re-initialise from it if it is the
    /// `reinit_after`-th failure in a row.
    fn hold(&mut self, m: &Measurement, fail: Failure) -> UpdateOutcome {
        if self.consecutive_rejections.saturating_add(1) >= self.params.reinit_after {
            self.initialise(m);
            self.counters.reinitialised += 1;
            UpdateOutcome::Reinitialised
        } else {
            self.held = Some((*m, fail));
            UpdateOutcome::Held
        }
    }

    /// Predict to `m` and fuse it as `mode` says; returns `|y|²/S + 3 ln S` summed over
    /// position and (if measured) orientation (twice the negative log-likelihood, up to a
    /// constant). On a gate failure the state is left as it was and the innovations returned.
    fn kalman_fuse(
        &mut self,
        m: &Measurement,
        k: &KalmanParams,
        mode: Fuse,
    ) -> Result<f64, Failure> {
        let Some(pos) = self.pos else {
            self.initialise(m);
            return Ok(0.0);
        };
        let dt = m.t_measured - self.t;
        if k.n_models > 1 {
            return self.imm_fuse(m, k, mode, &pos, dt);
        }
        let sp = self.noise().0;
        let x_pred = transition(dt) * pos.x;
        let y = m.position - x_pred.row(0).transpose();
        let pc = Channel::gate(
            &pos.cov,
            dt,
            y,
            k.q,
            sp,
            pos.adapt,
            &pos.manoeuvre_y,
            mode,
            k,
        );
        let (rot_pred, rc) = self.rot_gate(m, k, mode);
        if !pc.pass || rc.is_some_and(|c| !c.pass) {
            return Err(Failure::of(y, pc.d, rot_pred, rc));
        }
        let gain = pc.cov_pred.column(0) / pc.s;
        self.pos = Some(PosFilter {
            x: x_pred + gain * y.transpose(),
            cov: symmetrise(pc.cov_pred - gain * pc.cov_pred.row(0)),
            n: pos.n.saturating_add(1),
            adapt: pc.adapted(k.adapt_max.max(1.0)),
            manoeuvre_y: if pc.manoeuvre { y } else { Vector3::zeros() },
            ..pos
        });
        self.fuse_rot(m, k, rot_pred.zip(rc), pc.score())
    }

    /// The IMM position update of [`Estimator::kalman_fuse`] (one cycle: mixing, per-model
    /// prediction and update, model probabilities from the innovations' likelihoods).
    ///
    /// Gate: the mixture's predicted innovation (`Confirm`: the model that expects the
    /// measurement most, the smallest `|y|²/S`); a forced fusion (`Manoeuvre`, `Tail`) skips the
    /// gate — the models' likelihoods then move the weight to the one that explains it. Score: `−2 ln` of the
    /// mixture's likelihood (up to a constant).
    fn imm_fuse(
        &mut self,
        m: &Measurement,
        k: &KalmanParams,
        mode: Fuse,
        pos: &PosFilter,
        dt: f64,
    ) -> Result<f64, Failure> {
        let n = k.n_models.clamp(1, MAX_MODELS);
        let sp = self.noise().0;
        let f = transition(dt);
        // Markov switching over dt: stay with probability exp(−rate·dt), else move to any
        // other model alike.
        let stay = (-k.switch_rate * dt).exp();
        let pij = |i: usize, j: usize| {
            if i == j {
                stay
            } else {
                (1.0 - stay) / (n - 1) as f64
            }
        };
        // c_j: the predicted probability of model j.
        let mut c = [0.0; MAX_MODELS];
        for (j, cj) in c.iter_mut().enumerate().take(n) {
            *cj = (0..n)
                .map(|i| pij(i, j) * pos.mu[i])
                .sum::<f64>()
                .max(1e-300);
        }
        let mut modes = pos.modes;
        let mut log_l = [0.0; MAX_MODELS];
        let mut ys = [Vector3::zeros(); MAX_MODELS];
        let mut ss = [0.0; MAX_MODELS];
        let mut y_mix = Vector3::zeros();
        for j in 0..n {
            // Mixing: the prior of model j.
            let mut x0 = Matrix3::zeros();
            for i in 0..n {
                x0 += pos.modes[i].x * (pij(i, j) * pos.mu[i] / c[j]);
            }
            let mut p0 = Matrix3::zeros();
            for i in 0..n {
                let dx = pos.modes[i].x - x0;
                p0 +=
                    (pos.modes[i].cov + dx * dx.transpose() / 3.0) * (pij(i, j) * pos.mu[i] / c[j]);
            }
            let xp = f * x0;
            let pp = f * p0 * f.transpose() + process_noise(k.models[j], dt);
            let y = m.position - xp.row(0).transpose();
            let s = pp[(0, 0)] + sp * sp;
            let d = y.norm_squared() / s;
            y_mix += y * c[j];
            ys[j] = y;
            ss[j] = s;
            log_l[j] = -0.5 * (d + 3.0 * s.ln());
            let g = pp.column(0) / s;
            modes[j] = ImmMode {
                x: xp + g * y.transpose(),
                cov: symmetrise(pp - g * pp.row(0)),
            };
        }
        // The gate on the mixture's predicted innovation: its covariance is the models'
        // weighted by their predicted probabilities, spread included (a still target's
        // outlier meets the still model's narrow gate; a manoeuvre that has moved the weight
        // to the agile models meets theirs).
        let mut s_mix = 0.0;
        for j in 0..n {
            s_mix += c[j] * (ss[j] + (ys[j] - y_mix).norm_squared() / 3.0);
        }
        let d_mix = y_mix.norm_squared() / s_mix;
        let (rot_pred, rc) = self.rot_gate(m, k, mode);
        let d_gate = if mode == Fuse::Confirm {
            (0..n).fold(f64::INFINITY, |d, j| d.min(ys[j].norm_squared() / ss[j]))
        } else {
            d_mix
        };
        let pass = d_gate <= k.gate_chi2 || !matches!(mode, Fuse::Gated | Fuse::Confirm);
        if !pass || rc.is_some_and(|c| !c.pass) {
            return Err(Failure::of(y_mix, d_mix, rot_pred, rc));
        }
        // Model probabilities ∝ c_j·L_j (log-sum-exp).
        let top = log_l[..n].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut w = [0.0; MAX_MODELS];
        let mut total = 0.0;
        for j in 0..n {
            w[j] = c[j] * (log_l[j] - top).exp();
            total += w[j];
        }
        let mut mu = [0.0; MAX_MODELS];
        if total > 0.0 && total.is_finite() {
            for j in 0..n {
                mu[j] = w[j] / total;
            }
        } else {
            mu[..n].copy_from_slice(&c[..n]);
        }
        let mut x = Matrix3::zeros();
        for j in 0..n {
            x += modes[j].x * mu[j];
        }
        let mut cov = Matrix3::zeros();
        for j in 0..n {
            let dx = modes[j].x - x;
            cov += (modes[j].cov + dx * dx.transpose() / 3.0) * mu[j];
        }
        self.pos = Some(PosFilter {
            x,
            cov: symmetrise(cov),
            n: pos.n.saturating_add(1),
            modes,
            mu,
            ..*pos
        });
        let score = -2.0 * (top + total.max(1e-300).ln());
        self.fuse_rot(m, k, rot_pred.zip(rc), score)
    }

    /// The orientation part of a fusion whose position part is done (`score` its score), and
    /// the book-keeping.
    fn fuse_rot(
        &mut self,
        m: &Measurement,
        k: &KalmanParams,
        rot: Option<(RotPrediction, Channel)>,
        mut score: f64,
    ) -> Result<f64, Failure> {
        let adapt_max = k.adapt_max.max(1.0);
        if let Some(((_, _, r_pred, w_pred, wd_pred, innov), c)) = rot {
            let g = c.cov_pred.column(0) / c.s;
            self.rot = Some(RotFilter {
                r: so3_renormalize(&(so3_exp(&(innov * g[0])) * r_pred)),
                w: w_pred + innov * g[1],
                wd: wd_pred + innov * g[2],
                cov: symmetrise(c.cov_pred - g * c.cov_pred.row(0)),
                t: m.t_measured,
                n: 0,
                adapt: c.adapted(adapt_max),
                manoeuvre_y: if c.manoeuvre { innov } else { Vector3::zeros() },
            });
            score += c.score();
        }
        self.fused(m);
        Ok(score)
    }

    /// The orientation's prediction to `m` and its gated channel (None if `m` has no
    /// orientation or none is filtered).
    fn rot_gate(
        &self,
        m: &Measurement,
        k: &KalmanParams,
        mode: Fuse,
    ) -> (Option<RotPrediction>, Option<Channel>) {
        let sr = self.noise().1;
        let rot_pred = self.rot_prediction(m);
        let rc = rot_pred.map(|(rf, dtr, .., innov)| {
            Channel::gate(
                &rf.cov,
                dtr,
                innov,
                k.q_rot,
                sr,
                rf.adapt,
                &rf.manoeuvre_y,
                mode,
                k,
            )
        });
        (rot_pred, rc)
    }

    /// The orientation filter predicted to `m` and the innovation (None if `m` has no
    /// orientation or the orientation is not filtered yet, or lost).
    fn rot_prediction(&self, m: &Measurement) -> Option<RotPrediction> {
        let lost_after = self.params.timeout + self.params.hold;
        match (self.rot, m.orientation) {
            (Some(rf), Some(rm)) => {
                let dtr = m.t_measured - rf.t;
                if dtr > 0.0 && dtr <= lost_after {
                    let (r_pred, w_pred, wd_pred) = rf.predicted(dtr);
                    let innov = so3_log(&(rm * r_pred.inverse()));
                    Some((rf, dtr, r_pred, w_pred, wd_pred, innov))
                } else {
                    None
                }
            }
            _ => None,
        }
    }

    /// The α-β-γ path of [`Estimator::update`].
    fn update_abg(&mut self, m: &Measurement, a: &AbgParams) -> UpdateOutcome {
        let Some(pos) = self.pos else {
            self.initialise(m);
            return UpdateOutcome::Initialised;
        };
        let (sp, sr) = self.noise();
        let dt = m.t_measured - self.t;
        let x_pred = transition(dt) * pos.x;
        let y = m.position - x_pred.row(0).transpose();
        let rot_pred = self.rot_prediction(m);
        let gap_factor = (dt / a.period).max(1.0);
        let pos_gains = abg_gains(&a.gains, pos.n.saturating_add(1));
        let mut pass = true;
        if pos_gains.1 {
            pass &= y.norm() <= a.gate_sigmas * sp * gap_factor;
        }
        if let Some((rf, .., innov)) = rot_pred {
            if abg_gains(&a.gains, rf.n.saturating_add(1)).1 {
                pass &= innov.norm() <= a.gate_sigmas * sr * gap_factor;
            }
        }
        if !pass {
            return self.reject(m);
        }
        let k = abg_vector(&pos_gains.0, a.period);
        let x = x_pred + k * y.transpose();
        self.pos = Some(PosFilter {
            x,
            cov: pos.cov,
            n: pos.n.saturating_add(1),
            ..pos
        });
        if let Some((rf, _, r_pred, w_pred, wd_pred, innov)) = rot_pred {
            let g = abg_vector(&abg_gains(&a.gains, rf.n.saturating_add(1)).0, a.period);
            self.rot = Some(RotFilter {
                r: so3_renormalize(&(so3_exp(&(innov * g[0])) * r_pred)),
                w: w_pred + innov * g[1],
                wd: wd_pred + innov * g[2],
                cov: rf.cov,
                t: m.t_measured,
                n: rf.n.saturating_add(1),
                ..rf
            });
        }
        self.fused(m);
        UpdateOutcome::Accepted
    }

    /// Book-keeping after a fused measurement: an orientation measured for the first time (or
    /// after its own loss) initialises it; the filter time moves to `m`.
    fn fused(&mut self, m: &Measurement) {
        let interval = m.t_measured - self.t;
        if self.pos.is_some()
            && self.counters.accepted > 0
            && interval > 0.0
            && interval <= self.params.timeout
        {
            self.interval = Some(match self.interval {
                Some(a) => 0.8 * a + 0.2 * interval,
                None => interval,
            });
        }
        let lost_after = self.params.timeout + self.params.hold;
        if let Some(rm) = m.orientation {
            let fresh = match self.rot {
                None => true,
                Some(rf) => m.t_measured - rf.t > lost_after,
            };
            if fresh {
                self.rot = Some(self.init_rot(m.t_measured, rm));
            }
        }
        self.t = m.t_measured;
        self.consecutive_rejections = 0;
        self.counters.accepted += 1;
    }

    pub(super) fn reject(&mut self, m: &Measurement) -> UpdateOutcome {
        self.consecutive_rejections = self.consecutive_rejections.saturating_add(1);
        if self.consecutive_rejections >= self.params.reinit_after {
            self.initialise(m);
            self.counters.reinitialised += 1;
            UpdateOutcome::Reinitialised
        } else {
            self.counters.rejected += 1;
            UpdateOutcome::Rejected
        }
    }

    /// The target at the controller tick `t_now` (same clock as `t_measured`).
    ///
    /// Tracking / Extrapolating: the filter state predicted from the latest accepted
    /// measurement time to `t_now` with the constant-acceleration model
    /// (`p + v·dt + ½a·dt²`, `v + a·dt`, `a`; `R = exp(ω dt + ½ω̇ dt²)·R`, `ω + ω̇ dt`, `ω̇`).
    /// Lost: the prediction at the moment of loss (`t_last + timeout + hold`) with all rates
    /// zero. NotInitialised: at rest at the origin.
    pub fn estimate(&self, t_now: f64) -> Estimate {
        let Some(pos) = self.pos else {
            return Estimate::not_initialised();
        };
        let (age, status) = age_and_status(t_now, self.t, self.params.timeout, self.params.hold);
        let t_eval = if status == TrackStatus::Lost {
            self.t + self.params.timeout + self.params.hold
        } else {
            self.t + age
        };
        let x = transition(t_eval - self.t) * pos.x;
        let mut target = TargetState {
            position: x.row(0).transpose(),
            velocity: x.row(1).transpose(),
            acceleration: x.row(2).transpose(),
            orientation: Rotation3::identity(),
            angular_velocity: Vector3::zeros(),
            angular_acceleration: Vector3::zeros(),
        };
        if let Some(rf) = self.rot {
            let (r, w, wd) = rf.predicted(t_eval - rf.t);
            target.orientation = r;
            target.angular_velocity = w;
            target.angular_acceleration = wd;
        }
        // The covariance predicted to the evaluation time (white jerk: `F·P·Fᵀ + Q(q, dt)`,
        // with the mixture's density with interacting models, the adapted one with a single
        // model), over at most one sampling interval (`rate_horizon`): the variances of the
        // rates the law feeds forward.
        let (mut pos_var, mut rot_var) = (None, None);
        if let FilterParams::Kalman(k) = &self.params.filter {
            let q = if k.n_models > 1 {
                let n = k.n_models.min(MAX_MODELS);
                (0..n).map(|j| pos.mu[j] * k.models[j]).sum::<f64>()
            } else {
                k.q * pos.adapt
            };
            let predicted = |cov: &Matrix3<f64>, q: f64, dt: f64| {
                let dt = dt.max(0.0);
                let f = transition(dt);
                let p = f * cov * f.transpose() + process_noise(q, dt);
                (p[(1, 1)].max(0.0), p[(2, 2)].max(0.0))
            };
            pos_var = Some(predicted(&pos.cov, q, self.rate_horizon(t_eval - self.t)));
            rot_var = self.rot.map(|rf| {
                predicted(
                    &rf.cov,
                    k.q_rot * rf.adapt,
                    self.rate_horizon(t_eval - rf.t),
                )
            });
        }
        if status == TrackStatus::Lost {
            target.velocity = Vector3::zeros();
            target.acceleration = Vector3::zeros();
            target.angular_velocity = Vector3::zeros();
            target.angular_acceleration = Vector3::zeros();
            pos_var = None;
            rot_var = None;
        }
        Estimate {
            target,
            status,
            age,
            has_orientation: self.rot.is_some(),
            velocity_var: pos_var.map(|v| v.0),
            acceleration_var: pos_var.map(|v| v.1),
            angular_velocity_var: rot_var.map(|v| v.0),
            angular_acceleration_var: rot_var.map(|v| v.1),
        }
    }

    /// The prediction horizon of the fed-forward rates' variances for an estimate `age` old:
    /// the age itself up to one sampling interval of the stream (`interval`), no further —
    /// the uncertainty the next measurement is expected to correct. A dropout extrapolates the
    /// rates at the weight they had (the model's prediction is the best bridge) instead of
    /// fading them out, and the weight does not depend on arrival times (a live receiver
    /// stamps them to its cycle).
    fn rate_horizon(&self, age: f64) -> f64 {
        match self.interval {
            Some(i) => age.min(i),
            None => age,
        }
    }

    /// Standard deviation of the position estimate per axis `[m]` at the filter time (Kalman;
    /// `None` for α-β-γ or before initialisation).
    pub fn position_std(&self) -> Option<f64> {
        match (&self.params.filter, self.pos) {
            (FilterParams::Kalman(_), Some(p)) => Some(p.cov[(0, 0)].max(0.0).sqrt()),
            _ => None,
        }
    }
}

/// Gains to use for the `n`-th sample after initialisation, and whether the gate applies
/// (fixed gains in use).
#[inline]
pub(super) fn abg_gains(fixed: &AbgGains, n: u32) -> (AbgGains, bool) {
    let e = expanding_gains(n);
    if n >= 2 && e.alpha <= fixed.alpha {
        (*fixed, true)
    } else {
        (e, false)
    }
}

#[inline]
pub(super) fn abg_vector(g: &AbgGains, period: f64) -> Vector3<f64> {
    Vector3::new(g.alpha, g.beta / period, 2.0 * g.gamma / (period * period))
}

#[inline]
pub(super) fn symmetrise(m: Matrix3<f64>) -> Matrix3<f64> {
    (m + m.transpose()) * 0.5
}
