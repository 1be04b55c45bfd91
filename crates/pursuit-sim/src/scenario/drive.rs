//! `[drive]`: ideal drives or second-order servos (`T`, `zeta`, one value or one per joint).

use pursuit_core::control::drive::{DriveParams, Servo2};
use pursuit_core::tomlx::num;
use serde::Deserialize;

use super::{Ctx, ScenarioError, DRIVE_T_STEPS, MAX_DRIVE_T, MAX_DRIVE_ZETA};

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct DriveSection {
    #[serde(default)]
    model: DriveModelKey,
    #[serde(rename = "T")]
    t: Option<OneOrMany>,
    zeta: Option<OneOrMany>,
}

impl Default for DriveSection {
    fn default() -> Self {
        DriveSection {
            model: DriveModelKey::Ideal,
            t: None,
            zeta: None,
        }
    }
}

#[derive(Deserialize, Debug, Clone, Copy, Default, PartialEq)]
#[serde(rename_all = "lowercase")]
enum DriveModelKey {
    #[default]
    Ideal,
    Servo2,
}

#[derive(Deserialize, Debug, Clone)]
#[serde(untagged)]
enum OneOrMany {
    One(f64),
    Many(Vec<f64>),
}

/// `T` or `zeta`: one value for every joint or one per joint (required for servo drives).
fn per_joint(
    v: &Option<OneOrMany>,
    key: &str,
    n: usize,
    cx: &Ctx,
) -> Result<Vec<f64>, ScenarioError> {
    match v {
        None => Err(cx.at(
            "drive.model",
            format!("[drive] {key}: required for model = \"servo2\""),
        )),
        Some(OneOrMany::One(x)) => Ok(vec![*x; n]),
        Some(OneOrMany::Many(xs)) if xs.len() == n => Ok(xs.clone()),
        Some(OneOrMany::Many(xs)) => Err(cx.at(
            &format!("drive.{key}"),
            format!("[drive] {key}: expected 1 or {n} values, got {}", xs.len()),
        )),
    }
}

/// Servo drives: `T` and `zeta` within their physical ranges for the integration step `step`
/// (`None` if `[sim]` is invalid; it reports its own error).
fn servo2(
    cx: &Ctx,
    d: &DriveSection,
    n: usize,
    sim_step: Option<f64>,
) -> Result<DriveParams, ScenarioError> {
    let ts = per_joint(&d.t, "T", n, cx)?;
    let zs = per_joint(&d.zeta, "zeta", n, cx)?;
    // Physical ranges (docs/scenario.md): T from 10 integration steps (RK4 resolves
    // the drive's dynamics, fastest pole 2ζ/T, accurately and stably) to 10 s; ζ in
    // (0, 10] (a real drive is damped; beyond 10 it is a first-order lag of T·2ζ).
    let step = sim_step.unwrap_or(0.0);
    let t_min = DRIVE_T_STEPS * step;
    let many = |v: &Option<OneOrMany>| matches!(v, Some(OneOrMany::Many(_)));
    for i in 0..n {
        let p = |key: &str, many: bool| {
            if many {
                format!("drive.{key}[{i}]")
            } else {
                format!("drive.{key}")
            }
        };
        let tp = p("T", many(&d.t));
        let lo = t_min.max(f64::MIN_POSITIVE);
        if !(ts[i].is_finite() && ts[i] >= lo && ts[i] <= MAX_DRIVE_T) {
            return Err(cx.at(
                &tp,
                format!(
                    "[drive] T: {} s is outside [{}, {MAX_DRIVE_T}] s (at least \
                     {DRIVE_T_STEPS} integration steps of {step} s)",
                    num(ts[i]),
                    num(lo)
                ),
            ));
        }
        cx.in_range(
            zs[i],
            0.0,
            MAX_DRIVE_ZETA,
            true,
            &p("zeta", many(&d.zeta)),
            "",
        )?;
    }
    let servos: Vec<Servo2> = ts
        .iter()
        .zip(&zs)
        .map(|(&t, &zeta)| Servo2 { t, zeta })
        .collect();
    DriveParams::servo2_per_joint(&servos).map_err(|e| cx.at("drive.model", format!("[drive] {e}")))
}

/// The drives of an `n`-joint robot.
pub(super) fn resolve(
    cx: &Ctx,
    d: &DriveSection,
    n: usize,
    sim_step: Option<f64>,
) -> Result<DriveParams, ScenarioError> {
    match d.model {
        DriveModelKey::Ideal => Ok(DriveParams::Ideal),
        DriveModelKey::Servo2 => servo2(cx, d, n, sim_step),
    }
}
