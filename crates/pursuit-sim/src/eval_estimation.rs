//! `pursuit eval-estimation`: the estimate-to-tool chain on motion classes nobody tuned for
//! (issue 14, with issue 22's peers). Seeded, deterministic generators give a true motion per
//! class, sampled at 100 Hz into a C² spline law (the CSV sample law); the setup is issue 14's:
//! KR 30-3 transport axes, servo2 drives T = 0.018 s / ζ = 0.55, a 4 ms controller, a camera at
//! 25 Hz / 60 ms / 1 mm, Kalman defaults, λ = 8 fixed, ξ = 0.8, RMS against the true target from
//! 2 s. Per class: the pursuit law, servo-ff (default K and the best K of a small sweep), the
//! MoveIt-shaped baseline, the default estimator's own error at the controller ticks, and the
//! reference: a constant-acceleration Kalman filter without gate whose `q` is the best of a
//! grid, per class, on the same measurements.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use pursuit_core::estimator::{Estimator, EstimatorParams, FilterParams, KalmanParams};
use pursuit_core::target::TargetState;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use pursuit_core::control::servo_ff::DEFAULT_SERVO_GAIN;

use crate::measurement::MeasurementStream;
use crate::scenario::{LoadOptions, Scenario, TargetSource};
use crate::sim::{run, Sample, TraceSink};
use crate::target_law::TargetLaw;

/// The motion classes, in report order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionClass {
    /// Sines plus a constant drift, ≈ 0.3 m/s (the paper's kind of target).
    Smooth,
    /// 0.3 m/s along −y, C² stops over 0.4 s, 1.2 s rest, C² restarts.
    Conveyor,
    /// r = 0.2 m at 1 rad/s, reversing its direction smoothly (0.6 s) every 3 s.
    Circle,
    /// A sum of sines of 0.3–1.6 rad/s on each axis.
    Manoeuvring,
    /// Slow drift with pauses and a 2 mm tremor at 2 Hz.
    HandHeld,
    /// Thrown up (10 m/s² for 0.25 s), ballistic, caught (10 m/s² for 0.25 s), every 3 s.
    Throw,
    /// Seeded random jerk (bounded), pulled back towards a centre: a jerk-limited path.
    RandomJerk,
}

/// All classes.
pub const CLASSES: [MotionClass; 7] = [
    MotionClass::Smooth,
    MotionClass::Conveyor,
    MotionClass::Circle,
    MotionClass::Manoeuvring,
    MotionClass::HandHeld,
    MotionClass::Throw,
    MotionClass::RandomJerk,
];

impl MotionClass {
    /// Short name (table, JSON).
    pub fn name(self) -> &'static str {
        match self {
            MotionClass::Smooth => "smooth",
            MotionClass::Conveyor => "conveyor",
            MotionClass::Circle => "circle",
            MotionClass::Manoeuvring => "manoeuvring",
            MotionClass::HandHeld => "hand-held",
            MotionClass::Throw => "throw",
            MotionClass::RandomJerk => "random-jerk",
        }
    }
}

/// `∫₀ᵘ smooth` of the quintic smoothstep `smooth(u) = 10u³ − 15u⁴ + 6u⁵` (zero first and
/// second derivatives at 0 and 1) for u in [0, 1]; `u − ½` beyond 1, 0 below 0.
fn smooth_int(u: f64) -> f64 {
    if u <= 0.0 {
        0.0
    } else if u >= 1.0 {
        u - 0.5
    } else {
        u.powi(4) * (2.5 + u * (-3.0 + u))
    }
}

/// Distance travelled by `t` of a speed profile that cruises at `v` for `cruise`, stops
/// (1 − smooth) over `ramp`, rests for `rest`, restarts (smooth) over `ramp`, and repeats;
/// the speed is C².
fn stop_and_go(t: f64, v: f64, cruise: f64, ramp: f64, rest: f64) -> f64 {
    let period = cruise + 2.0 * ramp + rest;
    let per_cycle = v * (cruise + ramp);
    let k = (t / period).floor();
    let tau = t - k * period;
    let within = if tau < cruise {
        v * tau
    } else if tau < cruise + ramp {
        let u = (tau - cruise) / ramp;
        v * (cruise + ramp * (u - smooth_int(u)))
    } else if tau < cruise + ramp + rest {
        v * (cruise + 0.5 * ramp)
    } else {
        let u = (tau - cruise - ramp - rest) / ramp;
        v * (cruise + 0.5 * ramp + ramp * smooth_int(u))
    };
    k * per_cycle + within
}

/// The true position of `class` at `t`; `jerk_path` is the precomputed random path (1 ms grid)
/// for [`MotionClass::RandomJerk`].
fn position(class: MotionClass, t: f64, jerk_path: &[Vector3<f64>]) -> Vector3<f64> {
    use std::f64::consts::TAU;
    match class {
        MotionClass::Smooth => Vector3::new(
            1.25 + 0.25 * (0.5 * t).sin(),
            1.5 - 0.3 * t,
            0.3 + 0.05 * (0.8 * t).sin(),
        ),
        MotionClass::Conveyor => Vector3::new(1.25, 1.5 - stop_and_go(t, 0.3, 1.5, 0.4, 1.2), 0.3),
        MotionClass::Circle => {
            // θ̇ = ±1 rad/s, reversed by 1 − 2·smooth over 0.6 s at the end of every 3 s.
            let (period, turn) = (3.0, 0.6);
            let k = (t / period).floor();
            let tau = t - k * period;
            let sign = if (k as i64) % 2 == 0 { 1.0 } else { -1.0 };
            let cruise = period - turn;
            // Each full period nets `cruise` (the reversal's integral is 0): alternating.
            let base = if (k as i64) % 2 == 0 { 0.0 } else { cruise };
            let within = if tau < cruise {
                tau
            } else {
                let u = (tau - cruise) / turn;
                cruise + turn * (u - 2.0 * smooth_int(u))
            };
            let theta = base + sign * within;
            Vector3::new(1.25 + 0.2 * theta.cos(), 0.6 + 0.2 * theta.sin(), 0.3)
        }
        MotionClass::Manoeuvring => Vector3::new(
            1.25 + 0.15 * (0.3 * t).sin()
                + 0.08 * (0.9 * t + 1.0).sin()
                + 0.04 * (1.6 * t + 2.0).sin(),
            0.6 + 0.18 * (0.4 * t + 0.5).sin()
                + 0.07 * (1.1 * t).sin()
                + 0.04 * (1.5 * t + 1.0).sin(),
            0.3 + 0.08 * (0.35 * t + 2.0).sin() + 0.05 * (1.3 * t + 0.3).sin(),
        ),
        MotionClass::HandHeld => {
            // 0.08 m/s for 1 s, stop over 0.3 s, 1 s pause, restart over 0.3 s; the drift
            // direction turns by 90° about z each cycle (a smooth sweep of the heading would
            // add acceleration at rest; here the direction changes only during the pause).
            let (cruise, ramp, rest) = (1.0, 0.3, 1.0);
            let period = cruise + 2.0 * ramp + rest;
            let cycles = (t / period).floor() as i64;
            let mut p = Vector3::new(1.25, 0.6, 0.3);
            let step = 0.08 * (cruise + ramp);
            let dir = |k: i64| match k.rem_euclid(4) {
                0 => Vector3::new(1.0, 0.0, 0.0),
                1 => Vector3::new(0.0, 1.0, 0.0),
                2 => Vector3::new(-1.0, 0.0, 0.0),
                _ => Vector3::new(0.0, -1.0, 0.0),
            };
            for k in 0..cycles {
                p += dir(k) * step;
            }
            // The cycle restarts at the start of its motion (the pause sits at its end).
            let tau = t - cycles as f64 * period;
            let s = stop_and_go(tau, 0.08, cruise, ramp, rest).min(step);
            p += dir(cycles) * s;
            let w = TAU * 2.0;
            p + 0.002 * Vector3::new((w * t).sin(), (w * t + 2.1).sin(), (w * t + 4.2).sin())
        }
        MotionClass::Throw => {
            let (g, a, ta) = (9.81, 10.0, 0.25);
            let v = a * ta;
            let flight = 2.0 * v / g;
            let period = 3.0;
            let first = 2.5;
            let z = if t < first {
                0.0
            } else {
                let k = ((t - first) / period).floor();
                let tau = t - first - k * period;
                let rise = 0.5 * a * ta * ta;
                if tau < ta {
                    0.5 * a * tau * tau
                } else if tau < ta + flight {
                    let s = tau - ta;
                    rise + v * s - 0.5 * g * s * s
                } else if tau < 2.0 * ta + flight {
                    let s = tau - ta - flight;
                    rise - v * s + 0.5 * a * s * s
                } else {
                    0.0
                }
            };
            Vector3::new(1.25, 1.5 - 0.3 * t, 0.1 + z)
        }
        MotionClass::RandomJerk => {
            let i = (t / JERK_DT).floor().max(0.0) as usize;
            jerk_path[i.min(jerk_path.len() - 1)]
        }
    }
}

