//! `[robot]`: the model (preset, URDF or DH file), its chain (base, tip, tool) and locked joints.

use pursuit_core::math::iso_from_xyz_rpy;
use pursuit_core::tomlx::Exact;
use pursuit_core::{ChainSpec, LockedJoint, Model, ModelError};
use serde::Deserialize;
use toml::Spanned;

use super::{Ctx, ScenarioError, MAX_TOOL_OFFSET};

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct RobotSection {
    preset: Option<String>,
    urdf: Option<Spanned<String>>,
    dh: Option<Spanned<String>>,
    base: Option<String>,
    tip: Option<String>,
    tool: Option<ToolSection>,
    #[serde(default)]
    lock: toml::Table,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct ToolSection {
    #[serde(default)]
    xyz: Exact<f64, 3>,
    #[serde(default)]
    rpy: Exact<f64, 3>,
}

/// The chain as the keys give it: base, tip, the tool's offset and the locked joints.
fn chain(cx: &Ctx, r: &RobotSection) -> Result<ChainSpec, ScenarioError> {
    let mut spec = ChainSpec {
        base: r.base.clone(),
        tip: r.tip.clone(),
        ..ChainSpec::default()
    };
    if let Some(t) = &r.tool {
        for (i, v) in t.xyz.0.iter().enumerate() {
            cx.in_range(
                *v,
                -MAX_TOOL_OFFSET,
                MAX_TOOL_OFFSET,
                false,
                &format!("robot.tool.xyz[{i}]"),
                "m",
            )?;
        }
        let turn = pursuit_core::model::MAX_ROTATIONAL_LIMIT;
        for (i, v) in t.rpy.0.iter().enumerate() {
            cx.in_range(
                *v,
                -turn,
                turn,
                false,
                &format!("robot.tool.rpy[{i}]"),
                "rad",
            )?;
        }
        spec.tip_from_tool = Some(iso_from_xyz_rpy(t.xyz.0, t.rpy.0));
    }
    for (k, v) in &r.lock {
        let value = v
            .as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .ok_or_else(|| {
                cx.at(
                    &format!("robot.lock.{k}"),
                    format!("[robot] lock.{k}: expected a number (rad or m)"),
                )
            })?;
        spec.locked.push(LockedJoint {
            name: k.clone(),
            value,
        });
    }
    Ok(spec)
}

/// A model error about a locked joint points at its `lock` key, others at the robot key.
fn model_err(cx: &Ctx, r: &RobotSection, key: &str, e: ModelError) -> ScenarioError {
    let joint = match &e {
        ModelError::InvalidJoint { joint, .. } | ModelError::UnknownJoint { joint, .. } => {
            Some(joint.clone())
        }
        _ => None,
    };
    let lock = joint.filter(|j| r.lock.contains_key(j));
    let path = match &lock {
        Some(j) => format!("robot.lock.{j}"),
        None => format!("robot.{key}"),
    };
    let what = match &lock {
        Some(j) => format!("[robot] lock.{j}: {e}"),
        None => format!("[robot] {key}: {e}"),
    };
    cx.at(&path, what)
}

/// The model of `[robot]` (the model's own limits; `[limits]` overrides them after).
pub(super) fn model(cx: &Ctx, r: &RobotSection) -> Result<Model, ScenarioError> {
    let spec = chain(cx, r)?;
    let model = match (&r.preset, &r.urdf, &r.dh) {
        (Some(p), None, None) => {
            Model::preset_with(p, &spec).map_err(|e| model_err(cx, r, "preset", e))?
        }
        (None, Some(u), None) => Model::from_urdf_file(cx.path(u.get_ref()), &spec)
            .map_err(|e| model_err(cx, r, "urdf", e))?,
        (None, None, Some(d)) => Model::from_dh_toml_file(cx.path(d.get_ref()), &spec)
            .map_err(|e| model_err(cx, r, "dh", e))?,
        _ => return Err(cx.err("[robot]: give exactly one of preset, urdf, dh".into())),
    };
    Ok(model)
}
