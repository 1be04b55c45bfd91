//! `pursuit live`: the measured-target controller in real time (protocol and options in
//! `docs/live.md`).
//!
//! Three threads:
//! - **receiver**: JSON lines over UDP (`{"t": s, "p": [x, y, z], "q": [w, x, y, z]}`), parsed
//!   into [`Measurement`]s stamped with their arrival time on the loop's monotonic clock and
//!   passed on through a bounded channel (no allocation on either side). Malformed lines are
//!   counted and logged to stderr, never fatal.
//! - **control loop** (the caller's thread): tick `k` is due at `epoch + k·h` on
//!   `std::time::Instant`; it sleeps to the deadline, drains the measurements, runs one
//!   [`Tracker`] tick (estimator, law, stop supervisor), optionally the simulated drives
//!   (`robot_sim`), and hands the joint command to the writer. Nothing here allocates per tick
//!   (the timing histograms and the optional record buffers are sized at start-up).
//! - **writer**: formats the commands as JSON lines to stdout or UDP, and the periodic
//!   statistics to stderr, so that slow output never blocks the loop.
//!
//! A stop (Ctrl-C, the end of `duration`, a lost target) brings the program to rest at the
//! bounded deceleration; the loop ends once the program (and the simulated robot) is at rest.

use std::io::Write;
use std::net::SocketAddr;

use nalgebra::{Quaternion, Rotation3, UnitQuaternion, Vector3};
use pursuit_core::control::controller::{
    ControllerParams, PhiOn, PursuitController, TickOutput, TickStatus,
};
use pursuit_core::control::drive::DriveParams;
use pursuit_core::control::lambda::LambdaPolicy;
use pursuit_core::control::law::{LawParams, Task};
use pursuit_core::control::tracking::{
    FeedForward, Phase, PursuitFeedback, StopReason, Tracker, TrackingLaw, TrackingParams,
    DEFAULT_REACQUIRE_BLEND, DEFAULT_STOP_DECEL,
};
use pursuit_core::estimator::{Counters, EstimatorParams, Measurement};
use pursuit_core::plant::{DelayLine, DrivePlant, Plant, ProgramSegment};
use pursuit_core::{forward_kinematics, Data, Model, MAX_DOF};
use serde::{Deserialize, Serialize};

use crate::measured::REST_SPEED;
use crate::scenario::{Hold, Mode, Scenario};

/// The longest simulated measurement delay of `live`'s robot simulator `[ticks]`.
pub const MAX_LIVE_DELAY: usize = 15;

/// How the `t` of a measurement line maps to the loop's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockMode {
    /// `t` is UNIX time in seconds (the sender's wall clock, synchronised with ours: the same
    /// host, or NTP/PTP).
    Unix,
    /// `t` is ignored: every measurement is taken to be true at its arrival.
    Arrival,
}

/// Where the joint commands go.
#[derive(Debug, Clone)]
pub enum CommandOut {
    /// Nowhere.
    None,
    /// JSON lines on stdout.
    Stdout,
    /// One JSON line per UDP datagram to this address.
    Udp(SocketAddr),
}

