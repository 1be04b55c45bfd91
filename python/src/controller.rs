//! `Controller`: the real-time tick (and the estimator-fed tracker) for a Python control loop.

#[allow(unused_imports)]
use super::*;

pub(crate) fn status_name(s: &TickStatus) -> (&'static str, Option<String>) {
    match s {
        TickStatus::Ok => ("ok", None),
        TickStatus::Saturated { joint, kind } => {
            ("saturated", Some(format!("joint {}: {kind:?}", joint + 1)))
        }
        TickStatus::NearSingular { sigma_min } => (
            "near_singular",
            Some(format!("sigma_min = {sigma_min:.3e}")),
        ),
        TickStatus::Fault(e) => ("fault", Some(e.to_string())),
    }
}

/// The pursuit controller, stepped from the caller's loop.
#[pyclass(module = "pursuit._native")]
pub(crate) struct Controller {
    model: Model,
    params: ControllerParams,
    tracking: TrackingParams,
    period: f64,
    state: ControllerState,
    tracker: Option<TrackingState>,
    /// The scenario's `[drive] compensate`: the drive model whose inverse shapes `"command"`.
    compensation: Option<pursuit_core::control::drive::DriveParams>,
}

impl Controller {
    fn output<'py>(&self, py: Python<'py>, out: &TickOutput) -> PyResult<Bound<'py, PyDict>> {
        let n = self.model.nq();
        let d = PyDict::new(py);
        d.set_item("qdd", out.qdd[..n].to_vec().into_pyarray(py))?;
        d.set_item("qd", out.qd_program[..n].to_vec().into_pyarray(py))?;
        d.set_item("q", out.q_program[..n].to_vec().into_pyarray(py))?;
        // The position to command: the program, or with the scenario's `[drive] compensate`
        // the program through the inverse drive model (`q + 2ζT·q̇ + T²·q̈`).
        let end = pursuit_core::plant::ProgramSegment::Position {
            q: out.q_program,
            qd: out.qd_program,
        };
        let command = end
            .compensated(self.compensation.as_ref(), &out.qdd, n)
            .end(self.period, n)
            .0;
        d.set_item("command", command[..n].to_vec().into_pyarray(py))?;
        d.set_item("lambda", out.lambda)?;
        let (status, detail) = status_name(&out.status);
        d.set_item("status", status)?;
        d.set_item("detail", detail)?;
        Ok(d)
    }
}

