//! The external side of KUKA RSI over a scenario, without sockets: what `pursuit rsi` runs on
//! each received `<Rob>` datagram (the command owns the socket, the clock and the signals).
//!
//! Per datagram ([`RsiServer::on_datagram`], allocation-free): the [`RsiSession`] parses it
//! (the first well-formed one latches the start pose); the controller's program `(q_p, q̇_p)`
//! starts at the **commanded** pose — the latched `ASPos` plus the correction (zero at the
//! latch), the servo's reference — at rest, so the first correction is only the law's first
//! step; `AIPos`, the **actual** pose (below the commanded one under gravity by the servo's
//! steady error), is the measured state fed back. The pursuit controller runs on `AIPos`
//! with `q̇` as the scenario's `[controller] velocity` says (`difference`: backward difference of
//! successive `AIPos` over the IPOC step; `program`: the program velocity); the target is the
//! scenario's law at the time the command takes effect, `t = (IPOC − IPOC₀)/1000 + delay·period`
//! (with the scenario's `delay`, the robot's pipeline delay in cycles: the same timing as the
//! offline discrete simulation); the program position `q_p(t_{k+1})` is commanded through the
//! session (joint limits, correction window) and the reply written.
//!
//! **Smooth stop.** When the target is lost (the law is not finite), ends (past the scenario's
//! duration), the controller faults, or a stop is requested ([`RsiServer::request_stop`]), the
//! program velocity is ramped to zero along its current direction in joint space: all joints
//! decelerate together, the one that needs longest at its limit (the model's
//! `max_acceleration`, or [`ServerOptions::stop_decel`]); then the position is held (the robot
//! keeps receiving the same correction).
//!
//! **Anti-windup.** When the session clamps an axis (window or joint limit), the program of that
//! axis is set to the clamped command at zero velocity, so it never runs away beyond what the
//! robot is allowed to do.

use pursuit_core::control::controller::{
    ControllerState, PursuitController, TickInput, TickStatus,
};
use pursuit_core::control::stop::StopRamp;
use pursuit_core::rsi::{
    DatagramBuf, Incoming, RsiError, RsiSession, SessionConfig, SessionStats, TagNames,
};
use pursuit_core::{forward_kinematics, Data, Model, MAX_DOF};
use serde::Serialize;

use crate::error_stats::ErrorStats;
use crate::latency::LatencyHistogram;
use crate::measured::{MeasuredRun, Truth};
use crate::scenario::{Hold, Mode, Scenario, TargetSource, Velocity};

mod frame;

/// Options of the server beyond the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServerOptions {
    /// Tag names (must match the robot's ETHERNET config).
    pub tags: TagNames,
    /// Correction window per axis, ± `[deg]` relative to the start pose.
    pub window_deg: [f64; 6],
    /// Deceleration of a smooth stop for joints whose model has no `max_acceleration`
    /// `[rad/s²]`.
    pub stop_decel: f64,
    /// An IPOC step larger than this starts a new RSI run `[ms]` (0: never; see
    /// [`SessionConfig::new_run_gap_ms`]).
    pub new_run_gap_ms: u64,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            tags: TagNames::default(),
            window_deg: [90.0; 6],
            stop_decel: 100f64.to_radians(),
            new_run_gap_ms: SessionConfig::default().new_run_gap_ms,
        }
    }
}

/// Why the server stopped pursuing: the tracker's stop vocabulary (re-exported here).
pub use pursuit_core::control::tracking::StopReason;

/// What the server is doing. Not the tracker's [`pursuit_core::control::tracking::Phase`]:
/// the server's stop carries its velocity ramp, and after it the server holds the program
/// position whatever the reason (kept in `stop_cause`), while the tracker's phases carry the
/// reason and leave the ramp to the law.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ServerPhase {
    /// No well-formed datagram yet.
    Waiting,
    /// Pursuing the target.
    Tracking,
    /// Ramping the program velocity to zero.
    Stopping { ramp: StopRamp },
    /// Holding the program position.
    Holding,
}

/// Tracking error of the actual tool position against the scenario's target.
#[derive(Debug, Clone, Copy)]
struct Tracking {
    /// Time of the last recorded error `[s]`.
    last_t: f64,
    errors: ErrorStats,
}

