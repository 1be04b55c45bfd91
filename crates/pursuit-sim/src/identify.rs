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
    /// Sample times [s], strictly increasing.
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
    /// Largest delay tried [s] (capped at a fifth of the record).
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
    /// Time constant T [s].
    pub t: f64,
    /// Damping ratio ζ.
    pub zeta: f64,
    /// Pure delay τ [s] (a whole number of median sample steps).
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

/// The continuous-time model: x = (y, ẏ), ÿ = (u − y − 2ζTẏ)/T².
#[derive(Clone, Copy)]
struct Drive {
    t: f64,
    zeta: f64,
}

/// The three simulated columns at the sample times: the forced response (zero initial state)
/// and the free responses from y(0) = 1 and from ẏ(0) = 1.
struct Sim {
    forced: Vec<f64>,
    free_y: Vec<f64>,
    free_v: Vec<f64>,
}

/// One step of [`walk`].
enum Event {
    /// A segment [s0, s1] on which the delayed command is one piece of its hold, from u(s0) to
    /// u(s1) (deviations from the first command).
    Segment { s0: f64, s1: f64, ua: f64, ub: f64 },
    /// The end of a sample interval: record the state.
    Sample,
}

/// Walk the record: for each sample interval, the segments on which the delayed command is one
/// piece of its hold (constant for `Zoh`, linear for `Linear`), then the sample.
/// Before the record the command is its first value. The breakpoints are the command's sample
/// times shifted by `delay`; one within 1e-9 s of a sample time counts as at it.
fn walk(t: &[f64], u: &[f64], delay: f64, hold: Hold, mut visit: impl FnMut(Event)) {
    let n = t.len();
    let u0 = u[0];
    // j: the piece in force — None before t[0] + delay (the first value), else the index of
    // the last command sample at or before s − delay.
    let mut j: Option<usize> = if delay > 1e-9 { None } else { Some(0) };
    let value = |j: Option<usize>, s: f64| -> f64 {
        match j {
            None => 0.0,
            Some(j) => match hold {
                Hold::Zoh => u[j] - u0,
                Hold::Linear if j + 1 < n => {
                    let w = ((s - delay - t[j]) / (t[j + 1] - t[j])).clamp(0.0, 1.0);
                    u[j] + w * (u[j + 1] - u[j]) - u0
                }
                Hold::Linear => u[j] - u0,
            },
        }
    };
    let next = |j: Option<usize>| -> f64 {
        match j {
            None => t[0] + delay,
            Some(j) if j + 1 < n => t[j + 1] + delay,
            Some(_) => f64::INFINITY,
        }
    };
    let advance = |j: Option<usize>| Some(j.map_or(0, |j| j + 1));
    for i in 1..n {
        let (mut s, end) = (t[i - 1], t[i]);
        loop {
            let b = next(j);
            if b < end - 1e-9 {
                if b > s {
                    let (ua, ub) = (value(j, s), value(j, b));
                    visit(Event::Segment {
                        s0: s,
                        s1: b,
                        ua,
                        ub,
                    });
                    s = b;
                }
                j = advance(j);
            } else {
                let (ua, ub) = (value(j, s), value(j, end));
                visit(Event::Segment {
                    s0: s,
                    s1: end,
                    ua,
                    ub,
                });
                if b <= end + 1e-9 {
                    j = advance(j);
                }
                break;
            }
        }
        visit(Event::Sample);
    }
}

