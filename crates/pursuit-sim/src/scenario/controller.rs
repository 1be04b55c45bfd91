//! `[controller]`: ξ, timing (period, delay, hold, velocity), λ, the law's options (orientation
//! error, damping, null space), φ, the approach ramp; the measured-target keys (`law`,
//! `baseline_gain`, `servo_gain`, `stop_decel`) are resolved with `[measurement]`.

use pursuit_core::control::controller::{ControllerParams, PhiOn};
use pursuit_core::control::drive::DriveParams;
use pursuit_core::control::lambda::LambdaPolicy;
use pursuit_core::control::law::{LawParams, OrientationError, Posture, Task};
use pursuit_core::control::limits::JointLimits;
use pursuit_core::tomlx::num;
use pursuit_core::Model;
use serde::Deserialize;
use toml::Spanned;

use super::lambda::{check_lambda_range, resolve_auto_lambda, Bound, LambdaBounds, LambdaSection};
use super::limits::LimitsSection;
use super::measured::{FeedForwardKey, FeedbackKey, LawKey};
use super::sim::SimSection;
use super::{Ctx, Mode, ScenarioError, MAX_STEPS, MAX_XI};

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct ControllerSection {
    #[serde(default = "default_xi")]
    xi: f64,
    /// `law` (measured-target mode).
    pub(super) law: Option<Spanned<LawKey>>,
    /// `baseline_gain` `[1/s]` (measured-target mode).
    pub(super) baseline_gain: Option<Spanned<f64>>,
    /// `servo_gain` `[1/s]` (measured-target mode).
    pub(super) servo_gain: Option<Spanned<f64>>,
    /// `stop_decel` `[rad/s²]` (measured-target mode).
    pub(super) stop_decel: Option<Spanned<f64>>,
    /// `feedback` (measured-target mode, pursuit law).
    pub(super) feedback: Option<Spanned<FeedbackKey>>,
    /// `feed_forward` (measured-target mode, pursuit law and servo-ff).
    pub(super) feed_forward: Option<Spanned<FeedForwardKey>>,
    /// `period` `[s]` (0: continuous).
    #[serde(default)]
    pub(super) period: f64,
    #[serde(default)]
    delay: usize,
    #[serde(default)]
    hold: Hold,
    #[serde(default)]
    velocity: Velocity,
    #[serde(default = "default_lambda")]
    lambda: Spanned<LambdaSection>,
    #[serde(default)]
    orientation_error: OrientationErrorKey,
    phi_angular_weight: Option<f64>,
    sigma_threshold: Option<f64>,
    max_damping: Option<f64>,
    max_error: Option<f64>,
    #[serde(default)]
    compensate_delay: bool,
    null_space: Option<Spanned<NullSpaceKey>>,
    null_space_gain: Option<Spanned<f64>>,
    null_space_weights: Option<Spanned<Vec<f64>>>,
    ramp: Option<Spanned<f64>>,
}

/// Longest approach ramp `[controller] ramp` `[s]`.
pub const MAX_RAMP: f64 = 10.0;

fn default_xi() -> f64 {
    0.8
}

fn default_lambda() -> Spanned<LambdaSection> {
    Spanned::new(
        0..0,
        LambdaSection::Fixed {
            value: Bound::Value(12.0),
            min_damping: None,
            settle_time: None,
            settle_band: None,
        },
    )
}

impl Default for ControllerSection {
    fn default() -> Self {
        ControllerSection {
            xi: default_xi(),
            law: None,
            baseline_gain: None,
            servo_gain: None,
            stop_decel: None,
            feedback: None,
            feed_forward: None,
            period: 0.0,
            delay: 0,
            hold: Hold::default(),
            velocity: Velocity::default(),
            lambda: default_lambda(),
            orientation_error: OrientationErrorKey::default(),
            phi_angular_weight: None,
            sigma_threshold: None,
            max_damping: None,
            max_error: None,
            compensate_delay: false,
            null_space: None,
            null_space_gain: None,
            null_space_weights: None,
            ramp: None,
        }
    }
}

/// What a discrete controller holds between ticks (`hold = "acceleration" | "position"`): one
/// type shared with the stability analysis, which models exactly the simulator's discrete mode.
pub use pursuit_core::stability::Hold;

/// Where a discrete controller's joint velocity `q̇` comes from.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Velocity {
    /// The actual (drive) velocity, measured with the positions (what a simulation can know).
    #[default]
    Measured,
    /// The backward difference of the last two measured positions over the period,
    /// `(q_k − q_{k−1})/h` (zero at the first tick): what a position-only interface such as
    /// KUKA RSI allows.
    Difference,
    /// The controller's own program velocity `q̇_p` (no velocity feedback).
    Program,
}