const JERK_DT: f64 = 0.001;

/// A random jerk-limited path on a 1 ms grid: per axis, a jerk redrawn uniformly in ±4 m/s³
/// every 0.3 s plus a pull towards the centre (triple pole at 2 rad/s), clamped to ±6 m/s³,
/// integrated exactly (the acceleration is continuous: C²).
fn jerk_path(seed: u64, duration: f64) -> Vec<Vector3<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6a65_726b);
    let centre = Vector3::new(1.25, 0.6, 0.3);
    let n = (duration / JERK_DT).ceil() as usize + 2;
    let mut out = Vec::with_capacity(n);
    let (mut p, mut v, mut a) = (centre, Vector3::<f64>::zeros(), Vector3::<f64>::zeros());
    let redraw = (0.3 / JERK_DT).round() as usize;
    let mut u = Vector3::<f64>::zeros();
    for i in 0..n {
        out.push(p);
        if i % redraw == 0 {
            u = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
        }
        let h = JERK_DT;
        for c in 0..3 {
            let j =
                (4.0 * u[c] - 8.0 * (p[c] - centre[c]) - 12.0 * v[c] - 6.0 * a[c]).clamp(-6.0, 6.0);
            p[c] += v[c] * h + a[c] * h * h / 2.0 + j * h * h * h / 6.0;
            v[c] += a[c] * h + j * h * h / 2.0;
            a[c] += j * h;
        }
    }
    out
}

/// The class's true motion as a CSV of samples (100 Hz, `t,x,y,z`) over `[0, duration + 0.5]`.
pub fn class_csv(class: MotionClass, seed: u64, duration: f64) -> String {
    let path = match class {
        MotionClass::RandomJerk => jerk_path(seed, duration + 1.0),
        _ => Vec::new(),
    };
    let n = ((duration + 0.5) * 100.0).round() as usize;
    let mut s = String::from("t,x,y,z\n");
    for i in 0..=n {
        let t = i as f64 * 0.01;
        let p = position(class, t, &path);
        let _ = writeln!(s, "{t},{},{},{}", p.x, p.y, p.z);
    }
    s
}

/// The class's true motion as a law (the C² spline through [`class_csv`]).
pub fn class_law(class: MotionClass, seed: u64, duration: f64) -> Result<TargetLaw, String> {
    TargetLaw::from_csv_str(&class_csv(class, seed, duration), class.name())
        .map_err(|e| e.to_string())
}

/// Options of one evaluation.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Seed of the measurement noise and the random path.
    pub seed: u64,
    /// Simulated time per run `[s]` (RMS from 2 s; > 2.5).
    pub duration: f64,
    /// servo-ff gains swept for the best K (the default K is always included).
    pub servo_gains: Vec<f64>,
    /// The reference filter's `q` grid `[m²/s⁵]`.
    pub q_grid: Vec<f64>,
    /// Acceleration limits of A1..A3 `[rad/s²]` enforced on every law (`[limits] accel`;
    /// `None`: the transport preset's, which has none beyond the servo default `v_max/(4T)`).
    pub accel_limits: Option<Vec<f64>>,
    /// The pursuit law as the evaluation runs it by default (issue 14's setup: λ = 8, ξ = 0.8,
    /// measured feedback).
    pub pursuit: PursuitConfig,
    /// The pursuit law closed on its program ([`PursuitFeedback::Program`]): a second row.
    pub pursuit_program: PursuitConfig,
}

/// One configuration of the pursuit law in the evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PursuitConfig {
    /// λ.
    pub lambda: Lambda,
    /// Damping ξ.
    pub xi: f64,
    /// `[controller] feedback = "program"` (else `"measured"`).
    pub program: bool,
}

impl PursuitConfig {
    /// Issue 14's pursuit law: λ = 8 fixed, ξ = 0.8, measured feedback.
    pub const DEFAULT: PursuitConfig = PursuitConfig {
        lambda: Lambda::Fixed(8.0),
        xi: 0.8,
        program: false,
    };
    /// Closed on its program, λ = 40, ξ = 2 (the best single setting, by the geometric mean
    /// of the tool RMS over the classes, of λ ∈ 8…56 × ξ ∈ {1, 1.4, 2}; docs/estimation.md).
    pub const PROGRAM: PursuitConfig = PursuitConfig {
        lambda: Lambda::Fixed(40.0),
        xi: 2.0,
        program: true,
    };
}

