//! The measured-target keys: `[measurement]`, `[estimator]`, `[conveyor]` and `[controller]
//! law / baseline_gain / servo_gain / stop_decel`, resolved into a
//! [`MeasuredSetup`](crate::measured::MeasuredSetup) (the run-time side is
//! [`crate::measured`]).

use pursuit_core::control::baseline::BaselineParams;
use pursuit_core::control::controller::ControllerParams;
use pursuit_core::control::servo_ff::ServoFfParams;
use pursuit_core::control::tracking::{
    FeedForward, PursuitFeedback, TrackingLaw, TrackingParams, DEFAULT_REACQUIRE_BLEND,
    DEFAULT_STOP_DECEL,
};
use pursuit_core::estimator::{
    BeltParams, EstimatorConfig, EstimatorError, EstimatorKind, EstimatorParams,
};
use pursuit_core::tomlx::{describe_path, num};
use pursuit_core::Model;
use serde::Deserialize;
use toml::Spanned;

use super::controller::ControllerSection;
use super::{Ctx, File, ScenarioError, MAX_DURATION, MAX_LAMBDA};
use crate::measured::{
    baseline_gain_rule, ConveyorSetup, MeasuredSetup, ABG_NOISE_POS_FLOOR, ABG_NOISE_ROT_FLOOR,
    KALMAN_NOISE_POS_FLOOR, KALMAN_NOISE_ROT_FLOOR,
};
use crate::measurement::{ConveyorParams, MeasurementError, MeasurementParams};
use crate::target_law::TargetLaw;

/// `[controller] law`.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub(super) enum LawKey {
    /// The pursuit law (5).
    #[default]
    Pursuit,
    /// The velocity servo baseline.
    ServoBaseline,
    /// The feed-forward velocity servo.
    ServoFf,
}

/// `[controller] feedback`: what the pursuit law closes its loop on.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub(super) enum FeedbackKey {
    /// The measured joint state (the paper).
    #[default]
    Measured,
    /// The program state, the estimate ahead by the drives' lag
    /// ([`PursuitFeedback::Program`]).
    Program,
}

/// `[controller] feed_forward`: how the pursuit law and servo-ff feed the estimated rates
/// forward ([`FeedForward`]).
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub(super) enum FeedForwardKey {
    /// At full weight.
    Full,
    /// Weighted by its signal-to-noise ratio (default).
    Weighted,
}

/// `[estimator]` as written: [`EstimatorConfig`]'s keys plus `reacquire_blend`.
#[derive(Deserialize, Debug, Clone, Copy, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct EstimatorSection {
    #[serde(default)]
    kind: EstimatorKind,
    q: Option<f64>,
    q_rot: Option<f64>,
    noise_pos: Option<f64>,
    noise_rot: Option<f64>,
    gate_chi2: Option<f64>,
    adapt_max: Option<f64>,
    models: Option<pursuit_core::estimator::ModelList>,
    switch_rate: Option<f64>,
    bandwidth: Option<f64>,
    alpha: Option<f64>,
    beta: Option<f64>,
    gamma: Option<f64>,
    period: Option<f64>,
    gate_sigmas: Option<f64>,
    timeout: Option<f64>,
    hold: Option<f64>,
    reinit_after: Option<u32>,
    reacquire_blend: Option<f64>,
}

