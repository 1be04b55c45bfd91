//! The per-class runs: one scenario per law, the estimator's and the reference filter's own
//! error.

use std::path::PathBuf;

use nalgebra::Vector3;
use pursuit_core::control::servo_ff::DEFAULT_SERVO_GAIN;
use pursuit_core::estimator::{Estimator, EstimatorParams, FilterParams, KalmanParams};
use pursuit_core::target::TargetState;
use rayon::prelude::*;

use super::{
    class_law, ClassResult, EvalOptions, EvalReport, Lambda, LawSpec, MotionClass, RunFigures,
    PERIOD, RMS_FROM,
};
use crate::measurement::MeasurementStream;
use crate::scenario::{LoadOptions, Scenario, TargetSource};
use crate::sim::{run, Sample, TraceSink};
use crate::target_law::TargetLaw;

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
        LawSpec::ServoFf(k, _) => format!("{servo}\nlaw = \"servo-ff\"\nservo_gain = {k:?}"),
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

/// `[drive] compensate` of a law's run.
fn compensates(law: &LawSpec) -> bool {
    match law {
        LawSpec::Pursuit(p) => p.compensate,
        LawSpec::ServoFf(_, c) => *c,
        LawSpec::Baseline => false,
    }
}

fn scenario_text(p0: Vector3<f64>, law: &LawSpec, o: &EvalOptions, outliers: bool) -> String {
    let controller_extra = law_lines(law);
    let compensate = match (compensates(law), o.compensation_model) {
        (false, _) => String::new(),
        (true, None) => "compensate = true\n".into(),
        (true, Some((t, zeta))) => format!("compensate = {{ T = {t:?}, zeta = {zeta:?} }}\n"),
    };
    let (seed, duration) = (o.seed, o.duration);
    let outlier_lines = if outliers {
        format!(
            "outlier_probability = {:?}\noutlier_pos = {:?}\n",
            o.outliers.probability, o.outliers.size_m
        )
    } else {
        String::new()
    };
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
{outlier_lines}[estimator]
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
{compensate}[sim]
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

/// One run of `law` on `target`'s class (`outliers`: the camera with
/// [`EvalOptions::outliers`]).
pub(super) fn run_law(
    p0: Vector3<f64>,
    spec: &LawSpec,
    o: &EvalOptions,
    target: &TargetLaw,
    outliers: bool,
) -> Result<RunFigures, String> {
    let sc = load(&scenario_text(p0, spec, o, outliers), target)?;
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
/// controller ticks (what the law sees), and the outliers the stream injected.
fn estimator_rms(
    sc: &Scenario,
    params: EstimatorParams,
    law: &TargetLaw,
) -> Result<(f64, u64), String> {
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
    let rms = if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    };
    Ok((rms, stream.stats().outliers))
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
    // 0 pursuit, 1 baseline, 2 pursuit-program, 3 compensated, then servo-ff over the gains
    // without and with drive compensation.
    let mut laws = vec![
        LawSpec::Pursuit(o.pursuit),
        LawSpec::Baseline,
        LawSpec::Pursuit(o.pursuit_program),
        LawSpec::Pursuit(o.pursuit_compensated),
    ];
    const SERVO: usize = 4;
    laws.extend(gains.iter().map(|&k| LawSpec::ServoFf(k, false)));
    laws.extend(gains.iter().map(|&k| LawSpec::ServoFf(k, true)));
    // The default pursuit law again, on the camera with outliers: the last run.
    let mut jobs: Vec<(LawSpec, bool)> = laws.iter().map(|&l| (l, false)).collect();
    jobs.push((LawSpec::Pursuit(o.pursuit), true));
    let mut runs: Vec<RunFigures> = jobs
        .par_iter()
        .map(|(spec, out)| run_law(p0, spec, o, &law, *out))
        .collect::<Result<_, _>>()?;
    let pursuit_outliers = runs.pop().ok_or("no runs")?;
    let sc = load(&scenario_text(p0, &laws[0], o, false), &law)?;
    let default = sc
        .measured
        .as_ref()
        .map(|m| m.tracking.estimator)
        .ok_or("no estimator")?;
    let (estimator, _) = estimator_rms(&sc, default, &law)?;
    let sc_out = load(&scenario_text(p0, &laws[0], o, true), &law)?;
    let (estimator_outliers, injected) = estimator_rms(&sc_out, default, &law)?;
    let refs: Vec<f64> = o
        .q_grid
        .par_iter()
        .map(|&q| {
            let mut p = default;
            p.filter = FilterParams::Kalman(KalmanParams {
                q,
                gate_chi2: f64::MAX,
                adapt_max: 1.0,
                n_models: 1,
                ..match default.filter {
                    FilterParams::Kalman(k) => k,
                    _ => KalmanParams::default(),
                }
            });
            p.reinit_after = u32::MAX;
            estimator_rms(&sc, p, &law).map(|(r, _)| r)
        })
        .collect::<Result<_, _>>()?;
    let (ri, reference) =
        refs.iter().copied().enumerate().fold(
            (0, f64::INFINITY),
            |b, (i, r)| if r < b.1 { (i, r) } else { b },
        );
    let best_of = |runs: &[RunFigures]| {
        runs.iter()
            .enumerate()
            .fold((0, f64::INFINITY), |b, (i, r)| {
                if r.tool_mm < b.1 {
                    (i, r.tool_mm)
                } else {
                    b
                }
            })
            .0
    };
    let ng = gains.len();
    let bi = best_of(&runs[SERVO..SERVO + ng]);
    let bdc = best_of(&runs[SERVO + ng..SERVO + 2 * ng]);
    Ok(ClassResult {
        class: class.name().into(),
        pursuit: runs[0],
        pursuit_program: runs[2],
        pursuit_compensated: runs[3],
        servo_ff: runs[SERVO],
        servo_ff_best: runs[SERVO + bi],
        servo_ff_best_k: gains[bi],
        servo_ff_dc_best: runs[SERVO + ng + bdc],
        servo_ff_dc_best_k: gains[bdc],
        baseline: runs[1],
        estimator_mm: estimator * 1e3,
        reference_mm: reference * 1e3,
        reference_q: o.q_grid.get(ri).copied().unwrap_or(f64::NAN),
        pursuit_over_reference: runs[0].tool_mm / (reference * 1e3),
        pursuit_outliers,
        estimator_outliers_mm: estimator_outliers * 1e3,
        outliers_injected: injected,
    })
}

pub(super) fn check_duration(o: &EvalOptions) -> Result<(), String> {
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
        pursuit_compensated: o.pursuit_compensated,
        compensation_model: o.compensation_model,
        outliers: o.outliers,
        classes,
    })
}
