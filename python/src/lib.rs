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

pub(crate) fn err(e: impl std::fmt::Display) -> PyErr {
    Error::new_err(e.to_string().replace('\n', " "))
}

pub(crate) fn vec_of(a: &PyReadonlyArray1<f64>, what: &str, n: usize) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = a.as_array().iter().copied().collect();
    if v.len() != n {
        return Err(err(format!("{what}: expected {n} values, got {}", v.len())));
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(err(format!("{what}: {x} is not finite")));
    }
    Ok(v)
}

pub(crate) fn vec3(
    a: Option<PyArrayLike1<f64, AllowTypeChange>>,
    what: &str,
) -> PyResult<Vector3<f64>> {
    match a {
        None => Ok(Vector3::zeros()),
        Some(a) => Ok(Vector3::from_column_slice(&vec_of(&a, what, 3)?)),
    }
}

pub(crate) fn rot3(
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

mod controller;
mod robot;
mod runs;

use controller::Controller;
use robot::Robot;
use runs::{identify, run, scenario_of, tune};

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
