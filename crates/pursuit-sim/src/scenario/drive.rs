//! `[drive]`: ideal drives or second-order servos (`T`, `zeta`, one value or one per joint),
//! and `compensate`: the controller's command shaped by the inverse of a drive model.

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
    /// `compensate = true` (invert the model above) or `{ T = …, zeta = … }` (the
    /// controller's own model of the drives).
    compensate: Option<toml::Spanned<CompensateKey>>,
}

impl Default for DriveSection {
    fn default() -> Self {
        DriveSection {
            model: DriveModelKey::Ideal,
            t: None,
            zeta: None,
            compensate: None,
        }
    }
}

#[derive(Debug, Clone)]
enum CompensateKey {
    Flag(bool),
    Model(CompensateModel),
}

impl<'de> Deserialize<'de> for CompensateKey {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        match toml::Value::deserialize(d)? {
            toml::Value::Boolean(b) => Ok(CompensateKey::Flag(b)),
            v @ toml::Value::Table(_) => CompensateModel::deserialize(v)
                .map(CompensateKey::Model)
                .map_err(|e| D::Error::custom(e.message())),
            other => Err(D::Error::custom(format!(
                "expected true, false or a drive model {{ T = …, zeta = … }}, not a TOML {}",
                other.type_str()
            ))),
        }
    }
}

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
struct CompensateModel {
    #[serde(rename = "T")]
    t: Option<OneOrMany>,
    zeta: Option<OneOrMany>,
}

#[derive(Deserialize, Debug, Clone, Copy, Default, PartialEq)]
#[serde(rename_all = "lowercase")]
enum DriveModelKey {
    #[default]
    Ideal,
    Servo2,
}

#[derive(Debug, Clone)]
enum OneOrMany {
    One(f64),
    Many(Vec<f64>),
}

impl<'de> Deserialize<'de> for OneOrMany {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let number = |v: &toml::Value| match v {
            toml::Value::Float(x) => Some(*x),
            toml::Value::Integer(i) => Some(*i as f64),
            _ => None,
        };
        let v = toml::Value::deserialize(d)?;
        if let Some(x) = number(&v) {
            return Ok(OneOrMany::One(x));
        }
        match &v {
            toml::Value::Array(a) => a
                .iter()
                .map(|x| {
                    number(x).ok_or_else(|| {
                        D::Error::custom(format!("expected numbers, not a TOML {}", x.type_str()))
                    })
                })
                .collect::<Result<Vec<f64>, D::Error>>()
                .map(OneOrMany::Many),
            other => Err(D::Error::custom(format!(
                "expected a number or one number per joint, not a TOML {}",
                other.type_str()
            ))),
        }
    }
}

/// `T` or `zeta`: one value for every joint or one per joint (required for servo drives).
fn per_joint(
    v: &Option<OneOrMany>,
    key: &str,
    n: usize,
    cx: &Ctx,
    at: &Keys,
) -> Result<Vec<f64>, ScenarioError> {
    match v {
        None => Err(cx.at(
            at.whole,
            format!("[drive] {}{key}: {}", at.label, at.required),
        )),
        Some(OneOrMany::One(x)) => Ok(vec![*x; n]),
        Some(OneOrMany::Many(xs)) if xs.len() == n => Ok(xs.clone()),
        Some(OneOrMany::Many(xs)) => Err(cx.at(
            &format!("{}{key}", at.prefix),
            format!(
                "[drive] {}{key}: expected 1 or {n} values, got {}",
                at.label,
                xs.len()
            ),
        )),
    }
}

/// Where a servo model's keys are: `[drive]` itself or its `compensate` table.
struct Keys {
    /// Key path prefix (`drive.` or `drive.compensate.`).
    prefix: &'static str,
    /// The key a missing value is reported at.
    whole: &'static str,
    /// Prefix of the key in messages (empty or `compensate.`).
    label: &'static str,
    /// Why a missing value is required.
    required: &'static str,
}

const DRIVE_KEYS: Keys = Keys {
    prefix: "drive.",
    whole: "drive.model",
    label: "",
    required: "required for model = \"servo2\"",
};

