//! One frame of an RSI run: the step, the tick of the law or of the measured-target mode, the
//! smooth stop and the command written into the reply.

#[allow(unused_imports)]
use super::*;

impl RsiServer<'_> {
    /// The first frame of an RSI run: start over from the commanded pose; the step `[s]`
    /// (`None`: cannot pursue).
    pub(super) fn start_run(&mut self, q: [f64; 6], ipoc: u64) -> Option<f64> {
        if self.phase != ServerPhase::Waiting {
            // A new RSI run (the session re-latched): start over, statistics of the
            // tracking included; a stop asked for earlier still holds.
            self.stop_cause = None;
            self.stop_at = None;
            self.stopped_at = None;
            self.tracking = Tracking::new(self.tracking.errors.threshold());
        }
        self.ipoc0 = ipoc;
        self.prev_q = q;
        // The program starts at the commanded pose (ASPos + the correction, zero at the
        // latch): the servo's reference. AIPos is only the measured state the law sees; a
        // position servo under load sits off its reference (gravity sag), and a program
        // started at AIPos would move the reference to the sagged pose at once.
        let commanded = self.session.commanded_rad().unwrap_or(q);
        self.state = self.ctrl.init(&commanded, &[0.0; 6]);
        if let Some(m) = self.measured.as_mut() {
            if m.restart(&self.state).is_err() {
                // Cannot happen for a validated setup; never pursue without an estimator.
                self.phase = ServerPhase::Holding;
                self.stop_cause = Some(StopReason::ControllerFault);
                return None;
            }
        }
        self.phase = ServerPhase::Tracking;
        Some(self.period)
    }

    /// The step of this frame `[s]` (`None`: a duplicate or reordered datagram, answered
    /// with the last correction, or a run that cannot start).
    pub(super) fn frame_dt(&mut self, first: bool, q: [f64; 6], ipoc: u64) -> Option<f64> {
        if first {
            return self.start_run(q, ipoc);
        }
        if ipoc <= self.last_ipoc {
            return None;
        }
        // A missed datagram makes the step longer; a robot that paused should not make the
        // program jump.
        Some(
            self.session
                .ipoc_seconds(self.last_ipoc, ipoc)
                .min(25.0 * self.period),
        )
    }

    /// The tool's error against the true target at `t`, while pursuing a known truth.
    pub(super) fn record_error(&mut self, t: f64, q: &[f64; 6]) {
        if self.phase == ServerPhase::Tracking && !self.external && t <= self.duration + 1e-9 {
            let target = self.truth.at(t);
            if target.is_finite() && forward_kinematics(self.model, &mut self.obs, q).is_ok() {
                let e = (target.position - self.obs.world_from_tool().translation.vector).norm();
                self.tracking.record(t, e);
            }
        }
    }

    /// A tick of the measured-target mode (camera, belt or live measurements).
    pub(super) fn tick_measured(&mut self, t: f64, q: &[f64; 6], qd: &[f64], dt: f64) {
        // Live measurements: the estimate at the server's clock when the command takes
        // effect; a scenario's stream: the offline simulation's tick time.
        let base = if self.external { self.now } else { t };
        let t_cmd = base + self.delay as f64 * self.period;
        if !self.external && t_cmd > self.duration + 1e-9 {
            self.begin_stop(StopReason::TargetEnded, t);
            return;
        }
        // The estimator's own loss handling (extrapolate, then a smooth stop) runs inside the
        // tracker; the measurements are those arrived by the time the command takes effect
        // (the offline simulation's tick time).
        let truth = &self.truth;
        let truth = |t: f64| truth.at(t);
        let before = self.state.program;
        let (fault, lost) = match self.measured.as_mut() {
            Some(m) => {
                let out = m.tick(&mut self.state, t_cmd, q, qd, dt, &truth);
                let lost = m.lost().then(|| m.report().target_lost_at.unwrap_or(t_cmd));
                (matches!(out.status, TickStatus::Fault(_)), lost)
            }
            None => (false, None),
        };
        if fault {
            self.controller_faults += 1;
            self.state.program = before;
            self.begin_stop(StopReason::ControllerFault, t);
        } else if let Some(lost_at) = lost {
            self.stop_cause.get_or_insert(StopReason::TargetLost);
            self.stop_at.get_or_insert(lost_at);
            self.phase = ServerPhase::Holding;
            self.stopped_at = Some(t);
        }
    }

    /// A tick of the law on the scenario's target, known to the controller.
    pub(super) fn tick_law(&mut self, t: f64, q: &[f64; 6], qd: &[f64], dt: f64) {
        let t_cmd = t + self.delay as f64 * self.period;
        let target = self.truth.at(t_cmd);
        if t_cmd > self.duration + 1e-9 {
            self.begin_stop(StopReason::TargetEnded, t);
        } else if !target.is_finite() {
            self.begin_stop(StopReason::TargetLost, t);
        } else {
            let before = self.state.program;
            let out = self.ctrl.step(
                &mut self.state,
                &TickInput {
                    q,
                    qd,
                    target: &target,
                },
                dt,
            );
            if matches!(out.status, TickStatus::Fault(_)) {
                self.controller_faults += 1;
                self.state.program = before;
                self.begin_stop(StopReason::ControllerFault, t);
            }
        }
    }

    pub(super) fn on_frame(&mut self, first: bool) {
        let (Some(q), Some(ipoc)) = (self.session.actual_rad(), self.session.reply_ipoc()) else {
            return;
        };
        let Some(dt) = self.frame_dt(first, q, ipoc) else {
            return;
        };
        self.last_ipoc = ipoc;
        let t = self.session.ipoc_seconds(self.ipoc0, ipoc);
        self.last_t = t;
        let mut qd = [0.0; MAX_DOF];
        match self.velocity {
            Velocity::Difference | Velocity::Measured => {
                for i in 0..6 {
                    qd[i] = (q[i] - self.prev_q[i]) / dt;
                }
            }
            Velocity::Program => qd = self.state.program.qd,
        }
        self.prev_q = q;
        if self.stop_requested && self.phase == ServerPhase::Tracking {
            self.begin_stop(StopReason::Requested, t);
        }
        self.record_error(t, &q);
        match self.phase {
            ServerPhase::Waiting | ServerPhase::Holding => {}
            ServerPhase::Tracking if self.measured.is_some() => {
                self.tick_measured(t, &q, &qd[..6], dt)
            }
            ServerPhase::Tracking => self.tick_law(t, &q, &qd[..6], dt),
            ServerPhase::Stopping { .. } => {}
        }
        if let ServerPhase::Stopping { ramp } = self.phase {
            self.ramp(&ramp, dt, t);
        }
        self.command(t);
    }

    pub(super) fn begin_stop(&mut self, cause: StopReason, t: f64) {
        if self.stop_cause.is_none() {
            self.stop_cause = Some(cause);
            self.stop_at = Some(t);
        }
        let v = &mut self.state.program.qd;
        if v[..6].iter().any(|x| !x.is_finite()) {
            v[..6].fill(0.0);
        }
        // Every joint decelerates to arrive at rest together (the one stop ramp of the project).
        if v[..6].iter().any(|&x| x != 0.0) {
            let mut limit = [1.0; MAX_DOF];
            limit[..6].copy_from_slice(&self.stop_decel);
            self.phase = ServerPhase::Stopping {
                ramp: StopRamp::plan(v, &limit, 6),
            };
        } else {
            self.phase = ServerPhase::Holding;
            self.stopped_at = Some(t);
        }
    }

    pub(super) fn ramp(&mut self, ramp: &StopRamp, dt: f64, t: f64) {
        ramp.step(&mut self.state.program, 6, dt);
        if StopRamp::done(&self.state.program, 6) {
            self.phase = ServerPhase::Holding;
            self.stopped_at = Some(t);
        }
    }

    pub(super) fn command(&mut self, t: f64) {
        let mut q = [0.0; 6];
        q.copy_from_slice(&self.state.program.q[..6]);
        match self.session.set_target_rad(&q) {
            Ok(clamped) if !clamped.is_none() => {
                // Anti-windup: the program of a clamped axis stays at the clamped command.
                if let Some(cmd) = self.session.commanded_rad() {
                    let mask = clamped.limits | clamped.window;
                    for i in 0..6 {
                        if mask & (1 << i) != 0 {
                            self.state.program.q[i] = cmd[i];
                            self.state.program.qd[i] = 0.0;
                        }
                    }
                }
            }
            Ok(_) => {}
            Err(_) => {
                // Non-finite program: keep the last correction, restart the program there at
                // rest and hold.
                if let Some(cmd) = self.session.commanded_rad() {
                    self.state.program.q[..6].copy_from_slice(&cmd);
                }
                self.state.program.qd = [0.0; MAX_DOF];
                self.controller_faults += 1;
                if self.stop_cause.is_none() {
                    self.stop_cause = Some(StopReason::ControllerFault);
                    self.stop_at = Some(t);
                }
                self.phase = ServerPhase::Holding;
                self.stopped_at.get_or_insert(t);
            }
        }
    }
}