/// `[controller] null_space`: the posture objective of the spare joints of a redundant task.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
enum NullSpaceKey {
    Auto,
    Hold,
    Centre,
    Off,
}

#[derive(Deserialize, Debug, Clone, Copy, Default)]
#[serde(rename_all = "kebab-case")]
enum OrientationErrorKey {
    #[default]
    Log,
    VectorDifference,
}

impl ControllerSection {
    /// The simulation mode of the controller's timing keys.
    pub(super) fn mode(&self) -> Mode {
        if self.period > 0.0 {
            Mode::Discrete {
                period: self.period,
                delay: self.delay,
                hold: self.hold,
                velocity: self.velocity,
            }
        } else {
            Mode::Continuous
        }
    }
}

/// ξ, then the timing keys: period (within the duration, not too many ticks), delay (within
/// the delay line), and the keys that need a discrete controller.
fn timing(cx: &Ctx, c: &ControllerSection, sim: &SimSection) -> Result<(), ScenarioError> {
    cx.in_range(c.xi, 0.0, MAX_XI, true, "controller.xi", "")?;
    if !(c.period >= 0.0 && c.period.is_finite()) {
        return Err(cx.at(
            "controller.period",
            format!(
                "[controller] period: must be >= 0 (0 = continuous), got {}",
                c.period
            ),
        ));
    }
    // The [sim] keys are checked later; the bounds that depend on them apply when they are
    // valid (else [sim] reports its own error).
    if c.period > 0.0 {
        if let Some(duration) = sim.valid_duration() {
            cx.in_range(
                c.period,
                0.0,
                duration,
                true,
                "controller.period",
                "s (the duration)",
            )?;
            let ticks = duration / c.period;
            if ticks > MAX_STEPS {
                return Err(cx.at(
                    "controller.period",
                    format!(
                        "[controller] period: {} s over {duration} s is {ticks:.3e} ticks, more \
                         than the {MAX_STEPS:e} a run may take",
                        num(c.period)
                    ),
                ));
            }
        }
    }
    if c.delay > pursuit_core::plant::MAX_DELAY_TICKS {
        return Err(cx.at(
            "controller.delay",
            format!(
                "[controller] delay: {} ticks, at most {} (the simulator's and the RSI server's \
                 delay line)",
                c.delay,
                pursuit_core::plant::MAX_DELAY_TICKS
            ),
        ));
    }
    if c.period == 0.0 && c.velocity != Velocity::Measured {
        return Err(
            cx.err("[controller] velocity: needs a discrete controller (period > 0)".into())
        );
    }
    if c.period == 0.0 && c.delay > 0 {
        return Err(cx.err("[controller] delay: needs a discrete controller (period > 0)".into()));
    }
    Ok(())
}

/// An error of a `lambda` key, at the `lambda` line (0 if the key is not written).
fn lambda_err(cx: &Ctx, c: &ControllerSection, message: String) -> ScenarioError {
    let span = c.lambda.span();
    cx.err_at((!span.is_empty()).then_some(span), message)
}

/// The λ policy as written, checked unless a bound is `"auto"` (resolved by [`auto_lambda`]
/// after `[drive]`; until then its `"auto"` bounds are NaN).
fn lambda(cx: &Ctx, c: &ControllerSection) -> Result<LambdaPolicy, ScenarioError> {
    let section = c.lambda.get_ref();
    let lambda = section.policy(c.xi, None);
    if section.auto_keys().is_empty() {
        let (d, st, band) = section.requirement_keys();
        for (key, v) in [
            ("min_damping", d),
            ("settle_time", st),
            ("settle_band", band),
        ] {
            if v.is_some() {
                return Err(lambda_err(
                    cx,
                    c,
                    format!("[controller] lambda.{key}: only used with \"auto\" bounds"),
                ));
            }
        }
        lambda
            .validate()
            .map_err(|e| lambda_err(cx, c, format!("[controller] {e}")))?;
        check_lambda_range(&lambda).map_err(|m| lambda_err(cx, c, m))?;
    }
    Ok(lambda)
}

