//! `pursuit identify`: the drive model W(p) = e^{-τp}/(T²p² + 2ζTp + 1) of each joint, fitted
//! to a recorded response (commanded and measured joint positions over time).
//!
//! **Input.** A CSV whose header names a time column (`t`, `t_s`, `time`…), N command columns
//! (`cmd1..cmdN`, `cmd_a1`, …: names starting with `cmd`, `command` or `q_cmd`/`qcmd`) and N
//! measured columns (`q1..qN`: names starting with `q`), in that shape; or a `pursuit rsi --log`
//! file (`ipoc, t_s, …, a1..a6, ak1..ak6, …`): measured = `AIPos` (a1..a6), commanded = the
//! start pose (the first row's `AIPos`, where the correction is latched at zero) + the
//! correction `ak1..ak6` it was answered with; degrees there, converted to rad. Sampling may be
//! uneven; time must increase.
//!
//! **Method.** The command is held between samples (`Hold::Zoh`, what a position servo sees of
//! a setpoint stream) or interpolated linearly (`Hold::Linear`). For each candidate delay τ on a
//! grid of the median sample step, the model is simulated on the data's grid in closed form
//! (per piece of the delayed command: the ramp's particular solution plus e^{Ah} of the rest)
//! and T, ζ fitted by Levenberg–Marquardt on the output error (in ln T, ln ζ, from a coarse
//! grid); the initial position and velocity and a constant output offset (a sag, a start-pose
//! offset) enter linearly and are solved exactly at every evaluation (variable projection). The
//! delay with the smallest residual wins; T, ζ found at the edge of the search box, or a
//! joint whose command does not move, are refused as uninformative.

use std::fmt;
use std::path::Path;

use nalgebra::{Matrix3, Vector3};

/// What is wrong with a response file or its data: `file:line: column: what`.
#[derive(Debug, Clone, PartialEq)]
pub struct IdentifyError {
    /// The file (as given).
    pub file: String,
    /// 1-based line, when one line is at fault.
    pub line: Option<usize>,
    /// The column (name and 1-based index), when one column is at fault.
    pub column: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for IdentifyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if let Some(c) = &self.column {
            write!(f, ": {c}")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for IdentifyError {}

/// How the command is taken between its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// Held until the next sample (a setpoint stream).
    Zoh,
    /// Linear interpolation between samples.
    Linear,
}

impl std::str::FromStr for Hold {
    type Err = String;
    fn from_str(s: &str) -> Result<Hold, String> {
        match s {
            "zoh" => Ok(Hold::Zoh),
            "linear" => Ok(Hold::Linear),
            o => Err(format!("hold: '{o}': expected \"zoh\" or \"linear\"")),
        }
    }
}

/// A recorded response: time, and per joint the commanded and the measured position.
#[derive(Debug, Clone)]
pub struct Response {
    /// Joint names (from the measured columns' headers).
    pub names: Vec<String>,
    /// Sample times `[s]`, strictly increasing.
    pub t: Vec<f64>,
    /// Commanded positions, per joint.
    pub cmd: Vec<Vec<f64>>,
    /// Measured positions, per joint.
    pub q: Vec<Vec<f64>>,
    /// Header of each joint's command and measured column: (index 1-based, name).
    pub columns: Vec<((usize, String), (usize, String))>,
    /// True for a `pursuit rsi --log` file (degrees converted to rad).
    pub rsi_log: bool,
}

/// Options of the fit.
#[derive(Debug, Clone, Copy)]
pub struct IdentifyOptions {
    /// The command between samples.
    pub hold: Hold,
    /// Largest delay tried `[s]` (capped at a fifth of the record).
    pub max_delay: f64,
}

impl Default for IdentifyOptions {
    fn default() -> Self {
        IdentifyOptions {
            hold: Hold::Zoh,
            max_delay: 0.1,
        }
    }
}

/// One joint's identified drive.
#[derive(Debug, Clone, PartialEq)]
pub struct JointFit {
    /// Joint name.
    pub name: String,
    /// Time constant T `[s]`.
    pub t: f64,
    /// Damping ratio ζ.
    pub zeta: f64,
    /// Pure delay τ `[s]` (a whole number of median sample steps).
    pub delay_s: f64,
    /// The delay in median sample steps.
    pub delay_samples: usize,
    /// RMS of the output error of the fit (the data's unit: rad or m).
    pub fit_rms: f64,
    /// RMS of the measured motion about its mean (for scale).
    pub motion_rms: f64,
}

/// Fewest samples accepted.
pub const MIN_SAMPLES: usize = 20;

fn err(file: &str, line: Option<usize>, column: Option<String>, message: String) -> IdentifyError {
    IdentifyError {
        file: file.to_string(),
        line,
        column,
        message,
    }
}

fn is_time(h: &str) -> bool {
    matches!(h, "t" | "t_s" | "time" | "time_s" | "timestamp")
}

fn is_cmd(h: &str) -> bool {
    h.starts_with("cmd")
        || h.starts_with("command")
        || h.starts_with("q_cmd")
        || h.starts_with("qcmd")
}

fn is_meas(h: &str) -> bool {
    h.starts_with('q') && !is_cmd(h) && !h.starts_with("qd")
}

/// Read a response file (see the module's description).
pub fn read_response(path: &Path) -> Result<Response, IdentifyError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| err(&file, None, None, format!("cannot read: {e}")))?;
    parse_response(&text, &file)
}

