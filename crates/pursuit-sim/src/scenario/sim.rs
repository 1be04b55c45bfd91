//! `[sim]`: duration, integration step, trace interval, settling threshold and RMS window.

use pursuit_core::tomlx::num;
use serde::Deserialize;

use super::{Ctx, ScenarioError, MAX_DURATION, MAX_STEPS};

#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub(super) struct SimSection {
    #[serde(default = "default_duration")]
    duration: f64,
    #[serde(default = "default_step")]
    step: f64,
    trace_every: Option<f64>,
    #[serde(default = "default_settle")]
    settle_threshold: f64,
    rms_from: Option<f64>,
}

fn default_duration() -> f64 {
    6.0
}
fn default_step() -> f64 {
    0.0002
}
fn default_settle() -> f64 {
    0.01
}

impl Default for SimSection {
    fn default() -> Self {
        SimSection {
            duration: default_duration(),
            step: default_step(),
            trace_every: None,
            settle_threshold: default_settle(),
            rms_from: None,
        }
    }
}

impl SimSection {
    /// The duration if it is valid (the bounds of other keys that depend on it apply then).
    pub(super) fn valid_duration(&self) -> Option<f64> {
        Some(self.duration).filter(|d| *d > 0.0 && *d <= MAX_DURATION)
    }

    /// The step if it is valid (within the valid duration).
    pub(super) fn valid_step(&self) -> Option<f64> {
        let duration = self.valid_duration();
        Some(self.step).filter(|h| *h > 0.0 && duration.is_some_and(|d| *h <= d))
    }
}

/// The resolved `[sim]` (but the RMS window: [`rms_from`]).
pub(super) struct Sim {
    /// Duration `[s]`.
    pub(super) duration: f64,
    /// Integration step `[s]`.
    pub(super) step: f64,
    /// Trace sample interval `[s]`.
    pub(super) trace_every: f64,
    /// Settling threshold on |e| `[m]`.
    pub(super) settle_threshold: f64,
}

/// Duration, step (not too many), trace interval and settling threshold within their ranges.
pub(super) fn resolve(cx: &Ctx, s: &SimSection) -> Result<Sim, ScenarioError> {
    let duration = cx.in_range(s.duration, 0.0, MAX_DURATION, true, "sim.duration", "s")?;
    let step = cx.in_range(s.step, 0.0, duration, true, "sim.step", "s (the duration)")?;
    if duration / step > MAX_STEPS {
        return Err(cx.at(
            "sim.step",
            format!(
                "[sim] step: {} s over {duration} s is {:.3e} steps, more than the \
                 {MAX_STEPS:e} a run may take",
                num(step),
                duration / step
            ),
        ));
    }
    let trace_every = match s.trace_every {
        Some(v) => cx.in_range(
            v,
            0.0,
            duration,
            true,
            "sim.trace_every",
            "s (the duration)",
        )?,
        None => step.max(0.001),
    };
    let settle_threshold = cx.in_range(
        s.settle_threshold,
        0.0,
        10.0,
        true,
        "sim.settle_threshold",
        "m",
    )?;
    Ok(Sim {
        duration,
        step,
        trace_every,
        settle_threshold,
    })
}

/// The start of the RMS window `[s]` (`None`: from the settling time). After the end it gives
/// an empty window: `null` in summary.json.
pub(super) fn rms_from(cx: &Ctx, s: &SimSection) -> Result<Option<f64>, ScenarioError> {
    s.rms_from
        .map(|v| cx.in_range(v, 0.0, MAX_DURATION, false, "sim.rms_from", "s"))
        .transpose()
}
