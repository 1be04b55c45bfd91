//! The robot-controller side of RSI, simulated (for `pursuit rsi-sim`, tests and demos). No
//! sockets: the caller moves the datagrams.
//!
//! One cycle: [`RobotControllerSim::write_datagram`] (send `<Rob>`) → zero or more
//! [`RobotControllerSim::on_reply`] (received `<Sen>`) → [`RobotControllerSim::end_cycle`] at the
//! end of the cycle: the correction accepted in this cycle (or, when none arrived in time, the
//! last one with HOLDON, zero without) moves the axis setpoint to `ASPos + AK` — in this cycle,
//! or [`SimConfig::pipeline_delay`] cycles later — the servo drives follow it for one cycle, the
//! IPOC advances by the cycle in ms.
//!
//! A reply is *on time* when it arrives before `end_cycle` and echoes the current IPOC; anything
//! else is late. What the real controller does: the ETHERNET object's `Timeout` parameter
//! (default 100) is the number of late packets after which RSI stops with the error
//! "RSITimeout" and the robot stops ("Stop by $CORRECTION function"). Public sources
//! (`kuka_rsi_hw_interface`'s README: "the controller will increment a counter. When this counter
//! hits the Timeout parameter (100), the RSI connection will shut down") do not say whether the
//! counter is reset by an on-time packet; the older ETHERNETRSIXML (KR C2) had both a
//! consecutive limit and a percentage over a window. Hence [`LateCounting`]: consecutive
//! (default) or total.

use super::parse::{parse_sen, RobFrame, SenFrame, Values6, AXIS_ATTRS};
use super::write::write_rob;
use super::{Element, RsiError, TagNames, DEFAULT_DECIMALS};
use crate::control::drive::{DriveParams, DriveState};
use crate::model::MAX_DOF;
use crate::plant::DelayLine;

/// How late replies add up to a stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LateCounting {
    /// Stop after `max_late` late replies in a row (an on-time reply resets the count).
    #[default]
    Consecutive,
    /// Stop after `max_late` late replies in total.
    Total,
}

/// Configuration of the simulated robot controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Tag names (the `<Rob>` written and the `<Sen>` expected).
    pub tags: TagNames,
    /// Decimals of the numbers in `<Rob>`.
    pub decimals: u8,
    /// Interpolation cycle `[ms]` (4 KR C4, 12 KR C2); also the IPOC increment.
    pub cycle_ms: u64,
    /// IPOC of the first datagram.
    pub ipoc_start: u64,
    /// IPOC increment per cycle (0: `cycle_ms`, as a KR C4 on RSI 3.x; 1: a cycle counter, as a
    /// KR C2 on RSI 2.3 and the public simulators).
    pub ipoc_step: u64,
    /// Start pose `[deg]` (= `ASPos`, and the initial `AIPos`).
    pub start_deg: [f64; 6],
    /// Drive model of the six axes.
    pub drive: DriveParams,
    /// AXISCORR limits: the correction is clamped to `[lower, upper]` per axis `[deg]`.
    pub window_lower_deg: [f64; 6],
    /// See `window_lower_deg`.
    pub window_upper_deg: [f64; 6],
    /// Late replies after which RSI stops (the ETHERNET object's `Timeout`, default 100).
    pub max_late: u32,
    /// How late replies count.
    pub late_counting: LateCounting,
    /// HOLDON="1": a late cycle keeps the last correction; `false`: it falls back to zero.
    pub holdon: bool,
    /// Cycles between receiving a correction and the setpoint using it (0 ≤ d ≤
    /// [`MAX_PIPELINE_DELAY`]): with 0 the reply to cycle k's datagram moves the setpoint over
    /// cycle k itself (an ideal controller); with 1 over cycle k + 1 (the correction enters the
    /// interpolator at the next cycle — the conservative model of a real controller).
    pub pipeline_delay: u32,
    /// Integration steps of the drive model per cycle (≥ 1; RK4 each).
    pub drive_substeps: u32,
    /// A constant offset of the actual axis position from what the drives follow `[deg]`:
    /// `AIPos = drive output + offset`, from the first datagram on (the start pose is the
    /// commanded one, `ASPos`). Models the steady sag of a position servo under gravity (a
    /// real robot's actual angles sit below the commanded ones by a load-dependent amount).
    /// Zero by default.
    pub actual_offset_deg: [f64; 6],
    /// Send `ASPos` (the start setpoint). `false`: the datagrams carry `AIPos` only, as the
    /// public Ethernet configurations that never send it (kroshu's, KUKA's RSI_Ethernet
    /// example); the server then latches the first `AIPos`.
    pub send_aspos: bool,
}