/// The KR 30-3 six-axis preset's acceleration limits of A1..A3, 350, 315, 350 °/s² (assumed:
/// data-sheet speed in 0.4 s, docs/robots.md), in rad/s²: the evaluation's default limits.
pub fn kr30_3_transport_accel() -> Vec<f64> {
    [350.0f64, 315.0, 350.0]
        .iter()
        .map(|d| d.to_radians())
        .collect()
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            seed: 1,
            duration: 8.0,
            servo_gains: vec![4.0, 6.0, 8.0, 12.0, 16.0, 32.0],
            q_grid: (0..=16)
                .map(|k| 10f64.powf(-5.0 + 0.5 * k as f64))
                .collect(),
            accel_limits: Some(kr30_3_transport_accel()),
            pursuit: PursuitConfig::DEFAULT,
            pursuit_program: PursuitConfig::PROGRAM,
        }
    }
}

/// The pursuit law's λ in one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Lambda {
    /// Constant λ `[1/s]`.
    Fixed(f64),
    /// The paper's online tuning: λ ∈ [3, 21] 1/s, |λ̇| ≤ 80 1/s², λ0 = 12.
    Adaptive,
}

/// A law of the comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
enum LawSpec {
    Pursuit(PursuitConfig),
    ServoFf(f64),
    Baseline,
}

/// What one run measured; the effort over the RMS window (from 2 s), worst joint.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct RunFigures {
    /// Tool RMS against the true target `[mm]` (∞, `null` in JSON, if the run diverged).
    pub tool_mm: f64,
    /// RMS program joint acceleration of the worst joint `[rad/s²]`.
    pub program_accel_rms: f64,
    /// RMS actual (drive output) joint acceleration of the worst joint `[rad/s²]`.
    pub actual_accel_rms: f64,
    /// Peak |actual joint acceleration| of the worst joint `[rad/s²]`.
    pub actual_accel_peak: f64,
    /// RMS program joint jerk of the worst joint `[rad/s³]`.
    pub program_jerk_rms: f64,
    /// RMS actual joint jerk of the worst joint `[rad/s³]`.
    pub actual_jerk_rms: f64,
    /// Time a joint limit scaled the demand `[s]` (whole run).
    pub time_at_limit_s: f64,
    /// Measurements rejected by the estimator's gate.
    pub rejected: u64,
    /// Measurements used.
    pub used: u64,
}

/// One class's figures (lengths in mm).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClassResult {
    /// Class name.
    pub class: String,
    /// The pursuit law on the default estimator ([`EvalOptions::pursuit`]).
    pub pursuit: RunFigures,
    /// The pursuit law closed on its program ([`EvalOptions::pursuit_program`]).
    pub pursuit_program: RunFigures,
    /// servo-ff at its default K.
    pub servo_ff: RunFigures,
    /// servo-ff at its best K of the sweep.
    pub servo_ff_best: RunFigures,
    /// That K `[1/s]`.
    pub servo_ff_best_k: f64,
    /// The MoveIt-shaped baseline.
    pub baseline: RunFigures,
    /// The default estimator's own RMS error at the controller ticks (from 2 s).
    pub estimator_mm: f64,
    /// The reference filter's own RMS error (best `q` of the grid, no gate).
    pub reference_mm: f64,
    /// The reference's `q` `[m²/s⁵]`.
    pub reference_q: f64,
    /// Pursuit tool RMS over the reference's own error.
    pub pursuit_over_reference: f64,
}

/// The evaluation's report.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EvalReport {
    /// Seed.
    pub seed: u64,
    /// Duration per run `[s]`.
    pub duration_s: f64,
    /// The acceleration limits every law ran under `[rad/s²]` (`null`: none given).
    pub accel_limits_rad_s2: Option<Vec<f64>>,
    /// The pursuit law's default configuration.
    pub pursuit: PursuitConfig,
    /// The pursuit law closed on its program.
    pub pursuit_program: PursuitConfig,
    /// Per class.
    pub classes: Vec<ClassResult>,
}

const PERIOD: f64 = 0.004;
const RMS_FROM: f64 = 2.0;

/// The law of one run: its `[controller]` lines (the λ line included).
fn law_lines(law: &LawSpec) -> String {
    let servo = format!("xi = 0.8\n{}", lambda_line(&Lambda::Fixed(8.0)));
    match law {
        LawSpec::Pursuit(p) => format!(
            "xi = {:?}\n{}{}",
            p.xi,
            lambda_line(&p.lambda),
            if p.program {
                "\nfeedback = \"program\""
            } else {
                ""
            }
        ),
        LawSpec::ServoFf(k) => format!("{servo}\nlaw = \"servo-ff\"\nservo_gain = {k:?}"),
        LawSpec::Baseline => format!("{servo}\nlaw = \"servo-baseline\""),
    }
}

fn lambda_line(l: &Lambda) -> String {
    match l {
        Lambda::Fixed(v) => format!("lambda = {{ mode = \"fixed\", value = {v:?} }}"),
        Lambda::Adaptive => {
            "lambda = { mode = \"adaptive\", min = 3.0, max = 21.0, rate = 80.0, initial = 12.0 }"
                .into()
        }
    }
}