const COMPENSATE_KEYS: Keys = Keys {
    prefix: "drive.compensate.",
    whole: "drive.compensate",
    label: "compensate.",
    required: "required in the compensation's drive model",
};

/// Servo drives: `T` and `zeta` within their physical ranges for the integration step `step`
/// (`None` if `[sim]` is invalid; it reports its own error).
fn servo2(
    cx: &Ctx,
    (t, zeta): (&Option<OneOrMany>, &Option<OneOrMany>),
    n: usize,
    sim_step: Option<f64>,
    at: &Keys,
) -> Result<DriveParams, ScenarioError> {
    let ts = per_joint(t, "T", n, cx, at)?;
    let zs = per_joint(zeta, "zeta", n, cx, at)?;
    // Physical ranges (docs/scenario.md): T from 10 integration steps (RK4 resolves
    // the drive's dynamics, fastest pole 2ζ/T, accurately and stably) to 10 s; ζ in
    // (0, 10] (a real drive is damped; beyond 10 it is a first-order lag of T·2ζ).
    let step = sim_step.unwrap_or(0.0);
    let t_min = DRIVE_T_STEPS * step;
    let many = |v: &Option<OneOrMany>| matches!(v, Some(OneOrMany::Many(_)));
    for i in 0..n {
        let p = |key: &str, many: bool| {
            if many {
                format!("{}{key}[{i}]", at.prefix)
            } else {
                format!("{}{key}", at.prefix)
            }
        };
        let tp = p("T", many(t));
        let lo = t_min.max(f64::MIN_POSITIVE);
        if !(ts[i].is_finite() && ts[i] >= lo && ts[i] <= MAX_DRIVE_T) {
            return Err(cx.at(
                &tp,
                format!(
                    "[drive] {}T: {} s is outside [{}, {MAX_DRIVE_T}] s (at least \
                     {DRIVE_T_STEPS} integration steps of {step} s)",
                    at.label,
                    num(ts[i]),
                    num(lo)
                ),
            ));
        }
        cx.in_range(zs[i], 0.0, MAX_DRIVE_ZETA, true, &p("zeta", many(zeta)), "")?;
    }
    let servos: Vec<Servo2> = ts
        .iter()
        .zip(&zs)
        .map(|(&t, &zeta)| Servo2 { t, zeta })
        .collect();
    DriveParams::servo2_per_joint(&servos).map_err(|e| cx.at(at.whole, format!("[drive] {e}")))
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
        DriveModelKey::Servo2 => servo2(cx, (&d.t, &d.zeta), n, sim_step, &DRIVE_KEYS),
    }
}

/// `[drive] compensate`: the drive model whose inverse shapes the command (`None`: the
/// program is commanded as it is). `true` inverts `drive` (the resolved `[drive]`); a table
/// gives the controller's own model (an identified one, which may differ from the plant's).
/// Needs a discrete controller (`discrete`).
pub(super) fn compensation(
    cx: &Ctx,
    d: &DriveSection,
    n: usize,
    sim_step: Option<f64>,
    drive: &DriveParams,
    discrete: bool,
) -> Result<Option<DriveParams>, ScenarioError> {
    let Some(c) = &d.compensate else {
        return Ok(None);
    };
    let model = match c.get_ref() {
        CompensateKey::Flag(false) => return Ok(None),
        CompensateKey::Flag(true) => match drive {
            DriveParams::Ideal => {
                return Err(cx.at(
                    "drive.compensate",
                    "[drive] compensate = true: the drives are ideal, there is nothing to \
                     invert (give the model: compensate = { T = …, zeta = … })"
                        .into(),
                ))
            }
            servo => *servo,
        },
        CompensateKey::Model(m) => servo2(cx, (&m.t, &m.zeta), n, sim_step, &COMPENSATE_KEYS)?,
    };
    if !discrete {
        return Err(cx.at(
            "drive.compensate",
            "[drive] compensate: needs a discrete controller ([controller] period > 0)".into(),
        ));
    }
    Ok(Some(model))
}