/// Everything `pursuit live` runs with.
#[derive(Debug, Clone)]
pub struct LiveConfig {
    /// The robot.
    pub model: Model,
    /// Pursuit controller parameters.
    pub controller: ControllerParams,
    /// Law, estimator, stop and re-acquisition parameters.
    pub tracking: TrackingParams,
    /// Drives of the simulated robot.
    pub drive: DriveParams,
    /// `[drive] compensate`: the drive model whose inverse shapes the command (the simulated
    /// drives' input and the command sent); `None`: the program as it is.
    pub compensation: Option<DriveParams>,
    /// What the simulated drives receive between ticks.
    pub hold: Hold,
    /// Ticks between the simulated robot's joint measurement and its use.
    pub delay: usize,
    /// Integration step of the simulated drives `[s]` (≤ period).
    pub step: f64,
    /// Initial joint positions `[rad]`.
    pub q0: Vec<f64>,
    /// Initial joint velocities `[rad/s]`.
    pub qd0: Vec<f64>,
    /// Controller period `[s]`.
    pub period: f64,
    /// Close the loop with the simulated drives (otherwise the controller is fed its own
    /// program: an ideal robot).
    pub robot_sim: bool,
    /// Run for this long, then stop the robot (`None`: until Ctrl-C).
    pub duration: Option<f64>,
    /// Clock of the measurement lines.
    pub clock: ClockMode,
    /// Measurements more than this far in the future of their arrival are rejected as
    /// malformed (clock not synchronised) `[s]`; less is clamped to the arrival.
    pub future_tolerance: f64,
    /// Joint command output.
    pub out: CommandOut,
    /// Print timing statistics to stderr every this many seconds.
    pub stats_every: Option<f64>,
    /// Keep a per-tick record and the received measurements in memory (for `--log` and tests).
    pub record: bool,
    /// Longest time to wait for the robot to come to rest after a stop `[s]`.
    pub stop_timeout: f64,
    /// SCHED_FIFO priority for the control loop thread (Linux; ignored if not permitted).
    pub rt_priority: Option<i32>,
    /// Run the control loop only on this CPU (Linux `sched_setaffinity`); an error if refused.
    pub cpu: Option<usize>,
}

impl LiveConfig {
    /// Defaults for `model`: the pursuit law at λ = 12 (fixed), ξ = 0.8, position task, the
    /// model's joint limits enforced, the default Kalman estimator, stop at `DEFAULT_STOP_DECEL`, ideal drives, the robot at its
    /// neutral configuration, h = 4 ms.
    pub fn for_model(model: Model) -> LiveConfig {
        let controller = ControllerParams {
            law: LawParams {
                task: Task::Position,
                ..LawParams::default()
            },
            lambda: LambdaPolicy::Fixed(12.0),
            phi_on: PhiOn::Linear,
            ..ControllerParams::default_for(&model)
        };
        let tracking = TrackingParams {
            law: TrackingLaw::Pursuit,
            estimator: EstimatorParams::default(),
            stop_decel: TrackingParams::stop_decel_for(&model, DEFAULT_STOP_DECEL),
            reacquire_blend: DEFAULT_REACQUIRE_BLEND,
            feedback: PursuitFeedback::Measured,
            feed_forward: FeedForward::Weighted,
        };
        let n = model.nq();
        let q0 = model.neutral_configuration();
        LiveConfig {
            model,
            controller,
            tracking,
            drive: DriveParams::Ideal,
            compensation: None,
            hold: Hold::Acceleration,
            delay: 0,
            step: 0.0004,
            q0,
            qd0: vec![0.0; n],
            period: 0.004,
            robot_sim: false,
            duration: None,
            clock: ClockMode::Unix,
            future_tolerance: 0.05,
            out: CommandOut::None,
            stats_every: None,
            record: false,
            stop_timeout: 5.0,
            rt_priority: None,
            cpu: None,
        }
    }

    /// Settings from a scenario: robot, controller, `[estimator]` (and the measurement noise
    /// defaults), law, stop deceleration, drives (and `[drive] compensate`), hold, delay,
    /// initial state, period (if the scenario's is > 0); with `feedback = "program"` the
    /// estimate's lead from the drives, as offline. Its `[target]` only places the robot
    /// (`[initial] offset`).
    pub fn from_scenario(s: &Scenario) -> LiveConfig {
        let mut c = LiveConfig::for_model(s.model.clone());
        c.controller = s.controller;
        if let Some(m) = &s.measured {
            c.tracking = m.tracking;
        }
        c.drive = s.drive;
        c.compensation = s.drive_compensation;
        // `[controller] feedback = "program"`: the estimate's lead as the offline simulation
        // of the same scenario takes it.
        c.tracking.feedback = s.resolve_feedback(c.tracking.feedback);
        if let Mode::Discrete {
            period,
            delay,
            hold,
            ..
        } = s.mode
        {
            c.period = period;
            c.delay = delay;
            c.hold = hold;
        }
        c.step = s.step;
        c.q0 = s.q0.clone();
        c.qd0 = s.qd0.clone();
        c
    }
}