fn scenario_text(p0: Vector3<f64>, controller_extra: &str, o: &EvalOptions) -> String {
    let (seed, duration) = (o.seed, o.duration);
    let limits = match &o.accel_limits {
        Some(a) => format!(
            "[limits]\naccel = [{}]\n",
            a.iter()
                .map(|v| format!("{v:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None => String::new(),
    };
    format!(
        r#"
[robot]
preset = "kr30-3-transport"
[target]
position = ["{:?}", "{:?}", "{:?}"]
[measurement]
rate = 25.0
latency = 0.06
noise_pos = 0.001
orientation = false
seed = {seed}
[estimator]
kind = "kalman"
[initial]
offset = [0.0, 0.0, 0.8]
[controller]
period = {PERIOD}
delay = 0
hold = "acceleration"
{controller_extra}
[drive]
model = "servo2"
T = 0.018
zeta = 0.55
[sim]
duration = {duration}
step = 0.0004
trace_every = {PERIOD}
rms_from = {RMS_FROM}
{limits}"#,
        p0.x, p0.y, p0.z
    )
}

struct Discard;

impl TraceSink for Discard {
    fn sample(&mut self, _: &Sample) -> std::io::Result<()> {
        Ok(())
    }
}

fn load(text: &str, law: &TargetLaw) -> Result<Scenario, String> {
    let opts = LoadOptions {
        base_dir: PathBuf::from("."),
    };
    let mut sc = Scenario::from_str(text, "eval.toml", "eval", &opts).map_err(|e| e.to_string())?;
    sc.target = TargetSource::Law(law.clone());
    Ok(sc)
}

/// One run of `law` on `law_target`'s class.
fn run_law(
    p0: Vector3<f64>,
    spec: &LawSpec,
    o: &EvalOptions,
    target: &TargetLaw,
) -> Result<RunFigures, String> {
    let sc = load(&scenario_text(p0, &law_lines(spec), o), target)?;
    let s = run(&sc, &mut Discard).map_err(|e| e.to_string())?;
    let tool = if s.diverged {
        f64::INFINITY
    } else {
        s.rms_error_after_settle_m.unwrap_or(f64::INFINITY)
    };
    let f = |v: Option<f64>| v.unwrap_or(f64::NAN);
    Ok(RunFigures {
        tool_mm: tool * 1e3,
        program_accel_rms: f(s.program_accel_rms_max_rad_s2),
        actual_accel_rms: f(s.actual_accel_rms_max_rad_s2),
        actual_accel_peak: f(s.actual_accel_peak_max_rad_s2),
        program_jerk_rms: f(s.program_jerk_rms_max_rad_s3),
        actual_jerk_rms: f(s.actual_jerk_rms_max_rad_s3),
        time_at_limit_s: s.time_at_limit_s,
        rejected: s.rejected_measurements,
        used: s.measurements_used,
    })
}

/// The RMS error [m] from 2 s of an estimator fed the scenario's measurement stream, at the
/// controller ticks (what the law sees).
fn estimator_rms(sc: &Scenario, params: EstimatorParams, law: &TargetLaw) -> Result<f64, String> {
    let mp = sc
        .measured
        .as_ref()
        .and_then(|m| m.measurement.clone())
        .ok_or("no [measurement]")?;
    let mut stream = MeasurementStream::new(mp).map_err(|e| e.to_string())?;
    let mut est = Estimator::new(params).map_err(|e| e.to_string())?;
    let truth = |t: f64| -> TargetState { law.sample(t) };
    let (mut sum, mut n) = (0.0, 0usize);
    let ticks = (sc.duration / PERIOD).round() as usize;
    for k in 0..=ticks {
        let t = k as f64 * PERIOD;
        while let Some(m) = stream.poll(t, &truth) {
            est.update(&m);
        }
        if t >= RMS_FROM {
            let e = est.estimate(t);
            sum += (e.target.position - law.sample(t).position).norm_squared();
            n += 1;
        }
    }
    Ok(if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    })
}

fn eval_class(class: MotionClass, o: &EvalOptions) -> Result<ClassResult, String> {
    let law = class_law(class, o.seed, o.duration)?;
    let p0 = law.sample(0.0).position;
    let mut gains = vec![DEFAULT_SERVO_GAIN];
    gains.extend(
        o.servo_gains
            .iter()
            .copied()
            .filter(|&k| k != DEFAULT_SERVO_GAIN),
    );
    let mut laws = vec![
        LawSpec::Pursuit(o.pursuit),
        LawSpec::Baseline,
        LawSpec::Pursuit(o.pursuit_program),
    ];
    laws.extend(gains.iter().map(|&k| LawSpec::ServoFf(k)));
    let runs: Vec<RunFigures> = laws
        .par_iter()
        .map(|spec| run_law(p0, spec, o, &law))
        .collect::<Result<_, _>>()?;
    let sc = load(&scenario_text(p0, &law_lines(&laws[0]), o), &law)?;
    let default = sc
        .measured
        .as_ref()
        .map(|m| m.tracking.estimator)
        .ok_or("no estimator")?;
    let estimator = estimator_rms(&sc, default, &law)?;
    let refs: Vec<f64> = o
        .q_grid
        .par_iter()
        .map(|&q| {
            let mut p = default;
            p.filter = FilterParams::Kalman(KalmanParams {
                q,
                gate_chi2: f64::MAX,
                adapt_max: 1.0,
                ..match default.filter {
                    FilterParams::Kalman(k) => k,
                    _ => KalmanParams::default(),
                }
            });
            p.reinit_after = u32::MAX;
            estimator_rms(&sc, p, &law)
        })
        .collect::<Result<_, _>>()?;
    let (ri, reference) =
        refs.iter().copied().enumerate().fold(
            (0, f64::INFINITY),
            |b, (i, r)| if r < b.1 { (i, r) } else { b },
        );
    let (bi, _) = runs[3..]
        .iter()
        .enumerate()
        .fold((0, f64::INFINITY), |b, (i, r)| {
            if r.tool_mm < b.1 {
                (i, r.tool_mm)
            } else {
                b
            }
        });
    Ok(ClassResult {
        class: class.name().into(),
        pursuit: runs[0],
        pursuit_program: runs[2],
        servo_ff: runs[3],
        servo_ff_best: runs[3 + bi],
        servo_ff_best_k: gains[bi],
        baseline: runs[1],
        estimator_mm: estimator * 1e3,
        reference_mm: reference * 1e3,
        reference_q: o.q_grid.get(ri).copied().unwrap_or(f64::NAN),
        pursuit_over_reference: runs[0].tool_mm / (reference * 1e3),
    })
}

fn check_duration(o: &EvalOptions) -> Result<(), String> {
    if !(o.duration.is_finite() && o.duration > RMS_FROM + 0.5 && o.duration <= 600.0) {
        return Err(format!(
            "duration: must be in ({}, 600] s, got {}",
            RMS_FROM + 0.5,
            o.duration
        ));
    }
    Ok(())
}

/// Run the evaluation on `classes` (runs in parallel on rayon; the result does not depend on
/// the thread count).
pub fn evaluate(classes: &[MotionClass], o: &EvalOptions) -> Result<EvalReport, String> {
    check_duration(o)?;
    let classes = classes
        .par_iter()
        .map(|&c| eval_class(c, o))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(EvalReport {
        seed: o.seed,
        duration_s: o.duration,
        accel_limits_rad_s2: o.accel_limits.clone(),
        pursuit: o.pursuit,
        pursuit_program: o.pursuit_program,
        classes,
    })
}

/// One point of a Pareto sweep.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ParetoPoint {
    /// `"pursuit"` (measured feedback, [`EvalOptions::pursuit`]'s ξ), `"pursuit-program"`
    /// (program feedback, [`EvalOptions::pursuit_program`]'s ξ) or `"servo-ff"`.
    pub law: &'static str,
    /// λ (pursuit; `null` for the adaptive λ) or K (servo-ff) `[1/s]`.
    pub gain: Option<f64>,
    /// The run's figures.
    pub figures: RunFigures,
}

/// One class's Pareto sweep.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ParetoClass {
    /// Class name.
    pub class: String,
    /// Pursuit over λ (fixed λ in the order given, then the adaptive λ), pursuit closed on its
    /// program over λ, then servo-ff over K.
    pub points: Vec<ParetoPoint>,
}

/// The gains of a Pareto sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct ParetoGains {
    /// Fixed λ of the pursuit law `[1/s]` (the adaptive λ is always added).
    pub lambdas: Vec<f64>,
    /// Fixed λ of the pursuit law closed on its program `[1/s]`.
    pub program_lambdas: Vec<f64>,
    /// servo-ff K `[1/s]`.
    pub servo_gains: Vec<f64>,
}

impl Default for ParetoGains {
    fn default() -> Self {
        ParetoGains {
            lambdas: vec![4.0, 6.0, 8.0, 12.0, 16.0, 20.0, 28.0, 40.0],
            program_lambdas: vec![8.0, 12.0, 16.0, 20.0, 28.0, 40.0, 56.0],
            servo_gains: vec![4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0],
        }
    }
}