/// Columns of a response file (0-based): time, commands, measured positions.
type Columns = (usize, Vec<usize>, Vec<usize>);

/// The columns of a `pursuit rsi --log` file: `t_s`, the corrections `ak1..ak6` and the
/// measured `a1..a6`.
fn rsi_log_columns(heads: &[String], file: &str) -> Result<Columns, IdentifyError> {
    let col = |name: &str| heads.iter().position(|h| h == name);
    let a: Option<Vec<usize>> = (1..=6).map(|i| col(&format!("a{i}"))).collect();
    let ak: Option<Vec<usize>> = (1..=6).map(|i| col(&format!("ak{i}"))).collect();
    match (a, ak) {
        (Some(a), Some(ak)) => Ok((col("t_s").unwrap_or(1), ak, a)),
        _ => Err(err(
            file,
            Some(1),
            None,
            "a pursuit rsi --log file needs the columns a1..a6 and ak1..ak6".into(),
        )),
    }
}

/// The columns of a response file `t,cmd1..cmdN,q1..qN`.
fn response_columns(heads: &[String], file: &str) -> Result<Columns, IdentifyError> {
    let time_col = match heads.iter().position(|h| is_time(h)) {
        Some(0) => 0,
        Some(i) => {
            return Err(err(
                file,
                Some(1),
                Some(format!("column {} ({})", i + 1, heads[i])),
                "the time column must be the first".into(),
            ))
        }
        None => {
            return Err(err(
                file,
                Some(1),
                Some(format!("column 1 ({})", heads.first().map_or("", |s| s))),
                "expected a header t,cmd1..cmdN,q1..qN (first column the time: t, t_s or time)"
                    .into(),
            ))
        }
    };
    let mut cmd = Vec::new();
    let mut q = Vec::new();
    for (i, h) in heads.iter().enumerate().skip(1) {
        if is_cmd(h) {
            if !q.is_empty() {
                return Err(err(
                    file,
                    Some(1),
                    Some(format!("column {} ({h})", i + 1)),
                    "command columns must come before the measured ones (t,cmd1..cmdN,q1..qN)"
                        .into(),
                ));
            }
            cmd.push(i);
        } else if is_meas(h) {
            q.push(i);
        } else {
            return Err(err(
                file,
                Some(1),
                Some(format!("column {} ({h})", i + 1)),
                "neither a command (cmd…) nor a measured (q…) column".into(),
            ));
        }
    }
    if cmd.is_empty() || cmd.len() != q.len() {
        return Err(err(
            file,
            Some(1),
            None,
            format!(
                "mismatched columns: {} command (cmd…) and {} measured (q…) columns; \
                 expected t,cmd1..cmdN,q1..qN with N >= 1",
                cmd.len(),
                q.len()
            ),
        ));
    }
    Ok((time_col, cmd, q))
}

/// Field `c` of the record on `line`: a finite number.
fn field(
    rec: &csv::StringRecord,
    header: &csv::StringRecord,
    c: usize,
    file: &str,
    line: usize,
) -> Result<f64, IdentifyError> {
    let s = &rec[c];
    let v: f64 = s.parse().map_err(|_| {
        err(
            file,
            Some(line),
            Some(format!("column {} ({})", c + 1, &header[c])),
            format!("'{s}' is not a number"),
        )
    })?;
    if !v.is_finite() {
        return Err(err(
            file,
            Some(line),
            Some(format!("column {} ({})", c + 1, &header[c])),
            format!("'{s}' is not a finite number"),
        ));
    }
    Ok(v)
}