/// Largest [`SimConfig::pipeline_delay`].
pub const MAX_PIPELINE_DELAY: u32 = 7;

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            tags: TagNames::default(),
            decimals: DEFAULT_DECIMALS,
            cycle_ms: 4,
            ipoc_start: 1_000_000,
            ipoc_step: 0,
            start_deg: [0.0, -90.0, 90.0, 0.0, 90.0, 0.0],
            drive: DriveParams::Ideal,
            window_lower_deg: [-90.0; 6],
            window_upper_deg: [90.0; 6],
            max_late: 100,
            late_counting: LateCounting::Consecutive,
            holdon: true,
            pipeline_delay: 0,
            drive_substeps: 1,
            actual_offset_deg: [0.0; 6],
            send_aspos: true,
        }
    }
}

/// Why the simulated robot controller stopped RSI (its own reason, not the pursuit's
/// [`crate::control::tracking::StopReason`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimStopReason {
    /// Too many late or missing replies (`count` reached `max_late`).
    LateReplies {
        /// The count that reached the limit.
        count: u64,
    },
}

/// State of the simulated controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimStatus {
    /// RSI running.
    Running,
    /// RSI stopped; no more datagrams.
    Stopped(SimStopReason),
}

/// What became of one reply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReplyOutcome {
    /// On time: its correction is applied at the end of the cycle.
    Accepted,
    /// Echoes another IPOC (typically the previous cycle's: late); ignored.
    Stale {
        /// IPOC in the reply.
        ipoc: u64,
        /// IPOC expected.
        expected: u64,
    },
    /// A second reply for this cycle; ignored.
    Duplicate,
    /// Not a usable `<Sen>` (parse error, or no complete axis correction); ignored.
    Malformed(RsiError),
    /// RSI has stopped; ignored.
    Stopped,
}

/// Counters of the simulated controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimStats {
    /// Cycles completed.
    pub cycles: u64,
    /// Replies accepted on time.
    pub accepted: u64,
    /// Cycles without an on-time reply (what `Delay` reports).
    pub late_total: u64,
    /// Current run of late cycles.
    pub late_consecutive: u64,
    /// Replies with a wrong IPOC.
    pub stale: u64,
    /// Unusable replies.
    pub malformed: u64,
    /// Extra replies within a cycle.
    pub duplicates: u64,
    /// Accepted replies whose `Type` did not match `SENTYPE`.
    pub type_mismatch: u64,
    /// Accepted corrections clamped by the AXISCORR limits.
    pub window_clamped: u64,
}

/// A simulated KUKA controller running RSI with an AXISCORR object (see the module docs).
#[derive(Debug, Clone)]
pub struct RobotControllerSim {
    cfg: SimConfig,
    drive: DriveState,
    ipoc: u64,
    correction_deg: [f64; 6],
    /// Corrections received in the last `pipeline_delay + 1` cycles (ring, by cycle count).
    pipeline: DelayLine<[f64; 6], { MAX_PIPELINE_DELAY as usize + 2 }>,
    /// The correction the setpoint uses this cycle.
    applied_deg: [f64; 6],
    pending: Option<[f64; 6]>,
    reply: SenFrame,
    stats: SimStats,
    status: SimStatus,
}

