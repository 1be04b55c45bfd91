//! The measured-target mode of the simulator: scenario keys `[measurement]`, `[estimator]`,
//! `[controller] law / baseline_gain / servo_gain / stop_decel`, their resolution, and the per-tick hook of
//! the discrete loop (poll the measurement stream up to the tick → estimator → tracker).
//!
//! The controller sees only the estimate; the metrics keep using the true target.

use std::ops::Range;

use pursuit_core::control::baseline::BaselineParams;
use pursuit_core::control::controller::{ControllerParams, ControllerState, TickOutput};
use pursuit_core::control::lambda::LambdaPolicy;
use pursuit_core::control::servo_ff::ServoFfParams;
use pursuit_core::control::tracking::{
    Phase, PursuitFeedback, StopReason, Tracker, TrackingLaw, TrackingParams, TrackingState,
    DEFAULT_REACQUIRE_BLEND, DEFAULT_STOP_DECEL,
};
use pursuit_core::estimator::{
    BeltParams, BeltTracker, Counters, EstimatorConfig, EstimatorKind, EstimatorParams,
    Measurement, UpdateOutcome,
};
use pursuit_core::{Model, TargetState};
use serde::Deserialize;
use toml::Spanned;

use crate::measurement::{
    ConveyorEvent, ConveyorParams, ConveyorSource, MeasurementError, MeasurementParams,
    MeasurementStream, StreamStats,
};
use crate::scenario::ScenarioError;

/// Floor of the estimator's position noise when it defaults from `[measurement] noise_pos`
/// (Kalman) `[m]`: zero measurement noise gives a fast, not a singular, filter.
pub const KALMAN_NOISE_POS_FLOOR: f64 = 1e-6;
/// Floor of the estimator's orientation noise (Kalman) `[rad]`.
pub const KALMAN_NOISE_ROT_FLOOR: f64 = 1e-6;
/// Floor of the α-β-γ noise (it only sets the outlier gate `gate_sigmas·σ`) `[m]`.
pub const ABG_NOISE_POS_FLOOR: f64 = 1e-3;
/// Floor of the α-β-γ orientation noise `[rad]`.
pub const ABG_NOISE_ROT_FLOOR: f64 = 5e-3;
/// The robot counts as at rest when every actual joint speed is below this `[rad/s]`.
pub const REST_SPEED: f64 = 1e-3;

/// `[controller] law`.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LawKey {
    /// The pursuit law (5).
    #[default]
    Pursuit,
    /// The velocity servo baseline.
    ServoBaseline,
    /// The feed-forward velocity servo.
    ServoFf,
}

/// `[controller] feedback`: what the pursuit law closes its loop on.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum FeedbackKey {
    /// The measured joint state (the paper).
    #[default]
    Measured,
    /// The program state, the estimate ahead by the drives' lag
    /// ([`PursuitFeedback::Program`]).
    Program,
}

/// `[estimator]` as written: [`EstimatorConfig`]'s keys plus `reacquire_blend`.
#[derive(Deserialize, Debug, Clone, Copy, Default)]
#[serde(deny_unknown_fields)]
pub struct EstimatorSection {
    #[serde(default)]
    kind: EstimatorKind,
    q: Option<f64>,
    q_rot: Option<f64>,
    noise_pos: Option<f64>,
    noise_rot: Option<f64>,
    gate_chi2: Option<f64>,
    bandwidth: Option<f64>,
    alpha: Option<f64>,
    beta: Option<f64>,
    gamma: Option<f64>,
    period: Option<f64>,
    gate_sigmas: Option<f64>,
    timeout: Option<f64>,
    hold: Option<f64>,
    reinit_after: Option<u32>,
    reacquire_blend: Option<f64>,
}

/// The keys of `[controller]` that belong to this mode.
#[derive(Debug, Clone, Copy, Default)]
pub struct ControllerKeys<'a> {
    /// `law`.
    pub law: Option<&'a Spanned<LawKey>>,
    /// `baseline_gain` `[1/s]`.
    pub baseline_gain: Option<&'a Spanned<f64>>,
    /// `servo_gain` `[1/s]` (servo-ff).
    pub servo_gain: Option<&'a Spanned<f64>>,
    /// `stop_decel` `[rad/s²]`.
    pub stop_decel: Option<&'a Spanned<f64>>,
    /// `feedback` (pursuit law).
    pub feedback: Option<&'a Spanned<FeedbackKey>>,
}

