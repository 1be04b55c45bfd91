//! The report of `pursuit tune --json` (and of the Python package's `pursuit.tune`): the loop,
//! critical λ, recommended bounds, damping, margins and poles, as one JSON object. Non-finite
//! numbers are `null` (undefined).

use pursuit_core::stability::{LoopParams, Pole, Recommendation, Timing};
use serde_json::{json, Value};

/// JSON number, or null when not finite.
fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

fn pole_json(p: &Pole) -> Value {
    let mut v = json!({
        "joint": p.joint + 1,
        "re": num(p.s.re),
        "im": num(p.s.im),
        "damping": num(p.damping),
    });
    if let Some(z) = p.z {
        v["z_re"] = num(z.re);
        v["z_im"] = num(z.im);
        v["z_abs"] = num(z.norm());
    }
    v
}

fn opt(x: Option<f64>) -> Value {
    x.map_or(Value::Null, num)
}

/// The JSON report of a recommendation for the loop `p`.
pub fn report_json(p: &LoopParams, r: &Recommendation) -> Value {
    let (mode, period, delay, hold) = match p.timing {
        Timing::Continuous => ("continuous", Value::Null, Value::Null, Value::Null),
        Timing::Discrete(s) => (
            "discrete",
            json!(s.period),
            json!(s.delay),
            json!(s.hold.name()),
        ),
    };
    json!({
        "mode": mode,
        "period": period,
        "delay": delay,
        "hold": hold,
        "xi": p.xi,
        "drives": p.drives.iter().map(|d| json!({"T": d.t, "zeta": d.zeta})).collect::<Vec<_>>(),
        "governing_joint": r.governing_joint + 1,
        "slowest_joint": r.slowest_joint + 1,
        "lambda_crit_per_joint": r.per_joint_crit.iter().map(|&x| num(x)).collect::<Vec<_>>(),
        "lambda_crit": num(r.lambda_crit),
        "lambda_max_recommended": num(r.lambda_max),
        "lambda_min_recommended": opt(r.lambda_min),
        "damping_at_max": num(r.damping_at_max),
        "gain_margin_at_max": opt(r.gain_margin_at_max),
        "settle_time_at_max": opt(r.settle_time_at_max),
        "settle_time_at_min": opt(r.settle_time_at_min),
        "min_damping": r.requirements.min_damping,
        "settle_time_required": opt(r.requirements.settle_time),
        "settle_band": r.requirements.settle_band,
        "poles_at_max": r.poles_at_max.iter().map(pole_json).collect::<Vec<_>>(),
        "poles_at_min": r.poles_at_min.as_ref().map(|v| v.iter().map(pole_json).collect::<Vec<_>>()),
        "warnings": r.warnings,
    })
}
