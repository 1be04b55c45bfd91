//! `[controller] lambda`: the λ policy as written (a number or `"auto"` per bound), its ranges,
//! and the resolution of `"auto"` bounds by the stability analysis of the scenario's loop.

use pursuit_core::control::drive::DriveParams;
use pursuit_core::control::lambda::{AdaptiveParams, Coefficients, LambdaPolicy, Selection};
use pursuit_core::stability::{
    recommend, LoopParams, Recommendation, Requirements, Sampling, Timing,
};
use pursuit_core::tomlx::num;
use serde::Deserialize;

use super::{Mode, MAX_LAMBDA, MAX_LAMBDA_RATE};

/// λ values within (0, [`MAX_LAMBDA`]], the rate within (0, [`MAX_LAMBDA_RATE`]].
pub(super) fn check_lambda_range(p: &LambdaPolicy) -> Result<(), String> {
    let named: Vec<(&str, f64)> = match p {
        LambdaPolicy::Fixed(v) => vec![("value", *v)],
        LambdaPolicy::Adaptive(a) => vec![
            ("min", a.min),
            ("max", a.max),
            ("initial", a.initial),
            ("preferred", a.preferred),
        ],
    };
    for (k, v) in named {
        if !(v > 0.0 && v <= MAX_LAMBDA) {
            return Err(format!(
                "[controller] lambda.{k}: {} 1/s is outside (0, {MAX_LAMBDA}] 1/s",
                num(v)
            ));
        }
    }
    if let LambdaPolicy::Adaptive(a) = p {
        if !(a.rate > 0.0 && a.rate <= MAX_LAMBDA_RATE) {
            return Err(format!(
                "[controller] lambda.rate: {} 1/s² is outside (0, {MAX_LAMBDA_RATE:e}] 1/s²",
                num(a.rate)
            ));
        }
    }
    Ok(())
}

#[derive(Deserialize, Debug, Clone)]
#[serde(tag = "mode", rename_all = "lowercase", deny_unknown_fields)]
pub(super) enum LambdaSection {
    Fixed {
        value: Bound,
        min_damping: Option<f64>,
        settle_time: Option<f64>,
        settle_band: Option<f64>,
    },
    Adaptive {
        min: Bound,
        max: Bound,
        min_damping: Option<f64>,
        settle_time: Option<f64>,
        settle_band: Option<f64>,
        rate: f64,
        initial: Option<f64>,
        preferred: Option<f64>,
        #[serde(default)]
        coefficients: CoefficientsKey,
        #[serde(default)]
        selection: SelectionKey,
    },
}

/// A λ given as a number or as `"auto"` (resolved by the stability analysis).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Bound {
    Value(f64),
    Auto,
}

impl Bound {
    fn is_auto(self) -> bool {
        self == Bound::Auto
    }
    /// The value, or `auto` if it is `"auto"`.
    fn or(self, auto: f64) -> f64 {
        match self {
            Bound::Value(v) => v,
            Bound::Auto => auto,
        }
    }
}