/// Physical ranges of the measured-target keys, `(table, key, lower, upper, lower open)`;
/// their own validation (`measurement/`, the resolvers below) checks signs and consistency.
const MEASURED_RANGES: &[(&str, &str, f64, f64, bool)] = &[
    ("measurement", "rate", 0.0, 1e4, true),
    ("measurement", "latency", 0.0, 10.0, false),
    ("measurement", "jitter", 0.0, 10.0, false),
    ("measurement", "noise_pos", 0.0, 1.0, false),
    ("measurement", "noise_rot", 0.0, std::f64::consts::PI, false),
    ("measurement", "start", 0.0, MAX_DURATION, false),
    ("measurement.dropouts", "start", 0.0, MAX_DURATION, false),
    ("measurement.dropouts", "duration", 0.0, MAX_DURATION, true),
    ("estimator", "q", 0.0, 1e6, true),
    ("estimator", "models", 0.0, 1e6, true),
    ("estimator", "q_rot", 0.0, 1e6, true),
    ("estimator", "noise_pos", 0.0, 1.0, false),
    ("estimator", "noise_rot", 0.0, std::f64::consts::PI, false),
    ("estimator", "gate_chi2", 0.0, 1e6, true),
    ("estimator", "adapt_max", 1.0, 1e6, false),
    ("estimator", "switch_rate", 0.0, 1e3, false),
    ("estimator", "bandwidth", 0.0, 1e4, true),
    ("estimator", "period", 0.0, 10.0, true),
    ("estimator", "gate_sigmas", 0.0, 1e3, true),
    ("estimator", "timeout", 0.0, 3600.0, true),
    ("estimator", "hold", 0.0, 3600.0, false),
    ("estimator", "reacquire_blend", 0.0, 60.0, false),
    ("conveyor", "speed", -100.0, 100.0, false),
    ("conveyor", "encoder_resolution", 0.0, 1.0, true),
    ("conveyor", "encoder_rate", 0.0, 1e6, true),
    ("conveyor", "encoder_latency", 0.0, 10.0, false),
    ("conveyor", "trigger_time", 0.0, MAX_DURATION, false),
    ("conveyor", "camera_latency", 0.0, 10.0, false),
    ("conveyor", "noise_pos", 0.0, 1.0, false),
    ("conveyor", "noise_rot", 0.0, std::f64::consts::PI, false),
    ("conveyor.speed", "mean", -100.0, 100.0, false),
    ("conveyor.speed", "amplitude", -100.0, 100.0, false),
    ("conveyor.speed", "frequency", 0.0, 1e3, false),
    (
        "controller",
        "stop_decel",
        0.0,
        pursuit_core::model::MAX_JOINT_ACCEL,
        true,
    ),
    ("controller", "baseline_gain", 0.0, MAX_LAMBDA, true),
    ("controller", "servo_gain", 0.0, MAX_LAMBDA, true),
];

/// The keys of [`MEASURED_RANGES`] within their ranges, and `[conveyor] direction` of exactly
/// three values.
fn check_ranges(cx: &Ctx, upper_only: bool) -> Result<(), ScenarioError> {
    let Ok(doc) = toml::from_str::<toml::Table>(cx.text) else {
        return Ok(());
    };
    let number = |v: &toml::Value| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
    for &(table, key, lo, hi, open_lo) in MEASURED_RANGES {
        // The table (or each table of an array of them, e.g. `dropouts`).
        let mut parts = table.split('.');
        let mut cur: Option<&toml::Value> = parts.next().and_then(|t| doc.get(t));
        for p in parts {
            cur = cur.and_then(|c| c.get(p));
        }
        let tables: Vec<(String, &toml::Value)> = match cur {
            Some(toml::Value::Array(a)) => a
                .iter()
                .enumerate()
                .map(|(i, t)| (format!("{table}[{i}]"), t))
                .collect(),
            Some(t) => vec![(table.to_string(), t)],
            None => vec![],
        };
        for (path, t) in tables {
            // A number, or each number of an array of them (`[estimator] models`).
            let values: Vec<f64> = match t.get(key) {
                Some(toml::Value::Array(a)) => a.iter().filter_map(number).collect(),
                Some(v) => number(v).into_iter().collect(),
                None => continue,
            };
            for v in values {
                let above = if open_lo { v > lo } else { v >= lo };
                let ok = v.is_finite() && (upper_only || above) && v <= hi;
                if ok {
                    continue;
                }
                let full = format!("{path}.{key}");
                return Err(cx.at(
                    &full,
                    format!(
                        "{}: {} is outside {}{}, {}]",
                        describe_path(&full),
                        num(v),
                        if open_lo { "(" } else { "[" },
                        num(lo),
                        num(hi)
                    ),
                ));
            }
        }
    }
    if let Some(d) = doc
        .get("conveyor")
        .and_then(|c| c.get("direction"))
        .and_then(|d| d.as_array())
    {
        if d.len() != 3 {
            return Err(cx.at(
                "conveyor.direction",
                format!(
                    "[conveyor] direction: invalid length {}, expected exactly 3 values",
                    d.len()
                ),
            ));
        }
    }
    Ok(())
}