/// Distribution summary of a timing quantity `[µs]`.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct Dist {
    /// Median.
    pub p50_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Largest.
    pub max_us: f64,
    /// Mean.
    pub mean_us: f64,
}

/// Timing of the control loop.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct TimingStats {
    /// Ticks run.
    pub ticks: u64,
    /// Nominal period `[s]`.
    pub period_s: f64,
    /// Ticks that started more than one period after their deadline (missed ticks).
    pub missed_ticks: u64,
    /// Ticks whose compute time exceeded the period.
    pub overruns: u64,
    /// `|start_k − start_{k−1} − h|`.
    pub period_jitter: Dist,
    /// `start_k − deadline_k`.
    pub lateness: Dist,
    /// Compute time of a tick (drain, tracker, simulated drives, hand-off).
    pub compute: Dist,
}

/// One tick, as recorded with `record`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    /// Nominal tick time (loop clock) `[s]`.
    pub t: f64,
    /// Start of the tick after its deadline `[s]`.
    pub lateness: f64,
    /// Compute time `[s]`.
    pub compute: f64,
    /// Tool position of the measured joint state at the tick `[m]`.
    pub tool: Vector3<f64>,
    /// The estimate's position at the tick `[m]`.
    pub estimate: Vector3<f64>,
    /// Phase after the tick.
    pub phase: Phase,
}

/// What a live run did.
#[derive(Debug, Clone, Serialize)]
pub struct LiveReport {
    /// Loop timing.
    pub timing: TimingStats,
    /// UNIX time of tick 0 `[s]`.
    pub epoch_unix_s: f64,
    /// Lines received (valid or not).
    pub lines: u64,
    /// Malformed lines (bad JSON, wrong shape, non-finite, from the future).
    pub malformed: u64,
    /// Valid measurements dropped because the loop's queue was full.
    pub queue_overflow: u64,
    /// Measurements the estimator used.
    pub measurements_used: u64,
    /// Measurements rejected by the outlier gate.
    pub rejected_measurements: u64,
    /// Stale (out-of-order) measurements.
    pub stale_measurements: u64,
    /// Commands the writer could not keep up with (dropped).
    pub commands_dropped: u64,
    /// The target was lost.
    pub target_lost: bool,
    /// Why the robot was stopped, if it was (`target_lost`, `requested`).
    pub stop_reason: Option<String>,
    /// The program (and the simulated robot) ended at rest.
    pub ended_at_rest: bool,
    /// Whether the SCHED_FIFO priority was applied.
    pub rt_priority_applied: bool,
    /// Per-tick records (with `record`).
    #[serde(skip)]
    pub records: Vec<TickRecord>,
    /// Received measurements in the order the loop took them, with the tick that took them
    /// (with `record`).
    #[serde(skip)]
    pub measurements: Vec<(u64, Measurement)>,
}

/// Errors before the loop can start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LiveError {
    /// Socket or thread set-up.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// Bad configuration.
    #[error("{0}")]
    Config(String),
}

/// One measurement line: `{"t": s, "p": [x, y, z], "q": [w, x, y, z]}` (`t`, `q` optional).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Line {
    t: Option<f64>,
    p: [f64; 3],
    q: Option<[f64; 4]>,
}

/// A parsed measurement line: `t` (if given), position, orientation (if given).
pub type ParsedLine = (Option<f64>, Vector3<f64>, Option<Rotation3<f64>>);

/// Parse one line into `(t, position, orientation)`.
pub fn parse_line(line: &[u8]) -> Result<ParsedLine, String> {
    let l: Line = serde_json::from_slice(line).map_err(|e| e.to_string())?;
    let p = Vector3::from(l.p);
    if !p.iter().all(|v| v.is_finite()) || l.t.is_some_and(|t| !t.is_finite()) {
        return Err("non-finite value".into());
    }
    let r = match l.q {
        None => None,
        Some([w, x, y, z]) => {
            let q = Quaternion::new(w, x, y, z);
            let norm = q.norm();
            if !(norm.is_finite() && (norm - 1.0).abs() < 0.1) {
                return Err(format!("quaternion norm {norm} is not 1"));
            }
            Some(UnitQuaternion::from_quaternion(q).to_rotation_matrix())
        }
    };
    Ok((l.t, p, r))
}