impl<'de> Deserialize<'de> for Bound {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Bound, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Bound;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number (1/s) or \"auto\"")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Bound, E> {
                Ok(Bound::Value(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Bound, E> {
                Ok(Bound::Value(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Bound, E> {
                Ok(Bound::Value(v as f64))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Bound, E> {
                if v == "auto" {
                    Ok(Bound::Auto)
                } else {
                    Err(E::invalid_value(serde::de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(V)
    }
}

impl LambdaSection {
    /// The keys given as `"auto"`, in the order value, max, min.
    pub(super) fn auto_keys(&self) -> Vec<&'static str> {
        match self {
            LambdaSection::Fixed { value, .. } => {
                if value.is_auto() {
                    vec!["value"]
                } else {
                    vec![]
                }
            }
            LambdaSection::Adaptive { min, max, .. } => [("max", max), ("min", min)]
                .into_iter()
                .filter(|(_, b)| b.is_auto())
                .map(|(k, _)| k)
                .collect(),
        }
    }

    /// `(min_damping, settle_time, settle_band)` as given.
    pub(super) fn requirement_keys(&self) -> (Option<f64>, Option<f64>, Option<f64>) {
        match *self {
            LambdaSection::Fixed {
                min_damping,
                settle_time,
                settle_band,
                ..
            }
            | LambdaSection::Adaptive {
                min_damping,
                settle_time,
                settle_band,
                ..
            } => (min_damping, settle_time, settle_band),
        }
    }

    /// The policy, with `"auto"` bounds taken from `rec` (NaN without it).
    pub(super) fn policy(&self, xi: f64, rec: Option<&Recommendation>) -> LambdaPolicy {
        let auto_max = rec.map_or(f64::NAN, |r| r.lambda_max);
        let auto_min = rec.and_then(|r| r.lambda_min).unwrap_or(f64::NAN);
        match *self {
            LambdaSection::Fixed { value, .. } => LambdaPolicy::Fixed(value.or(auto_max)),
            LambdaSection::Adaptive {
                min,
                max,
                rate,
                initial,
                preferred,
                coefficients,
                selection,
                ..
            } => {
                let (min, max) = (min.or(auto_min), max.or(auto_max));
                let initial = initial.unwrap_or(0.5 * (min + max));
                LambdaPolicy::Adaptive(AdaptiveParams {
                    min,
                    max,
                    rate,
                    initial,
                    preferred: preferred.unwrap_or(initial),
                    xi,
                    coefficients: match coefficients {
                        CoefficientsKey::Exact => Coefficients::Exact,
                        CoefficientsKey::Paper => Coefficients::Paper,
                    },
                    selection: match selection {
                        SelectionKey::Nearest => Selection::Nearest,
                        SelectionKey::Paper => Selection::Paper,
                    },
                    eps: 1e-6,
                })
            }
        }
    }
}

/// λ bounds resolved from `"auto"` by the stability analysis (`docs/stability.md`), as written
/// into summary.json.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[non_exhaustive]
pub struct LambdaBounds {
    /// The keys that were `"auto"` (`value`, `max`, `min`).
    pub auto: Vec<String>,
    /// Fixed mode: the λ used `[1/s]`.
    pub value: Option<f64>,
    /// Adaptive mode: λmin used `[1/s]`.
    pub min: Option<f64>,
    /// Adaptive mode: λmax used `[1/s]`.
    pub max: Option<f64>,
    /// Critical λ of the loop (scenario's drives, ξ and controller timing) `[1/s]`.
    pub lambda_crit: f64,
    /// Recommended λmax: least damping ≥ `min_damping` on (0, λmax] `[1/s]`.
    pub lambda_max_recommended: f64,
    /// Recommended λmin for `settle_time` (if required and reachable) `[1/s]`.
    pub lambda_min_recommended: Option<f64>,
    /// Least damping ratio at the recommended λmax.
    pub damping_at_max: f64,
    /// Gain margin at the recommended λmax.
    pub gain_margin_at_max: Option<f64>,
    /// The joint whose drive governs (1-based): the slowest link.
    pub governing_joint: usize,
    /// Its drive's time constant `[s]`.
    #[serde(rename = "governing_drive_T")]
    pub governing_drive_t: f64,
    /// Its drive's damping ratio.
    pub governing_drive_zeta: f64,
    /// The loop analysed: `continuous` or `discrete h = .. ms, d = .., .. hold`.
    pub timing: String,
    /// Requirement: minimum damping ratio.
    pub min_damping: f64,
    /// Requirement: settling time of the initial error `[s]`, if any.
    pub settle_time: Option<f64>,
    /// Requirement: settling band (fraction of the initial error).
    pub settle_band: f64,
    /// Notes of the analysis.
    pub warnings: Vec<String>,
}

/// Resolve the `"auto"` λ keys with the stability analysis of this scenario's loop.
pub(super) fn resolve_auto_lambda(
    section: &LambdaSection,
    xi: f64,
    drive: &DriveParams,
    n: usize,
    mode: Mode,
) -> Result<(LambdaPolicy, LambdaBounds), String> {
    let keys = section.auto_keys();
    let first = format!("[controller] lambda.{} = \"auto\"", keys[0]);
    let drives = match drive {
        DriveParams::Ideal => {
            return Err(format!(
                "{first}: needs servo drives ([drive] model = \"servo2\"); an ideal drive puts \
                 no stability limit on lambda"
            ))
        }
        DriveParams::Servo2(s) => s[..n].to_vec(),
    };
    let timing = match mode {
        Mode::Continuous => Timing::Continuous,
        Mode::Discrete {
            period,
            delay,
            hold,
            ..
        } => Timing::Discrete(Sampling {
            period,
            delay,
            hold,
        }),
    };
    let (min_damping, settle_time, settle_band) = section.requirement_keys();
    let req = Requirements {
        min_damping: min_damping.unwrap_or(Requirements::default().min_damping),
        settle_time,
        settle_band: settle_band.unwrap_or(Requirements::default().settle_band),
    };
    if keys.contains(&"min") && settle_time.is_none() {
        return Err(
            "[controller] lambda.min = \"auto\": needs settle_time (the required settling time \
             of the initial error, s)"
                .into(),
        );
    }
    let params = LoopParams { drives, xi, timing };
    let rec = recommend(&params, &req).map_err(|e| format!("{first}: {e}"))?;
    if keys.contains(&"min") && rec.lambda_min.is_none() {
        return Err(format!(
            "[controller] lambda.min = \"auto\": no lambda up to the recommended max {:.3} \
             settles the initial error within settle_time = {} s (band {})",
            rec.lambda_max,
            settle_time.unwrap_or(f64::NAN),
            req.settle_band
        ));
    }
    let policy = section.policy(xi, Some(&rec));
    let (value, min, max) = match policy {
        LambdaPolicy::Fixed(v) => (Some(v), None, None),
        LambdaPolicy::Adaptive(a) => (None, Some(a.min), Some(a.max)),
    };
    Ok((
        policy,
        LambdaBounds {
            auto: keys.iter().map(|k| k.to_string()).collect(),
            value,
            min,
            max,
            lambda_crit: rec.lambda_crit,
            lambda_max_recommended: rec.lambda_max,
            lambda_min_recommended: rec.lambda_min,
            damping_at_max: rec.damping_at_max,
            gain_margin_at_max: rec.gain_margin_at_max,
            governing_joint: rec.governing_joint + 1,
            governing_drive_t: rec.governing_drive.t,
            governing_drive_zeta: rec.governing_drive.zeta,
            timing: rec.timing.describe(),
            min_damping: req.min_damping,
            settle_time: req.settle_time,
            settle_band: req.settle_band,
            warnings: rec.warnings.clone(),
        },
    ))
}

#[derive(Deserialize, Debug, Clone, Copy, Default)]
#[serde(rename_all = "lowercase")]
pub(super) enum SelectionKey {
    #[default]
    Nearest,
    Paper,
}

#[derive(Deserialize, Debug, Clone, Copy, Default)]
#[serde(rename_all = "lowercase")]
pub(super) enum CoefficientsKey {
    #[default]
    Exact,
    Paper,
}
