//! `[initial]`: the start, as joint positions `q` or as a tool offset from the target solved by
//! IK (from `guess`), and the joint velocities `qd`.

use nalgebra::Vector3;
use pursuit_core::control::law::Task;
use pursuit_core::ik::{solve_ik, IkOptions, IkTarget};
use pursuit_core::math::iso_from_xyz_rpy;
use pursuit_core::tomlx::Exact;
use pursuit_core::Model;
use serde::Deserialize;
use toml::Spanned;

use super::target::Target;
use super::{Ctx, ScenarioError, MAX_OFFSET};

#[derive(Deserialize, Debug, Clone, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct InitialSection {
    offset: Option<Exact<f64, 3>>,
    rpy_offset: Option<Exact<f64, 3>>,
    q: Option<Spanned<Vec<f64>>>,
    qd: Option<Spanned<Vec<f64>>>,
    guess: Option<Spanned<Vec<f64>>>,
}

/// One value per joint, finite; positions (q, the IK guess) inside the joint's range, speeds
/// (qd) within its limit.
fn joint_vec(
    cx: &Ctx,
    model: &Model,
    v: &Spanned<Vec<f64>>,
    key: &str,
) -> Result<Vec<f64>, ScenarioError> {
    let n = model.nq();
    if v.get_ref().len() != n {
        return Err(cx.err_at(
            Some(v.span()),
            format!(
                "[initial] {key}: expected {n} values for {}, got {}",
                model.name,
                v.get_ref().len()
            ),
        ));
    }
    for (i, (&x, j)) in v.get_ref().iter().zip(model.joints()).enumerate() {
        let path = format!("initial.{key}[{i}]");
        if !x.is_finite() {
            return Err(cx.at(&path, format!("[initial] {key}[{i}]: {x} is not finite")));
        }
        let (range, unit) = if key == "qd" {
            (j.max_velocity.map(|v| [-v, v]), "speed limit")
        } else {
            (j.position_limits, "limits")
        };
        if let Some([lo, hi]) = range {
            if x < lo || x > hi {
                return Err(cx.at(
                    &path,
                    format!(
                        "[initial] {key}[{i}]: {x} is outside joint {}'s {unit} [{lo}, {hi}]",
                        j.name
                    ),
                ));
            }
        }
    }
    Ok(v.get_ref().clone())
}

/// The start by IK: the tool `offset` from the target's start (and `rpy_offset` from its
/// orientation, for a pose task), solved from `guess`.
fn by_ik(
    cx: &Ctx,
    i: &InitialSection,
    model: &Model,
    target: &Target,
    rpy_offset: [f64; 3],
    guess: &[f64],
) -> Result<Vec<f64>, ScenarioError> {
    let off = Vector3::from(i.offset.map_or([0.0; 3], |o| o.0));
    for (k, v) in off.iter().enumerate() {
        cx.in_range(
            *v,
            -MAX_OFFSET,
            MAX_OFFSET,
            false,
            &format!("initial.offset[{k}]"),
            "m",
        )?;
    }
    let t0 = &target.t0;
    let goal = match target.task {
        Task::Position => IkTarget::Position(t0.position + off),
        Task::Pose => {
            let r_off = iso_from_xyz_rpy([0.0; 3], rpy_offset).rotation;
            IkTarget::Pose(pursuit_core::Iso::from_parts(
                (t0.position + off).into(),
                t0.orientation * r_off,
            ))
        }
    };
    solve_ik(model, &goal, guess, &IkOptions::default()).map_err(|e| {
        cx.at(
            if i.offset.is_some() {
                "initial.offset"
            } else {
                "target.position"
            },
            format!("[initial] offset: cannot place the tool at the start: {e}"),
        )
    })
}

/// The initial joint positions and velocities.
pub(super) fn resolve(
    cx: &Ctx,
    i: &InitialSection,
    model: &Model,
    target: &Target,
) -> Result<(Vec<f64>, Vec<f64>), ScenarioError> {
    // Checked whether or not they are used (with `q`, the IK keys are not).
    let turn = pursuit_core::model::MAX_ROTATIONAL_LIMIT;
    let rpy_offset = i.rpy_offset.map_or([0.0; 3], |r| r.0);
    for (k, v) in rpy_offset.iter().enumerate() {
        cx.in_range(
            *v,
            -turn,
            turn,
            false,
            &format!("initial.rpy_offset[{k}]"),
            "rad",
        )?;
    }
    let guess = match &i.guess {
        Some(g) => joint_vec(cx, model, g, "guess")?,
        None => model.neutral_configuration(),
    };
    let qd0 = match &i.qd {
        Some(v) => joint_vec(cx, model, v, "qd")?,
        None => vec![0.0; model.nq()],
    };
    let q0 = match (&i.q, &i.offset) {
        (Some(q), None) => joint_vec(cx, model, q, "q")?,
        (None, _) => by_ik(cx, i, model, target, rpy_offset, &guess)?,
        (Some(_), Some(_)) => {
            return Err(cx.at(
                "initial.offset",
                "[initial]: give q or offset, not both".into(),
            ))
        }
    };
    Ok((q0, qd0))
}
