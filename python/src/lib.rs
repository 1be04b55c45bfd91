//! `pursuit._native`: the Python bindings of pursuit (PyO3 + numpy). The public Python API is
//! the `pursuit` package (`python/pursuit/__init__.py`), which wraps these. Every error leaves
//! as `pursuit.Error` (a `ValueError`) carrying the CLI's one-line message.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, Vector3};
use numpy::ndarray::{Array1, Array2};
use numpy::{AllowTypeChange, IntoPyArray, PyArray2, PyArrayLike1, PyArrayLike2, PyReadonlyArray1};
use pursuit_core::control::controller::{
    ControllerParams, ControllerState, PhiOn, PursuitController, TickInput, TickOutput, TickStatus,
};
use pursuit_core::control::lambda::{AdaptiveParams, LambdaPolicy};
use pursuit_core::control::law::{LawParams, Task};
use pursuit_core::control::tracking::{Tracker, TrackingParams, TrackingState};
use pursuit_core::estimator::{Measurement, UpdateOutcome};
use pursuit_core::math::iso_from_xyz_rpy;
use pursuit_core::stability::{recommend, Hold, LoopParams, Requirements, Servo2, Timing};
use pursuit_core::{kinematics, ChainSpec, Data, LockedJoint, Model, TargetState, MAX_DOF};
use pursuit_sim::output::{trace_columns, trace_values};
use pursuit_sim::scenario::{LoadOptions, Mode, Scenario};
use pursuit_sim::sim::{self, Sample, TraceSink};
use pursuit_sim::sweep::{run_scenario_text, SweepSpec};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

create_exception!(
    _native,
    Error,
    PyValueError,
    "A pursuit error: bad input (file, line, key and what is wrong) or a failed run."
);

fn err(e: impl std::fmt::Display) -> PyErr {
    Error::new_err(e.to_string().replace('\n', " "))
}

fn vec_of(a: &PyReadonlyArray1<f64>, what: &str, n: usize) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = a.as_array().iter().copied().collect();
    if v.len() != n {
        return Err(err(format!("{what}: expected {n} values, got {}", v.len())));
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(err(format!("{what}: {x} is not finite")));
    }
    Ok(v)
}

fn vec3(a: Option<PyArrayLike1<f64, AllowTypeChange>>, what: &str) -> PyResult<Vector3<f64>> {
    match a {
        None => Ok(Vector3::zeros()),
        Some(a) => Ok(Vector3::from_column_slice(&vec_of(&a, what, 3)?)),
    }
}

fn rot3(
    a: Option<PyArrayLike2<f64, AllowTypeChange>>,
    what: &str,
) -> PyResult<Option<Rotation3<f64>>> {
    let Some(a) = a else { return Ok(None) };
    let m = a.as_array();
    if m.shape() != [3, 3] {
        return Err(err(format!(
            "{what}: expected a 3x3 rotation matrix, got {:?}",
            m.shape()
        )));
    }
    let r = Matrix3::from_fn(|i, j| m[[i, j]]);
    let orth = (r.transpose() * r - Matrix3::identity()).norm();
    if !orth.is_finite() || orth > 1e-6 || r.determinant() < 0.0 {
        return Err(err(format!(
            "{what}: not a rotation matrix (|RᵀR − I| = {orth:.2e})"
        )));
    }
    Ok(Some(Rotation3::from_matrix_unchecked(r)))
}

/// A robot model: a preset, a URDF file or a DH table, cut to a chain.
#[pyclass(module = "pursuit._native")]
struct Robot {
    model: Model,
    /// The kinematics workspace, reused by every call.
    data: Data,
}

#[pymethods]
impl Robot {
    /// Load `spec` (as the CLI's ROBOT): a preset name (`kr30-3`, `kr30-3-transport`), a URDF
    /// path or a DH TOML path; `tip` the chain's tip link (URDF), `lock` {joint: value} held
    /// fixed, `tool` the tool offset from the tip: (x, y, z[, roll, pitch, yaw]) [m, rad],
    /// `base` the chain's base link (URDF; default the root).
    #[staticmethod]
    #[pyo3(signature = (spec, tip=None, lock=None, tool=None, base=None))]
    fn load(
        spec: &str,
        tip: Option<String>,
        lock: Option<std::collections::BTreeMap<String, f64>>,
        tool: Option<Vec<f64>>,
        base: Option<String>,
    ) -> PyResult<Robot> {
        let mut chain = ChainSpec {
            base,
            tip,
            ..ChainSpec::default()
        };
        if let Some(t) = tool {
            if (t.len() != 3 && t.len() != 6) || t.iter().any(|x| !x.is_finite()) {
                return Err(err(format!(
                    "tool: expected 3 or 6 finite values (x, y, z[, roll, pitch, yaw]), got {t:?}"
                )));
            }
            let rpy = if t.len() == 6 {
                [t[3], t[4], t[5]]
            } else {
                [0.0; 3]
            };
            chain.tip_from_tool = Some(iso_from_xyz_rpy([t[0], t[1], t[2]], rpy));
        }
        for (name, value) in lock.unwrap_or_default() {
            if !value.is_finite() {
                return Err(err(format!("lock: {name} = {value} is not finite")));
            }
            chain.locked.push(LockedJoint { name, value });
        }
        let model = Model::load(spec, &chain).map_err(err)?;
        let data = Data::new(&model);
        Ok(Robot { model, data })
    }

