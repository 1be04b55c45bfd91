//! The runs of a sweep: the design expanded into scenario texts, run on rayon, and the table.

#[allow(unused_imports)]
use super::*;

impl SweepSpec {
    /// Read a sweep file.
    pub fn from_file(path: &Path) -> Result<SweepSpec, SweepError> {
        let source = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| SweepError::Spec {
            path: source.clone(),
            message: format!("cannot read: {e}"),
        })?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        SweepSpec::from_str(&text, &source, &dir)
    }

    /// Parse a sweep from TOML text; `source` names it in errors, `dir` resolves `base`.
    pub fn from_str(text: &str, source: &str, dir: &Path) -> Result<SweepSpec, SweepError> {
        let err = |message: String| spec_err(source, message);
        let f: SpecFile = toml::from_str(text).map_err(|e| {
            let (line, message) = pursuit_core::toml_error_context(text, &e);
            err(if line > 0 {
                format!("line {line}: {message}")
            } else {
                message
            })
        })?;
        if let Some(m) = &f.metric {
            let field = m.split('.').next().unwrap_or_default();
            if !crate::sim::Summary::FIELDS.contains(&field) {
                return Err(err(format!(
                    "metric: '{m}' is not a field of summary.json (e.g. phi_rise_deg, \
                     rms_error_after_settle_m, settle_time_s: docs/scenario.md, summary.json)"
                )));
            }
        }
        let (base_path, base) = read_base(&f.base, dir, source)?;
        let design = design(&f.design, source)?;
        if f.axis.is_empty() {
            return Err(err("[[axis]]: a sweep needs at least one axis".into()));
        }
        let mut axes = Vec::with_capacity(f.axis.len());
        for (i, a) in f.axis.into_iter().enumerate() {
            let axis = axis(i, a, design, &axes, source)?;
            axes.push(axis);
        }
        if let Design::Grid = design {
            let total = axes.iter().try_fold(1usize, |acc, a| {
                acc.checked_mul(a.values.as_ref().map_or(a.steps, Vec::len))
            });
            match total {
                Some(t) if t <= MAX_RUNS => {}
                _ => {
                    return Err(err(format!(
                        "the grid has more than {MAX_RUNS} runs: use fewer values"
                    )))
                }
            }
        }
        Ok(SweepSpec {
            source: source.to_string(),
            base_path,
            base,
            metric: f.metric,
            design,
            axes,
        })
    }

    /// Expand the design into runs (their scenario texts; not yet checked).
    pub fn plan(&self) -> Result<SweepPlan, SweepError> {
        let combos: Vec<Vec<toml::Value>> = match self.design {
            Design::Grid => {
                let lists: Vec<Vec<toml::Value>> = self.axes.iter().map(grid_values).collect();
                let mut out = vec![Vec::new()];
                for list in &lists {
                    out = out
                        .into_iter()
                        .flat_map(|prefix| {
                            list.iter().map(move |v| {
                                let mut p = prefix.clone();
                                p.push(v.clone());
                                p
                            })
                        })
                        .collect();
                }
                out
            }
            Design::Random { samples, seed } => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                (0..samples)
                    .map(|_| self.axes.iter().map(|a| draw(a, &mut rng)).collect())
                    .collect()
            }
        };
        let runs = combos
            .into_iter()
            .enumerate()
            .map(|(index, values)| {
                let mut doc = self.base.clone();
                for (a, v) in self.axes.iter().zip(&values) {
                    set_key(&mut doc, &a.key, v.clone()).map_err(|m| SweepError::Spec {
                        path: self.source.clone(),
                        message: format!("[[axis]] {}: {m}", a.key),
                    })?;
                }
                let scenario = toml::to_string(&doc).map_err(|e| SweepError::Spec {
                    path: self.source.clone(),
                    message: format!("cannot write run {index}'s scenario: {e}"),
                })?;
                Ok(SweepRun {
                    index,
                    values,
                    scenario,
                })
            })
            .collect::<Result<Vec<_>, SweepError>>()?;
        Ok(SweepPlan {
            spec: self.clone(),
            runs,
        })
    }
}

