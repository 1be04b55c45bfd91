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
    /// servo-ff gains swept for the best K (the default K = 24 is always included).
    pub servo_gains: Vec<f64>,
    /// The reference filter's `q` grid `[m²/s⁵]`.
    pub q_grid: Vec<f64>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            seed: 1,
            duration: 8.0,
            servo_gains: vec![8.0, 16.0, 32.0],
            q_grid: (0..=16)
                .map(|k| 10f64.powf(-5.0 + 0.5 * k as f64))
                .collect(),
        }
    }
}

/// One class's figures (lengths in mm).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClassResult {
    /// Class name.
    pub class: String,
    /// Tool RMS, pursuit law on the default estimator.
    pub pursuit_mm: f64,
    /// Tool RMS, servo-ff at its default K.
    pub servo_ff_mm: f64,
    /// Tool RMS, servo-ff at its best K of the sweep.
    pub servo_ff_best_mm: f64,
    /// That K `[1/s]`.
    pub servo_ff_best_k: f64,
    /// Tool RMS, the MoveIt-shaped baseline.
    pub baseline_mm: f64,
    /// The default estimator's own RMS error at the controller ticks (from 2 s).
    pub estimator_mm: f64,
    /// The reference filter's own RMS error (best `q` of the grid, no gate).
    pub reference_mm: f64,
    /// The reference's `q` `[m²/s⁵]`.
    pub reference_q: f64,
    /// Measurements rejected by the default estimator in the pursuit run.
    pub rejected: u64,
    /// Measurements used in the pursuit run.
    pub used: u64,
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
    /// Per class.
    pub classes: Vec<ClassResult>,
}

const PERIOD: f64 = 0.004;
const RMS_FROM: f64 = 2.0;

fn scenario_text(p0: Vector3<f64>, controller_extra: &str, seed: u64, duration: f64) -> String {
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
xi = 0.8
period = {PERIOD}
delay = 0
hold = "acceleration"
lambda = {{ mode = "fixed", value = 8.0 }}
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
"#,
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

/// Tool RMS [m] (∞ if the run diverged), rejected and used measurements.
fn tool_rms(text: &str, law: &TargetLaw) -> Result<(f64, u64, u64), String> {
    let sc = load(text, law)?;
    let s = run(&sc, &mut Discard).map_err(|e| e.to_string())?;
    let rms = if s.diverged {
        f64::INFINITY
    } else {
        s.rms_error_after_settle_m.unwrap_or(f64::INFINITY)
    };
    Ok((rms, s.rejected_measurements, s.measurements_used))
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
    let text = |extra: &str| scenario_text(p0, extra, o.seed, o.duration);
    let mut gains = vec![24.0];
    gains.extend(o.servo_gains.iter().copied().filter(|&k| k != 24.0));
    let mut laws: Vec<String> = vec![String::new(), "law = \"servo-baseline\"".into()];
    laws.extend(
        gains
            .iter()
            .map(|k| format!("law = \"servo-ff\"\nservo_gain = {k:?}")),
    );
    let runs: Vec<(f64, u64, u64)> = laws
        .par_iter()
        .map(|extra| tool_rms(&text(extra), &law))
        .collect::<Result<_, _>>()?;
    let sc = load(&text(""), &law)?;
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
    let (bi, best) =
        runs[2..].iter().enumerate().fold(
            (0, f64::INFINITY),
            |b, (i, r)| if r.0 < b.1 { (i, r.0) } else { b },
        );
    Ok(ClassResult {
        class: class.name().into(),
        pursuit_mm: runs[0].0 * 1e3,
        servo_ff_mm: runs[2].0 * 1e3,
        servo_ff_best_mm: best * 1e3,
        servo_ff_best_k: gains[bi],
        baseline_mm: runs[1].0 * 1e3,
        estimator_mm: estimator * 1e3,
        reference_mm: reference * 1e3,
        reference_q: o.q_grid.get(ri).copied().unwrap_or(f64::NAN),
        rejected: runs[0].1,
        used: runs[0].2,
        pursuit_over_reference: runs[0].0 / reference,
    })
}

/// Run the evaluation on `classes` (runs in parallel on rayon; the result does not depend on
/// the thread count).
pub fn evaluate(classes: &[MotionClass], o: &EvalOptions) -> Result<EvalReport, String> {
    if !(o.duration.is_finite() && o.duration > RMS_FROM + 0.5 && o.duration <= 600.0) {
        return Err(format!(
            "duration: must be in ({}, 600] s, got {}",
            RMS_FROM + 0.5,
            o.duration
        ));
    }
    let classes = classes
        .par_iter()
        .map(|&c| eval_class(c, o))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(EvalReport {
        seed: o.seed,
        duration_s: o.duration,
        classes,
    })
}

/// The report as a Markdown table.
pub fn table(r: &EvalReport) -> String {
    let mut s = String::from(
        "| class | pursuit | servo-ff K = 24 | servo-ff best (K) | baseline | estimator | reference (q) | pursuit / reference | rejected / used |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for c in &r.classes {
        let _ = writeln!(
            s,
            "| {} | {:.2} | {:.2} | {:.2} ({}) | {:.1} | {:.2} | {:.2} ({:.0e}) | {:.2}x | {} / {} |",
            c.class,
            c.pursuit_mm,
            c.servo_ff_mm,
            c.servo_ff_best_mm,
            c.servo_ff_best_k,
            c.baseline_mm,
            c.estimator_mm,
            c.reference_mm,
            c.reference_q,
            c.pursuit_over_reference,
            c.rejected,
            c.used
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
    let series: [Series; 6] = [
        ("pursuit", RGBColor(31, 119, 180), |c| c.pursuit_mm),
        ("servo-ff K = 24", RGBColor(255, 127, 14), |c| c.servo_ff_mm),
        ("servo-ff best K", RGBColor(44, 160, 44), |c| {
            c.servo_ff_best_mm
        }),
        ("baseline", RGBColor(214, 39, 40), |c| c.baseline_mm),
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
                c.pursuit_mm,
                c.servo_ff_mm,
                c.baseline_mm,
                c.estimator_mm,
                c.reference_mm,
            ] {
                assert!(v.is_finite() && v > 0.0, "{c:?}");
            }
            assert!(c.used > 0 && c.servo_ff_best_mm <= c.servo_ff_mm, "{c:?}");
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
}