/// e^{Ah} of the drive A = [[0, 1], [−ω², −2ζω]] (ω = 1/T), closed form: e^{−ζωh}·(c·I +
/// s·(A + ζωI)) with c, s the cosine/sine (cosh/sinh) of the damped frequency; by series near
/// ζ = 1; the overdamped branch as differences of decaying exponentials (no overflow).
fn expm(d: Drive, h: f64) -> [[f64; 2]; 2] {
    let w = 1.0 / d.t;
    let zw = d.zeta * w;
    let m2 = w * w * (d.zeta * d.zeta - 1.0); // μ²: > 0 overdamped, < 0 underdamped
    let x = m2 * h * h;
    let (ec, es) = if x.abs() < 1e-3 {
        // c = Σ x^k/(2k)!, s = h Σ x^k/(2k+1)!
        let c = 1.0 + x / 2.0 * (1.0 + x / 12.0 * (1.0 + x / 30.0));
        let sn = h * (1.0 + x / 6.0 * (1.0 + x / 20.0 * (1.0 + x / 42.0)));
        let e = (-zw * h).exp();
        (e * c, e * sn)
    } else if m2 < 0.0 {
        let wd = (-m2).sqrt();
        let e = (-zw * h).exp();
        (e * (wd * h).cos(), e * (wd * h).sin() / wd)
    } else {
        let mu = m2.sqrt();
        let (p, q) = (((mu - zw) * h).exp(), ((-mu - zw) * h).exp());
        (0.5 * (p + q), 0.5 * (p - q) / mu)
    };
    [[ec + es * zw, es], [-es * w * w, ec - es * zw]]
}

/// Simulate the drive on `t` with the command `u` delayed by `delay` [s], exactly: on each
/// segment the command is a ramp a + b·(s − s0) (b = 0 for `Zoh`), whose particular solution
/// is y = u − 2ζT·b, ẏ = b; the rest decays by e^{Ah}.
fn simulate(d: Drive, t: &[f64], u: &[f64], delay: f64, hold: Hold) -> Sim {
    let n = t.len();
    let u0 = u[0];
    let mut sim = Sim {
        forced: Vec::with_capacity(n),
        free_y: Vec::with_capacity(n),
        free_v: Vec::with_capacity(n),
    };
    // forced: (y − u0, ẏ) from rest; free: the columns (y, ẏ) from y(0) = 1 and from ẏ(0) = 1.
    let mut f = [0.0f64; 2];
    let mut g = [[1.0f64, 0.0], [0.0, 1.0]];
    sim.forced.push(u0);
    sim.free_y.push(1.0);
    sim.free_v.push(0.0);
    let two_zt = 2.0 * d.zeta * d.t;
    walk(t, u, delay, hold, |ev| match ev {
        Event::Segment { s0, s1, ua, ub } => {
            let h = s1 - s0;
            let e = expm(d, h);
            let slope = if h > 0.0 { (ub - ua) / h } else { 0.0 };
            let z0 = [f[0] - (ua - two_zt * slope), f[1] - slope];
            f = [
                ub - two_zt * slope + e[0][0] * z0[0] + e[0][1] * z0[1],
                slope + e[1][0] * z0[0] + e[1][1] * z0[1],
            ];
            for c in 0..2 {
                let (y, v) = (g[0][c], g[1][c]);
                g[0][c] = e[0][0] * y + e[0][1] * v;
                g[1][c] = e[1][0] * y + e[1][1] * v;
            }
        }
        Event::Sample => {
            sim.forced.push(u0 + f[0]);
            sim.free_y.push(g[0][0]);
            sim.free_v.push(g[0][1]);
        }
    });
    sim
}

fn deriv(d: Drive, x: [f64; 2], u: f64) -> [f64; 2] {
    [x[1], (u - x[0]) / (d.t * d.t) - 2.0 * d.zeta / d.t * x[1]]
}

/// The forced response by RK4 with sub-steps of `frac` / (the fastest pole's rate): an
/// integrator independent of `simulate`'s closed form, for synthetic test data.
fn simulate_rk4(d: Drive, t: &[f64], u: &[f64], delay: f64, hold: Hold, frac: f64) -> Vec<f64> {
    let u0 = u[0];
    let rate = (1.0 / d.t).max(2.0 * d.zeta / d.t);
    let hmax = frac / rate;
    let mut x = [0.0f64; 2];
    let mut out = Vec::with_capacity(t.len());
    out.push(u0);
    walk(t, u, delay, hold, |ev| match ev {
        Event::Segment { s0, s1, ua, ub } => {
            let len = s1 - s0;
            let m = (len / hmax).ceil().max(1.0) as usize;
            let h = len / m as f64;
            let uf = |s: f64| ua + (ub - ua) * ((s - s0) / len.max(1e-300));
            let at = |x: [f64; 2], k: [f64; 2], c: f64| [x[0] + c * k[0], x[1] + c * k[1]];
            for k in 0..m {
                let a = s0 + k as f64 * h;
                let k1 = deriv(d, x, uf(a));
                let k2 = deriv(d, at(x, k1, 0.5 * h), uf(a + 0.5 * h));
                let k3 = deriv(d, at(x, k2, 0.5 * h), uf(a + 0.5 * h));
                let k4 = deriv(d, at(x, k3, h), uf(a + h));
                for c in 0..2 {
                    x[c] += h / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c]);
                }
            }
        }
        Event::Sample => out.push(u0 + x[0]),
    });
    out
}

