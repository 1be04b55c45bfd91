//! Parameter sweeps: a base scenario plus axes over any of its keys, expanded into runs (a grid
//! or a seeded random design), run in parallel, gathered into one table.
//!
//! A sweep file (TOML; `docs/python.md` has the full format):
//!
//! ```toml
//! base = "paper.toml"                 # the base scenario, relative to this file
//! metric = "rms_error_after_settle_m" # the summary field the plot shows (optional)
//! [design]
//! kind = "grid"                       # or "random" (with samples = N, seed = S)
//! [[axis]]
//! key = "controller.lambda.max"       # a dotted scenario key
//! values = [8.0, 10.0, 12.0]          # or range = [lo, hi] with steps = N (grid)
//! [[axis]]
//! key = "drive.T"
//! range = [0.018, 0.036]
//! steps = 3
//! ```
//!
//! Every run is the base scenario's TOML with the axis values set at their keys, loaded and
//! validated like a scenario file before anything runs ([`SweepPlan::check`]). The table has a
//! `run` column, one column per axis and one per summary field (nested fields dotted, the run's
//! `wall_time_s` left out): the same sweep gives the same table whatever the number of threads,
//! and whatever executes the runs (the Python package's Ray executor builds it with
//! [`SweepPlan::table_csv`] from the same summaries).

use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::Value as Json;

use crate::scenario::{LoadOptions, Scenario};
use crate::sim::{self, Sample, Summary, TraceSink};

/// At most this many runs in one sweep.
pub const MAX_RUNS: usize = 1_000_000;

/// Errors of a sweep: the file, the key and what is wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// The sweep file is wrong.
    #[error("{path}: {message}")]
    Spec {
        /// Sweep file.
        path: String,
        /// What is wrong (naming the key).
        message: String,
    },
    /// One run's scenario does not load.
    #[error("{path}: run {run} ({values}): {message}")]
    Run {
        /// Sweep file.
        path: String,
        /// Run number (from 0).
        run: usize,
        /// Its axis values, `key = value, ...`.
        values: String,
        /// The scenario error.
        message: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    base: String,
    #[serde(default)]
    metric: Option<String>,
    #[serde(default)]
    design: DesignFile,
    #[serde(default)]
    axis: Vec<AxisFile>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct DesignFile {
    #[serde(default)]
    kind: Option<String>,
    #[serde(default)]
    samples: Option<usize>,
    #[serde(default)]
    seed: Option<u64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisFile {
    key: String,
    #[serde(default)]
    values: Option<Vec<toml::Value>>,
    #[serde(default)]
    range: Option<Vec<f64>>,
    #[serde(default)]
    steps: Option<usize>,
    #[serde(default)]
    integer: bool,
}

/// How the runs are chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Design {
    /// Every combination of the axes' values (the last axis varies fastest).
    Grid,
    /// `samples` runs, each axis drawn independently (uniform in its range, or one of its
    /// values), from a ChaCha8 generator seeded with `seed`.
    Random {
        /// Number of runs.
        samples: usize,
        /// Seed.
        seed: u64,
    },
}

/// One axis of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Dotted scenario key (`controller.lambda.max`).
    pub key: String,
    /// Explicit values (grid: all of them; random: one drawn per run).
    pub values: Option<Vec<toml::Value>>,
    /// Range `[lo, hi]` (grid: `steps` evenly spaced values; random: uniform).
    pub range: Option<(f64, f64)>,
    /// Grid steps over the range (≥ 2).
    pub steps: usize,
    /// Round the range's values to integers (e.g. `measurement.seed`).
    pub integer: bool,
}

/// A parsed sweep file.
#[derive(Debug, Clone)]
pub struct SweepSpec {
    /// Sweep file (for messages).
    pub source: String,
    /// The base scenario's file.
    pub base_path: PathBuf,
    base: toml::Table,
    /// The plotted summary field.
    pub metric: Option<String>,
    /// How runs are chosen.
    pub design: Design,
    /// The axes.
    pub axes: Vec<Axis>,
}

/// One run of a sweep: its axis values and scenario text.
#[derive(Debug, Clone)]
pub struct SweepRun {
    /// Run number (from 0).
    pub index: usize,
    /// One value per axis.
    pub values: Vec<toml::Value>,
    /// The base scenario with the values set (TOML).
    pub scenario: String,
}

/// The runs of a sweep, ready to run.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    /// The sweep.
    pub spec: SweepSpec,
    /// The runs, in order.
    pub runs: Vec<SweepRun>,
}

/// An error of the sweep file `source`.
fn spec_err(source: &str, message: String) -> SweepError {
    SweepError::Spec {
        path: source.to_string(),
        message,
    }
}