/// The Pareto sweep: per class, the pursuit law over λ (and the adaptive λ), the pursuit law
/// closed on its program over λ, and servo-ff over K, under the same limits and measurements
/// (parallel on rayon; deterministic).
pub fn pareto(
    classes: &[MotionClass],
    o: &EvalOptions,
    g: &ParetoGains,
) -> Result<Vec<ParetoClass>, String> {
    check_duration(o)?;
    let with = |base: PursuitConfig, lambda| LawSpec::Pursuit(PursuitConfig { lambda, ..base });
    let mut specs: Vec<LawSpec> = g
        .lambdas
        .iter()
        .map(|&l| with(o.pursuit, Lambda::Fixed(l)))
        .collect();
    specs.push(with(o.pursuit, Lambda::Adaptive));
    specs.extend(
        g.program_lambdas
            .iter()
            .map(|&l| with(o.pursuit_program, Lambda::Fixed(l))),
    );
    specs.extend(g.servo_gains.iter().map(|&k| LawSpec::ServoFf(k)));
    let laws = classes
        .iter()
        .map(|&c| class_law(c, o.seed, o.duration))
        .collect::<Result<Vec<_>, _>>()?;
    let jobs: Vec<(usize, LawSpec)> = (0..classes.len())
        .flat_map(|c| specs.iter().map(move |s| (c, *s)))
        .collect();
    let runs: Vec<RunFigures> = jobs
        .par_iter()
        .map(|(c, spec)| run_law(laws[*c].sample(0.0).position, spec, o, &laws[*c]))
        .collect::<Result<_, _>>()?;
    Ok(classes
        .iter()
        .enumerate()
        .map(|(c, class)| ParetoClass {
            class: class.name().into(),
            points: specs
                .iter()
                .zip(&runs[c * specs.len()..(c + 1) * specs.len()])
                .map(|(spec, f)| ParetoPoint {
                    law: match spec {
                        LawSpec::ServoFf(_) => "servo-ff",
                        LawSpec::Pursuit(p) if p.program => "pursuit-program",
                        _ => "pursuit",
                    },
                    gain: match spec {
                        LawSpec::Pursuit(PursuitConfig {
                            lambda: Lambda::Fixed(l),
                            ..
                        }) => Some(*l),
                        LawSpec::ServoFf(k) => Some(*k),
                        _ => None,
                    },
                    figures: *f,
                })
                .collect(),
        })
        .collect())
}

/// Where a class's pursuit points stand against servo-ff's at equal or lower acceleration.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ParetoVerdict {
    /// The pursuit point (either feedback) with the lowest ratio below.
    pub law: &'static str,
    /// Its λ (`null`: the adaptive λ).
    pub gain: Option<f64>,
    /// Its tool RMS `[mm]`.
    pub tool_mm: f64,
    /// Its RMS actual joint acceleration `[rad/s²]`.
    pub actual_accel_rms: f64,
    /// servo-ff's front at that acceleration `[mm]` ([`pareto_verdict`]).
    pub servo_ff_mm: f64,
    /// `tool_mm / servo_ff_mm`: < 1 where pursuit is lower at equal acceleration.
    pub ratio: f64,
}

/// servo-ff's front: the tool RMS it reaches at RMS actual acceleration `x`, from its
/// non-dominated points (sorted by acceleration), interpolated linearly in log–log between
/// neighbours (as if K could be tuned between the grid's values); beyond its last point the last
/// point's RMS (more acceleration bought servo-ff nothing), before its first point the first
/// point's (servo-ff needs more acceleration for it: conservative for the pursuit law).
fn servo_front(front: &[(f64, f64)], x: f64) -> f64 {
    match front {
        [] => f64::INFINITY,
        [first, ..] if x <= first.0 => first.1,
        [.., last] if x >= last.0 => last.1,
        _ => {
            let i = front
                .iter()
                .position(|p| p.0 > x)
                .unwrap_or(front.len() - 1);
            let ((x0, y0), (x1, y1)) = (front[i - 1], front[i]);
            let u = (x / x0).ln() / (x1 / x0).ln();
            (y0.ln() + u * (y1 / y0).ln()).exp()
        }
    }
}

/// The pursuit point (either feedback) with the lowest tool RMS relative to servo-ff's front
/// at the same RMS actual acceleration ([`servo_front`]); `None` if a side has no finite
/// point.
pub fn pareto_verdict(c: &ParetoClass) -> Option<ParetoVerdict> {
    let mut servo: Vec<(f64, f64)> = c
        .points
        .iter()
        .filter(|p| p.law == "servo-ff")
        .map(|p| (p.figures.actual_accel_rms, p.figures.tool_mm))
        .filter(|(x, y)| x.is_finite() && y.is_finite() && *x > 0.0 && *y > 0.0)
        .collect();
    servo.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut front: Vec<(f64, f64)> = Vec::new();
    for p in servo {
        if front.last().is_none_or(|l| p.1 < l.1) {
            front.push(p);
        }
    }
    let mut best: Option<ParetoVerdict> = None;
    for p in c.points.iter().filter(|p| p.law != "servo-ff") {
        let (x, y) = (p.figures.actual_accel_rms, p.figures.tool_mm);
        if !(x.is_finite() && y.is_finite() && x > 0.0) {
            continue;
        }
        let s = servo_front(&front, x);
        if !s.is_finite() {
            continue;
        }
        let v = ParetoVerdict {
            law: p.law,
            gain: p.gain,
            tool_mm: y,
            actual_accel_rms: x,
            servo_ff_mm: s,
            ratio: y / s,
        };
        if best.is_none_or(|b| v.ratio < b.ratio) {
            best = Some(v);
        }
    }
    best
}

/// The verdicts as a Markdown table.
pub fn pareto_table(p: &[ParetoClass]) -> String {
    let mut s = String::from(
        "| class | best pursuit point (λ) | its tool RMS @ RMS accel | servo-ff front at that accel | ratio |\n| --- | --- | --- | --- | --- |\n",
    );
    for c in p {
        match pareto_verdict(c) {
            Some(v) => {
                let _ = writeln!(
                    s,
                    "| {} | {} ({}) | {:.2} mm @ {:.2} rad/s² | {:.2} mm | {:.2}x |",
                    c.class,
                    v.law,
                    v.gain
                        .map(|g| format!("{g}"))
                        .unwrap_or_else(|| "adaptive".into()),
                    v.tool_mm,
                    v.actual_accel_rms,
                    v.servo_ff_mm,
                    v.ratio
                );
            }
            None => {
                let _ = writeln!(s, "| {} | – | – | – | – |", c.class);
            }
        }
    }
    s
}

