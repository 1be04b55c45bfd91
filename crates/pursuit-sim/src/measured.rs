//! The measured-target mode of the simulator: its resolved set-up ([`MeasuredSetup`], made from
//! the scenario's `[measurement]`, `[estimator]`, `[conveyor]` and `[controller] law /
//! baseline_gain / servo_gain / stop_decel` keys by `scenario`), the scenario's true target
//! and the per-tick hook of the discrete loop (poll the measurement stream up to the tick →
//! estimator → tracker).
//!
//! The controller sees only the estimate; the metrics keep using the true target.

use pursuit_core::control::controller::{ControllerState, TickOutput};
use pursuit_core::control::lambda::LambdaPolicy;
use pursuit_core::control::tracking::{Phase, StopReason, Tracker, TrackingParams, TrackingState};
use pursuit_core::estimator::{BeltParams, BeltTracker, Counters, Measurement, UpdateOutcome};
use pursuit_core::TargetState;

use crate::measurement::{
    ConveyorEvent, ConveyorParams, ConveyorSource, MeasurementError, MeasurementParams,
    MeasurementStream, StreamStats,
};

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
            stopped: matches!(self.state.phase(), Phase::Stopped(_)),
        }
    }
}