/// The base scenario (`base`, relative to `dir`): its path and its table.
fn read_base(base: &str, dir: &Path, source: &str) -> Result<(PathBuf, toml::Table), SweepError> {
    let err = |message: String| spec_err(source, message);
    let base_path = {
        let p = Path::new(base);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            dir.join(p)
        }
    };
    let base_text = std::fs::read_to_string(&base_path)
        .map_err(|e| err(format!("base: {}: cannot read: {e}", base_path.display())))?;
    let base: toml::Table = toml::from_str(&base_text).map_err(|e| {
        err(format!(
            "base: {}: {}",
            base_path.display(),
            pursuit_core::toml_error_context(&base_text, &e).1
        ))
    })?;
    Ok((base_path, base))
}

/// `[design]`: a grid, or `samples` random runs from `seed`.
fn design(d: &DesignFile, source: &str) -> Result<Design, SweepError> {
    let err = |message: String| spec_err(source, message);
    match d.kind.as_deref() {
        None | Some("grid") => {
            if d.samples.is_some() || d.seed.is_some() {
                return Err(err(
                    "[design] samples, seed: only for kind = \"random\"".into()
                ));
            }
            Ok(Design::Grid)
        }
        Some("random") => {
            let samples = d
                .samples
                .ok_or_else(|| err("[design] samples: needed for kind = \"random\"".into()))?;
            if samples == 0 || samples > MAX_RUNS {
                return Err(err(format!(
                    "[design] samples: must be in 1..={MAX_RUNS}, got {samples}"
                )));
            }
            Ok(Design::Random {
                samples,
                seed: d.seed.unwrap_or(0),
            })
        }
        Some(k) => Err(err(format!(
            "[design] kind: '{k}': expected \"grid\" or \"random\""
        ))),
    }
}

/// The `i`-th `[[axis]]` (0-based), after the axes `before`.
fn axis(
    i: usize,
    a: AxisFile,
    design: Design,
    before: &[Axis],
    source: &str,
) -> Result<Axis, SweepError> {
    let at = |m: &str| spec_err(source, format!("[[axis]] #{} ({}): {m}", i + 1, a.key));
    if a.key.is_empty() || a.key.split('.').any(str::is_empty) {
        return Err(at("key: expected a dotted scenario key like drive.T"));
    }
    if before.iter().any(|b: &Axis| b.key == a.key) {
        return Err(at("key: given twice"));
    }
    let range = match &a.range {
        None => None,
        Some(r) if r.len() == 2 && r.iter().all(|v| v.is_finite()) && r[0] <= r[1] => {
            Some((r[0], r[1]))
        }
        Some(r) => {
            return Err(at(&format!(
                "range: expected [lo, hi] with finite lo <= hi, got {r:?}"
            )))
        }
    };
    match (&a.values, range) {
        (Some(_), Some(_)) => return Err(at("give values or range, not both")),
        (None, None) => return Err(at("give values = [...] or range = [lo, hi]")),
        (Some(v), None) if v.is_empty() => return Err(at("values: empty")),
        (Some(v), None) => {
            if a.steps.is_some() {
                return Err(at("steps: only with range"));
            }
            if let Some(bad) = v.iter().find(|x| !scalar(x)) {
                return Err(at(&format!(
                    "values: {bad} is not a number, string or boolean"
                )));
            }
        }
        (None, Some(_)) => {}
    }
    let steps = match (design, range, a.steps) {
        (Design::Grid, Some(_), None) => return Err(at("steps: needed with range")),
        (Design::Grid, Some(_), Some(s)) if !(2..=MAX_RUNS).contains(&s) => {
            return Err(at(&format!("steps: must be in 2..={MAX_RUNS}, got {s}")))
        }
        (Design::Random { .. }, _, Some(_)) => {
            return Err(at("steps: not used by a random design"))
        }
        (_, _, s) => s.unwrap_or(0),
    };
    Ok(Axis {
        key: a.key,
        values: a.values,
        range,
        steps,
        integer: a.integer,
    })
}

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

fn scalar(v: &toml::Value) -> bool {
    match v {
        toml::Value::Float(f) => f.is_finite(),
        toml::Value::Integer(_) | toml::Value::String(_) | toml::Value::Boolean(_) => true,
        _ => false,
    }
}

fn number(x: f64, integer: bool) -> toml::Value {
    if integer {
        toml::Value::Integer(x.round() as i64)
    } else {
        toml::Value::Float(x)
    }
}

