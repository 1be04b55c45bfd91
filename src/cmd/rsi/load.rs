//! The scenario as `pursuit rsi` runs it: what RSI implies filled in.

#[allow(unused_imports)]
use super::*;

/// What RSI implies for the controller and a scenario need not say: the 4 ms cycle, position
/// hold (the robot takes a position correction), q̇ by differencing `AIPos` (RSI sends
/// positions only).
pub(super) const RSI_IMPLIES: [(&str, &str); 3] = [
    ("period", "0.004"),
    ("hold", "\"position\""),
    ("velocity", "\"difference\""),
];

/// Load the scenario with what RSI implies filled in where `[controller]` does not say it
/// (announced once); what it does say is kept, and a contradiction is refused by the server.
/// The keys are inserted after the `[controller]` header (or a new section at the end), and
/// error lines are mapped back to the file's own.
pub(super) fn load_for_rsi(path: &std::path::Path) -> Result<Scenario> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(Scenario::from_file(path)?);
    };
    let Ok(table) = text.parse::<toml::Table>() else {
        return Ok(Scenario::from_file(path)?);
    };
    let given = table.get("controller").and_then(|c| c.as_table());
    // A continuous controller (period = 0) contradicts RSI: nothing to fill in, the server says
    // what to set.
    let continuous = given
        .and_then(|c| c.get("period"))
        .and_then(|p| p.as_float().or(p.as_integer().map(|i| i as f64)))
        .is_some_and(|p| p <= 0.0);
    if continuous {
        return Ok(Scenario::from_file(path)?);
    }
    let missing: Vec<String> = RSI_IMPLIES
        .iter()
        .filter(|(k, _)| given.is_none_or(|c| !c.contains_key(*k)))
        .map(|(k, v)| format!("{k} = {v}"))
        .collect();
    if missing.is_empty() {
        return Ok(Scenario::from_file(path)?);
    }
    let lines: Vec<&str> = text.lines().collect();
    let header = lines.iter().position(|l| l.trim() == "[controller]");
    let (edited, at, added) = match header {
        Some(h) => {
            let mut out: Vec<String> = lines[..=h].iter().map(|l| l.to_string()).collect();
            out.extend(missing.iter().cloned());
            out.extend(lines[h + 1..].iter().map(|l| l.to_string()));
            (out.join("\n") + "\n", h + 1, missing.len())
        }
        None => (
            format!("{text}\n[controller]\n{}\n", missing.join("\n")),
            usize::MAX,
            0,
        ),
    };
    let base_dir = path
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_default();
    let name = path
        .file_stem()
        .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
    let scenario = Scenario::from_str(
        &edited,
        &path.display().to_string(),
        &name,
        &pursuit_sim::scenario::LoadOptions { base_dir },
    )
    .map_err(|mut e| {
        if e.line > at {
            e.line -= added;
        }
        e
    })?;
    eprintln!(
        "pursuit rsi: RSI implies [controller] {} (not in {})",
        missing.join(", "),
        path.display()
    );
    Ok(scenario)
}

pub(super) fn period_s(s: &Scenario) -> f64 {
    match s.mode {
        Mode::Discrete { period, .. } => period,
        Mode::Continuous => 0.004,
    }
}
