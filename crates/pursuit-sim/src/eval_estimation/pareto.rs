//! The Pareto sweep: the laws over their gains, and the verdict against servo-ff's front.

use rayon::prelude::*;
use serde::Serialize;

use super::run::{check_duration, run_law};
use super::{class_law, EvalOptions, Lambda, LawSpec, MotionClass, PursuitConfig, RunFigures};

/// One point of a Pareto sweep.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ParetoPoint {
    /// `"pursuit"` (measured feedback, [`EvalOptions::pursuit`]'s ξ), `"pursuit-program"`
    /// (program feedback, [`EvalOptions::pursuit_program`]'s ξ) or `"servo-ff"`; with the
    /// suffix `-dc` the same with drive compensation (`[drive] compensate = true`).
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
    /// program over λ, then servo-ff over K; then, with [`ParetoGains::compensated`], the three
    /// again with drive compensation.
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
    /// Sweep every law a second time with drive compensation (`[drive] compensate = true`).
    pub compensated: bool,
}

impl Default for ParetoGains {
    fn default() -> Self {
        ParetoGains {
            lambdas: vec![4.0, 6.0, 8.0, 12.0, 16.0, 20.0, 28.0, 40.0],
            program_lambdas: vec![8.0, 12.0, 16.0, 20.0, 28.0, 40.0, 56.0],
            servo_gains: vec![2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0],
            compensated: true,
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
    let mut specs: Vec<LawSpec> = Vec::new();
    let sweeps: &[bool] = if g.compensated {
        &[false, true]
    } else {
        &[false]
    };
    for &compensate in sweeps {
        let with = |base: PursuitConfig, lambda| {
            LawSpec::Pursuit(PursuitConfig {
                lambda,
                compensate,
                ..base
            })
        };
        specs.extend(g.lambdas.iter().map(|&l| with(o.pursuit, Lambda::Fixed(l))));
        specs.push(with(o.pursuit, Lambda::Adaptive));
        specs.extend(
            g.program_lambdas
                .iter()
                .map(|&l| with(o.pursuit_program, Lambda::Fixed(l))),
        );
        specs.extend(
            g.servo_gains
                .iter()
                .map(|&k| LawSpec::ServoFf(k, compensate)),
        );
    }
    let laws = classes
        .iter()
        .map(|&c| class_law(c, o.seed, o.duration))
        .collect::<Result<Vec<_>, _>>()?;
    let jobs: Vec<(usize, LawSpec)> = (0..classes.len())
        .flat_map(|c| specs.iter().map(move |s| (c, *s)))
        .collect();
    let runs: Vec<RunFigures> = jobs
        .par_iter()
        .map(|(c, spec)| run_law(laws[*c].sample(0.0).position, spec, o, &laws[*c], false))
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
                        LawSpec::ServoFf(_, false) => "servo-ff",
                        LawSpec::ServoFf(_, true) => "servo-ff-dc",
                        LawSpec::Pursuit(p) => match (p.program, p.compensate) {
                            (false, false) => "pursuit",
                            (true, false) => "pursuit-program",
                            (false, true) => "pursuit-dc",
                            (true, true) => "pursuit-program-dc",
                        },
                        LawSpec::Baseline => "servo-baseline",
                    },
                    gain: match spec {
                        LawSpec::Pursuit(PursuitConfig {
                            lambda: Lambda::Fixed(l),
                            ..
                        }) => Some(*l),
                        LawSpec::ServoFf(k, _) => Some(*k),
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
pub(super) fn servo_front(front: &[(f64, f64)], x: f64) -> f64 {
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
/// at the same RMS actual acceleration (`servo_front`); `None` if a side has no finite
/// point.
pub fn pareto_verdict(c: &ParetoClass) -> Option<ParetoVerdict> {
    let mut servo: Vec<(f64, f64)> = c
        .points
        .iter()
        .filter(|p| p.law.starts_with("servo-ff"))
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
    for p in c.points.iter().filter(|p| p.law.starts_with("pursuit")) {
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