/// A parsed line as a [`Measurement`] that arrived at `arrival` on the loop's clock (seconds
/// since the loop's epoch, which is `epoch_unix` in UNIX time): its `t` maps to that clock as
/// `clock` says; a `t` more than `future_tolerance` `[s]` after the arrival is refused (clocks
/// not synchronised), one before it is kept, one after it (within the tolerance) clamped.
pub fn stamp_line(
    (t, position, orientation): ParsedLine,
    arrival: f64,
    epoch_unix: f64,
    clock: ClockMode,
    future_tolerance: f64,
) -> Result<Measurement, String> {
    let t_measured = match (clock, t) {
        (ClockMode::Unix, Some(t)) => t - epoch_unix,
        _ => arrival,
    };
    if t_measured > arrival + future_tolerance {
        return Err(format!(
            "t is {:.3} s in the future: clocks not synchronised?",
            t_measured - arrival
        ));
    }
    Ok(Measurement {
        t_measured: t_measured.min(arrival),
        t_arrival: arrival,
        position,
        orientation,
    })
}

/// Write `m` as one JSON line of the protocol (docs/live.md) into `buf`: with its time `t` in
/// UNIX seconds when `epoch_unix` (the UNIX time of the sender's τ = 0) is given.
pub fn write_line(buf: &mut Vec<u8>, m: &Measurement, epoch_unix: Option<f64>) {
    let _ = write!(buf, "{{");
    if let Some(e) = epoch_unix {
        let _ = write!(buf, "\"t\": {:.6}, ", e + m.t_measured);
    }
    let p = m.position;
    let _ = write!(buf, "\"p\": [{:.9}, {:.9}, {:.9}]", p.x, p.y, p.z);
    if let Some(r) = m.orientation {
        let q = UnitQuaternion::from_rotation_matrix(&r);
        let _ = write!(
            buf,
            ", \"q\": [{:.9}, {:.9}, {:.9}, {:.9}]",
            q.w, q.i, q.j, q.k
        );
    }
    let _ = writeln!(buf, "}}");
}

/// The per-tick work of `pursuit live`, without sockets, threads or clocks: the caller gives
/// the measurements received since the last tick ([`LiveCore::measurement`], stamped on the
/// loop's clock) and calls [`LiveCore::tick`] once per period. `pursuit_rt::live::Live::run` drives it from the
/// monotonic clock and a UDP socket; a test drives it from a simulated clock, which makes the
/// run the same whatever the load on the machine.
///
/// Inputs: measurements, stop requests. Outputs per tick: the joint program (q, q̇, q̈), the
/// phase, the estimate, and whether the run is over (stopped and at rest, or the stop took
/// longer than `stop_timeout`, or a stop before the target was ever seen). With `robot_sim`
/// the measured joint state is the simulated drives' after `delay` ticks; otherwise the
/// controller is fed its own program. Allocation-free after [`LiveCore::new`].
pub struct LiveCore<'c> {
    cfg: &'c LiveConfig,
    tracker: Tracker<'c>,
    cs: pursuit_core::control::controller::ControllerState,
    ts: pursuit_core::control::tracking::TrackingState,
    robot: DrivePlant,
    fk: Data,
    line: DelayLine<([f64; MAX_DOF], [f64; MAX_DOF]), { MAX_LIVE_DELAY + 2 }>,
    k: u64,
    stop_requested: bool,
    stop_since: Option<f64>,
}