/// The samples after the header into `out` (times strictly increasing; an RSI log's
/// corrections made programs by adding the start pose; degrees to radians).
fn read_samples(
    records: impl Iterator<Item = csv::Result<csv::StringRecord>>,
    header: &csv::StringRecord,
    (time_col, cmd_cols, q_cols): &Columns,
    file: &str,
    out: &mut Response,
) -> Result<(), IdentifyError> {
    let width = header.len();
    let scale = if out.rsi_log { 1f64.to_radians() } else { 1.0 };
    let mut start: Option<Vec<f64>> = None;
    for rec in records {
        let rec = rec.map_err(|e| {
            let line = e.position().map(|p| p.line() as usize);
            err(file, line, None, format!("malformed CSV: {e}"))
        })?;
        let line = rec.position().map_or(0, |p| p.line() as usize);
        if rec.iter().all(|f| f.is_empty()) {
            continue;
        }
        if rec.len() != width {
            return Err(err(
                file,
                Some(line),
                None,
                format!("{} fields, the header has {width}", rec.len()),
            ));
        }
        let num = |c: usize| field(&rec, header, c, file, line);
        let t = num(*time_col)?;
        if let Some(&prev) = out.t.last() {
            if t <= prev {
                return Err(err(
                    file,
                    Some(line),
                    Some(format!("column {} ({})", time_col + 1, &header[*time_col])),
                    format!("time {t} does not increase (previous sample {prev})"),
                ));
            }
        }
        out.t.push(t);
        let meas: Vec<f64> = q_cols.iter().map(|&c| num(c)).collect::<Result<_, _>>()?;
        let mut cmds: Vec<f64> = cmd_cols.iter().map(|&c| num(c)).collect::<Result<_, _>>()?;
        if out.rsi_log {
            // The program = the start pose (the first AIPos, latched with a zero correction)
            // + the correction.
            let s = start.get_or_insert_with(|| meas.clone());
            for (c, s) in cmds.iter_mut().zip(s.iter()) {
                *c += s;
            }
        }
        for j in 0..q_cols.len() {
            out.cmd[j].push(cmds[j] * scale);
            out.q[j].push(meas[j] * scale);
        }
    }
    Ok(())
}

/// Parse a response from CSV text; `file` names it in errors.
pub fn parse_response(text: &str, file: &str) -> Result<Response, IdentifyError> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut records = rdr.records();
    let header = match records.next() {
        Some(Ok(h)) => h,
        Some(Err(e)) => return Err(err(file, Some(1), None, format!("malformed CSV: {e}"))),
        None => return Err(err(file, None, None, "empty file: no header".into())),
    };
    let heads: Vec<String> = header.iter().map(|h| h.to_ascii_lowercase()).collect();
    let has = |name: &str| heads.iter().any(|h| h == name);
    let rsi_log = has("ipoc") && has("t_s");
    let columns = if rsi_log {
        rsi_log_columns(&heads, file)?
    } else {
        response_columns(&heads, file)?
    };
    let (_, cmd_cols, q_cols) = &columns;
    let n = q_cols.len();
    let names: Vec<String> = q_cols.iter().map(|&c| header[c].to_string()).collect();
    let pairs = cmd_cols
        .iter()
        .zip(q_cols)
        .map(|(&c, &m)| {
            (
                (c + 1, header[c].to_string()),
                (m + 1, header[m].to_string()),
            )
        })
        .collect();
    let mut out = Response {
        names,
        t: Vec::new(),
        cmd: vec![Vec::new(); n],
        q: vec![Vec::new(); n],
        columns: pairs,
        rsi_log,
    };
    read_samples(records, &header, &columns, file, &mut out)?;
    if out.t.len() < MIN_SAMPLES {
        return Err(err(
            file,
            None,
            None,
            format!("too few samples: {} (at least {MIN_SAMPLES})", out.t.len()),
        ));
    }
    Ok(out)
}

mod fit;
mod report;
#[cfg(test)]
mod tests;

pub use fit::*;
pub use report::*;