fn grid_values(a: &Axis) -> Vec<toml::Value> {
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

fn draw(a: &Axis, rng: &mut ChaCha8Rng) -> toml::Value {
    if let Some(v) = &a.values {
        return v[rng.random_range(0..v.len())].clone();
    }
    let (lo, hi) = a.range.unwrap_or((0.0, 0.0));
    let u: f64 = rng.random();
    number(lo + u * (hi - lo), a.integer)
}

/// Set the dotted `key` in `doc` to `value`, creating tables on the way.
fn set_key(doc: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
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
struct Discard;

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

    fn run_error(&self, r: &SweepRun, message: String) -> SweepError {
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

fn toml_cell(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Float(f) => format!("{f}"),
        other => other.to_string(),
    }
}

fn flatten(prefix: &str, v: &Json, out: &mut Vec<(String, String)>) {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> Result<SweepSpec, SweepError> {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/scenarios");
        SweepSpec::from_str(text, "s.toml", &dir)
    }

    #[test]
    fn grid_expands_in_order_and_sets_keys() {
        let s = spec(
            "base = \"paper.toml\"\n[[axis]]\nkey = \"controller.lambda.max\"\nvalues = [14.0, 21.0]\n\
             [[axis]]\nkey = \"drive.T\"\nrange = [0.018, 0.036]\nsteps = 3\n",
        )
        .unwrap();
        let p = s.plan().unwrap();
        assert_eq!(p.runs.len(), 6);
        assert!((p.runs[1].values[1].as_float().unwrap() - 0.027).abs() < 1e-15);
        assert_eq!(p.runs[1].values[0].as_float(), Some(14.0));
        assert_eq!(
            p.describe(&p.runs[5]),
            "controller.lambda.max = 21.0, drive.T = 0.036"
        );
        let t: toml::Table = toml::from_str(&p.runs[5].scenario).unwrap();
        assert_eq!(t["drive"]["T"].as_float(), Some(0.036));
        assert_eq!(t["controller"]["lambda"]["max"].as_float(), Some(21.0));
        p.check().unwrap();
    }

    #[test]
    fn random_design_is_seeded() {
        let text = "base = \"paper.toml\"\n[design]\nkind = \"random\"\nsamples = 5\nseed = 3\n\
                    [[axis]]\nkey = \"drive.T\"\nrange = [0.01, 0.04]\n";
        let a = spec(text).unwrap().plan().unwrap();
        let b = spec(text).unwrap().plan().unwrap();
        assert_eq!(a.runs.len(), 5);
        for (x, y) in a.runs.iter().zip(&b.runs) {
            assert_eq!(x.values, y.values);
        }
        let t = a.runs[0].values[0].as_float().unwrap();
        assert!((0.01..=0.04).contains(&t));
    }

    #[test]
    fn bad_sweeps_name_the_key() {
        let cases = [
            ("base = \"paper.toml\"\n", "at least one axis"),
            ("base = \"nope.toml\"\n[[axis]]\nkey = \"drive.T\"\nvalues = [1.0]\n", "cannot read"),
            ("base = \"paper.toml\"\n[[axis]]\nkey = \"drive.T\"\nrange = [0.1, 0.01]\nsteps = 2\n", "drive.T): range"),
            ("base = \"paper.toml\"\n[[axis]]\nkey = \"drive.T\"\nrange = [0.01, 0.1]\n", "steps: needed"),
            ("base = \"paper.toml\"\n[[axis]]\nkey = \"drive..T\"\nvalues = [1.0]\n", "dotted scenario key"),
            ("base = \"paper.toml\"\n[design]\nkind = \"lhs\"\n[[axis]]\nkey = \"drive.T\"\nvalues = [1.0]\n", "kind: 'lhs'"),
            ("base = \"paper.toml\"\nfoo = 1\n", "unknown field"),
        ];
        for (text, needle) in cases {
            let e = spec(text)
                .and_then(|s| s.plan().map(|_| ()))
                .unwrap_err()
                .to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
        // A key the scenario does not know fails at the check, naming the run.
        let s =
            spec("base = \"paper.toml\"\n[[axis]]\nkey = \"drive.tau\"\nvalues = [1.0]\n").unwrap();
        let e = s.plan().unwrap().check().unwrap_err().to_string();
        assert!(
            e.contains("run 0 (drive.tau = 1.0)") && e.contains("tau"),
            "{e}"
        );
        // A key through a value that is not a table.
        let s = spec("base = \"paper.toml\"\n[[axis]]\nkey = \"drive.model.x\"\nvalues = [1.0]\n")
            .unwrap();
        let e = s.plan().unwrap_err().to_string();
        assert!(e.contains("'drive.model' is a string"), "{e}");
    }
}