/// Without a measured mode: the mode's `[controller]` keys are refused.
fn unused_keys(cx: &Ctx, c: &ControllerSection) -> Result<(), ScenarioError> {
    for (key, v) in [
        ("baseline_gain", &c.baseline_gain),
        ("servo_gain", &c.servo_gain),
        ("stop_decel", &c.stop_decel),
    ] {
        if let Some(v) = v {
            return Err(cx.err_at(
                Some(v.span()),
                format!(
                    "[controller] {key}: only used with [measurement] or law = \"servo-baseline\" / \"servo-ff\""
                ),
            ));
        }
    }
    if let Some(f) = &c.feedback {
        return Err(cx.err_at(
            Some(f.span()),
            "[controller] feedback: only used with [measurement] (the estimated target)".into(),
        ));
    }
    if let Some(f) = &c.feed_forward {
        return Err(cx.err_at(
            Some(f.span()),
            "[controller] feed_forward: only used with [measurement] (the estimated target)".into(),
        ));
    }
    Ok(())
}

/// `[controller] feed_forward` (the pursuit law and servo-ff: the baseline feeds nothing
/// forward).
fn feed_forward(cx: &Ctx, c: &ControllerSection) -> Result<FeedForward, ScenarioError> {
    let law = c.law.as_ref().map_or(LawKey::Pursuit, |l| *l.get_ref());
    Ok(match &c.feed_forward {
        Some(f) if law == LawKey::ServoBaseline => {
            return Err(cx.err_at(
                Some(f.span()),
                "[controller] feed_forward: only used with law = \"pursuit\" or \"servo-ff\" \
                 (the baseline feeds nothing forward)"
                    .into(),
            ));
        }
        Some(f) if *f.get_ref() == FeedForwardKey::Full => FeedForward::Full,
        _ => FeedForward::Weighted,
    })
}

/// `[controller] feedback` (pursuit law only).
fn feedback(cx: &Ctx, c: &ControllerSection) -> Result<PursuitFeedback, ScenarioError> {
    let law = c.law.as_ref().map_or(LawKey::Pursuit, |l| *l.get_ref());
    Ok(match &c.feedback {
        Some(f) if *f.get_ref() == FeedbackKey::Program && law != LawKey::Pursuit => {
            return Err(cx.err_at(
                Some(f.span()),
                "[controller] feedback: only used with law = \"pursuit\"".into(),
            ));
        }
        Some(f) if *f.get_ref() == FeedbackKey::Program => PursuitFeedback::Program { lead: None },
        _ => PursuitFeedback::Measured,
    })
}

/// The measured mode needs a discrete controller: the error names the first section that asks
/// for the mode.
fn needs_discrete(cx: &Ctx, f: &File) -> ScenarioError {
    let period = f.controller.period;
    let (span, what) = if let Some(m) = &f.measurement {
        (Some(m.span()), "[measurement]")
    } else if let Some(c) = &f.conveyor {
        (Some(c.span()), "[conveyor]")
    } else if let Some(e) = &f.estimator {
        (Some(e.span()), "[estimator]")
    } else {
        (
            f.controller.law.as_ref().map(|l| l.span()),
            "[controller] law",
        )
    };
    cx.err_at(
        span,
        format!(
            "{what}: needs a discrete controller ([controller] period > 0, e.g. 0.004), got period = {period}"
        ),
    )
}

/// `[measurement]`, validated.
fn measurement(
    cx: &Ctx,
    m: Option<&Spanned<MeasurementParams>>,
) -> Result<Option<MeasurementParams>, ScenarioError> {
    let Some(m) = m else { return Ok(None) };
    let p = m.get_ref().clone();
    if let Err(e) = p.validate() {
        let key = e.key();
        return Err(cx.at_key(
            Some(m.span()),
            &format!("measurement.{key}"),
            format!("[measurement] {key}: {e}"),
        ));
    }
    Ok(Some(p))
}

/// Encoder age before the belt tracker extrapolates: the default, or five encoder periods
/// plus the encoder latency if that is longer.
fn belt_params(p: &ConveyorParams) -> BeltParams {
    let d = BeltParams::default();
    BeltParams {
        direction: nalgebra::Vector3::from(p.direction),
        resolution: p.encoder_resolution,
        timeout: d.timeout.max(p.encoder_latency + 5.0 / p.encoder_rate),
        ..d
    }
}