/// The output-error residuals for (T, ζ, delay): the linear parameters (initial position,
/// initial velocity, offset) solved by least squares. Returns (residuals, sum of squares).
fn residuals(d: Drive, t: &[f64], u: &[f64], q: &[f64], delay: f64, hold: Hold) -> Vec<f64> {
    let sim = simulate(d, t, u, delay, hold);
    // q ≈ forced + a·free_y + b·free_v + c (a: initial deviation, b: initial velocity, c:
    // offset). Normal equations, 3×3.
    let mut m = Matrix3::zeros();
    let mut r = Vector3::zeros();
    for i in 0..t.len() {
        let phi = Vector3::new(sim.free_y[i], sim.free_v[i], 1.0);
        let y = q[i] - sim.forced[i];
        m += phi * phi.transpose();
        r += phi * y;
    }
    // Scale-aware ridge: keeps the solve defined when a column vanishes (a drive so slow its
    // free response never decays looks like the offset).
    let ridge = 1e-12 * m.trace().max(1e-300);
    for c in 0..3 {
        m[(c, c)] += ridge;
    }
    let p = m.lu().solve(&r).unwrap_or_else(Vector3::zeros);
    (0..t.len())
        .map(|i| q[i] - sim.forced[i] - p[0] * sim.free_y[i] - p[1] * sim.free_v[i] - p[2])
        .collect()
}

fn ssq(r: &[f64]) -> f64 {
    r.iter().map(|x| x * x).sum()
}

/// The search box (ln T, ln ζ).
struct Bounds {
    ln_t: (f64, f64),
    ln_z: (f64, f64),
}

impl Bounds {
    fn clamp(&self, p: [f64; 2]) -> [f64; 2] {
        [
            p[0].clamp(self.ln_t.0, self.ln_t.1),
            p[1].clamp(self.ln_z.0, self.ln_z.1),
        ]
    }
}

const ZETA_MIN: f64 = 0.05;
const ZETA_MAX: f64 = 5.0;

fn drive_of(p: [f64; 2]) -> Drive {
    Drive {
        t: p[0].exp(),
        zeta: p[1].exp(),
    }
}