pub(super) fn scalar(v: &toml::Value) -> bool {
    match v {
        toml::Value::Float(f) => f.is_finite(),
        toml::Value::Integer(_) | toml::Value::String(_) | toml::Value::Boolean(_) => true,
        _ => false,
    }
}

pub(super) fn number(x: f64, integer: bool) -> toml::Value {
    if integer {
        toml::Value::Integer(x.round() as i64)
    } else {
        toml::Value::Float(x)
    }
}

pub(super) fn grid_values(a: &Axis) -> Vec<toml::Value> {
    if let Some(v) = &a.values {
        return v.clone();
    }
    let (lo, hi) = a.range.unwrap_or((0.0, 0.0));
    let n = (a.steps - 1) as f64;
    (0..a.steps)
        .map(|i| {
            let k = i as f64;
            // A weighted mean of the ends: exact at both, decimal steps print as typed.
            number((lo * (n - k) + hi * k) / n, a.integer)
        })
        .collect()
}

pub(super) fn draw(a: &Axis, rng: &mut ChaCha8Rng) -> toml::Value {
    if let Some(v) = &a.values {
        return v[rng.random_range(0..v.len())].clone();
    }
    let (lo, hi) = a.range.unwrap_or((0.0, 0.0));
    let u: f64 = rng.random();
    number(lo + u * (hi - lo), a.integer)
}

/// Set the dotted `key` in `doc` to `value`, creating tables on the way.
pub(super) fn set_key(doc: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    let (last, path) = parts.split_last().ok_or("empty key")?;
    let mut table = doc;
    for (i, p) in path.iter().enumerate() {
        let entry = table
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        table = match entry {
            toml::Value::Table(t) => t,
            other => {
                return Err(format!(
                    "'{}' is a {} in the base scenario, not a table",
                    parts[..=i].join("."),
                    other.type_str()
                ))
            }
        };
    }
    if let Some(old) = table.get(*last) {
        if matches!(old, toml::Value::Table(_) | toml::Value::Array(_)) {
            return Err(format!(
                "is a {} in the base scenario: an axis sets one value",
                old.type_str()
            ));
        }
    }
    table.insert(last.to_string(), value);
    Ok(())
}

/// A trace sink that keeps nothing (a sweep needs only the summaries).
pub(super) struct Discard;

impl TraceSink for Discard {
    fn sample(&mut self, _: &Sample) -> std::io::Result<()> {
        Ok(())
    }
}

/// Errors of [`run_scenario_text`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TextRunError {
    /// The scenario does not load.
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] sim::SimError),
}

/// Load and run one scenario text (a sweep run, or any scenario) without a trace: its
/// summary. `base_dir` resolves the scenario's relative paths.
pub fn run_scenario_text(
    text: &str,
    source: &str,
    base_dir: &Path,
) -> Result<Summary, TextRunError> {
    let opts = LoadOptions {
        base_dir: base_dir.to_path_buf(),
    };
    let scenario = Scenario::from_str(text, source, "sweep", &opts)?;
    Ok(sim::run(&scenario, &mut Discard)?)
}

impl SweepPlan {
    /// The base scenario's directory (for its relative paths).
    pub fn base_dir(&self) -> PathBuf {
        self.spec
            .base_path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default()
    }

