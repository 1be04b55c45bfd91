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
    /// Innovation of the latest gate failure (zero after an accepted measurement).
    pub(super) failed_y: Vector3<f64>,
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
}

impl RotFilter {
    /// Nominal state predicted by `dt` (any sign).
    #[inline]
    pub(super) fn predicted(&self, dt: f64) -> (Rotation3<f64>, Vector3<f64>, Vector3<f64>) {
        let step = self.w * dt + self.wd * (0.5 * dt * dt);
        (so3_exp(&step) * self.r, self.w + self.wd * dt, self.wd)
    }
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
    pub(super) counters: Counters,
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
            counters: Counters::default(),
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
        }
    }

    /// (Re-)initialise from one measurement: `p = z`, `v = a = 0`, `R = R_meas`, `ω = ω̇ = 0`,
    /// covariance `diag(σ², σ_v0², σ_a0²)`.
    pub(super) fn initialise(&mut self, m: &Measurement) {
        let (pc, _) = self.init_cov();
        let mut x = Matrix3::zeros();
        x.set_row(0, &m.position.transpose());
        self.pos = Some(PosFilter {
            x,
            cov: pc,
            n: 0,
            adapt: 1.0,
            failed_y: Vector3::zeros(),
        });
        self.rot = m.orientation.map(|r| self.init_rot(m.t_measured, r));
        self.t = m.t_measured;
        self.consecutive_rejections = 0;
        self.counters.accepted += 1;
    }

    /// Fuse one measurement (call in arrival order). Returns what was done with it.
    ///
    /// Steps: reject non-finite (`Invalid`); initialise if empty; reject if not newer than the
    /// filter time (`Stale`); re-initialise if older than `timeout + hold` (`Reacquired`);
    /// predict the filter to `t_measured`; gate position (and orientation, if measured and
    /// filtered) — a failure of either rejects the measurement, and the `reinit_after`-th
    /// consecutive failure re-initialises instead; otherwise update.
    pub fn update(&mut self, m: &Measurement) -> UpdateOutcome {
        if !m.is_finite() {
            self.counters.invalid += 1;
            return UpdateOutcome::Invalid;
        }
        let Some(pos) = self.pos else {
            self.initialise(m);
            return UpdateOutcome::Initialised;
        };
        let dt = m.t_measured - self.t;
        if dt <= 0.0 {
            self.counters.stale += 1;
            return UpdateOutcome::Stale;
        }
        let lost_after = self.params.timeout + self.params.hold;
        if dt > lost_after {
            self.initialise(m);
            self.counters.reacquired += 1;
            return UpdateOutcome::Reacquired;
        }
        let (sp, sr) = self.noise();

        // Position: predict and innovation.
        let f = transition(dt);
        let x_pred = f * pos.x;
        let y = m.position - x_pred.row(0).transpose();

        // Orientation: predict and innovation (None if not measured or not filtered yet).
        let rot_pred = match (self.rot, m.orientation) {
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
        };

        match self.params.filter {
            FilterParams::Kalman(k) => {
                let adapt_max = k.adapt_max.max(1.0);
                let ff = f * pos.cov * f.transpose();
                let mut cov_pred = ff + process_noise(k.q * pos.adapt, dt);
                let mut s = cov_pred[(0, 0)] + sp * sp;
                let mut pass = y.norm_squared() / s <= k.gate_chi2;
                let mut adapt = pos.adapt;
                // A gate failure pointing the same way as the previous one (rejected, or
                // itself fused as a manoeuvre): a manoeuvre, fused.
                let manoeuvre = !pass && adapt_max > 1.0 && y.dot(&pos.failed_y) > 0.0;
                if manoeuvre {
                    adapt = adapt_max;
                    cov_pred = ff + process_noise(k.q * adapt, dt);
                    s = cov_pred[(0, 0)] + sp * sp;
                    pass = true;
                }
                let rot_cov = rot_pred.map(|(rf, dtr, ..)| {
                    let fr = transition(dtr);
                    fr * rf.cov * fr.transpose() + process_noise(k.q_rot, dtr)
                });
                if let (Some((.., innov)), Some(c)) = (rot_pred, rot_cov) {
                    pass &= innov.norm_squared() / (c[(0, 0)] + sr * sr) <= k.gate_chi2;
                }
                if !pass {
                    if let Some(p) = self.pos.as_mut() {
                        p.failed_y = y;
                    }
                    return self.reject(m);
                }
                let gain = cov_pred.column(0) / s;
                let x = x_pred + gain * y.transpose();
                let cov = symmetrise(cov_pred - gain * cov_pred.row(0));
                let eps = y.norm_squared() / (3.0 * s);
                let grow = ((0.7 + 0.3 * eps) * 0.9).min(1.5);
                self.pos = Some(PosFilter {
                    x,
                    cov,
                    n: pos.n.saturating_add(1),
                    adapt: (adapt * grow * grow).clamp(1.0, adapt_max),
                    failed_y: if manoeuvre { y } else { Vector3::zeros() },
                });
                if let (Some((_, _, r_pred, w_pred, wd_pred, innov)), Some(c)) = (rot_pred, rot_cov)
                {
                    let sr2 = c[(0, 0)] + sr * sr;
                    let g = c.column(0) / sr2;
                    self.rot = Some(RotFilter {
                        r: so3_renormalize(&(so3_exp(&(innov * g[0])) * r_pred)),
                        w: w_pred + innov * g[1],
                        wd: wd_pred + innov * g[2],
                        cov: symmetrise(c - g * c.row(0)),
                        t: m.t_measured,
                        n: 0,
                    });
                }
            }
            FilterParams::Abg(a) => {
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
                    });
                }
            }
        }
        // An orientation measured for the first time (or after its own loss) initialises it.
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
        UpdateOutcome::Accepted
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
        if status == TrackStatus::Lost {
            target.velocity = Vector3::zeros();
            target.acceleration = Vector3::zeros();
            target.angular_velocity = Vector3::zeros();
            target.angular_acceleration = Vector3::zeros();
        }
        Estimate {
            target,
            status,
            age,
            has_orientation: self.rot.is_some(),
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