/// One tick of [`LiveCore`].
#[derive(Debug, Clone, Copy)]
pub struct LiveTick {
    /// Tick number (from 0).
    pub k: u64,
    /// Nominal tick time on the loop's clock `[s]`.
    pub t: f64,
    /// Joints.
    pub n: usize,
    /// The controller's output (program, status).
    pub out: TickOutput,
    /// The joint command at the end of the tick `[rad, rad/s]`: the program, or with
    /// [`LiveConfig::compensation`] the program through the inverse drive model.
    pub command: ([f64; MAX_DOF], [f64; MAX_DOF]),
    /// The supervisor's phase after the tick.
    pub phase: Phase,
    /// The estimated target position used by the tick `[m]`.
    pub estimate: Vector3<f64>,
    /// The measured joint positions the tick used `[rad]`.
    pub measured_q: [f64; MAX_DOF],
    /// The run is over: no further tick is needed.
    pub done: bool,
}

impl<'c> LiveCore<'c> {
    /// Set up for `cfg` (validated by `pursuit_rt::live::Live::bind` or here).
    pub fn new(cfg: &'c LiveConfig) -> Result<LiveCore<'c>, LiveError> {
        let n = cfg.model.nq();
        let robot = DrivePlant::new(cfg.drive, n, &cfg.q0, &cfg.qd0, cfg.step);
        let Some(line) = DelayLine::new(cfg.delay, robot.measure()) else {
            return Err(LiveError::Config(format!(
                "delay of {} ticks exceeds the supported {MAX_LIVE_DELAY}",
                cfg.delay
            )));
        };
        let ctrl = PursuitController::new(&cfg.model, cfg.controller);
        let tracker =
            Tracker::new(ctrl, cfg.tracking).map_err(|e| LiveError::Config(e.to_string()))?;
        let cs = ctrl.init(&cfg.q0, &cfg.qd0);
        let ts = tracker
            .init(&cs)
            .map_err(|e| LiveError::Config(e.to_string()))?;
        Ok(LiveCore {
            cfg,
            tracker,
            cs,
            ts,
            robot,
            fk: Data::new(&cfg.model),
            line,
            k: 0,
            stop_requested: false,
            stop_since: None,
        })
    }

    /// Number of the next tick.
    pub fn next_tick(&self) -> u64 {
        self.k
    }

    /// Nominal time of the next tick on the loop's clock `[s]`.
    pub fn next_t(&self) -> f64 {
        self.k as f64 * self.cfg.period
    }

    /// Give the estimator a measurement received before the next tick.
    pub fn measurement(&mut self, m: &Measurement) {
        self.tracker.measurement(&mut self.ts, m);
    }

    /// Bring the robot to rest (Ctrl-C); idempotent.
    pub fn request_stop(&mut self) {
        if !self.stop_requested {
            self.stop_requested = true;
            self.tracker.request_stop(&mut self.ts, &self.cs);
        }
    }

    /// Run the next tick.
    pub fn tick(&mut self) -> LiveTick {
        let cfg = self.cfg;
        let (n, h, k) = (cfg.model.nq(), cfg.period, self.k);
        let t = k as f64 * h;
        if cfg.duration.is_some_and(|d| t >= d) {
            self.request_stop();
        }
        // The measured joint state.
        let (mq, mqd) = if cfg.robot_sim {
            self.line.push(self.robot.measure());
            self.line.get(cfg.delay)
        } else {
            (self.cs.program.q, self.cs.program.qd)
        };
        let before = self.cs.program;
        let tick = self
            .tracker
            .step(&mut self.cs, &mut self.ts, t, &mq[..n], &mqd[..n], h);
        if let TickStatus::Fault(_) = tick.out.status {
            self.stop_requested = false;
            self.request_stop();
        }
        let compensate =
            |seg: ProgramSegment| seg.compensated(cfg.compensation.as_ref(), &tick.out.qdd, n);
        let end = compensate(ProgramSegment::Position {
            q: tick.out.q_program,
            qd: tick.out.qd_program,
        });
        if cfg.robot_sim {
            let segment = match cfg.hold {
                Hold::Acceleration => compensate(ProgramSegment::Acceleration {
                    q: before.q,
                    qd: before.qd,
                    qdd: tick.out.qdd,
                }),
                Hold::Position => end,
            };
            // The drive model only fails on non-finite values, which the tick has refused.
            let _ = self.robot.advance(&segment, h);
        }
        // End: stopped and at rest (or the stop took too long).
        let mut done = matches!(tick.phase, Phase::Stopped(_)) && self.at_rest();
        if matches!(tick.phase, Phase::Stopping(_) | Phase::Stopped(_)) {
            let since = *self.stop_since.get_or_insert(t);
            done |= t - since > cfg.stop_timeout;
        } else if self.stop_requested && matches!(tick.phase, Phase::Waiting) {
            done = true;
        }
        self.k += 1;
        LiveTick {
            k,
            t,
            n,
            out: tick.out,
            command: end.end(h, n),
            phase: tick.phase,
            estimate: tick.estimate.target.position,
            measured_q: mq,
            done,
        }
    }

    /// The tool position `[m]` at a tick's measured joints (NaN if the kinematics fail).
    pub fn tool_position(&mut self, tick: &LiveTick) -> Vector3<f64> {
        match forward_kinematics(&self.cfg.model, &mut self.fk, &tick.measured_q[..tick.n]) {
            Ok(()) => self.fk.tool_position(),
            Err(_) => Vector3::repeat(f64::NAN),
        }
    }

    /// The target-tracking state (estimator, phase, loss).
    pub fn tracking(&self) -> &pursuit_core::control::tracking::TrackingState {
        &self.ts
    }

    /// The program (and the simulated robot, if any) at rest.
    pub fn at_rest(&self) -> bool {
        let n = self.cfg.model.nq();
        self.cs.program.qd[..n].iter().all(|&v| v == 0.0)
            && (!self.cfg.robot_sim
                || self.robot.measure().1[..n]
                    .iter()
                    .all(|v| v.abs() < REST_SPEED))
    }

    /// Why the robot is stopping or stopped (`"target_lost"`, `"requested"`; the tracker
    /// stops for no other reason), if it is.
    pub fn stop_reason(&self) -> Option<&'static str> {
        match self.ts.phase() {
            Phase::Stopping(r) | Phase::Stopped(r) => Some(match r {
                StopReason::TargetLost => "target_lost",
                StopReason::TargetEnded => "target_ended",
                StopReason::ControllerFault => "controller_fault",
                StopReason::Requested => "requested",
            }),
            _ => None,
        }
    }