#[pymethods]
impl Controller {
    /// A controller for `robot`: the law at fixed `lam` (or adaptive between `lam_min` and
    /// `lam_max`), damping `xi`, a `task` "position" or "pose", ticks every `period` [s]; or
    /// the `[controller]` (and `[estimator]`, period) of a `scenario` (path or TOML text),
    /// whose robot is used when `robot` is None. The program starts at `q0` (default: the
    /// scenario's initial q, else the robot's neutral configuration), at rest.
    #[new]
    #[pyo3(signature = (robot=None, scenario=None, lam=12.0, xi=0.8, task="position", lam_min=None, lam_max=None, period=0.004, q0=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        robot: Option<PyRef<'_, Robot>>,
        scenario: Option<&str>,
        lam: f64,
        xi: f64,
        task: &str,
        lam_min: Option<f64>,
        lam_max: Option<f64>,
        period: f64,
        q0: Option<PyArrayLike1<'_, f64, AllowTypeChange>>,
    ) -> PyResult<Controller> {
        let (model, params, tracking, period, start, compensation) = match scenario {
            Some(text) => {
                let sc = scenario_of(text)?;
                let model = match &robot {
                    Some(r) if r.model.nq() != sc.model.nq() => {
                        return Err(err(format!(
                            "robot {} has {} joints, the scenario's {} has {}",
                            r.model.name,
                            r.model.nq(),
                            sc.model.name,
                            sc.model.nq()
                        )))
                    }
                    Some(r) => r.model.clone(),
                    None => sc.model.clone(),
                };
                let period = match sc.mode {
                    Mode::Discrete { period, .. } => period,
                    _ => period,
                };
                let tracking = match &sc.measured {
                    // The program-feedback lead as the offline simulation takes it.
                    Some(m) => TrackingParams {
                        feedback: sc.resolve_feedback(m.tracking.feedback),
                        ..m.tracking
                    },
                    None => pursuit_sim::live::LiveConfig::for_model(model.clone()).tracking,
                };
                (
                    model,
                    sc.controller,
                    tracking,
                    period,
                    sc.q0.clone(),
                    sc.drive_compensation,
                )
            }
            None => {
                let Some(r) = robot else {
                    return Err(err("give a robot or a scenario"));
                };
                let model = r.model.clone();
                if !(lam.is_finite() && lam > 0.0 && xi.is_finite() && xi > 0.0) {
                    return Err(err(format!("lam = {lam}, xi = {xi}: must be positive")));
                }
                let task = match task {
                    "position" => Task::Position,
                    "pose" => Task::Pose,
                    other => {
                        return Err(err(format!(
                            "task: '{other}': expected \"position\" or \"pose\""
                        )))
                    }
                };
                let lambda = match (lam_min, lam_max) {
                    (None, None) => LambdaPolicy::Fixed(lam),
                    (Some(lo), Some(hi))
                        if 0.0 < lo && lo <= lam && lam <= hi && hi.is_finite() =>
                    {
                        LambdaPolicy::Adaptive(AdaptiveParams {
                            min: lo,
                            max: hi,
                            initial: lam,
                            preferred: lam,
                            xi,
                            ..AdaptiveParams::paper()
                        })
                    }
                    _ => {
                        return Err(err(format!(
                        "lam_min, lam_max: need both, with 0 < lam_min <= lam ({lam}) <= lam_max"
                    )))
                    }
                };
                let params = ControllerParams {
                    law: LawParams {
                        task,
                        xi,
                        ..LawParams::default()
                    },
                    lambda,
                    phi_on: if task == Task::Pose {
                        PhiOn::Twist {
                            angular_weight: 0.2,
                        }
                    } else {
                        PhiOn::Linear
                    },
                    ..ControllerParams::default_for(&model)
                };
                let tracking = pursuit_sim::live::LiveConfig::for_model(model.clone()).tracking;
                let start = model.neutral_configuration();
                (model, params, tracking, period, start, None)
            }
        };
        if !(period.is_finite() && period > 0.0) {
            return Err(err(format!("period: must be positive, got {period}")));
        }
        let n = model.nq();
        let q0 = match q0 {
            Some(q) => vec_of(&q, "q0", n)?,
            None => start,
        };
        let state = PursuitController::new(&model, params).init(&q0, &vec![0.0; n]);
        Tracker::new(PursuitController::new(&model, params), tracking).map_err(err)?;
        Ok(Controller {
            model,
            params,
            tracking,
            period,
            state,
            tracker: None,
            compensation,
        })
    }

    /// Number of joints.
    #[getter]
    fn dof(&self) -> usize {
        self.model.nq()
    }

    /// Controller period [s].
    #[getter]
    fn period(&self) -> f64 {
        self.period
    }

    /// Restart the program at `q` (and `qd`, default at rest); the estimator starts over.
    #[pyo3(signature = (q, qd=None))]
    fn reset(
        &mut self,
        q: PyArrayLike1<'_, f64, AllowTypeChange>,
        qd: Option<PyArrayLike1<'_, f64, AllowTypeChange>>,
    ) -> PyResult<()> {
        let n = self.model.nq();
        let q = vec_of(&q, "q", n)?;
        let qd = match qd {
            Some(v) => vec_of(&v, "qd", n)?,
            None => vec![0.0; n],
        };
        self.state = PursuitController::new(&self.model, self.params).init(&q, &qd);
        self.tracker = None;
        Ok(())
    }

    /// One tick on the measured joint state (q, qd) and the target's pose, twist and
    /// acceleration (base frame; orientation a 3x3 rotation, for a pose task): a dict with the
    /// joint acceleration `qdd`, the velocity and position program `qd`, `q` after the tick
    /// (period `dt`, default the controller's), `lambda`, `status` ("ok", "saturated",
    /// "near_singular", "fault") and `detail`.
    #[pyo3(signature = (q, qd, position, velocity=None, acceleration=None, orientation=None, angular_velocity=None, angular_acceleration=None, dt=None))]
    #[allow(clippy::too_many_arguments)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
        qd: PyArrayLike1<'py, f64, AllowTypeChange>,
        position: PyArrayLike1<'py, f64, AllowTypeChange>,
        velocity: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
        acceleration: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
        orientation: Option<PyArrayLike2<'py, f64, AllowTypeChange>>,
        angular_velocity: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
        angular_acceleration: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
        dt: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let n = self.model.nq();
        let (mut qa, mut qda) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
        qa[..n].copy_from_slice(&vec_of(&q, "q", n)?);
        qda[..n].copy_from_slice(&vec_of(&qd, "qd", n)?);
        let target = TargetState {
            position: vec3(Some(position), "position")?,
            velocity: vec3(velocity, "velocity")?,
            acceleration: vec3(acceleration, "acceleration")?,
            orientation: rot3(orientation, "orientation")?.unwrap_or_else(Rotation3::identity),
            angular_velocity: vec3(angular_velocity, "angular_velocity")?,
            angular_acceleration: vec3(angular_acceleration, "angular_acceleration")?,
        };
        let dt = dt.unwrap_or(self.period);
        if !(dt.is_finite() && dt > 0.0) {
            return Err(err(format!("dt: must be positive, got {dt}")));
        }
        let ctrl = PursuitController::new(&self.model, self.params);
        let out = ctrl.step(
            &mut self.state,
            &TickInput {
                q: &qa[..n],
                qd: &qda[..n],
                target: &target,
            },
            dt,
        );
        self.output(py, &out)
    }

    /// Give the estimator a camera measurement: its capture time `t` [s] on the caller's
    /// clock (and `arrival`, default `t`), position [m] and optional 3x3 orientation.
    /// Returns what the estimator did with it: "initialised", "accepted", "held" (failed the
    /// outlier gate; the next measurement decides between a manoeuvre and an outlier),
    /// "rejected", "reinitialised", "reacquired", "stale" or "invalid".
    #[pyo3(signature = (t, position, orientation=None, arrival=None))]
    fn measure(
        &mut self,
        t: f64,
        position: PyArrayLike1<'_, f64, AllowTypeChange>,
        orientation: Option<PyArrayLike2<'_, f64, AllowTypeChange>>,
        arrival: Option<f64>,
    ) -> PyResult<&'static str> {
        let arrival = arrival.unwrap_or(t);
        if !t.is_finite() || !arrival.is_finite() || arrival < t {
            return Err(err(format!(
                "t = {t}, arrival = {arrival}: need finite t <= arrival"
            )));
        }
        let m = Measurement {
            t_measured: t,
            t_arrival: arrival,
            position: vec3(Some(position), "position")?,
            orientation: rot3(orientation, "orientation")?,
        };
        let ctrl = PursuitController::new(&self.model, self.params);
        let tracker = Tracker::new(ctrl, self.tracking).map_err(err)?;
        if self.tracker.is_none() {
            self.tracker = Some(tracker.init(&self.state).map_err(err)?);
        }
        let ts = self.tracker.as_mut().ok_or_else(|| err("no estimator"))?;
        let outcome = tracker.measurement(ts, &m);
        Ok(match outcome {
            UpdateOutcome::Initialised => "initialised",
            UpdateOutcome::Accepted => "accepted",
            UpdateOutcome::Rejected => "rejected",
            UpdateOutcome::Reinitialised => "reinitialised",
            UpdateOutcome::Reacquired => "reacquired",
            UpdateOutcome::Held => "held",
            UpdateOutcome::Invalid => "invalid",
            _ => "stale",
        })
    }

    /// One tick at time `t` [s] (the measurements' clock) on the estimate of the target from
    /// the measurements given so far: as `step`, plus `phase` ("waiting", "tracking",
    /// "stopping", "stopped") and the `estimate` position used.
    fn step_estimated<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
        qd: PyArrayLike1<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let n = self.model.nq();
        let q = vec_of(&q, "q", n)?;
        let qd = vec_of(&qd, "qd", n)?;
        if !t.is_finite() {
            return Err(err("t: not finite"));
        }
        let ctrl = PursuitController::new(&self.model, self.params);
        let tracker = Tracker::new(ctrl, self.tracking).map_err(err)?;
        if self.tracker.is_none() {
            self.tracker = Some(tracker.init(&self.state).map_err(err)?);
        }
        let ts = self.tracker.as_mut().ok_or_else(|| err("no estimator"))?;
        let tick = tracker.step(&mut self.state, ts, t, &q, &qd, self.period);
        let d = self.output(py, &tick.out)?;
        d.set_item("phase", tick.phase.as_str())?;
        let p = tick.estimate.target.position;
        d.set_item("estimate", vec![p.x, p.y, p.z].into_pyarray(py))?;
        Ok(d)
    }
}