/// The law's parameters: a straight mapping of the keys onto [`LawParams`] (defaults where a
/// key is not written).
fn law_params(
    cx: &Ctx,
    c: &ControllerSection,
    model: &Model,
    task: Task,
) -> Result<LawParams, ScenarioError> {
    let n = model.nq();
    let mut law = LawParams {
        xi: c.xi,
        task,
        ..LawParams::default()
    };
    law.orientation_error = match c.orientation_error {
        OrientationErrorKey::Log => OrientationError::Log,
        OrientationErrorKey::VectorDifference => OrientationError::VectorDifference,
    };
    if let Some(s) = c.sigma_threshold {
        law.sigma_threshold = cx.in_range(s, 0.0, 10.0, false, "controller.sigma_threshold", "")?;
    }
    if let Some(e) = c.max_error {
        law.max_error = cx.in_range(e, 0.0, 100.0, true, "controller.max_error", "m")?;
    }
    if let Some(d) = c.max_damping {
        law.max_damping = cx.in_range(d, 0.0, 10.0, true, "controller.max_damping", "")?;
    }
    if let Some(k) = &c.null_space {
        law.nullspace.posture = match k.get_ref() {
            NullSpaceKey::Auto => Posture::Auto,
            NullSpaceKey::Hold => Posture::Hold,
            NullSpaceKey::Centre => Posture::Centre,
            NullSpaceKey::Off => Posture::Off,
        };
    }
    if let Some(g) = &c.null_space_gain {
        let v = *g.get_ref();
        if !(v >= 0.0 && v.is_finite()) {
            return Err(cx.err_at(
                Some(g.span()),
                format!("[controller] null_space_gain: must be >= 0 and finite, got {v}"),
            ));
        }
        law.nullspace.gain = v;
    }
    if let Some(w) = &c.null_space_weights {
        let v = w.get_ref();
        if v.len() != n {
            return Err(cx.err_at(
                Some(w.span()),
                format!(
                    "[controller] null_space_weights: expected {n} values for {}, got {}",
                    model.name,
                    v.len()
                ),
            ));
        }
        if v.iter().any(|x| !(*x >= 0.0 && x.is_finite())) {
            return Err(cx.err_at(
                Some(w.span()),
                "[controller] null_space_weights: values must be >= 0 and finite".into(),
            ));
        }
        law.nullspace.weights[..n].copy_from_slice(v);
    }
    Ok(law)
}

/// What φ (the law's step-size measure) is taken on: `phi_angular_weight` 0 = the linear
/// velocity, otherwise the twist with that weight (default 0.2 m/rad).
fn phi_on(cx: &Ctx, c: &ControllerSection) -> Result<PhiOn, ScenarioError> {
    Ok(match c.phi_angular_weight {
        None => PhiOn::Twist {
            angular_weight: 0.2,
        },
        Some(0.0) => PhiOn::Linear,
        Some(w) => PhiOn::Twist {
            angular_weight: cx.in_range(
                w,
                0.0,
                100.0,
                true,
                "controller.phi_angular_weight",
                "m/rad",
            )?,
        },
    })
}

/// The approach ramp `[s]` (0 without one).
fn ramp(cx: &Ctx, c: &ControllerSection) -> Result<f64, ScenarioError> {
    let Some(r) = &c.ramp else { return Ok(0.0) };
    let v = *r.get_ref();
    if !(0.0..=MAX_RAMP).contains(&v) {
        return Err(cx.err_at(
            Some(r.span()),
            format!(
                "[controller] ramp: the approach ramp must be in [0, {MAX_RAMP}] s, got {}",
                num(v)
            ),
        ));
    }
    Ok(v)
}

/// The controller's parameters (with `"auto"` λ bounds still unresolved: see [`auto_lambda`]).
pub(super) fn resolve(
    cx: &Ctx,
    c: &ControllerSection,
    limits: &LimitsSection,
    model: &Model,
    task: Task,
    sim: &SimSection,
) -> Result<ControllerParams, ScenarioError> {
    timing(cx, c, sim)?;
    let lambda = lambda(cx, c)?;
    let law = law_params(cx, c, model, task)?;
    let phi_on = phi_on(cx, c)?;
    let limits = limits.enforce.then(|| JointLimits::from_model(model));
    Ok(ControllerParams {
        law,
        lambda,
        phi_on,
        limits,
        lookahead: if c.compensate_delay {
            c.delay as f64 * c.period
        } else {
            0.0
        },
        ramp: ramp(cx, c)?,
    })
}

/// λ `"auto"`: the stability analysis of this loop (drives, ξ, controller timing) sets the
/// bounds in `controller`; `None` if no λ key is `"auto"`.
pub(super) fn auto_lambda(
    cx: &Ctx,
    c: &ControllerSection,
    controller: &mut ControllerParams,
    drive: &DriveParams,
    n: usize,
    mode: Mode,
) -> Result<Option<LambdaBounds>, ScenarioError> {
    let section = c.lambda.get_ref();
    if section.auto_keys().is_empty() {
        return Ok(None);
    }
    let (policy, bounds) =
        resolve_auto_lambda(section, c.xi, drive, n, mode).map_err(|m| lambda_err(cx, c, m))?;
    policy.validate().map_err(|e| {
        lambda_err(
            cx,
            c,
            format!("[controller] {e} (after resolving \"auto\")"),
        )
    })?;
    check_lambda_range(&policy).map_err(|m| lambda_err(cx, c, m))?;
    controller.lambda = policy;
    Ok(Some(bounds))
}