    /// `key = value, ...` of a run.
    pub fn describe(&self, run: &SweepRun) -> String {
        self.spec
            .axes
            .iter()
            .zip(&run.values)
            .map(|(a, v)| format!("{} = {v}", a.key))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Load every run's scenario (validation before anything runs): the scenarios in run
    /// order, or the first error.
    pub fn load(&self) -> Result<Vec<Scenario>, SweepError> {
        let dir = self.base_dir();
        self.runs
            .par_iter()
            .map(|r| {
                let opts = LoadOptions {
                    base_dir: dir.clone(),
                };
                Scenario::from_str(&r.scenario, "scenario", "sweep", &opts)
                    .map_err(|e| self.run_error(r, e.message))
            })
            .collect()
    }

    /// [`SweepPlan::load`] for its verdict only (an executor that loads each run itself).
    pub fn check(&self) -> Result<(), SweepError> {
        self.load().map(drop)
    }

    pub(super) fn run_error(&self, r: &SweepRun, message: String) -> SweepError {
        SweepError::Run {
            path: self.spec.source.clone(),
            run: r.index,
            values: self.describe(r),
            message,
        }
    }

    /// Run the runs' `scenarios` (from [`SweepPlan::load`]) on the current rayon pool (`done` is
    /// called after each): the summaries as JSON objects, in run order whatever the number of
    /// threads.
    pub fn run_all(
        &self,
        scenarios: &[Scenario],
        done: impl Fn() + Sync,
    ) -> Result<Vec<Json>, SweepError> {
        self.runs
            .par_iter()
            .zip(scenarios)
            .map(|(r, sc)| {
                let s = sim::run(sc, &mut Discard).map_err(|e| self.run_error(r, e.to_string()))?;
                done();
                serde_json::to_value(&s).map_err(|e| self.run_error(r, e.to_string()))
            })
            .collect()
    }

    /// The table as CSV: `run`, the axes, then every summary field (nested ones dotted, in
    /// first-seen order; `wall_time_s` left out). Numbers in shortest round-trip form; an
    /// undefined value (JSON null) is an empty cell.
    pub fn table_csv(&self, summaries: &[Json]) -> Result<String, SweepError> {
        if summaries.len() != self.runs.len() {
            return Err(SweepError::Spec {
                path: self.spec.source.clone(),
                message: format!("{} summaries for {} runs", summaries.len(), self.runs.len()),
            });
        }
        let flat: Vec<Vec<(String, String)>> = summaries
            .iter()
            .map(|s| {
                let mut out = Vec::new();
                flatten("", s, &mut out);
                out.retain(|(k, _)| k != "wall_time_s");
                out
            })
            .collect();
        let mut columns: Vec<String> = Vec::new();
        for row in &flat {
            for (k, _) in row {
                if !columns.contains(k) {
                    columns.push(k.clone());
                }
            }
        }
        let mut w = csv::Writer::from_writer(Vec::new());
        let csv_err = |e: csv::Error| SweepError::Spec {
            path: self.spec.source.clone(),
            message: e.to_string(),
        };
        let mut header = vec!["run".to_string()];
        header.extend(self.spec.axes.iter().map(|a| a.key.clone()));
        header.extend(columns.iter().cloned());
        w.write_record(&header).map_err(csv_err)?;
        for (r, row) in self.runs.iter().zip(&flat) {
            let mut rec = vec![r.index.to_string()];
            rec.extend(r.values.iter().map(toml_cell));
            for c in &columns {
                rec.push(
                    row.iter()
                        .find(|(k, _)| k == c)
                        .map_or(String::new(), |(_, v)| v.clone()),
                );
            }
            w.write_record(&rec).map_err(csv_err)?;
        }
        let bytes = w.into_inner().map_err(|e| SweepError::Spec {
            path: self.spec.source.clone(),
            message: e.to_string(),
        })?;
        Ok(String::from_utf8_lossy(&bytes).into_owned())
    }

    /// The plotted metric per run (`None` where the summary has no number for it).
    pub fn metric_values(&self, summaries: &[Json]) -> Option<(String, Vec<Option<f64>>)> {
        let m = self.spec.metric.clone()?;
        let vals = summaries
            .iter()
            .map(|s| {
                m.split('.')
                    .try_fold(s, |v, k| v.get(k))
                    .and_then(Json::as_f64)
            })
            .collect();
        Some((m, vals))
    }
}

pub(super) fn toml_cell(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Float(f) => format!("{f}"),
        other => other.to_string(),
    }
}

pub(super) fn flatten(prefix: &str, v: &Json, out: &mut Vec<(String, String)>) {
    match v {
        Json::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, x, out);
            }
        }
        Json::Null => out.push((prefix.to_string(), String::new())),
        Json::String(s) => out.push((prefix.to_string(), s.clone())),
        Json::Number(n) => out.push((
            prefix.to_string(),
            n.as_f64().map_or(n.to_string(), |f| {
                if n.is_f64() {
                    format!("{f}")
                } else {
                    n.to_string()
                }
            }),
        )),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}