    /// Number of movable joints.
    #[getter]
    fn dof(&self) -> usize {
        self.model.nq()
    }

    /// Model name.
    #[getter]
    fn name(&self) -> String {
        self.model.name.clone()
    }

    /// The movable joints' names, in chain order.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.model.joints().iter().map(|j| j.name.clone()).collect()
    }

    /// {"position": (n, 2) [lower, upper] (±inf: none), "velocity": (n,), "acceleration":
    /// (n,)} (inf: none) in rad, rad/s, rad/s² (m, m/s, m/s² for prismatic joints).
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let j = self.model.joints();
        let n = j.len();
        let mut pos = Array2::<f64>::zeros((n, 2));
        for (i, jt) in j.iter().enumerate() {
            let [lo, hi] = jt
                .position_limits
                .unwrap_or([f64::NEG_INFINITY, f64::INFINITY]);
            pos[[i, 0]] = lo;
            pos[[i, 1]] = hi;
        }
        let vel = Array1::from_iter(j.iter().map(|x| x.max_velocity.unwrap_or(f64::INFINITY)));
        let acc = Array1::from_iter(
            j.iter()
                .map(|x| x.max_acceleration.unwrap_or(f64::INFINITY)),
        );
        let d = PyDict::new(py);
        d.set_item("position", pos.into_pyarray(py))?;
        d.set_item("velocity", vel.into_pyarray(py))?;
        d.set_item("acceleration", acc.into_pyarray(py))?;
        Ok(d)
    }

    /// The tool pose (4, 4) `base_from_tool`, J (6, n) and J̇ (6, n) (rows vx vy vz wx wy wz,
    /// base axes, at the tool point), as `pursuit kinematics --json`.
    #[pyo3(signature = (q, qd=None))]
    #[allow(clippy::type_complexity)]
    fn kinematics<'py>(
        &mut self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
        qd: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        let n = self.model.nq();
        let q = vec_of(&q, "q", n)?;
        let qd = match qd {
            Some(v) => vec_of(&v, "qd", n)?,
            None => vec![0.0; n],
        };
        let data = &mut self.data;
        kinematics(&self.model, data, &q, &qd).map_err(err)?;
        let t = data.world_from_tool().to_homogeneous();
        let pose = Array2::from_shape_fn((4, 4), |(r, c)| t[(r, c)]);
        let j = Array2::from_shape_fn((6, n), |(r, c)| data.jacobian()[(r, c)]);
        let jd = Array2::from_shape_fn((6, n), |(r, c)| data.jacobian_dot()[(r, c)]);
        Ok((
            pose.into_pyarray(py),
            j.into_pyarray(py),
            jd.into_pyarray(py),
        ))
    }

    fn __repr__(&self) -> String {
        format!(
            "Robot({:?}, dof={}, base={:?})",
            self.model.name,
            self.model.nq(),
            self.model.base_link
        )
    }
}

/// A scenario from a path (an existing file) or TOML text.
fn scenario_of(scenario: &str) -> PyResult<Scenario> {
    let path = Path::new(scenario);
    if !scenario.contains('\n') && (path.is_file() || scenario.ends_with(".toml")) {
        return Scenario::from_file(path).map_err(err);
    }
    let opts = LoadOptions {
        base_dir: std::env::current_dir().unwrap_or_default(),
    };
    Scenario::from_str(scenario, "<scenario>", "scenario", &opts).map_err(err)
}

/// The columns of trace.csv, collected as numbers (the CSV's empty cells are NaN).
struct Columns {
    names: Vec<String>,
    rows: Vec<f64>,
    n: usize,
    pose: bool,
}

impl TraceSink for Columns {
    fn begin(&mut self, model: &Model, pose_task: bool) -> std::io::Result<()> {
        self.n = model.nq();
        self.pose = pose_task;
        self.names = trace_columns(self.n, pose_task);
        Ok(())
    }

    fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        // As trace.csv: a value that is not finite is undefined (an empty cell there, NaN here).
        let rows = &mut self.rows;
        trace_values(s, self.n, self.pose, |v| {
            rows.push(if v.is_finite() { v } else { f64::NAN })
        });
        Ok(())
    }
}

/// Run a scenario (path or TOML text): (summary as JSON text, trace column names, trace
/// (rows, columns)). The GIL is released while it runs.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn run<'py>(
    py: Python<'py>,
    scenario: &str,
) -> PyResult<(String, Vec<String>, Bound<'py, PyArray2<f64>>)> {
    let sc = scenario_of(scenario)?;
    let (summary, cols) = py
        .detach(|| {
            let mut cols = Columns {
                names: Vec::new(),
                rows: Vec::new(),
                n: 0,
                pose: false,
            };
            sim::run(&sc, &mut cols).map(|s| (s, cols))
        })
        .map_err(err)?;
    let json = serde_json::to_string(&summary).map_err(err)?;
    let width = cols.names.len().max(1);
    let data = Array2::from_shape_vec((cols.rows.len() / width, width), cols.rows).map_err(err)?;
    Ok((json, cols.names, data.into_pyarray(py)))
}

/// `pursuit tune --json` as JSON text.
#[pyfunction]
#[pyo3(signature = (t, zeta, xi=0.8, period=None, delay=None, hold=None, min_damping=0.5, settle_time=None, settle_band=0.02))]
#[allow(clippy::too_many_arguments)]
fn tune(
    t: Vec<f64>,
    zeta: Vec<f64>,
    xi: f64,
    period: Option<f64>,
    delay: Option<i64>,
    hold: Option<String>,
    min_damping: f64,
    settle_time: Option<f64>,
    settle_band: f64,
) -> PyResult<String> {
    if zeta.len() != 1 && zeta.len() != t.len() {
        return Err(err(format!(
            "zeta: expected 1 or {} values (one per T), got {}",
            t.len(),
            zeta.len()
        )));
    }
    let drives = t
        .iter()
        .enumerate()
        .map(|(i, &t)| Servo2 {
            t,
            zeta: zeta[if zeta.len() == 1 { 0 } else { i }],
        })
        .collect();
    let hold = hold
        .as_deref()
        .map(str::parse::<Hold>)
        .transpose()
        .map_err(err)?;
    let timing = Timing::from_options(period.unwrap_or(0.0), delay, hold).map_err(err)?;
    if timing == Timing::Continuous && hold.is_some() {
        return Err(err("hold needs period (a discrete controller)"));
    }
    let p = LoopParams { drives, xi, timing };
    p.validate().map_err(err)?;
    let req = Requirements {
        min_damping,
        settle_time,
        settle_band,
    };
    let r = recommend(&p, &req).map_err(err)?;
    Ok(pursuit_sim::tune_report::report_json(&p, &r).to_string())
}

/// `pursuit identify --json` as JSON text, for a response given as arrays: `t` (n), `cmd` and
/// `q` (n × joints, or n for one joint).
#[pyfunction]
#[pyo3(signature = (t, cmd, q, names=None, hold="zoh", max_delay=0.1))]
fn identify(
    t: Vec<f64>,
    cmd: Vec<Vec<f64>>,
    q: Vec<Vec<f64>>,
    names: Option<Vec<String>>,
    hold: &str,
    max_delay: f64,
) -> PyResult<String> {
    use pursuit_sim::identify::{identify, report_json, IdentifyOptions, Response};
    let hold = hold.parse().map_err(err)?;
    if !(max_delay.is_finite() && (0.0..=10.0).contains(&max_delay)) {
        return Err(err("max_delay: expected a value in [0, 10] s"));
    }
    let joints = cmd.first().map_or(0, Vec::len);
    if cmd.len() != t.len() || q.len() != t.len() {
        return Err(err(format!(
            "t has {} samples, cmd {}, q {}",
            t.len(),
            cmd.len(),
            q.len()
        )));
    }
    if joints == 0 || cmd.iter().chain(&q).any(|r| r.len() != joints) {
        return Err(err(
            "cmd and q: expected n × joints arrays of the same shape",
        ));
    }
    if let Some(i) = t
        .iter()
        .chain(cmd.iter().flatten())
        .chain(q.iter().flatten())
        .position(|v| !v.is_finite())
    {
        return Err(err(format!(
            "value {i} (t, then cmd, then q, row-major) is not finite"
        )));
    }
    if let Some(i) = t.windows(2).position(|w| w[1] <= w[0]) {
        return Err(err(format!(
            "t[{}] = {} does not increase",
            i + 1,
            t[i + 1]
        )));
    }
    if t.len() < pursuit_sim::identify::MIN_SAMPLES {
        return Err(err(format!("too few samples: {}", t.len())));
    }
    let names = match names {
        Some(n) if n.len() == joints => n,
        Some(n) => return Err(err(format!("names: {} for {joints} joints", n.len()))),
        None => (1..=joints).map(|j| format!("q{j}")).collect(),
    };
    let col = |m: &Vec<Vec<f64>>, j: usize| m.iter().map(|r| r[j]).collect::<Vec<_>>();
    let resp = Response {
        columns: (0..joints)
            .map(|j| {
                (
                    (j + 2, format!("cmd{}", j + 1)),
                    (j + 2 + joints, names[j].clone()),
                )
            })
            .collect(),
        cmd: (0..joints).map(|j| col(&cmd, j)).collect(),
        q: (0..joints).map(|j| col(&q, j)).collect(),
        names,
        t,
        rsi_log: false,
    };
    let opts = IdentifyOptions { hold, max_delay };
    let fits = identify(&resp, "arrays", &opts).map_err(err)?;
    Ok(report_json("arrays", &fits).to_string())
}

