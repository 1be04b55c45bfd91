//! The report of `pursuit tune --json` (and of the Python package's `pursuit.tune`): the loop,
//! critical λ, recommended bounds, damping, margins and poles, as one JSON object. Non-finite
//! numbers are `null` (undefined).

use pursuit_core::stability::{LoopParams, Pole, Recommendation, Timing};
use serde::Serialize;
use serde_json::Value;

// The report's structs; serialized through `serde_json::Value`, whose map is key-sorted: the
// field order here does not set the output's. Non-finite numbers serialize as `null`.

/// One closed-loop pole (`z_*` only for a discrete loop).
#[derive(Serialize)]
struct PoleJson {
    joint: usize,
    re: f64,
    im: f64,
    damping: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    z_re: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    z_im: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    z_abs: Option<f64>,
}

impl PoleJson {
    fn of(p: &Pole) -> PoleJson {
        PoleJson {
            joint: p.joint + 1,
            re: p.s.re,
            im: p.s.im,
            damping: p.damping,
            z_re: p.z.map(|z| z.re),
            z_im: p.z.map(|z| z.im),
            z_abs: p.z.map(|z| z.norm()),
        }
    }
}

/// One joint's drive.
#[derive(Serialize)]
struct DriveJson {
    #[serde(rename = "T")]
    t: f64,
    zeta: f64,
}

/// The report (`null` where undefined).
#[derive(Serialize)]
struct TuneReport<'a> {
    mode: &'static str,
    period: Option<f64>,
    delay: Option<usize>,
    hold: Option<&'static str>,
    xi: f64,
    drives: Vec<DriveJson>,
    governing_joint: usize,
    slowest_joint: usize,
    lambda_crit_per_joint: &'a [f64],
    lambda_crit: f64,
    lambda_max_recommended: f64,
    lambda_min_recommended: Option<f64>,
    damping_at_max: f64,
    gain_margin_at_max: Option<f64>,
    settle_time_at_max: Option<f64>,
    settle_time_at_min: Option<f64>,
    min_damping: f64,
    settle_time_required: Option<f64>,
    settle_band: f64,
    poles_at_max: Vec<PoleJson>,
    poles_at_min: Option<Vec<PoleJson>>,
    warnings: &'a [String],
}

/// The JSON report of a recommendation for the loop `p`.
pub fn report_json(p: &LoopParams, r: &Recommendation) -> Value {
    let (mode, period, delay, hold) = match p.timing {
        Timing::Continuous => ("continuous", None, None, None),
        Timing::Discrete(s) => (
            "discrete",
            Some(s.period),
            Some(s.delay),
            Some(s.hold.name()),
        ),
    };
    let poles = |v: &[Pole]| v.iter().map(PoleJson::of).collect::<Vec<_>>();
    let report = TuneReport {
        mode,
        period,
        delay,
        hold,
        xi: p.xi,
        drives: p
            .drives
            .iter()
            .map(|d| DriveJson {
                t: d.t,
                zeta: d.zeta,
            })
            .collect(),
        governing_joint: r.governing_joint + 1,
        slowest_joint: r.slowest_joint + 1,
        lambda_crit_per_joint: &r.per_joint_crit,
        lambda_crit: r.lambda_crit,
        lambda_max_recommended: r.lambda_max,
        lambda_min_recommended: r.lambda_min,
        damping_at_max: r.damping_at_max,
        gain_margin_at_max: r.gain_margin_at_max,
        settle_time_at_max: r.settle_time_at_max,
        settle_time_at_min: r.settle_time_at_min,
        min_damping: r.requirements.min_damping,
        settle_time_required: r.requirements.settle_time,
        settle_band: r.requirements.settle_band,
        poles_at_max: poles(&r.poles_at_max),
        poles_at_min: r.poles_at_min.as_deref().map(poles),
        warnings: &r.warnings,
    };
    serde_json::to_value(report).expect("the tune report serializes")
}