/// The resolved measured mode of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredSetup {
    /// The measurement model (`None`: the law is given the true pose at every tick, without
    /// delay or noise — used by the baseline on a known law).
    pub measurement: Option<MeasurementParams>,
    /// Law, estimator, stop and re-acquisition parameters.
    pub tracking: TrackingParams,
    /// Conveyor source (`[conveyor]`): the target comes from a belt instead of `measurement`.
    pub conveyor: Option<ConveyorSetup>,
}

/// The resolved `[conveyor]` section: the source and the belt tracker's tuning.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConveyorSetup {
    /// The belt, its encoder and the camera at the trigger.
    pub params: ConveyorParams,
    /// The belt tracker (direction and resolution from `params`).
    pub belt: BeltParams,
}

impl ConveyorSetup {
    /// The source for a part whose pose at the trigger time is `(position, orientation)` (the
    /// scenario's `[target]` law at `trigger_time`): the belt carries it before and after.
    pub fn source(
        &self,
        position: nalgebra::Vector3<f64>,
        orientation: nalgebra::Rotation3<f64>,
    ) -> Result<ConveyorSource, MeasurementError> {
        let d = nalgebra::Vector3::from(self.params.direction);
        let d = d / d.norm();
        let s = self.params.speed.travel(self.params.trigger_time).0;
        ConveyorSource::new(self.params, position - d * s, orientation)
    }
}

/// The true target of a scenario: its law, or — with `[conveyor]` — the part the belt carries
/// from the law's pose at the trigger time.
pub struct Truth<'a> {
    law: &'a crate::target_law::TargetLaw,
    conveyor: Option<ConveyorSource>,
}

impl<'a> Truth<'a> {
    /// The truth of a scenario with target `law` and measured-target setup `measured`.
    pub fn new(
        law: &'a crate::target_law::TargetLaw,
        measured: Option<&MeasuredSetup>,
    ) -> Result<Truth<'a>, MeasurementError> {
        let conveyor = match measured.and_then(|m| m.conveyor.as_ref()) {
            Some(c) => {
                let at = law.sample(c.params.trigger_time);
                Some(c.source(at.position, at.orientation)?)
            }
            None => None,
        };
        Ok(Truth { law, conveyor })
    }

    /// The true target at `t` `[s]`.
    pub fn at(&self, t: f64) -> TargetState {
        match &self.conveyor {
            Some(c) => c.truth(t),
            None => self.law.sample(t),
        }
    }

    /// The conveyor source (its encoder and trigger events), if the target rides a belt.
    pub fn conveyor(&self) -> Option<&ConveyorSource> {
        self.conveyor.as_ref()
    }
}

/// Encoder age before the belt tracker extrapolates: the default, or five encoder periods
/// plus the encoder latency if that is longer.
fn belt_params(p: &ConveyorParams) -> BeltParams {
    let d = BeltParams::default();
    BeltParams {
        direction: nalgebra::Vector3::from(p.direction),
        resolution: p.encoder_resolution,
        timeout: d.timeout.max(p.encoder_latency + 5.0 / p.encoder_rate),
        ..d
    }
}

/// The baseline gain rule: `K = λ` of the pursuit law (the fixed value, or the adaptive
/// policy's preferred value). Both loops then have the same error-dynamics frequency on an ideal
/// drive (the pursuit law's `ë + 2ξλė + λ²e = 0`, the servo's `ė + K e = 0`), i.e. they ask the
/// drives for the same closed-loop bandwidth.
pub fn baseline_gain_rule(lambda: &LambdaPolicy) -> f64 {
    match lambda {
        LambdaPolicy::Fixed(v) => *v,
        LambdaPolicy::Adaptive(a) => a.preferred,
    }
}

fn line_at(text: &str, span: &Range<usize>) -> usize {
    pursuit_core::line_of(text, span.start)
}