/// The sweep as CSV: `class,law,gain,tool_mm,program_accel_rms,actual_accel_rms,
/// actual_accel_peak,program_jerk_rms,actual_jerk_rms,time_at_limit_s` (gain empty for the
/// adaptive λ).
pub fn pareto_csv(p: &[ParetoClass]) -> String {
    let mut s = String::from(
        "class,law,gain,tool_mm,program_accel_rms,actual_accel_rms,actual_accel_peak,program_jerk_rms,actual_jerk_rms,time_at_limit_s\n",
    );
    for c in p {
        for pt in &c.points {
            let f = &pt.figures;
            let _ = writeln!(
                s,
                "{},{},{},{:.4},{:.4},{:.4},{:.4},{:.2},{:.2},{:.3}",
                c.class,
                pt.law,
                pt.gain.map(|g| format!("{g}")).unwrap_or_default(),
                f.tool_mm,
                f.program_accel_rms,
                f.actual_accel_rms,
                f.actual_accel_peak,
                f.program_jerk_rms,
                f.actual_jerk_rms,
                f.time_at_limit_s
            );
        }
    }
    s
}

/// The report as a Markdown table: per law the tool RMS `[mm]` and, after `@`, the RMS
/// actual joint acceleration of the worst joint `[rad/s²]`.
pub fn table(r: &EvalReport) -> String {
    let mut s = String::from(
        "| class | pursuit | pursuit, program feedback | servo-ff default K | servo-ff best (K) | baseline | estimator | reference (q) | best pursuit / servo-ff best | rejected / used |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    let cell = |f: &RunFigures| format!("{:.2} @ {:.2}", f.tool_mm, f.actual_accel_rms);
    for c in &r.classes {
        let best = c.pursuit.tool_mm.min(c.pursuit_program.tool_mm);
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} ({}) | {} | {:.2} | {:.2} ({:.0e}) | {:.2}x | {} / {} |",
            c.class,
            cell(&c.pursuit),
            cell(&c.pursuit_program),
            cell(&c.servo_ff),
            cell(&c.servo_ff_best),
            c.servo_ff_best_k,
            cell(&c.baseline),
            c.estimator_mm,
            c.reference_mm,
            c.reference_q,
            best / c.servo_ff_best.tool_mm,
            c.pursuit.rejected,
            c.pursuit.used
        );
    }
    s
}

/// One bar series: name, colour, value of a class.
type Series = (
    &'static str,
    plotters::style::RGBColor,
    fn(&ClassResult) -> f64,
);

/// Grouped bars (log scale, mm) per class: the laws' tool RMS, the estimator's and the
/// reference's own error, as SVG.
pub fn write_plot(r: &EvalReport, path: &Path) -> Result<(), String> {
    use plotters::prelude::*;
    crate::plot::ensure_font();
    let series: [Series; 7] = [
        ("pursuit", RGBColor(31, 119, 180), |c| c.pursuit.tool_mm),
        ("pursuit, program", RGBColor(23, 190, 207), |c| {
            c.pursuit_program.tool_mm
        }),
        ("servo-ff default K", RGBColor(255, 127, 14), |c| {
            c.servo_ff.tool_mm
        }),
        ("servo-ff best K", RGBColor(44, 160, 44), |c| {
            c.servo_ff_best.tool_mm
        }),
        ("baseline", RGBColor(214, 39, 40), |c| c.baseline.tool_mm),
        ("estimator", RGBColor(148, 103, 189), |c| c.estimator_mm),
        ("reference", RGBColor(127, 127, 127), |c| c.reference_mm),
    ];
    let e = |x: &dyn std::fmt::Display| format!("{}: cannot draw plot: {x}", path.display());
    let root = SVGBackend::new(path, (1100, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let n = r.classes.len() as f64;
    let hi = r
        .classes
        .iter()
        .flat_map(|c| series.iter().map(move |s| (s.2)(c)))
        .filter(|v| v.is_finite())
        .fold(1.0f64, f64::max)
        * 2.0;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("tool and estimate RMS per motion class, seed {}", r.seed),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..n, (0.1f64..hi).log_scale())
        .map_err(|x| e(&x))?;
    let names: Vec<String> = r.classes.iter().map(|c| c.class.clone()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(r.classes.len() * 2 + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - x.floor() - 0.5).abs() < 1e-6 && i < names.len() {
                names[i].clone()
            } else {
                String::new()
            }
        })
        .y_desc("RMS [mm]")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|x| e(&x))?;
    let w = 0.8 / series.len() as f64;
    for (k, (name, col, f)) in series.iter().enumerate() {
        let col = *col;
        chart
            .draw_series(r.classes.iter().enumerate().map(|(i, c)| {
                let x0 = i as f64 + 0.1 + k as f64 * w;
                let v = f(c);
                let v = if v.is_finite() { v.max(0.1) } else { hi };
                Rectangle::new([(x0, 0.1), (x0 + w * 0.9, v)], col.filled())
            }))
            .map_err(|x| e(&x))?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], col.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// One class's Pareto plot, SVG (PNG if `path` ends in `.png`): tool RMS `[mm]` against the
/// RMS actual joint acceleration of the worst joint `[rad/s²]` (both log), the pursuit law
/// over λ with either feedback (the adaptive λ a separate marker) and servo-ff over K, each
/// point labelled with its gain.
pub fn write_pareto_plot(c: &ParetoClass, o: &EvalOptions, path: &Path) -> Result<(), String> {
    use plotters::prelude::*;
    crate::plot::ensure_font();
    let e = |x: String| format!("{}: cannot draw plot: {x}", path.display());
    let size = (720, 480);
    if path.extension().is_some_and(|x| x == "png") {
        draw_pareto(BitMapBackend::new(path, size).into_drawing_area(), c, o).map_err(e)
    } else {
        draw_pareto(SVGBackend::new(path, size).into_drawing_area(), c, o).map_err(e)
    }
}

/// The power of ten at or below `x > 0`.
fn decade_below(x: f64) -> f64 {
    10f64.powf(x.log10().floor())
}

