//! The discrete mode: the controller ticks every `period` ([`PursuitController::step`], or the
//! measured-target hook [`crate::measured::MeasuredRun::tick`]); its measurement is the actual
//! state `delay` ticks earlier (a [`DelayLine`]); the plant is a [`DrivePlant`] advanced over
//! each period on the tick's [`ProgramSegment`] (acceleration or position hold).

use pursuit_core::control::controller::{
    ControllerState, ProgramState, PursuitController, TickInput, TickOutput, TickStatus,
};
use pursuit_core::plant::{DelayLine, DrivePlant, Plant, ProgramSegment};
use pursuit_core::MAX_DOF;

use super::metrics::{JointState, Observer, Outcome};
use super::{SimError, Wiring, MAX_DELAY_TICKS};
use crate::measured::MeasuredRun;
use crate::scenario::{Hold, Velocity};

/// The measured joint states of the last ticks (positions, velocities).
type MeasurementLine = DelayLine<JointState, { MAX_DELAY_TICKS + 2 }>;

/// The discrete mode's timing: `[sim] mode = "discrete"`'s keys.
#[derive(Debug, Clone, Copy)]
pub(super) struct Timing {
    /// Controller period `[s]`.
    pub(super) period: f64,
    /// Measurement delay `[ticks]`.
    pub(super) delay: usize,
    /// What the plant holds over a period.
    pub(super) hold: Hold,
    /// The velocity the controller is given.
    pub(super) velocity: Velocity,
}

/// The discrete mode of one run.
struct Discrete<'a> {
    w: &'a Wiring<'a>,
    ctrl: &'a PursuitController<'a>,
    timing: Timing,
}

/// Run the discrete mode from the controller state `state`.
pub(super) fn run(
    w: &Wiring,
    ctrl: &PursuitController,
    timing: Timing,
    state: &mut ControllerState,
    obs: &mut Observer,
) -> Result<Outcome, SimError> {
    let d = Discrete { w, ctrl, timing };
    let Timing { period, delay, .. } = timing;
    let sc = w.scenario;
    let n = w.n;
    let ticks_total = (sc.duration / period).round() as u64;
    let mut outcome = Outcome::default();
    // The plant: the drives, sub-stepped at the simulation step.
    let mut plant = DrivePlant::new(sc.drive, n, &sc.q0, &sc.qd0, w.h);
    // The measurements `delay` ticks old (and the one before, for a differenced velocity);
    // before the first tick the plant was at rest at q0.
    let initial = plant.measure();
    let mut line = match MeasurementLine::new(delay, initial) {
        Some(l) => l,
        None => {
            // Refused when the scenario loads; kept for scenarios built in code.
            outcome.diverged = Some((
                format!("delay of {delay} ticks exceeds the supported {MAX_DELAY_TICKS}"),
                0.0,
            ));
            MeasurementLine::new(0, initial).expect("a line of one tick fits")
        }
    };
    // Measured-target mode: the controller sees only the estimate.
    let mut measured = d.measured(state, &mut outcome);
    let mut lambda = state.lambda.lambda;
    let mut last_status_sigma = f64::INFINITY;
    let mut last_qdd = [0.0; MAX_DOF];
    for k in 0..=ticks_total {
        if outcome.diverged.is_some() {
            break;
        }
        let t = k as f64 * period;
        // Measure now; use the measurement from `delay` ticks ago.
        let now = plant.measure();
        line.push(now);
        let (mq, mqd) = d.measurement(&line, state);
        let seen = obs.observe_and_trace(t, &now, &last_qdd, lambda, last_status_sigma, None)?;
        if let Some(reason) = seen {
            outcome.diverged = Some((reason, t));
            break;
        }
        obs.effort.actual(t, &now.1[..n], period);
        if k == ticks_total {
            break;
        }
        let before = state.program;
        let out = d.tick(state, measured.as_mut(), t, (&mq, &mqd));
        outcome.ticks += 1;
        if let TickStatus::Fault(e) = out.status {
            outcome.diverged = Some((format!("controller fault: {e}"), t));
            break;
        }
        lambda = out.lambda;
        last_qdd = out.qdd;
        let (pq, pqd) = (&out.q_program[..n], &out.qd_program[..n]);
        obs.program(t, pq, pqd, &out.qdd[..n], out.saturation.is_some(), period);
        last_status_sigma = out.law.map_or(f64::INFINITY, |l| l.sigma_min);
        // Plant over [t, t + period].
        if let Err(e) = plant.advance(&d.segment(&before, &out), period) {
            outcome.diverged = Some((format!("plant: {e}"), t));
            break;
        }
    }
    if let Some(m) = &measured {
        outcome.measured = m.report();
    }
    Ok(outcome)
}

