//! Checking the sweep file's sections: the base scenario, the design, each axis.

#[allow(unused_imports)]
use super::*;

/// An error of the sweep file `source`.
pub(super) fn spec_err(source: &str, message: String) -> SweepError {
    SweepError::Spec {
        path: source.to_string(),
        message,
    }
}

/// The base scenario (`base`, relative to `dir`): its path and its table.
pub(super) fn read_base(
    base: &str,
    dir: &Path,
    source: &str,
) -> Result<(PathBuf, toml::Table), SweepError> {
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
pub(super) fn design(d: &DesignFile, source: &str) -> Result<Design, SweepError> {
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
pub(super) fn axis(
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