fn draw_pareto<DB: plotters::prelude::DrawingBackend>(
    root: plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    c: &ParetoClass,
    o: &EvalOptions,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    use plotters::prelude::*;
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let finite = |x: f64, y: f64| x.is_finite() && y.is_finite() && x > 0.0 && y > 0.0;
    let all: Vec<(f64, f64)> = c
        .points
        .iter()
        .map(|p| (p.figures.actual_accel_rms, p.figures.tool_mm))
        .filter(|&(x, y)| finite(x, y))
        .collect();
    // The tool RMS axis up to 4× the lowest: points beyond (runs that oscillate against the
    // limits, tens to hundreds of mm) are left out and counted in the legend.
    let y0 = all.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let y_cap = 4.0 * y0;
    let shown = |x: f64, y: f64| finite(x, y) && y <= y_cap;
    let (mut x0, mut x1, mut y1) = (f64::INFINITY, 0.0f64, 0.0f64);
    for &(x, y) in all.iter().filter(|p| shown(p.0, p.1)) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y1 = y1.max(y);
    }
    let (y0, x0, x1, y1) = if all.is_empty() {
        (0.1, 0.1, 10.0, 10.0)
    } else {
        (y0, x0, x1, y1)
    };
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let limits = match &o.accel_limits {
        Some(_) => "KR 30-3 accel limits",
        None => "no accel limits",
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "{}: tool RMS vs joint acceleration, seed {}, {limits}",
                c.class, o.seed
            ),
            ("sans-serif", 17),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        // Each axis from a power of ten (plotters labels a log axis only if it holds one).
        .build_cartesian_2d(
            (decade_below(x0 / 1.3)..x1 * 1.3).log_scale(),
            (decade_below(y0 / 1.3)..y1 * 1.3).log_scale(),
        )
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("RMS actual joint acceleration, worst joint [rad/s²]")
        .y_desc("tool RMS [mm]")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|x| e(&x))?;
    let blue = RGBColor(31, 119, 180);
    let green = RGBColor(44, 160, 44);
    let cyan = RGBColor(23, 190, 207);
    for (law, col, prefix) in [
        ("pursuit", blue, "λ"),
        ("pursuit-program", cyan, "λ"),
        ("servo-ff", green, "K"),
    ] {
        let line: Vec<(f64, f64, Option<f64>)> = c
            .points
            .iter()
            .filter(|p| p.law == law && p.gain.is_some())
            .map(|p| (p.figures.actual_accel_rms, p.figures.tool_mm, p.gain))
            .collect();
        let off = line.iter().filter(|p| !shown(p.0, p.1)).count();
        let line: Vec<_> = line.into_iter().filter(|p| shown(p.0, p.1)).collect();
        let label = if off > 0 {
            format!("{law} over {prefix} ({off} off scale)")
        } else {
            format!("{law} over {prefix}")
        };
        chart
            .draw_series(LineSeries::new(
                line.iter().map(|p| (p.0, p.1)),
                col.stroke_width(2),
            ))
            .map_err(|x| e(&x))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)));
        chart
            .draw_series(line.iter().map(|p| {
                EmptyElement::at((p.0, p.1))
                    + Circle::new((0, 0), 3, col.filled())
                    + Text::new(
                        format!("{}", p.2.unwrap_or(f64::NAN)),
                        (4, -14),
                        ("sans-serif", 11).into_font().color(&col),
                    )
            }))
            .map_err(|x| e(&x))?;
    }
    let adaptive: Vec<(f64, f64)> = c
        .points
        .iter()
        .filter(|p| p.law == "pursuit" && p.gain.is_none())
        .map(|p| (p.figures.actual_accel_rms, p.figures.tool_mm))
        .filter(|&(x, y)| shown(x, y))
        .collect();
    let red = RGBColor(214, 39, 40);
    chart
        .draw_series(
            adaptive
                .iter()
                .map(|&p| TriangleMarker::new(p, 7, red.filled())),
        )
        .map_err(|x| e(&x))?
        .label("pursuit, adaptive λ (paper)")
        .legend(move |(x, y)| TriangleMarker::new((x + 9, y), 6, red.filled()));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Position, velocity, acceleration by central differences of the generator.
    fn derivs(class: MotionClass, t: f64, path: &[Vector3<f64>]) -> [Vector3<f64>; 3] {
        let h = 1e-3;
        let p = |t| position(class, t, path);
        [
            p(t),
            (p(t + h) - p(t - h)) / (2.0 * h),
            (p(t + h) - 2.0 * p(t) + p(t - h)) / (h * h),
        ]
    }

    #[test]
    fn conveyor_and_circle_are_c2_with_the_specified_speeds() {
        for class in [MotionClass::Conveyor, MotionClass::Circle] {
            let mut prev = derivs(class, 0.1, &[]);
            let (mut vmax, mut vmin) = (0.0f64, f64::INFINITY);
            let mut t = 0.1;
            while t < 9.0 {
                t += 0.002;
                let d = derivs(class, t, &[]);
                // Continuity of p, v, a at a 2 ms grid: jumps bounded by what a bounded
                // derivative gives (a C² law: |Δa| ≤ max|ȧ|·Δt).
                assert!((d[0] - prev[0]).norm() < 0.002, "{class:?} p at {t}");
                assert!((d[1] - prev[1]).norm() < 0.01, "{class:?} v at {t}");
                assert!((d[2] - prev[2]).norm() < 0.1, "{class:?} a at {t}");
                vmax = vmax.max(d[1].norm());
                vmin = vmin.min(d[1].norm());
                prev = d;
            }
            match class {
                MotionClass::Conveyor => {
                    assert!((vmax - 0.3).abs() < 1e-3, "{vmax}");
                    assert!(vmin < 1e-6, "rests: {vmin}");
                }
                _ => {
                    assert!((vmax - 0.2).abs() < 1e-3, "r·ω = 0.2 m/s: {vmax}");
                    assert!(vmin < 1e-3, "reverses: {vmin}");
                }
            }
        }
    }

    #[test]
    fn stop_and_go_rests_for_the_given_time() {
        let s0 = stop_and_go(1.9, 0.3, 1.5, 0.4, 1.2);
        let s1 = stop_and_go(3.1, 0.3, 1.5, 0.4, 1.2);
        assert_eq!(s0, s1);
        assert!((s0 - 0.3 * 1.7).abs() < 1e-12);
        assert!((stop_and_go(3.5, 0.3, 1.5, 0.4, 1.2) - 0.3 * 1.9).abs() < 1e-12);
    }

    #[test]
    fn other_classes_have_the_specified_speeds_and_are_seeded() {
        let path = jerk_path(1, 10.0);
        assert_eq!(path, jerk_path(1, 10.0));
        assert_ne!(path, jerk_path(2, 10.0));
        let speed = |class, t| derivs(class, t, &path)[1].norm();
        let mean = |class| (1..400).map(|i| speed(class, i as f64 * 0.02)).sum::<f64>() / 399.0;
        let smooth = mean(MotionClass::Smooth);
        assert!((0.25..0.4).contains(&smooth), "{smooth}");
        let man = mean(MotionClass::Manoeuvring);
        assert!((0.05..0.4).contains(&man), "{man}");
        // Hand-held: the 2 mm tremor at 2 Hz (4π·2 mm ≈ 25 mm/s peak per axis) over a
        // 0.08 m/s drift.
        let hand = (1..400)
            .map(|i| speed(MotionClass::HandHeld, i as f64 * 0.02))
            .fold(0.0, f64::max);
        assert!((0.03..0.2).contains(&hand), "{hand}");
        // Throw: 2.5 m/s at release, −g in flight.
        let a = derivs(MotionClass::Throw, 2.5 + 0.25 + 0.2, &path)[2].z;
        assert!((a + 9.81).abs() < 1e-6, "{a}");
        let v = derivs(MotionClass::Throw, 2.5 + 0.25, &path)[1].z;
        assert!((v - 2.5).abs() < 1e-2, "{v}");
        // Random path: moves, stays near its centre.
        let far = path
            .iter()
            .map(|p| (p - path[0]).norm())
            .fold(0.0, f64::max);
        assert!((0.02..0.6).contains(&far), "{far}");
        for c in CLASSES {
            assert!(class_law(c, 1, 8.0).is_ok(), "{c:?}");
        }
    }
    #[test]
    fn same_seed_same_report_and_a_short_run_is_sane() {
        let o = EvalOptions {
            duration: 3.0,
            q_grid: vec![1e-3, 1e-1],
            servo_gains: vec![8.0],
            ..EvalOptions::default()
        };
        let a = evaluate(&CLASSES, &o).unwrap();
        let b = evaluate(&CLASSES, &o).unwrap();
        assert_eq!(
            serde_json::to_string(&a).unwrap(),
            serde_json::to_string(&b).unwrap()
        );
        assert_eq!(a.classes.len(), CLASSES.len());
        for c in &a.classes {
            for v in [
                c.pursuit.tool_mm,
                c.servo_ff.tool_mm,
                c.baseline.tool_mm,
                c.estimator_mm,
                c.reference_mm,
                c.pursuit.actual_accel_rms,
                c.pursuit.program_accel_rms,
                c.servo_ff.actual_accel_rms,
            ] {
                assert!(v.is_finite() && v > 0.0, "{c:?}");
            }
            assert!(
                c.pursuit.used > 0 && c.servo_ff_best.tool_mm <= c.servo_ff.tool_mm,
                "{c:?}"
            );
        }
        let other = evaluate(
            &[MotionClass::Smooth],
            &EvalOptions {
                seed: 2,
                ..o.clone()
            },
        )
        .unwrap();
        assert_ne!(other.classes[0], a.classes[0]);
        assert!(evaluate(&CLASSES, &EvalOptions { duration: 2.0, ..o }).is_err());
        let dir = std::env::temp_dir().join(format!("pursuit-eval-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let svg = dir.join("eval.svg");
        write_plot(&a, &svg).unwrap();
        assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
        let _ = std::fs::remove_dir_all(&dir);
        assert!(table(&a).lines().count() == CLASSES.len() + 2);
    }

    /// A tiny sweep: one class, two gains per law; well-formed points, CSV, plot and verdict.
    #[test]
    fn pareto_sweep_is_well_formed_and_deterministic() {
        let o = EvalOptions {
            duration: 3.0,
            ..EvalOptions::default()
        };
        let g = ParetoGains {
            lambdas: vec![8.0, 16.0],
            program_lambdas: vec![20.0],
            servo_gains: vec![4.0, 8.0],
        };
        let p = pareto(&[MotionClass::Smooth], &o, &g).unwrap();
        assert_eq!(p, pareto(&[MotionClass::Smooth], &o, &g).unwrap());
        assert_eq!(p.len(), 1);
        let laws: Vec<(&str, Option<f64>)> = p[0].points.iter().map(|x| (x.law, x.gain)).collect();
        assert_eq!(
            laws,
            [
                ("pursuit", Some(8.0)),
                ("pursuit", Some(16.0)),
                ("pursuit", None),
                ("pursuit-program", Some(20.0)),
                ("servo-ff", Some(4.0)),
                ("servo-ff", Some(8.0)),
            ]
        );
        for pt in &p[0].points {
            let f = &pt.figures;
            assert!(f.tool_mm.is_finite() && f.tool_mm > 0.0, "{pt:?}");
            assert!(
                f.actual_accel_rms > 0.0 && f.program_accel_rms > 0.0,
                "{pt:?}"
            );
            assert!(f.actual_accel_peak >= f.actual_accel_rms, "{pt:?}");
        }
        // Under the limits (6.1, 5.5, 6.1 rad/s²), no actual RMS beyond the largest limit.
        let lim = kr30_3_transport_accel();
        assert!((lim[1] - 315f64.to_radians()).abs() < 1e-12);
        for pt in &p[0].points {
            assert!(pt.figures.actual_accel_rms <= lim[0], "{pt:?}");
        }
        let csv = pareto_csv(&p);
        assert_eq!(csv.lines().count(), 1 + laws.len());
        assert!(csv.lines().all(|l| l.split(',').count() == 10), "{csv}");
        assert!(csv.contains("\nsmooth,pursuit,,"), "adaptive λ: empty gain");
        let v = pareto_verdict(&p[0]).unwrap();
        assert!(v.law != "servo-ff" && (v.ratio - v.tool_mm / v.servo_ff_mm).abs() < 1e-12);
        assert_eq!(pareto_table(&p).lines().count(), 3);
        let dir = std::env::temp_dir().join(format!("pursuit-pareto-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["p.svg", "p.png"] {
            write_pareto_plot(&p[0], &o, &dir.join(name)).unwrap();
        }
        assert!(std::fs::read_to_string(dir.join("p.svg"))
            .unwrap()
            .contains("<svg"));
        assert!(std::fs::metadata(dir.join("p.png")).unwrap().len() > 1000);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// servo-ff's front: dominated points dropped, log–log interpolation between neighbours,
    /// flat outside; the verdict picks the pursuit point lowest against it.
    #[test]
    fn servo_front_and_verdict() {
        let front = [(1.0, 10.0), (4.0, 2.5)];
        assert_eq!(servo_front(&front, 0.5), 10.0);
        assert_eq!(servo_front(&front, 8.0), 2.5);
        assert!((servo_front(&front, 2.0) - 5.0).abs() < 1e-12);
        assert_eq!(servo_front(&[], 1.0), f64::INFINITY);
        let fig = |x: f64, y: f64| RunFigures {
            tool_mm: y,
            program_accel_rms: x,
            actual_accel_rms: x,
            actual_accel_peak: x,
            program_jerk_rms: 0.0,
            actual_jerk_rms: 0.0,
            time_at_limit_s: 0.0,
            rejected: 0,
            used: 1,
        };
        let pt = |law, gain, x, y| ParetoPoint {
            law,
            gain: Some(gain),
            figures: fig(x, y),
        };
        let c = ParetoClass {
            class: "t".into(),
            points: vec![
                pt("pursuit", 8.0, 2.0, 6.0),
                pt("pursuit-program", 20.0, 2.0, 4.0),
                pt("servo-ff", 4.0, 1.0, 10.0),
                // Dominated (more acceleration, more error): not on the front.
                pt("servo-ff", 6.0, 3.0, 12.0),
                pt("servo-ff", 8.0, 4.0, 2.5),
                pt("servo-ff", 64.0, 5.0, f64::INFINITY),
            ],
        };
        let v = pareto_verdict(&c).unwrap();
        assert_eq!((v.law, v.gain), ("pursuit-program", Some(20.0)));
        assert!((v.servo_ff_mm - 5.0).abs() < 1e-12 && (v.ratio - 0.8).abs() < 1e-12);
    }
}