impl RobotControllerSim {
    /// A controller at `cfg.start_deg`, at rest, about to send its first datagram.
    pub fn new(cfg: SimConfig) -> Result<RobotControllerSim, RsiError> {
        if cfg.cycle_ms == 0 || cfg.max_late == 0 || cfg.decimals > 9 {
            return Err(RsiError::BadConfig {
                what: "cycle_ms and max_late must be positive, decimals at most 9",
            });
        }
        if cfg.pipeline_delay > MAX_PIPELINE_DELAY || cfg.drive_substeps == 0 {
            return Err(RsiError::BadConfig {
                what: "pipeline_delay must be at most 7 and drive_substeps positive",
            });
        }
        let window_ok = (0..6).all(|i| {
            let (lo, hi) = (cfg.window_lower_deg[i], cfg.window_upper_deg[i]);
            lo.is_finite() && hi.is_finite() && lo <= 0.0 && hi >= 0.0
        });
        let finite = cfg.start_deg.iter().all(|d| d.is_finite())
            && cfg.actual_offset_deg.iter().all(|d| d.is_finite());
        if !window_ok || !finite {
            return Err(RsiError::BadConfig {
                what: "window must be finite and contain 0; start pose and offset finite",
            });
        }
        let Some(pipeline) = DelayLine::new(cfg.pipeline_delay as usize, [0.0; 6]) else {
            return Err(RsiError::BadConfig {
                what: "pipeline_delay must be at most 7 and drive_substeps positive",
            });
        };
        let mut drive = DriveState::default();
        for i in 0..6 {
            drive.y[i] = cfg.start_deg[i].to_radians();
        }
        Ok(RobotControllerSim {
            cfg,
            drive,
            ipoc: cfg.ipoc_start,
            correction_deg: [0.0; 6],
            pipeline,
            applied_deg: [0.0; 6],
            pending: None,
            reply: SenFrame::default(),
            stats: SimStats::default(),
            status: SimStatus::Running,
        })
    }

    /// The `<Rob>` datagram of the current cycle: `AIPos` = drive output (plus
    /// [`SimConfig::actual_offset_deg`]), `ASPos` = start pose,
    /// `Delay` = late cycles so far, `IPOC`. (`RIst`/`RSol` are not sent: the simulator has no
    /// kinematics; the parsers treat them as optional.) [`RsiError::Stopped`] once stopped.
    pub fn write_datagram(&self, out: &mut [u8]) -> Result<usize, RsiError> {
        if self.status != SimStatus::Running {
            return Err(RsiError::Stopped);
        }
        let frame = RobFrame {
            aipos: Values6::full(self.actual_deg()),
            aspos: if self.cfg.send_aspos {
                Values6::full(self.cfg.start_deg)
            } else {
                Values6::default()
            },
            delay: Some(self.stats.late_total),
            ipoc: Some(self.ipoc),
            ..RobFrame::default()
        };
        write_rob(&frame, &self.cfg.tags, self.cfg.decimals, out)
    }

    /// Handle a reply received during the current cycle.
    pub fn on_reply(&mut self, bytes: &[u8]) -> ReplyOutcome {
        if self.status != SimStatus::Running {
            return ReplyOutcome::Stopped;
        }
        let parsed = parse_sen(bytes, &self.cfg.tags, &mut self.reply)
            .and_then(|()| self.reply.axis_corr.require(Element::AxisCorr, &AXIS_ATTRS));
        let corr = match parsed {
            Ok(c) => c,
            Err(e) => {
                self.stats.malformed += 1;
                return ReplyOutcome::Malformed(e);
            }
        };
        let ipoc = self.reply.ipoc.unwrap_or(0);
        if ipoc != self.ipoc {
            self.stats.stale += 1;
            return ReplyOutcome::Stale {
                ipoc,
                expected: self.ipoc,
            };
        }
        if self.pending.is_some() {
            self.stats.duplicates += 1;
            return ReplyOutcome::Duplicate;
        }
        if !self.reply.type_matches {
            self.stats.type_mismatch += 1;
        }
        self.pending = Some(corr);
        ReplyOutcome::Accepted
    }

