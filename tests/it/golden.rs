//! Behaviour is preserved: `pursuit paper`'s nine cases and every scenario in
//! `examples/scenarios/` are run and compared with the golden files in `tests/golden/` —
//! summary.json field by field (wall time aside) and the trace (every column, decimated to about
//! 120 rows a run), each number to 1e-9 relative. Any drift fails.
//!
//! A deliberate change of behaviour is re-recorded with
//! `PURSUIT_BLESS=1 cargo test --release --test it golden` (and the diff of `tests/golden/`
//! reviewed and committed with it).

use std::path::{Path, PathBuf};

use pursuit_sim::output::{trace_columns, trace_values};
use pursuit_sim::paper;
use pursuit_sim::scenario::{LoadOptions, Scenario};
use pursuit_sim::sim::{run, Sample, TraceSink};
use serde_json::{json, Value};

/// Rows kept of a trace (about; every k-th sample).
const ROWS: usize = 120;

/// Relative tolerance of every number.
const REL: f64 = 1e-9;

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// Every `stride`-th trace row, as JSON numbers (non-finite values as `null`).
struct Decimated {
    n: usize,
    pose: bool,
    stride: usize,
    k: usize,
    rows: Vec<Value>,
}

impl TraceSink for Decimated {
    fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        if self.k.is_multiple_of(self.stride) {
            let mut row = Vec::new();
            trace_values(s, self.n, self.pose, |v| {
                row.push(if v.is_finite() { json!(v) } else { Value::Null })
            });
            self.rows.push(Value::Array(row));
        }
        self.k += 1;
        Ok(())
    }
}

/// The run of one scenario as its golden record.
fn record(sc: &Scenario) -> Value {
    let n = sc.model.nq();
    let pose = sc.controller.law.task.rows() == 6;
    let samples = (sc.duration / sc.trace_every).ceil() as usize + 1;
    let mut sink = Decimated {
        n,
        pose,
        stride: samples.div_ceil(ROWS).max(1),
        k: 0,
        rows: Vec::new(),
    };
    let summary = run(sc, &mut sink).unwrap_or_else(|e| panic!("{}: {e}", sc.name));
    let mut summary = serde_json::to_value(&summary).unwrap();
    summary.as_object_mut().unwrap().remove("wall_time_s");
    json!({
        "summary": summary,
        "trace_stride": sink.stride,
        "columns": trace_columns(n, pose),
        "rows": sink.rows,
    })
}

/// Where `got` differs from `want` (paths of the first few differences).
fn diff(want: &Value, got: &Value, path: &str, out: &mut Vec<String>) {
    if out.len() >= 12 {
        return;
    }
    match (want, got) {
        (Value::Number(a), Value::Number(b)) => {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            if (a - b).abs() > REL * a.abs().max(b.abs()) {
                out.push(format!("{path}: {a:?} → {b:?}"));
            }
        }
        (Value::Object(a), Value::Object(b)) => {
            for (k, v) in a {
                match b.get(k) {
                    Some(w) => diff(v, w, &format!("{path}.{k}"), out),
                    None => out.push(format!("{path}.{k}: missing")),
                }
            }
            for k in b.keys().filter(|k| !a.contains_key(*k)) {
                out.push(format!("{path}.{k}: new"));
            }
        }
        (Value::Array(a), Value::Array(b)) => {
            if a.len() != b.len() {
                out.push(format!("{path}: {} entries → {}", a.len(), b.len()));
            }
            for (i, (v, w)) in a.iter().zip(b).enumerate() {
                diff(v, w, &format!("{path}[{i}]"), out);
            }
        }
        (a, b) if a != b => out.push(format!("{path}: {a} → {b}")),
        _ => {}
    }
}

/// The runs under golden control: the paper's cases and the example scenarios.
fn runs() -> Vec<(String, Scenario)> {
    let mut out = Vec::new();
    for case in paper::cases() {
        let name = format!("paper_{}", case.slug());
        let sc = Scenario::from_str(
            &case.scenario_toml(),
            &name,
            &name,
            &LoadOptions { base_dir: repo("") },
        )
        .unwrap();
        out.push((name, sc));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo("examples/scenarios"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    for f in files {
        let name = f.file_stem().unwrap().to_string_lossy().into_owned();
        let sc = Scenario::from_file(&f).unwrap_or_else(|e| panic!("{e}"));
        out.push((name, sc));
    }
    out
}

#[test]
fn golden_runs_unchanged() {
    let bless = std::env::var_os("PURSUIT_BLESS").is_some();
    let dir = repo("tests/golden");
    let mut failures = Vec::new();
    let mut seen = Vec::new();
    for (name, sc) in runs() {
        let got = record(&sc);
        let path = dir.join(format!("{name}.json"));
        seen.push(format!("{name}.json"));
        if bless {
            std::fs::create_dir_all(&dir).unwrap();
            let text = serde_json::to_string(&got).unwrap();
            std::fs::write(&path, text + "\n").unwrap();
            continue;
        }
        let want: Value = match std::fs::read_to_string(&path) {
            Ok(t) => serde_json::from_str(&t).unwrap(),
            Err(_) => {
                failures.push(format!("{name}: no golden file {}", path.display()));
                continue;
            }
        };
        let mut d = Vec::new();
        diff(&want, &got, &name, &mut d);
        failures.extend(d);
    }
    // no stale golden files either
    if let Ok(entries) = std::fs::read_dir(&dir) {
        for e in entries.flatten() {
            let f = e.file_name().to_string_lossy().into_owned();
            if f.ends_with(".json") && !seen.contains(&f) {
                failures.push(format!("{f}: a golden file no run produces"));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "behaviour changed (re-record deliberately with PURSUIT_BLESS=1):\n{}",
        failures.join("\n")
    );
}