    /// The estimator's counters (accepted, rejected, stale measurements).
    pub fn counters(&self) -> Counters {
        self.ts.estimator.counters()
    }
}

/// One line of timing statistics.
pub fn format_stats(s: &TimingStats) -> String {
    format!(
        "live: {} ticks at {:.1} ms, missed {}, overruns {}; period jitter p50 {:.0} µs p99 {:.0} µs max {:.0} µs; compute p50 {:.1} µs p99 {:.1} µs max {:.1} µs",
        s.ticks,
        s.period_s * 1e3,
        s.missed_ticks,
        s.overruns,
        s.period_jitter.p50_us,
        s.period_jitter.p99_us,
        s.period_jitter.max_us,
        s.compute.p50_us,
        s.compute.p99_us,
        s.compute.max_us
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_parse_or_fail_cleanly() {
        let (t, p, r) = parse_line(br#"{"t": 1.5, "p": [1, 2, 3], "q": [1, 0, 0, 0]}"#).unwrap();
        assert_eq!(t, Some(1.5));
        assert_eq!(p, Vector3::new(1.0, 2.0, 3.0));
        assert!(r.unwrap().angle() < 1e-12);
        let (t, _, r) = parse_line(br#"{"p": [1, 2, 3]}"#).unwrap();
        assert!(t.is_none() && r.is_none());
        for bad in [
            &br#"{"p": [1, 2]}"#[..],
            br#"{"t": "x", "p": [1, 2, 3]}"#,
            br#"{"p": [1, 2, 3], "q": [0, 0, 0, 0]}"#,
            br#"{"p": [1, 2, 3], "v": 1}"#,
            b"not json",
        ] {
            assert!(parse_line(bad).is_err(), "{}", String::from_utf8_lossy(bad));
        }
    }
}