/// `[conveyor]`: one source of the target, no pose-estimator tuning.
fn conveyor(cx: &Ctx, f: &File, law: &TargetLaw) -> Result<Option<ConveyorSetup>, ScenarioError> {
    let Some(c) = &f.conveyor else {
        return Ok(None);
    };
    if let Some(m) = &f.measurement {
        return Err(cx.err_at(
            Some(m.span()),
            "[measurement]: not used with [conveyor] (the conveyor is the target's source)".into(),
        ));
    }
    if let Some(e) = &f.estimator {
        return Err(cx.err_at(
            Some(e.span()),
            "[estimator]: not used with [conveyor] (the belt tracker is tuned from [conveyor])"
                .into(),
        ));
    }
    let p = *c.get_ref();
    let setup = ConveyorSetup {
        params: p,
        belt: belt_params(&p),
    };
    // The source the run builds (`measured::Truth`), from the part's real pose: the
    // parameters are checked first, then the pose (the [target] law at the trigger time).
    let at = law.sample(p.trigger_time);
    if let Err(e) = setup.source(at.position, at.orientation) {
        let key = e.key();
        let message = match e {
            MeasurementError::PartPose => format!(
                "[conveyor] trigger_time: the [target] law at t = {} s gives no part pose (not finite)",
                p.trigger_time
            ),
            _ => format!("[conveyor] {key}: {e}"),
        };
        return Err(cx.at_key(Some(c.span()), &format!("conveyor.{key}"), message));
    }
    Ok(Some(setup))
}

/// `[estimator]`: its parameters (noise defaults from the measurement noise, with a floor) and
/// the re-acquisition blend `[s]`.
fn estimator(
    cx: &Ctx,
    estimator: Option<&Spanned<EstimatorSection>>,
    meas: Option<&MeasurementParams>,
    period: f64,
) -> Result<(EstimatorParams, f64), ScenarioError> {
    let es = estimator.map(|e| *e.get_ref()).unwrap_or_default();
    let (floor_pos, floor_rot) = match es.kind {
        EstimatorKind::Kalman => (KALMAN_NOISE_POS_FLOOR, KALMAN_NOISE_ROT_FLOOR),
        EstimatorKind::Abg => (ABG_NOISE_POS_FLOOR, ABG_NOISE_ROT_FLOOR),
    };
    let (mp, mr) = meas.map_or((0.0, 0.0), |m| (m.noise_pos, m.noise_rot));
    let config = EstimatorConfig {
        kind: es.kind,
        q: es.q,
        q_rot: es.q_rot,
        noise_pos: Some(es.noise_pos.unwrap_or(mp.max(floor_pos))),
        noise_rot: Some(es.noise_rot.unwrap_or(mr.max(floor_rot))),
        gate_chi2: es.gate_chi2,
        adapt_max: es.adapt_max,
        models: es.models,
        switch_rate: es.switch_rate,
        bandwidth: es.bandwidth,
        alpha: es.alpha,
        beta: es.beta,
        gamma: es.gamma,
        period: es.period.or_else(|| {
            (es.kind == EstimatorKind::Abg).then(|| 1.0 / meas.map_or(1.0 / period, |m| m.rate))
        }),
        gate_sigmas: es.gate_sigmas,
        timeout: es.timeout,
        hold: es.hold,
        reinit_after: es.reinit_after,
    };
    let params: EstimatorParams = config.to_params().map_err(|e| {
        let msg = e.to_string();
        let key = match e {
            EstimatorError::NotPositive { name, .. } | EstimatorError::Negative { name, .. } => {
                name
            }
            EstimatorError::KeyForOtherKind { key, .. } => key,
            EstimatorError::ReinitAfterZero => "reinit_after",
            EstimatorError::UnstableGains { .. } => "alpha",
            _ => "kind",
        };
        cx.at_key(
            estimator.map(|s| s.span()),
            &format!("estimator.{key}"),
            format!("[estimator] {key}: {msg}"),
        )
    })?;
    let blend = es.reacquire_blend.unwrap_or(DEFAULT_REACQUIRE_BLEND);
    if !(blend >= 0.0 && blend.is_finite()) {
        return Err(cx.at_key(
            estimator.map(|s| s.span()),
            "estimator.reacquire_blend",
            format!("[estimator] reacquire_blend: must be >= 0 (0 = off), got {blend}"),
        ));
    }
    Ok((params, blend))
}