impl Tracking {
    fn new(threshold: f64) -> Tracking {
        Tracking {
            last_t: f64::NAN,
            errors: ErrorStats::new(threshold),
        }
    }

    fn record(&mut self, t: f64, e: f64) {
        self.last_t = t;
        self.errors.record(t, e);
    }
}

/// What went wrong setting the server up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServerError {
    /// The scenario cannot be run over RSI.
    #[error("{0}")]
    Scenario(String),
    /// The RSI configuration is invalid.
    #[error("RSI configuration: {0}")]
    Rsi(#[from] RsiError),
}

/// Statistics of a server run (`--stats-json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ServerStats {
    /// Well-formed datagrams (controller cycles).
    pub cycles: u64,
    /// Datagrams received.
    pub datagrams: u64,
    /// Malformed datagrams.
    pub malformed: u64,
    /// Malformed datagrams answered with the last correction (HOLDON).
    pub held: u64,
    /// Malformed datagrams without a readable IPOC (not answered).
    pub unanswered: u64,
    /// Well-formed datagrams rejected because an axis value (`AIPos`, or `ASPos` at the
    /// latch) is outside the joint's range: answered with the last correction, the controller
    /// does not tick on them, the pursuit goes on.
    pub rejected_datagrams: u64,
    /// Replies sent.
    pub replies: u64,
    /// Replies sent later than one cycle after the datagram was received.
    pub late_replies: u64,
    /// Median reply latency (receive → send) `[µs]`.
    pub reply_latency_p50_us: f64,
    /// 99th percentile of the reply latency `[µs]`.
    pub reply_latency_p99_us: f64,
    /// Largest reply latency `[µs]`.
    pub reply_latency_max_us: f64,
    /// Mean reply latency `[µs]`.
    pub reply_latency_mean_us: f64,
    /// The robot's own late-reply count (`Delay`) in its last datagram.
    pub robot_delay: u64,
    /// IPOC steps larger than 1.5 cycles.
    pub ipoc_jumps: u64,
    /// Cycles missed, from the IPOC jumps.
    pub missed_cycles: u64,
    /// RSI runs served (a new run: an IPOC step of more than the new-run gap; each latches
    /// its own start pose; the tracking statistics are those of the last run).
    pub rsi_runs: u64,
    /// Duplicate or reordered datagrams.
    pub ipoc_not_increasing: u64,
    /// IPOC units per cycle as detected (1: a cycle counter; the cycle in ms; 0: unknown).
    pub ipoc_units_per_cycle: u64,
    /// The IPOC steps by a number of ms other than the scenario's period.
    pub ipoc_step_mismatch: bool,
    /// Commands clamped to the correction window.
    pub window_clamped: u64,
    /// Commands clamped to the joint limits.
    pub limit_clamped: u64,
    /// Controller faults (each starts a smooth stop).
    pub controller_faults: u64,
    /// Start pose latched from the first datagram `[deg]`.
    pub start_deg: Option<[f64; 6]>,
    /// Time of the last datagram, `(IPOC − IPOC₀)/1000` `[s]`.
    pub last_t_s: f64,
    /// Why pursuit stopped, if it did.
    pub stop_cause: Option<StopReason>,
    /// When the stop began `[s]`.
    pub stop_at_s: Option<f64>,
    /// When the program velocity reached zero `[s]`.
    pub stopped_at_s: Option<f64>,
    /// Cycles whose tracking error was measured (while pursuing, target finite).
    pub tracked_cycles: u64,
    /// RMS of |e| over the tracked cycles `[m]`.
    pub error_rms_m: f64,
    /// Largest |e| `[m]`.
    pub error_max_m: f64,
    /// Measured-target scenarios: measurements the estimator took.
    pub measurements_used: Option<u64>,
    /// Measured-target scenarios: measurements it rejected (outliers, out of order).
    pub measurements_rejected: Option<u64>,
    /// |e| at the last tracked cycle `[m]`.
    pub error_final_m: f64,
    /// Time after which |e| stayed below the settling threshold `[s]`.
    pub settle_time_s: Option<f64>,
    /// Largest |e| after settling `[m]`.
    pub error_max_after_settle_m: Option<f64>,
    /// RMS of |e| after settling `[m]`.
    pub error_rms_after_settle_m: Option<f64>,
}

