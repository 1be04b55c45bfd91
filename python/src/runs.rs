//! One scenario run (columns as numpy arrays), the stability tuning and the drive identification.

#[allow(unused_imports)]
use super::*;

/// A scenario from a path (an existing file) or TOML text.
pub(crate) fn scenario_of(scenario: &str) -> PyResult<Scenario> {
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
pub(crate) struct Columns {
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
pub(crate) fn run<'py>(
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
pub(crate) fn tune(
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
pub(crate) fn identify(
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