/// Levenberg–Marquardt on (ln T, ln ζ) from `p0`; returns (p, sum of squares).
fn lm(
    p0: [f64; 2],
    bounds: &Bounds,
    data: (&[f64], &[f64], &[f64]),
    delay: f64,
    hold: Hold,
    iterations: usize,
) -> ([f64; 2], f64) {
    let (t, u, q) = data;
    let f = |p: [f64; 2]| residuals(drive_of(p), t, u, q, delay, hold);
    let mut p = bounds.clamp(p0);
    let mut r = f(p);
    let mut cost = ssq(&r);
    let mut mu = 1e-3;
    for _ in 0..iterations {
        // Jacobian by forward differences.
        let eps = 1e-5;
        let mut jac = [Vec::new(), Vec::new()];
        for c in 0..2 {
            let mut pe = p;
            pe[c] += eps;
            let re = f(pe);
            jac[c] = re.iter().zip(&r).map(|(a, b)| (a - b) / eps).collect();
        }
        let mut a = [[0.0; 2]; 2];
        let mut g = [0.0; 2];
        for i in 0..r.len() {
            for c in 0..2 {
                g[c] += jac[c][i] * r[i];
                for e in 0..2 {
                    a[c][e] += jac[c][i] * jac[e][i];
                }
            }
        }
        let mut improved = false;
        for _ in 0..12 {
            let a00 = a[0][0] * (1.0 + mu) + 1e-300;
            let a11 = a[1][1] * (1.0 + mu) + 1e-300;
            let det = a00 * a11 - a[0][1] * a[1][0];
            if det.abs() < 1e-300 {
                mu *= 10.0;
                continue;
            }
            let dx = -(a11 * g[0] - a[0][1] * g[1]) / det;
            let dy = -(a00 * g[1] - a[1][0] * g[0]) / det;
            let pn = bounds.clamp([p[0] + dx, p[1] + dy]);
            let rn = f(pn);
            let cn = ssq(&rn);
            if cn < cost {
                let small = (pn[0] - p[0]).abs() < 1e-7 && (pn[1] - p[1]).abs() < 1e-7;
                p = pn;
                r = rn;
                let rel = (cost - cn) / cost.max(1e-300);
                cost = cn;
                mu = (mu * 0.3).max(1e-9);
                improved = true;
                if small || rel < 1e-10 {
                    return (p, cost);
                }
                break;
            }
            mu *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (p, cost)
}

/// The best (ln T, ln ζ) of a coarse grid at zero delay.
fn coarse_grid(bounds: &Bounds, (t, u, q): (&[f64], &[f64], &[f64]), hold: Hold) -> [f64; 2] {
    let mut best = ([0.0, 0.0], f64::INFINITY);
    let nt = 14;
    for i in 0..nt {
        let lt = bounds.ln_t.0 + (bounds.ln_t.1 - bounds.ln_t.0) * (i as f64 + 0.5) / nt as f64;
        for z in [0.2f64, 0.45, 0.7, 1.0, 1.6] {
            let p = [lt, z.ln()];
            let c = ssq(&residuals(drive_of(p), t, u, q, 0.0, hold));
            if c < best.1 {
                best = (p, c);
            }
        }
    }
    best.0
}

/// The best delay `k·dt` for `k` up to `kmax`, with its fit from `start`: a coarse delay grid
/// (at most ~30 candidates) with continuation, then single steps around the best.
fn best_delay(
    start: [f64; 2],
    bounds: &Bounds,
    data: (&[f64], &[f64], &[f64]),
    dt: f64,
    kmax: usize,
    hold: Hold,
) -> (usize, [f64; 2], f64) {
    let stride = kmax.div_ceil(30).max(1);
    let mut p = lm(start, bounds, data, 0.0, hold, 30).0;
    let mut by_k: Vec<(usize, [f64; 2], f64)> = Vec::new();
    let mut k = 0;
    while k <= kmax {
        let (pk, ck) = lm(p, bounds, data, k as f64 * dt, hold, 15);
        by_k.push((k, pk, ck));
        p = pk;
        k += stride;
    }
    let mut top = *by_k
        .iter()
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .expect("at least one delay");
    if stride > 1 {
        let lo = top.0.saturating_sub(stride - 1);
        let hi = (top.0 + stride - 1).min(kmax);
        for k in lo..=hi {
            if k % stride == 0 {
                continue;
            }
            let (pk, ck) = lm(top.1, bounds, data, k as f64 * dt, hold, 15);
            if ck < top.2 {
                top = (k, pk, ck);
            }
        }
    }
    top
}

/// Fit one joint's drive to its command `u` and response `q` on times `t`. Errors are plain
/// messages (the caller names the file and the joint).
pub fn fit_joint(
    name: &str,
    t: &[f64],
    u: &[f64],
    q: &[f64],
    opts: &IdentifyOptions,
) -> Result<JointFit, String> {
    let n = t.len();
    if n < MIN_SAMPLES || u.len() != n || q.len() != n {
        return Err(format!("too few samples: {n} (at least {MIN_SAMPLES})"));
    }
    let duration = t[n - 1] - t[0];
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    let dt = steps[steps.len() / 2];
    let range = |v: &[f64]| {
        v.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x))
            - v.iter().fold(f64::INFINITY, |m, &x| m.min(x))
    };
    let scale = 1.0 + u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if range(u) <= 1e-9 * scale {
        return Err("no excitation: the command does not move".into());
    }
    if range(q) <= 1e-9 * scale {
        return Err("no response: the measured position does not move".into());
    }
    let mean = q.iter().sum::<f64>() / n as f64;
    let motion_rms = (q.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n as f64).sqrt();
    let bounds = Bounds {
        ln_t: ((dt / 4.0).ln(), (duration / 3.0).ln()),
        ln_z: (ZETA_MIN.ln(), ZETA_MAX.ln()),
    };
    let data = (t, u, q);
    let best = coarse_grid(&bounds, data, opts.hold);
    let max_delay = opts.max_delay.min(duration / 5.0).max(0.0);
    let kmax = (max_delay / dt).floor() as usize;
    let top = best_delay(best, &bounds, data, dt, kmax, opts.hold);
    // Final polish at the best delay.
    let (pf, cf) = lm(top.1, &bounds, data, top.0 as f64 * dt, opts.hold, 40);
    let (pf, cf) = if cf <= top.2 {
        (pf, cf)
    } else {
        (top.1, top.2)
    };
    let at_edge = |x: f64, (lo, hi): (f64, f64)| (x - lo).abs() < 1e-6 || (hi - x).abs() < 1e-6;
    let d = drive_of(pf);
    if at_edge(pf[0], bounds.ln_t) {
        return Err(format!(
            "uninformative data: T = {:.4} s is at the edge of the search range [{:.4}, {:.4}] s \
             (the response is faster than the sampling or slower than the record)",
            d.t,
            bounds.ln_t.0.exp(),
            bounds.ln_t.1.exp()
        ));
    }
    if at_edge(pf[1], bounds.ln_z) {
        return Err(format!(
            "uninformative data: zeta = {:.3} is at the edge of the search range [{ZETA_MIN}, {ZETA_MAX}]",
            d.zeta
        ));
    }
    Ok(JointFit {
        name: name.to_string(),
        t: d.t,
        zeta: d.zeta,
        delay_s: top.0 as f64 * dt,
        delay_samples: top.0,
        fit_rms: (cf / n as f64).sqrt(),
        motion_rms,
    })
}