/// The RSI server loop over a scenario (see the module documentation).
pub struct RsiServer<'s> {
    model: &'s Model,
    /// The true target: the law, or (conveyor scenarios) the part on the belt.
    truth: Truth<'s>,
    /// Measured-target scenarios: the simulated measurement stream (or conveyor) and the
    /// estimator; the controller sees only the estimate.
    measured: Option<MeasuredRun<'s>>,
    /// Live measurements (a camera over UDP): no truth, the tick time is the server's clock.
    external: bool,
    /// The server's clock at the datagram being handled `[s]` (live measurements).
    now: f64,
    ctrl: PursuitController<'s>,
    state: ControllerState,
    session: RsiSession,
    reply: DatagramBuf<1024>,
    period: f64,
    delay: usize,
    velocity: Velocity,
    duration: f64,
    stop_decel: [f64; 6],
    ipoc0: u64,
    last_ipoc: u64,
    last_t: f64,
    prev_q: [f64; 6],
    phase: ServerPhase,
    stop_requested: bool,
    stop_cause: Option<StopReason>,
    stop_at: Option<f64>,
    stopped_at: Option<f64>,
    controller_faults: u64,
    obs: Data,
    tracking: Tracking,
    latency: LatencyHistogram,
}

/// The scenario's timing as RSI needs it: six joints, a discrete controller holding
/// positions, the velocity by difference or from the program, a whole number of ms;
/// `(period, delay, velocity)`.
fn rsi_timing(scenario: &Scenario) -> Result<(f64, usize, Velocity), ServerError> {
    let model = &scenario.model;
    if scenario.drive_compensation.is_some() {
        return Err(ServerError::Scenario(
            "[drive] compensate is not supported by the RSI server (the robot controller \
             interpolates the corrections itself); remove it"
                .into(),
        ));
    }
    if model.nq() != 6 {
        return Err(ServerError::Scenario(format!(
            "RSI drives six axes; {} has {} joints",
            model.name,
            model.nq()
        )));
    }
    let (period, delay, velocity) = match scenario.mode {
        Mode::Discrete {
            period,
            delay,
            hold: Hold::Position,
            velocity,
        } => (period, delay, velocity),
        _ => {
            return Err(ServerError::Scenario(
                "RSI is a position interface: the scenario needs [controller] period = the \
                 RSI cycle (e.g. 0.004) and hold = \"position\""
                    .into(),
            ))
        }
    };
    if velocity == Velocity::Measured {
        return Err(ServerError::Scenario(
            "RSI sends positions only: set [controller] velocity = \"difference\" or \
             \"program\""
                .into(),
        ));
    }
    let cycle_ms = (period * 1000.0).round();
    if !(1.0..=1000.0).contains(&cycle_ms) || (cycle_ms - period * 1000.0).abs() > 1e-9 {
        return Err(ServerError::Scenario(format!(
            "[controller] period = {period} s: the RSI cycle is a whole number of ms (0.004 \
             on a KR C4, 0.012 on a KR C2)"
        )));
    }
    Ok((period, delay, velocity))
}