/// Line of `key = ...` in the table that starts at `span` (up to the next table header; the
/// table's own line if not found).
fn key_line(text: &str, span: &Range<usize>, key: &str) -> usize {
    let start = span.start.min(text.len());
    let mut offset = start;
    for (i, l) in text[start..].split_inclusive('\n').enumerate() {
        let trimmed = l.trim_start();
        if i > 0 && trimmed.starts_with('[') {
            break;
        }
        if let Some(rest) = trimmed.strip_prefix(key) {
            if rest.trim_start().starts_with('=') {
                return pursuit_core::line_of(text, offset + (l.len() - trimmed.len()));
            }
        }
        // Inline tables: `key = ` anywhere on the line.
        if let Some(pos) = l.find(&format!("{key} =")) {
            let before = l[..pos].chars().last();
            if before.is_none_or(|c| c == ' ' || c == '{' || c == ',') {
                return pursuit_core::line_of(text, offset + pos);
            }
        }
        offset += l.len();
    }
    line_at(text, span)
}

/// Resolve the measured mode: `None` when the scenario has no `[measurement]`, no
/// `[estimator]` and the pursuit law (the known-law simulation, unchanged).
#[allow(clippy::too_many_arguments)]
pub fn resolve(
    text: &str,
    source: &str,
    model: &Model,
    controller: &ControllerParams,
    period: f64,
    measurement: Option<&Spanned<MeasurementParams>>,
    estimator: Option<&Spanned<EstimatorSection>>,
    conveyor: Option<&Spanned<ConveyorParams>>,
    keys: ControllerKeys,
) -> Result<Option<MeasuredSetup>, ScenarioError> {
    let fail = |line: usize, message: String| ScenarioError {
        path: source.to_string(),
        line,
        message,
    };
    let law = keys.law.map_or(LawKey::Pursuit, |l| *l.get_ref());
    if measurement.is_none() && estimator.is_none() && conveyor.is_none() && law == LawKey::Pursuit
    {
        for (key, v) in [
            ("baseline_gain", keys.baseline_gain),
            ("servo_gain", keys.servo_gain),
            ("stop_decel", keys.stop_decel),
        ] {
            if let Some(v) = v {
                return Err(fail(
                    line_at(text, &v.span()),
                    format!(
                        "[controller] {key}: only used with [measurement] or law = \"servo-baseline\" / \"servo-ff\""
                    ),
                ));
            }
        }
        if let Some(f) = keys.feedback {
            return Err(fail(
                line_at(text, &f.span()),
                "[controller] feedback: only used with [measurement] (the estimated target)".into(),
            ));
        }
        return Ok(None);
    }
    if period <= 0.0 {
        let (line, what) = if let Some(m) = measurement {
            (line_at(text, &m.span()), "[measurement]")
        } else if let Some(c) = conveyor {
            (line_at(text, &c.span()), "[conveyor]")
        } else if let Some(e) = estimator {
            (line_at(text, &e.span()), "[estimator]")
        } else {
            (
                keys.law.map_or(0, |l| line_at(text, &l.span())),
                "[controller] law",
            )
        };
        return Err(fail(
            line,
            format!(
                "{what}: needs a discrete controller ([controller] period > 0, e.g. 0.004), got period = {period}"
            ),
        ));
    }

    // [measurement]
    let meas = match measurement {
        Some(m) => {
            let p = m.get_ref().clone();
            if let Err(e) = p.validate() {
                let msg = e.to_string();
                let key = msg.split([' ', '.']).next().unwrap_or("");
                let key = if msg.starts_with("(latency") {
                    "latency"
                } else {
                    key
                };
                return Err(fail(
                    key_line(text, &m.span(), key),
                    format!("[measurement] {key}: {msg}"),
                ));
            }
            Some(p)
        }
        None => None,
    };

    // [conveyor]: one source of the target, no pose-estimator tuning.
    let conveyor = match conveyor {
        None => None,
        Some(c) => {
            if let Some(m) = measurement {
                return Err(fail(
                    line_at(text, &m.span()),
                    "[measurement]: not used with [conveyor] (the conveyor is the target's source)"
                        .into(),
                ));
            }
            if let Some(e) = estimator {
                return Err(fail(
                    line_at(text, &e.span()),
                    "[estimator]: not used with [conveyor] (the belt tracker is tuned from [conveyor])"
                        .into(),
                ));
            }
            let p = *c.get_ref();
            if let Err(e) = ConveyorSource::new(
                p,
                nalgebra::Vector3::zeros(),
                nalgebra::Rotation3::identity(),
            ) {
                let msg = e.to_string();
                let key = match e {
                    MeasurementError::BadDirection => "direction",
                    _ => msg.split([' ', '.']).next().unwrap_or(""),
                };
                return Err(fail(
                    key_line(text, &c.span(), key),
                    format!("[conveyor] {key}: {msg}"),
                ));
            }
            Some(ConveyorSetup {
                params: p,
                belt: belt_params(&p),
            })
        }
    };

    // [estimator]: noise defaults from the measurement noise, with a floor.
    let es = estimator.map(|e| *e.get_ref()).unwrap_or_default();
    let (floor_pos, floor_rot) = match es.kind {
        EstimatorKind::Kalman => (KALMAN_NOISE_POS_FLOOR, KALMAN_NOISE_ROT_FLOOR),
        EstimatorKind::Abg => (ABG_NOISE_POS_FLOOR, ABG_NOISE_ROT_FLOOR),
    };
    let (mp, mr) = meas
        .as_ref()
        .map_or((0.0, 0.0), |m| (m.noise_pos, m.noise_rot));
    let config = EstimatorConfig {
        kind: es.kind,
        q: es.q,
        q_rot: es.q_rot,
        noise_pos: Some(es.noise_pos.unwrap_or(mp.max(floor_pos))),
        noise_rot: Some(es.noise_rot.unwrap_or(mr.max(floor_rot))),
        gate_chi2: es.gate_chi2,
        bandwidth: es.bandwidth,
        alpha: es.alpha,
        beta: es.beta,
        gamma: es.gamma,
        period: es.period.or_else(|| {
            (es.kind == EstimatorKind::Abg)
                .then(|| 1.0 / meas.as_ref().map_or(1.0 / period, |m| m.rate))
        }),
        gate_sigmas: es.gate_sigmas,
        timeout: es.timeout,
        hold: es.hold,
        reinit_after: es.reinit_after,
    };
    let est_params: EstimatorParams = config.to_params().map_err(|e| {
        let msg = e.to_string();
        let key = match e {
            pursuit_core::estimator::EstimatorError::NotPositive { name, .. }
            | pursuit_core::estimator::EstimatorError::Negative { name, .. } => name,
            pursuit_core::estimator::EstimatorError::KeyForOtherKind { key, .. } => key,
            pursuit_core::estimator::EstimatorError::ReinitAfterZero => "reinit_after",
            pursuit_core::estimator::EstimatorError::UnstableGains { .. } => "alpha",
            _ => "kind",
        };
        let line = estimator.map_or(0, |s| key_line(text, &s.span(), key));
        fail(line, format!("[estimator] {key}: {msg}"))
    })?;
    let blend = es.reacquire_blend.unwrap_or(DEFAULT_REACQUIRE_BLEND);
    if !(blend >= 0.0 && blend.is_finite()) {
        let line = estimator.map_or(0, |s| key_line(text, &s.span(), "reacquire_blend"));
        return Err(fail(
            line,
            format!("[estimator] reacquire_blend: must be >= 0 (0 = off), got {blend}"),
        ));
    }

    // [controller] law, baseline_gain, stop_decel
    let positive = |v: Option<&Spanned<f64>>, key: &str, default: f64| match v {
        None => Ok(default),
        Some(s) if *s.get_ref() > 0.0 && s.get_ref().is_finite() => Ok(*s.get_ref()),
        Some(s) => Err(fail(
            line_at(text, &s.span()),
            format!(
                "[controller] {key}: must be positive and finite, got {}",
                s.get_ref()
            ),
        )),
    };
    let stop_decel = positive(keys.stop_decel, "stop_decel", DEFAULT_STOP_DECEL)?;
    let gain = positive(
        keys.baseline_gain,
        "baseline_gain",
        baseline_gain_rule(&controller.lambda),
    )?;
    let servo_gain = positive(
        keys.servo_gain,
        "servo_gain",
        pursuit_core::control::servo_ff::DEFAULT_SERVO_GAIN,
    )?;
    if law != LawKey::ServoBaseline {
        if let Some(g) = keys.baseline_gain {
            return Err(fail(
                line_at(text, &g.span()),
                "[controller] baseline_gain: only used with law = \"servo-baseline\"".into(),
            ));
        }
    }
    if law != LawKey::ServoFf {
        if let Some(g) = keys.servo_gain {
            return Err(fail(
                line_at(text, &g.span()),
                "[controller] servo_gain: only used with law = \"servo-ff\"".into(),
            ));
        }
    }
    let feedback = match keys.feedback {
        Some(f) if *f.get_ref() == FeedbackKey::Program && law != LawKey::Pursuit => {
            return Err(fail(
                line_at(text, &f.span()),
                "[controller] feedback: only used with law = \"pursuit\"".into(),
            ));
        }
        Some(f) if *f.get_ref() == FeedbackKey::Program => PursuitFeedback::Program { lead: None },
        _ => PursuitFeedback::Measured,
    };
    let tracking_law = match law {
        LawKey::Pursuit => TrackingLaw::Pursuit,
        LawKey::ServoBaseline => TrackingLaw::ServoBaseline(BaselineParams {
            gain,
            law: controller.law,
            limit_velocity: true,
        }),
        LawKey::ServoFf => TrackingLaw::ServoFf(ServoFfParams {
            gain: servo_gain,
            law: controller.law,
        }),
    };
    Ok(Some(MeasuredSetup {
        conveyor,
        measurement: meas,
        tracking: TrackingParams {
            law: tracking_law,
            estimator: est_params,
            stop_decel: TrackingParams::stop_decel_for(model, stop_decel),
            reacquire_blend: blend,
            feedback,
        },
    }))
}