/// Identify every joint of a response (in parallel); `file` names it in errors.
pub fn identify(
    resp: &Response,
    file: &str,
    opts: &IdentifyOptions,
) -> Result<Vec<JointFit>, IdentifyError> {
    use rayon::prelude::*;
    (0..resp.names.len())
        .into_par_iter()
        .map(|j| {
            fit_joint(&resp.names[j], &resp.t, &resp.cmd[j], &resp.q[j], opts).map_err(|m| {
                let ((ci, cn), (qi, qn)) = &resp.columns[j];
                err(
                    file,
                    None,
                    Some(format!("joint {} (columns {ci} {cn}, {qi} {qn})", j + 1)),
                    m,
                )
            })
        })
        .collect()
}

/// The slowest joint (largest T; first on ties), the model `pursuit tune` governs by when the
/// ζ are equal.
pub fn slowest(fits: &[JointFit]) -> Option<&JointFit> {
    fits.iter().fold(None, |m: Option<&JointFit>, f| match m {
        Some(b) if b.t >= f.t => Some(b),
        _ => Some(f),
    })
}

/// The JSON of `pursuit identify --json`.
pub fn report_json(file: &str, fits: &[JointFit]) -> serde_json::Value {
    use serde_json::json;
    let joints: Vec<_> = fits
        .iter()
        .map(|f| {
            json!({
                "name": f.name,
                "T": f.t,
                "zeta": f.zeta,
                "delay_s": f.delay_s,
                "fit_rms": f.fit_rms,
            })
        })
        .collect();
    let s = slowest(fits);
    json!({
        "file": file,
        "joints": joints,
        "drive": s.map(|s| json!({"model": "servo2", "T": s.t, "zeta": s.zeta})),
        "slowest_joint": s.map(|s| s.name.clone()),
        "delay_s": s.map(|s| s.delay_s),
    })
}

