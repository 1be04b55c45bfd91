//! `[target]`: the target law (expressions or CSV samples) and the task it makes.

use pursuit_core::control::law::Task;
use pursuit_core::tomlx::{num, Exact};
use pursuit_core::{Model, TargetState};
use serde::Deserialize;
use toml::Spanned;

use super::{Ctx, ScenarioError, MAX_TARGET_DISTANCE};
use crate::target_law::{Component, TargetLaw, TargetLawError};

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct TargetSection {
    position: Option<Spanned<Exact<String, 3>>>,
    rpy: Option<Spanned<Exact<String, 3>>>,
    csv: Option<Spanned<String>>,
}

/// The resolved `[target]`.
pub(super) struct Target {
    /// The law.
    pub(super) law: TargetLaw,
    /// Position or pose task (with an orientation).
    pub(super) task: Task,
    /// The law at `t = 0` (finite).
    pub(super) t0: TargetState,
}

/// The law as written: expressions or a CSV file.
fn law(cx: &Ctx, t: &TargetSection) -> Result<TargetLaw, ScenarioError> {
    match (&t.position, &t.csv) {
        (Some(p), None) => {
            let rpy = t.rpy.as_ref().map(|r| &r.get_ref().0);
            TargetLaw::from_expressions(&p.get_ref().0, rpy).map_err(|e| {
                let span = match &e {
                    TargetLawError::Expression {
                        component: Component::Rpy(_),
                        ..
                    } => t.rpy.as_ref().map(|r| r.span()),
                    _ => Some(p.span()),
                };
                cx.err_at(span, format!("[target] {e}"))
            })
        }
        (None, Some(c)) => TargetLaw::from_csv_file(cx.path(c.get_ref()))
            .map_err(|e| cx.err_at(Some(c.span()), format!("[target] csv: {e}"))),
        _ => Err(cx.err("[target]: give exactly one of position (expressions) or csv".into())),
    }
}

/// The law, its task (which the robot must have the joints for) and its finite start near the
/// base.
pub(super) fn resolve(cx: &Ctx, t: &TargetSection, model: &Model) -> Result<Target, ScenarioError> {
    let n = model.nq();
    let target_law = law(cx, t)?;
    let task = if target_law.has_orientation() {
        Task::Pose
    } else {
        Task::Position
    };
    if task.rows() > n {
        let (path, what) = match (task, &t.csv) {
            (Task::Pose, Some(_)) => (
                "target.csv",
                "[target] csv: roll, pitch, yaw make a 6-D task, which",
            ),
            (Task::Pose, None) => ("target.rpy", "[target] rpy: a 6-D task"),
            (Task::Position, Some(_)) => ("target.csv", "[target] csv: a 3-D position task"),
            (Task::Position, None) => ("target.position", "[target] position: a 3-D position task"),
        };
        return Err(cx.at(
            path,
            format!(
                "{what} needs at least {} joints; {} has {n}",
                task.rows(),
                model.name
            ),
        ));
    }
    // The law must be defined at the start, whether or not the start is given as q.
    let t0 = target_law.sample(0.0);
    if t0.is_finite() && t0.position.norm() > MAX_TARGET_DISTANCE {
        return Err(cx.at(
            if t.csv.is_some() { "target.csv" } else { "target.position" },
            format!(
                "[target] {}: the target starts {} m from the base, more than {MAX_TARGET_DISTANCE} m",
                if t.csv.is_some() { "csv" } else { "position" },
                num(t0.position.norm())
            ),
        ));
    }
    if !t0.is_finite() {
        let translational = t0
            .position
            .iter()
            .chain(&t0.velocity)
            .chain(&t0.acceleration)
            .all(|v| v.is_finite());
        let (path, key) = match (&t.csv, translational) {
            (Some(_), _) => ("target.csv", "csv"),
            (None, false) => ("target.position", "position"),
            (None, true) => ("target.rpy", "rpy"),
        };
        return Err(cx.at(
            path,
            format!(
                "[target] {key}: the law is not finite at t = 0 (position, velocity or \
                 acceleration, or the orientation's)"
            ),
        ));
    }
    Ok(Target {
        law: target_law,
        task,
        t0,
    })
}