/// A gain or deceleration key: positive and finite (`default` if not written).
fn positive(
    cx: &Ctx,
    v: &Option<Spanned<f64>>,
    key: &str,
    default: f64,
) -> Result<f64, ScenarioError> {
    match v {
        None => Ok(default),
        Some(s) if *s.get_ref() > 0.0 && s.get_ref().is_finite() => Ok(*s.get_ref()),
        Some(s) => Err(cx.err_at(
            Some(s.span()),
            format!(
                "[controller] {key}: must be positive and finite, got {}",
                s.get_ref()
            ),
        )),
    }
}

/// `[controller] law, baseline_gain, servo_gain`: the tracking law (each gain only with its law).
fn tracking_law(
    cx: &Ctx,
    c: &ControllerSection,
    controller: &ControllerParams,
) -> Result<TrackingLaw, ScenarioError> {
    let law = c.law.as_ref().map_or(LawKey::Pursuit, |l| *l.get_ref());
    let gain = positive(
        cx,
        &c.baseline_gain,
        "baseline_gain",
        baseline_gain_rule(&controller.lambda),
    )?;
    let servo_gain = positive(
        cx,
        &c.servo_gain,
        "servo_gain",
        pursuit_core::control::servo_ff::DEFAULT_SERVO_GAIN,
    )?;
    if law != LawKey::ServoBaseline {
        if let Some(g) = &c.baseline_gain {
            return Err(cx.err_at(
                Some(g.span()),
                "[controller] baseline_gain: only used with law = \"servo-baseline\"".into(),
            ));
        }
    }
    if law != LawKey::ServoFf {
        if let Some(g) = &c.servo_gain {
            return Err(cx.err_at(
                Some(g.span()),
                "[controller] servo_gain: only used with law = \"servo-ff\"".into(),
            ));
        }
    }
    Ok(match law {
        LawKey::Pursuit => TrackingLaw::Pursuit,
        LawKey::ServoBaseline => TrackingLaw::ServoBaseline(BaselineParams {
            gain,
            law: controller.law,
            limit_velocity: true,
        }),
        LawKey::ServoFf => TrackingLaw::ServoFf(ServoFfParams {
            gain: servo_gain,
            law: controller.law,
        }),
    })
}

/// The measured mode: `None` when the scenario has no `[measurement]`, no `[estimator]`, no
/// `[conveyor]` and the pursuit law (the known-law simulation, unchanged).
fn setup(
    cx: &Ctx,
    f: &File,
    model: &Model,
    controller: &ControllerParams,
    target_law: &TargetLaw,
) -> Result<Option<MeasuredSetup>, ScenarioError> {
    let c = &f.controller;
    let law = c.law.as_ref().map_or(LawKey::Pursuit, |l| *l.get_ref());
    if f.measurement.is_none()
        && f.estimator.is_none()
        && f.conveyor.is_none()
        && law == LawKey::Pursuit
    {
        unused_keys(cx, c)?;
        return Ok(None);
    }
    if c.period <= 0.0 {
        return Err(needs_discrete(cx, f));
    }
    let meas = measurement(cx, f.measurement.as_ref())?;
    let conveyor = conveyor(cx, f, target_law)?;
    let (est_params, blend) = estimator(cx, f.estimator.as_ref(), meas.as_ref(), c.period)?;
    let stop_decel = positive(cx, &c.stop_decel, "stop_decel", DEFAULT_STOP_DECEL)?;
    let tracking_law = tracking_law(cx, c, controller)?;
    let feedback = feedback(cx, c)?;
    let feed_forward = feed_forward(cx, c)?;
    Ok(Some(MeasuredSetup {
        conveyor,
        measurement: meas,
        tracking: TrackingParams {
            law: tracking_law,
            estimator: est_params,
            stop_decel: TrackingParams::stop_decel_for(model, stop_decel),
            reacquire_blend: blend,
            feedback,
            feed_forward,
        },
    }))
}

/// The measured mode of the scenario, with the physical ranges of its keys: upper bounds
/// first (a huge rate would otherwise be reported as too many samples in flight at the
/// latency's line), the lower bounds after the mode's own, more specific checks of signs.
pub(super) fn resolve(
    cx: &Ctx,
    f: &File,
    model: &Model,
    controller: &ControllerParams,
    law: &TargetLaw,
) -> Result<Option<MeasuredSetup>, ScenarioError> {
    check_ranges(cx, true)?;
    let measured = setup(cx, f, model, controller, law)?;
    check_ranges(cx, false)?;
    Ok(measured)
}