fn status_name(s: &TickStatus) -> (&'static str, Option<String>) {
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
struct Controller {
    model: Model,
    params: ControllerParams,
    tracking: TrackingParams,
    period: f64,
    state: ControllerState,
    tracker: Option<TrackingState>,
}

impl Controller {
    fn output<'py>(&self, py: Python<'py>, out: &TickOutput) -> PyResult<Bound<'py, PyDict>> {
        let n = self.model.nq();
        let d = PyDict::new(py);
        d.set_item("qdd", out.qdd[..n].to_vec().into_pyarray(py))?;
        d.set_item("qd", out.qd_program[..n].to_vec().into_pyarray(py))?;
        d.set_item("q", out.q_program[..n].to_vec().into_pyarray(py))?;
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
        let (model, params, tracking, period, start) = match scenario {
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
                    Some(m) => m.tracking,
                    None => pursuit_sim::live::LiveConfig::for_model(model.clone()).tracking,
                };
                (model, sc.controller, tracking, period, sc.q0.clone())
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
                (model, params, tracking, period, start)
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

/// A sweep's plan: (the base scenario's directory, every run's scenario text).
#[pyfunction]
fn sweep_plan(spec: &str) -> PyResult<(String, Vec<String>)> {
    let plan = SweepSpec::from_file(Path::new(spec))
        .and_then(|s| s.plan())
        .map_err(err)?;
    plan.check().map_err(err)?;
    Ok((
        plan.base_dir().display().to_string(),
        plan.runs.into_iter().map(|r| r.scenario).collect(),
    ))
}

/// Run one scenario text (a sweep run) without a trace: its summary as JSON text. The GIL is
/// released while it runs.
#[pyfunction]
fn run_summary(py: Python<'_>, scenario: &str, base_dir: &str) -> PyResult<String> {
    let dir = PathBuf::from(base_dir);
    let s = py
        .detach(|| run_scenario_text(scenario, "sweep run", &dir))
        .map_err(err)?;
    serde_json::to_string(&s).map_err(err)
}

/// The sweep's table (CSV text) from the runs' summaries (JSON texts, in run order).
#[pyfunction]
fn sweep_table(spec: &str, summaries: Vec<String>) -> PyResult<String> {
    let plan = SweepSpec::from_file(Path::new(spec))
        .and_then(|s| s.plan())
        .map_err(err)?;
    let parsed = summaries
        .iter()
        .map(|s| serde_json::from_str(s).map_err(err))
        .collect::<PyResult<Vec<serde_json::Value>>>()?;
    plan.table_csv(&parsed).map_err(err)
}

/// Run a whole sweep on this machine (rayon, `threads` workers, default all cores): the table
/// as CSV text, the same as `pursuit sweep`'s results.csv. The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (spec, threads=None))]
fn sweep_local(py: Python<'_>, spec: &str, threads: Option<usize>) -> PyResult<String> {
    let plan = SweepSpec::from_file(Path::new(spec))
        .and_then(|s| s.plan())
        .map_err(err)?;
    let scenarios = plan.load().map_err(err)?;
    if threads == Some(0) {
        return Err(err("threads: must be at least 1"));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .map_err(err)?;
    let summaries = py
        .detach(|| pool.install(|| plan.run_all(&scenarios, || {})))
        .map_err(err)?;
    plan.table_csv(&summaries).map_err(err)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("Error", m.py().get_type::<Error>())?;
    m.add_class::<Robot>()?;
    m.add_class::<Controller>()?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(tune, m)?)?;
    m.add_function(wrap_pyfunction!(identify, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_plan, m)?)?;
    m.add_function(wrap_pyfunction!(run_summary, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_table, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_local, m)?)?;
    Ok(())
}