/// A `[drive]` section a scenario accepts: the slowest joint's model, the per-joint values in
/// comments.
pub fn report_toml(file: &str, fits: &[JointFit]) -> String {
    let mut o = format!("# pursuit identify {file}\n");
    for f in fits {
        o += &format!(
            "#   {}: T = {:.5} s, zeta = {:.4}, delay = {:.4} s, fit RMS = {:.3e}\n",
            f.name, f.t, f.zeta, f.delay_s, f.fit_rms
        );
    }
    if let Some(s) = slowest(fits) {
        o += &format!(
            "# the slowest joint ({}, largest T); its delay {:.4} s belongs to [controller] delay (ticks)\n\
             [drive]\nmodel = \"servo2\"\nT = {:.6}\nzeta = {:.6}\n",
            s.name, s.delay_s, s.t, s.zeta
        );
    }
    o
}

/// The text table of `pursuit identify`.
pub fn report_table(fits: &[JointFit]) -> String {
    let mut o = format!(
        "{:<10} {:>10} {:>8} {:>10} {:>11} {:>8}\n",
        "joint", "T [s]", "zeta", "delay [s]", "fit RMS", "fit/motion"
    );
    for f in fits {
        o += &format!(
            "{:<10} {:>10.5} {:>8.4} {:>10.4} {:>11.3e} {:>7.2}%\n",
            f.name,
            f.t,
            f.zeta,
            f.delay_s,
            f.fit_rms,
            100.0 * f.fit_rms / f.motion_rms.max(1e-300)
        );
    }
    if let Some(s) = slowest(fits) {
        o += &format!(
            "slowest joint: {} (T = {:.5} s, zeta = {:.4}): pursuit tune --T {:.5} --zeta {:.4}\n",
            s.name, s.t, s.zeta, s.t, s.zeta
        );
    }
    o
}