/// What the measured mode adds to a run's summary.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MeasuredReport {
    /// Estimator counters.
    pub counters: Counters,
    /// Stream counters (simulated measurements).
    pub stream: StreamStats,
    /// Time the target was declared lost `[s]`.
    pub target_lost_at: Option<f64>,
    /// Time the program came to rest after a stop `[s]`.
    pub stopped_at: Option<f64>,
    /// Re-acquisition blends.
    pub blends: u64,
    /// The last phase.
    pub stopped: bool,
}

/// The per-run state of the measured mode: the stream, the tracker and its state.
pub struct MeasuredRun<'m> {
    /// The belt tracker as set up (for [`MeasuredRun::restart`]).
    belt0: Option<BeltTracker>,
    /// Measurements come from outside ([`MeasuredRun::measurement`]), not from the scenario.
    external: bool,
    stream: Option<MeasurementStream>,
    conveyor: Option<ConveyorSource>,
    tracker: Tracker<'m>,
    state: TrackingState,
}

impl<'m> MeasuredRun<'m> {
    /// Set up for a run (the controller state `cs` made by `PursuitController::init`).
    pub fn new(
        setup: &MeasuredSetup,
        controller: pursuit_core::control::controller::PursuitController<'m>,
        cs: &ControllerState,
    ) -> Result<MeasuredRun<'m>, String> {
        let stream = match &setup.measurement {
            Some(p) => Some(MeasurementStream::new(p.clone()).map_err(|e| e.to_string())?),
            None => None,
        };
        let tracker = Tracker::new(controller, setup.tracking).map_err(|e| e.to_string())?;
        let mut state = tracker.init(cs).map_err(|e| e.to_string())?;
        let belt0 = match &setup.conveyor {
            Some(c) => Some(BeltTracker::new(c.belt).map_err(|e| e.to_string())?),
            None => None,
        };
        if let Some(b) = &belt0 {
            tracker.use_belt(&mut state, b.clone());
        }
        Ok(MeasuredRun {
            belt0,
            external: false,
            stream,
            conveyor: None,
            tracker,
            state,
        })
    }

    /// Measurements from outside (a camera over UDP): no simulated stream; each is given with
    /// [`MeasuredRun::measurement`] and the tick only runs the tracker.
    pub fn external(
        tracking: TrackingParams,
        controller: pursuit_core::control::controller::PursuitController<'m>,
        cs: &ControllerState,
    ) -> Result<MeasuredRun<'m>, String> {
        let tracker = Tracker::new(controller, tracking).map_err(|e| e.to_string())?;
        let state = tracker.init(cs).map_err(|e| e.to_string())?;
        Ok(MeasuredRun {
            belt0: None,
            external: true,
            stream: None,
            conveyor: None,
            tracker,
            state,
        })
    }

    /// Give the estimator one measurement (external mode; allocation-free).
    pub fn measurement(&mut self, m: &Measurement) -> UpdateOutcome {
        self.tracker.measurement(&mut self.state, m)
    }

    /// Start over from the controller state `cs` (e.g. the robot's actual pose at the first
    /// datagram of an RSI run): a fresh tracking state (estimator, loss state machine, belt
    /// tracker) and the simulated stream or conveyor rewound to `t = 0`. Allocation-free.
    pub fn restart(&mut self, cs: &ControllerState) -> Result<(), String> {
        self.state = self.tracker.init(cs).map_err(|e| e.to_string())?;
        if let Some(b) = &self.belt0 {
            self.tracker.use_belt(&mut self.state, b.clone());
        }
        if let Some(s) = self.stream.as_mut() {
            s.rewind();
        }
        if let Some(c) = self.conveyor.as_mut() {
            c.rewind();
        }
        Ok(())
    }

    /// Whether the tracker has come to rest because the target was lost.
    pub fn lost(&self) -> bool {
        matches!(self.state.phase(), Phase::Stopped(StopReason::TargetLost))
    }

    /// Conveyor mode: the source of the encoder and trigger events (made by
    /// [`ConveyorSetup::source`]; `truth` of [`MeasuredRun::tick`] should be its `truth`).
    pub fn set_conveyor(&mut self, source: ConveyorSource) {
        self.conveyor = Some(source);
    }

    /// One controller tick at `t`: deliver the measurements that arrived by `t` (of the true
    /// motion `truth`), then the tracker's tick. Allocation-free.
    pub fn tick<F: Fn(f64) -> TargetState + ?Sized>(
        &mut self,
        cs: &mut ControllerState,
        t: f64,
        q: &[f64],
        qd: &[f64],
        dt: f64,
        truth: &F,
    ) -> TickOutput {
        if let Some(c) = self.conveyor.as_mut() {
            while let Some(ev) = c.poll(t) {
                match ev {
                    ConveyorEvent::Trigger { measurement, count } => {
                        self.tracker
                            .belt_trigger(&mut self.state, &measurement, Some(count));
                    }
                    ConveyorEvent::Encoder {
                        t_measured, count, ..
                    } => {
                        self.tracker
                            .belt_encoder(&mut self.state, t_measured, count);
                    }
                }
            }
            return self.tracker.step(cs, &mut self.state, t, q, qd, dt).out;
        }
        if self.external {
            return self.tracker.step(cs, &mut self.state, t, q, qd, dt).out;
        }
        match self.stream.as_mut() {
            Some(s) => {
                while let Some(m) = s.poll(t, truth) {
                    self.tracker.measurement(&mut self.state, &m);
                }
            }
            None => {
                let s = truth(t);
                let m = Measurement {
                    t_measured: t,
                    t_arrival: t,
                    position: s.position,
                    orientation: Some(s.orientation),
                };
                self.tracker.measurement(&mut self.state, &m);
            }
        }
        self.tracker.step(cs, &mut self.state, t, q, qd, dt).out
    }

    /// The phase now.
    pub fn phase(&self) -> Phase {
        self.state.phase()
    }

    /// Counters and events for the summary.
    pub fn report(&self) -> MeasuredReport {
        MeasuredReport {
            counters: match &self.state.belt {
                Some(b) => b.counters(),
                None => self.state.estimator.counters(),
            },
            stream: self.stream.as_ref().map(|s| s.stats()).unwrap_or_default(),
            target_lost_at: self.state.target_lost_at,
            stopped_at: self.state.stopped_at,
            blends: self.state.blends,
            stopped: matches!(
                self.state.phase(),
                Phase::Stopped(StopReason::TargetLost | StopReason::Requested)
            ),
        }
    }
}