impl<'s> RsiServer<'s> {
    /// A server for `scenario` (six joints; discrete mode, `hold = "position"`, `velocity`
    /// `difference` or `program`).
    pub fn new(scenario: &'s Scenario, opts: &ServerOptions) -> Result<RsiServer<'s>, ServerError> {
        let model = &scenario.model;
        let (period, delay, velocity) = rsi_timing(scenario)?;
        let cycle_ms = (period * 1000.0).round();
        if !opts.stop_decel.is_finite() || opts.stop_decel <= 0.0 {
            return Err(ServerError::Scenario(
                "the stop deceleration must be positive".into(),
            ));
        }
        let TargetSource::Law(law) = &scenario.target;
        let mut cfg = SessionConfig {
            tags: opts.tags,
            cycle_ms: cycle_ms as u64,
            new_run_gap_ms: opts.new_run_gap_ms,
            ..SessionConfig::default()
        }
        .with_model_limits(model);
        for i in 0..6 {
            cfg.window_lower_deg[i] = -opts.window_deg[i];
            cfg.window_upper_deg[i] = opts.window_deg[i];
        }
        let session = RsiSession::new(cfg)?;
        let mut stop_decel = [opts.stop_decel; 6];
        for (d, j) in stop_decel.iter_mut().zip(model.joints()) {
            if let Some(a) = j.max_acceleration.filter(|a| *a > 0.0 && a.is_finite()) {
                *d = a;
            }
        }
        let ctrl = PursuitController::new(model, scenario.controller);
        let state = ctrl.init(&scenario.q0, &scenario.qd0);
        // Measured-target mode, as in the offline simulation (everything allocated now; the
        // tracking state starts over at the first datagram, from the robot's pose).
        let truth = Truth::new(law, scenario.measured.as_ref())
            .map_err(|e| ServerError::Scenario(format!("[conveyor]: {e}")))?;
        let measured = match &scenario.measured {
            Some(setup) => {
                let mut m = MeasuredRun::new(setup, ctrl, &state)
                    .map_err(|e| ServerError::Scenario(format!("measured target: {e}")))?;
                if let Some(c) = truth.conveyor() {
                    m.set_conveyor(c.clone());
                }
                Some(m)
            }
            None => None,
        };
        Ok(RsiServer {
            model,
            truth,
            measured,
            external: false,
            now: 0.0,
            ctrl,
            state,
            session,
            reply: DatagramBuf::new(),
            period,
            delay,
            velocity,
            duration: scenario.duration,
            stop_decel,
            ipoc0: 0,
            last_ipoc: 0,
            last_t: 0.0,
            prev_q: [0.0; 6],
            phase: ServerPhase::Waiting,
            stop_requested: false,
            stop_cause: None,
            stop_at: None,
            stopped_at: None,
            controller_faults: 0,
            obs: Data::new(model),
            tracking: Tracking::new(scenario.settle_threshold),
            // Up to 50 ms in 1 µs bins (200 kB, once).
            latency: LatencyHistogram::new(50_000, (period * 1e9) as u64),
        })
    }

    /// A server whose target comes from live measurements ([`RsiServer::on_measurement`], e.g.
    /// a camera's JSON lines over UDP) instead of the scenario's law: the scenario gives the
    /// controller, its `[estimator]` (noise defaults from `[measurement]`) and the stop
    /// deceleration; its `[target]`, `[measurement]` stream, `[conveyor]` and duration are not
    /// used. Datagrams must be given with [`RsiServer::on_datagram_at`]; the pursuit runs until
    /// the target is lost or a stop is requested. No tracking error is recorded (no truth).
    pub fn with_live_measurements(
        scenario: &'s Scenario,
        opts: &ServerOptions,
    ) -> Result<RsiServer<'s>, ServerError> {
        let mut server = RsiServer::new(scenario, opts)?;
        let tracking = crate::live::LiveConfig::from_scenario(scenario).tracking;
        server.measured = Some(
            MeasuredRun::external(tracking, server.ctrl, &server.state)
                .map_err(|e| ServerError::Scenario(format!("live measurements: {e}")))?,
        );
        server.external = true;
        Ok(server)
    }

    /// Give the estimator a live measurement, stamped on the clock of
    /// [`RsiServer::on_datagram_at`] (allocation-free; ignored unless made by
    /// [`RsiServer::with_live_measurements`]).
    pub fn on_measurement(&mut self, m: &pursuit_core::estimator::Measurement) {
        if !self.external {
            return;
        }
        if let Some(r) = self.measured.as_mut() {
            r.measurement(m);
        }
    }

    /// Handle one datagram received at `now` on the server's clock `[s]` (the clock the live
    /// measurements are stamped on). Otherwise as [`RsiServer::on_datagram`].
    pub fn on_datagram_at(&mut self, bytes: &[u8], now: f64) -> Option<&[u8]> {
        self.now = now;
        self.on_datagram(bytes)
    }

    /// Handle one datagram; returns the reply to send (`None`: nothing to answer). Never
    /// allocates, never panics.
    pub fn on_datagram(&mut self, bytes: &[u8]) -> Option<&[u8]> {
        match self.session.on_datagram(bytes) {
            Incoming::Frame { first } => self.on_frame(first),
            Incoming::HoldOn { .. } => {}
            Incoming::NoReply { .. } => return None,
        }
        let (reply, session) = (&mut self.reply, &mut self.session);
        reply.fill(|b| session.write_reply(b)).ok()
    }