/// Synthetic responses for tests and examples: the true drive (with `delay` [s]) simulated
/// finely on the command held between the sample times `t`, sampled at `t`, plus seeded
/// Gaussian noise of `noise` × the motion's RMS.
pub fn synthesize(
    t: &[f64],
    cmd: &[f64],
    t_const: f64,
    zeta: f64,
    delay: f64,
    noise: f64,
    seed: u64,
) -> Vec<f64> {
    use rand::{RngExt, SeedableRng};
    let d = Drive { t: t_const, zeta };
    // RK4, not the fit's closed form: the test is not the fit's own integrator against itself.
    let y = simulate_rk4(d, t, cmd, delay, Hold::Zoh, 0.01);
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let rms = (y.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    y.iter()
        .map(|&v| {
            let e: f64 = rng.sample(rand_distr::StandardNormal);
            v + noise * rms * e
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(duration: f64, dt: f64) -> Vec<f64> {
        (0..=(duration / dt).round() as usize)
            .map(|i| i as f64 * dt)
            .collect()
    }

    fn check(t: &[f64], cmd: &[f64], tc: f64, z: f64, k: usize, seed: u64) {
        let dt = t[1] - t[0];
        let q = synthesize(t, cmd, tc, z, k as f64 * dt, 0.01, seed);
        let f = fit_joint("j", t, cmd, &q, &IdentifyOptions::default()).unwrap();
        assert!((f.t / tc - 1.0).abs() < 0.05, "T {} vs {tc}", f.t);
        assert!((f.zeta / z - 1.0).abs() < 0.05, "zeta {} vs {z}", f.zeta);
        assert!(
            (f.delay_samples as i64 - k as i64).abs() <= 1,
            "delay {} vs {k}",
            f.delay_samples
        );
    }

    #[test]
    fn step_response_recovers_t_zeta_delay() {
        let t = grid(1.0, 0.004);
        let cmd: Vec<f64> = t
            .iter()
            .map(|&s| if s >= 0.1 { 0.2 } else { 0.0 })
            .collect();
        check(&t, &cmd, 0.036, 0.55, 3, 1);
    }

    #[test]
    fn chirp_recovers_t_zeta_delay() {
        let t = grid(2.0, 0.002);
        let cmd: Vec<f64> = t
            .iter()
            .map(|&s| 0.1 * (2.0 * std::f64::consts::PI * (0.5 * s + 3.0 * s * s)).sin())
            .collect();
        check(&t, &cmd, 0.018, 0.7, 5, 2);
    }

    #[test]
    fn closed_form_matches_fine_rk4_on_uneven_samples_with_delay() {
        // Uneven grid; a delay that is not a multiple of any step; under-, critically and
        // over-damped; both holds.
        let t: Vec<f64> = (0..300)
            .map(|i| i as f64 * 0.004 + 0.0013 * ((i * 7 % 5) as f64))
            .collect();
        let u: Vec<f64> = t
            .iter()
            .map(|&s| (9.0 * s).sin() + (s > 0.3) as u8 as f64)
            .collect();
        for (tc, z) in [(0.03, 0.3), (0.02, 1.0), (0.02, 1.0 + 1e-6), (0.05, 2.5)] {
            for hold in [Hold::Zoh, Hold::Linear] {
                let d = Drive { t: tc, zeta: z };
                let exact = simulate(d, &t, &u, 0.0107, hold).forced;
                let rk4 = simulate_rk4(d, &t, &u, 0.0107, hold, 0.005);
                let err = exact
                    .iter()
                    .zip(&rk4)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(err < 1e-8, "T {tc} zeta {z} {hold:?}: {err}");
            }
        }
    }

    #[test]
    fn uninformative_and_short_data_are_refused() {
        let t = grid(1.0, 0.004);
        let flat = vec![0.3; t.len()];
        let e = fit_joint("j", &t, &flat, &flat, &IdentifyOptions::default()).unwrap_err();
        assert!(e.contains("no excitation"), "{e}");
        let e = fit_joint(
            "j",
            &t[..5],
            &flat[..5],
            &flat[..5],
            &IdentifyOptions::default(),
        )
        .unwrap_err();
        assert!(e.contains("too few"), "{e}");
    }

    #[test]
    fn parse_detects_columns_and_reports_lines() {
        let mut text = String::from("time,cmd_a,cmd_b,q_a,q_b\n");
        for i in 0..30 {
            text += &format!("{},{},0,{},0\n", i as f64 * 0.01, i, i);
        }
        let r = parse_response(&text, "f.csv").unwrap();
        assert_eq!(r.names, ["q_a", "q_b"]);
        assert_eq!(r.t.len(), 30);
        let bad = text.replace("0.05,5,0,5,0", "0.05,5,0,nan,0");
        let e = parse_response(&bad, "f.csv").unwrap_err().to_string();
        assert!(e.starts_with("f.csv:7: column 4 (q_a):"), "{e}");
        let bad = text.replace("0.05,", "0.01,");
        let e = parse_response(&bad, "f.csv").unwrap_err().to_string();
        assert!(e.contains(":7:") && e.contains("does not increase"), "{e}");
        let e = parse_response("t,cmd1,q1,q2\n", "f.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("mismatched columns"), "{e}");
    }

    #[test]
    fn rsi_log_commands_are_start_plus_correction_in_rad() {
        let mut text = String::from(
            "ipoc,t_s,reply_latency_us,a1,a2,a3,a4,a5,a6,ak1,ak2,ak3,ak4,ak5,ak6,error_m,phase\n",
        );
        for i in 0..25 {
            text += &format!(
                "{},{:.3},10.0,{},-90,90,0,0,0,{},0,0,0,0,0,,tracking\n",
                1000 + 4 * i,
                i as f64 * 0.004,
                10.0 + 0.5 * i as f64,
                i as f64
            );
        }
        let r = parse_response(&text, "log.csv").unwrap();
        assert!(r.rsi_log);
        assert_eq!(r.names.len(), 6);
        assert!((r.cmd[0][4] - (10.0f64 + 4.0).to_radians()).abs() < 1e-12);
        assert!((r.q[1][0] + 90f64.to_radians()).abs() < 1e-12);
    }
}