impl<'a> Discrete<'a> {
    /// The measured-target hook of a scenario with `[measurement]` or `[conveyor]` (its set-up
    /// error, if any, ends the run before its start).
    fn measured(&self, state: &ControllerState, outcome: &mut Outcome) -> Option<MeasuredRun<'a>> {
        let mut setup = self.w.scenario.measured.clone()?;
        // `[controller] feedback = "program"`: the estimate ahead by the drives' lag.
        setup.tracking.feedback = self.w.scenario.resolve_feedback(setup.tracking.feedback);
        match MeasuredRun::new(&setup, *self.ctrl, state) {
            Ok(mut m) => {
                if let Some(c) = self.w.truth.conveyor() {
                    m.set_conveyor(c.clone());
                }
                Some(m)
            }
            Err(e) => {
                outcome.diverged = Some((format!("measured mode: {e}"), 0.0));
                None
            }
        }
    }

    /// What the controller is given: the positions `delay` ticks old and the velocities of the
    /// `[controller] velocity` rule.
    fn measurement(&self, line: &MeasurementLine, state: &ControllerState) -> JointState {
        let Timing {
            period,
            delay,
            velocity,
            ..
        } = self.timing;
        let (mq, mut mqd) = line.get(delay);
        match velocity {
            Velocity::Measured => {}
            Velocity::Difference => {
                let prev = line.get(delay + 1).0;
                for i in 0..self.w.n {
                    mqd[i] = (mq[i] - prev[i]) / period;
                }
            }
            Velocity::Program => mqd = state.program.qd,
        }
        (mq, mqd)
    }

    /// One controller tick at `t` on the measurement `(mq, mqd)`.
    fn tick(
        &self,
        state: &mut ControllerState,
        measured: Option<&mut MeasuredRun>,
        t: f64,
        (mq, mqd): (&[f64; MAX_DOF], &[f64; MAX_DOF]),
    ) -> TickOutput {
        let (n, period) = (self.w.n, self.timing.period);
        let target_at = |t: f64| self.w.truth.at(t);
        match measured {
            Some(m) => m.tick(state, t, &mq[..n], &mqd[..n], period, &target_at),
            None => self.ctrl.step(
                state,
                &TickInput {
                    q: &mq[..n],
                    qd: &mqd[..n],
                    target: &target_at(t),
                },
                period,
            ),
        }
    }

    /// The command the plant follows over the tick (`before`: the program at its start): the
    /// program, shaped by the inverse drive model with `[drive] compensate`.
    fn segment(&self, before: &ProgramState, out: &TickOutput) -> ProgramSegment {
        let program = match self.timing.hold {
            Hold::Acceleration => ProgramSegment::Acceleration {
                q: before.q,
                qd: before.qd,
                qdd: out.qdd,
            },
            Hold::Position => ProgramSegment::Position {
                q: out.q_program,
                qd: out.qd_program,
            },
        };
        program.compensated(
            self.w.scenario.drive_compensation.as_ref(),
            &out.qdd,
            self.w.n,
        )
    }
}