    /// Ask for a smooth stop (taken at the next datagram).
    pub fn request_stop(&mut self) {
        self.stop_requested = true;
    }

    /// Record the latency of a reply (receive → send) `[ns]`.
    pub fn record_latency(&mut self, ns: u64) {
        self.latency.record(ns);
    }

    /// The pursuit has stopped and the program stands still (or nothing has started).
    pub fn is_holding(&self) -> bool {
        self.phase == ServerPhase::Holding
    }

    /// Why the pursuit stopped, if it did.
    pub fn stop_cause(&self) -> Option<StopReason> {
        self.stop_cause
    }

    /// The session (counters, start pose, last frame).
    pub fn session(&self) -> &RsiSession {
        &self.session
    }

    /// The latency histogram.
    pub fn latency(&self) -> &LatencyHistogram {
        &self.latency
    }

    /// What the server is doing: `waiting` (no datagram yet), `tracking`, `stopping`,
    /// `holding`.
    pub fn phase_name(&self) -> &'static str {
        match self.phase {
            ServerPhase::Waiting => "waiting",
            ServerPhase::Tracking => "tracking",
            ServerPhase::Stopping { .. } => "stopping",
            ServerPhase::Holding => "holding",
        }
    }

    /// The tool's |e| against the true target at the last datagram `[m]`, if it was measured
    /// there (pursuing, a known truth).
    pub fn last_error_m(&self) -> Option<f64> {
        (self.tracking.errors.count() > 0 && self.tracking.last_t == self.last_t)
            .then_some(self.tracking.errors.last())
    }

    /// Time of the last well-formed datagram from the IPOC (in ms, or 1 per cycle) `[s]`.
    pub fn last_t(&self) -> f64 {
        self.last_t
    }

    /// The program's joint accelerations of the last controller tick `[rad/s²]` (first six
    /// used): what the limits block let through.
    pub fn program_accel(&self) -> &[f64; MAX_DOF] {
        &self.state.last_qdd
    }

    /// The program's joint positions `[rad]` (the command before the session's window).
    pub fn program_q(&self) -> &[f64; MAX_DOF] {
        &self.state.program.q
    }

    /// The statistics so far.
    pub fn stats(&self) -> ServerStats {
        let s: &SessionStats = self.session.stats();
        let tr = &self.tracking.errors;
        let settle_time_s = tr.settle_time();
        ServerStats {
            cycles: s.frames,
            datagrams: s.datagrams,
            malformed: s.malformed,
            held: s.held,
            unanswered: s.unanswered,
            rejected_datagrams: s.rejected_datagrams,
            replies: self.latency.count(),
            late_replies: self.latency.late(),
            reply_latency_p50_us: self.latency.quantile_us(0.5),
            reply_latency_p99_us: self.latency.quantile_us(0.99),
            reply_latency_max_us: self.latency.max_us(),
            reply_latency_mean_us: self.latency.mean_us(),
            robot_delay: s.robot_delay,
            ipoc_jumps: s.ipoc_jumps,
            missed_cycles: s.missed_cycles,
            rsi_runs: s.runs,
            ipoc_not_increasing: s.ipoc_not_increasing,
            ipoc_units_per_cycle: s.ipoc_units_per_cycle,
            ipoc_step_mismatch: s.ipoc_step_mismatch,
            window_clamped: s.window_clamped,
            limit_clamped: s.limit_clamped,
            controller_faults: self.controller_faults,
            start_deg: self.session.start_deg(),
            last_t_s: self.last_t,
            stop_cause: self.stop_cause,
            stop_at_s: self.stop_at,
            stopped_at_s: self.stopped_at,
            tracked_cycles: tr.count(),
            error_rms_m: tr.rms().unwrap_or(0.0),
            error_max_m: tr.max(),
            measurements_used: self.measured.as_ref().map(|m| m.report().counters.accepted),
            measurements_rejected: self.measured.as_ref().map(|m| m.report().counters.rejected),
            error_final_m: if tr.count() > 0 { tr.last() } else { 0.0 },
            settle_time_s,
            error_max_after_settle_m: settle_time_s.map(|_| tr.max_after_settle()),
            error_rms_after_settle_m: settle_time_s.and(tr.rms_after_settle()),
        }
    }
}
