//! `[limits]`: overrides of the model's joint limits (applied to the model itself) and whether
//! the controller enforces them.

use pursuit_core::tomlx::Exact;
use pursuit_core::Model;
use serde::Deserialize;
use toml::Spanned;

use super::{Ctx, ScenarioError};

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct LimitsSection {
    /// The controller enforces the joint limits.
    #[serde(default = "yes")]
    pub(super) enforce: bool,
    speed: Option<Spanned<Vec<f64>>>,
    accel: Option<Spanned<Vec<f64>>>,
    position: Option<Spanned<Vec<Exact<f64, 2>>>>,
}

fn yes() -> bool {
    true
}

impl Default for LimitsSection {
    fn default() -> Self {
        LimitsSection {
            enforce: true,
            speed: None,
            accel: None,
            position: None,
        }
    }
}

/// `speed` or `accel`: one positive value per joint, up to the model's bound.
fn per_joint(
    cx: &Ctx,
    model: &Model,
    v: &Option<Spanned<Vec<f64>>>,
    key: &str,
) -> Result<Option<Vec<f64>>, ScenarioError> {
    let Some(v) = v else { return Ok(None) };
    let n = model.nq();
    if v.get_ref().len() != n {
        return Err(cx.err_at(
            Some(v.span()),
            format!(
                "[limits] {key}: expected {n} values for {}, got {}",
                model.name,
                v.get_ref().len()
            ),
        ));
    }
    let max = if key == "speed" {
        pursuit_core::model::MAX_JOINT_SPEED
    } else {
        pursuit_core::model::MAX_JOINT_ACCEL
    };
    for (i, x) in v.get_ref().iter().enumerate() {
        cx.in_range(*x, 0.0, max, true, &format!("limits.{key}[{i}]"), "")?;
    }
    Ok(Some(v.get_ref().clone()))
}

/// `position`: one `[lower, upper]` pair per joint, valid for the joint's kind.
fn position(
    cx: &Ctx,
    model: &Model,
    p: &Option<Spanned<Vec<Exact<f64, 2>>>>,
) -> Result<Option<Vec<[f64; 2]>>, ScenarioError> {
    let Some(p) = p else { return Ok(None) };
    let n = model.nq();
    if p.get_ref().len() != n {
        return Err(cx.err_at(
            Some(p.span()),
            format!(
                "[limits] position: expected {n} [lower, upper] pairs, got {}",
                p.get_ref().len()
            ),
        ));
    }
    for (i, (Exact([lo, hi]), j)) in p.get_ref().iter().zip(model.joints()).enumerate() {
        pursuit_core::model::check_position_limits(j.kind, *lo, *hi).map_err(|m| {
            cx.at(
                &format!("limits.position[{i}]"),
                format!("[limits] position[{i}] (joint {}): {m}", j.name),
            )
        })?;
    }
    Ok(Some(p.get_ref().iter().map(|e| e.0).collect()))
}

/// The model with the limits of `[limits]` in place of its own.
pub(super) fn apply(cx: &Ctx, lim: &LimitsSection, model: Model) -> Result<Model, ScenarioError> {
    let speed = per_joint(cx, &model, &lim.speed, "speed")?;
    let accel = per_joint(cx, &model, &lim.accel, "accel")?;
    let position = position(cx, &model, &lim.position)?;
    Ok(model.with_joint_limits(|i, j| {
        if let Some(v) = &speed {
            j.max_velocity = Some(v[i]);
        }
        if let Some(a) = &accel {
            j.max_acceleration = Some(a[i]);
        }
        if let Some(p) = &position {
            j.position_limits = Some(p[i]);
        }
    }))
}