    /// End the current cycle: count a late reply if none was accepted (and stop at
    /// `max_late`), apply the correction through the drives for one cycle, advance the IPOC.
    pub fn end_cycle(&mut self) -> SimStatus {
        if self.status != SimStatus::Running {
            return self.status;
        }
        match self.pending.take() {
            Some(mut corr) => {
                self.stats.accepted += 1;
                self.stats.late_consecutive = 0;
                let mut clamped = false;
                for (i, c) in corr.iter_mut().enumerate() {
                    let v = c.clamp(self.cfg.window_lower_deg[i], self.cfg.window_upper_deg[i]);
                    clamped |= v != *c;
                    *c = v;
                }
                if clamped {
                    self.stats.window_clamped += 1;
                }
                self.correction_deg = corr;
            }
            None => {
                self.stats.late_total += 1;
                self.stats.late_consecutive += 1;
                if !self.cfg.holdon {
                    self.correction_deg = [0.0; 6];
                }
                let count = match self.cfg.late_counting {
                    LateCounting::Consecutive => self.stats.late_consecutive,
                    LateCounting::Total => self.stats.late_total,
                };
                if count >= u64::from(self.cfg.max_late) {
                    self.status = SimStatus::Stopped(SimStopReason::LateReplies { count });
                    return self.status;
                }
            }
        }
        // The pipeline: what was received `pipeline_delay` cycles ago drives this cycle.
        self.pipeline.push(self.correction_deg);
        self.applied_deg = self.pipeline.get(self.cfg.pipeline_delay as usize);
        let setpoint = self.setpoint_rad();
        // Joints beyond the sixth (unused) hold where they are.
        let mut u = self.drive.y;
        u[..6].copy_from_slice(&setpoint);
        let substeps = self.cfg.drive_substeps.max(1);
        let dt = self.cfg.cycle_ms as f64 * 1e-3 / f64::from(substeps);
        for _ in 0..substeps {
            self.cfg
                .drive
                .step(&mut self.drive, &u, &[0.0; MAX_DOF], 6, dt);
        }
        let step = if self.cfg.ipoc_step == 0 {
            self.cfg.cycle_ms
        } else {
            self.cfg.ipoc_step
        };
        self.ipoc = self.ipoc.wrapping_add(step);
        self.stats.cycles += 1;
        self.status
    }

    /// Actual axis positions (drive outputs plus [`SimConfig::actual_offset_deg`]) `[deg]`.
    pub fn actual_deg(&self) -> [f64; 6] {
        let mut d = [0.0; 6];
        for (i, v) in d.iter_mut().enumerate() {
            *v = self.drive.y[i].to_degrees() + self.cfg.actual_offset_deg[i];
        }
        d
    }

    /// Actual axis positions `[rad]`.
    pub fn actual_rad(&self) -> [f64; 6] {
        let mut d = [0.0; 6];
        for (i, v) in d.iter_mut().enumerate() {
            *v = self.drive.y[i] + self.cfg.actual_offset_deg[i].to_radians();
        }
        d
    }

    /// Axis setpoint of the last cycle, start + applied correction `[rad]`.
    pub fn setpoint_rad(&self) -> [f64; 6] {
        let mut q = [0.0; 6];
        for (i, v) in q.iter_mut().enumerate() {
            *v = (self.cfg.start_deg[i] + self.applied_deg[i]).to_radians();
        }
        q
    }

    /// The last correction received (kept by HOLDON) `[deg]`; with a pipeline delay the
    /// setpoint uses it that many cycles later.
    pub fn correction_deg(&self) -> [f64; 6] {
        self.correction_deg
    }

    /// The correction the setpoint used in the last cycle `[deg]`.
    pub fn applied_deg(&self) -> [f64; 6] {
        self.applied_deg
    }

    /// IPOC of the current cycle.
    pub fn ipoc(&self) -> u64 {
        self.ipoc
    }

    /// Running or stopped.
    pub fn status(&self) -> SimStatus {
        self.status
    }

    /// The counters.
    pub fn stats(&self) -> &SimStats {
        &self.stats
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }
}
