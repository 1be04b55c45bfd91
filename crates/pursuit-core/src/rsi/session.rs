//! The external (server) side of RSI without sockets: one [`RsiSession`] per RSI run.
//!
//! Per datagram: [`RsiSession::on_datagram`] → (if [`Incoming::Frame`]) the controller reads
//! [`RsiSession::actual_rad`] and calls [`RsiSession::set_target_rad`] → [`RsiSession::write_reply`]
//! → send. All of it is allocation-free.
//!
//! **HOLDON rule.** A malformed datagram is counted ([`SessionStats::malformed`]) and never fatal.
//! If a complete `<IPOC>` could be read from it, the session answers it with the *last*
//! correction and that IPOC ([`Incoming::HoldOn`]) — the robot keeps its correction, exactly what
//! RSI's `HOLDON="1"` does for a missing value, and the late counter does not grow. Otherwise
//! there is nothing to echo, so no reply is sent ([`Incoming::NoReply`]); the robot counts one late
//! reply and, with `HOLDON="1"`, keeps the last correction.
//!
//! **Implausible values.** A well-formed datagram whose `AIPos` (or, when it latches the start
//! pose, `ASPos`) puts an axis outside the joint's range by more than
//! [`SessionConfig::range_margin_deg`], or beyond [`MAX_AXIS_VALUE`] on an unlimited axis, is
//! rejected ([`RsiError::OutOfRange`], counted in [`SessionStats::rejected_datagrams`]) and
//! answered like a malformed one with its IPOC: the last correction ([`Incoming::HoldOn`]).
//! The last good frame stays the controller's measurement; the pursuit goes on at the next
//! good datagram. (Parsing already refuses non-finite numbers.)
//!
//! **Correction window.** The correction `AK = q − ASPos` is clamped per axis to
//! `[window_lower_deg, window_upper_deg]` (default ±90°, like the AXISCORR object's
//! `LowerLimA*`/`UpperLimA*` in `kuka_rsi_hw_interface`'s context), after the commanded position
//! has been clamped to the joint limits; the window wins where the two disagree, so the robot
//! never sees a correction outside its own AXISCORR limits if they are configured the same.
//!
//! **A new RSI run.** The robot stops RSI after `Timeout` (100) cycles without a reply, so an
//! IPOC that jumps forward by more than [`SessionConfig::new_run_gap_ms`] (500 ms by default,
//! above 100 cycles of 4 ms), or back by more than it, cannot belong to the same run: the session
//! starts over — the datagram's `ASPos` (or, when the configuration sends none, its `AIPos`) is
//! latched as the new start pose, and the correction restarts from zero ([`Incoming::Frame`] with `first`). Without this the new run
//! would be answered with the old run's correction, relative to a start pose it no longer has.

use super::parse::{parse_rob, RobFrame, AXIS_ATTRS};
use super::write::{write_reply, Reply};
use super::{Element, RsiError, TagNames, DEFAULT_DECIMALS, MAX_AXIS_VALUE};
use crate::model::Model;

/// Configuration of a session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionConfig {
    /// Tag names (must match the robot's ETHERNET config).
    pub tags: TagNames,
    /// Decimals of the correction printed in the reply (≤ 9).
    pub decimals: u8,
    /// Lower bound of the correction per axis relative to the start pose `[deg]` (≤ 0).
    pub window_lower_deg: [f64; 6],
    /// Upper bound of the correction per axis relative to the start pose `[deg]` (≥ 0).
    pub window_upper_deg: [f64; 6],
    /// Lower joint limits `[rad]` (absolute; `-inf` for none).
    pub joint_lower_rad: [f64; 6],
    /// Upper joint limits `[rad]` (absolute; `+inf` for none).
    pub joint_upper_rad: [f64; 6],
    /// Nominal IPOC increment per cycle `[ms]` (4 on a KR C4, 12 on a KR C2), for counting
    /// missed datagrams from IPOC jumps.
    pub cycle_ms: u64,
    /// An IPOC step larger than this (forward or back) starts a new run `[ms]` (0: never).
    /// Keep it above the controller's `Timeout` × cycle.
    pub new_run_gap_ms: u64,
    /// An actual (`AIPos`) or start (`ASPos`) axis value more than this outside the joint
    /// limits rejects the datagram `[deg]` (the robot's own limit switches sit a little beyond
    /// the software limits a model gives).
    pub range_margin_deg: f64,
}

impl Default for SessionConfig {
    fn default() -> Self {
        SessionConfig {
            tags: TagNames::default(),
            decimals: DEFAULT_DECIMALS,
            window_lower_deg: [-90.0; 6],
            window_upper_deg: [90.0; 6],
            joint_lower_rad: [f64::NEG_INFINITY; 6],
            joint_upper_rad: [f64::INFINITY; 6],
            cycle_ms: 4,
            new_run_gap_ms: 500,
            range_margin_deg: 1.0,
        }
    }
}

impl SessionConfig {
    /// The same window `±deg` on every axis.
    pub fn with_window_deg(mut self, deg: f64) -> SessionConfig {
        self.window_lower_deg = [-deg; 6];
        self.window_upper_deg = [deg; 6];
        self
    }

    /// Joint limits from the first six joints of `model` (joints without limits, or missing
    /// joints, stay unlimited).
    pub fn with_model_limits(mut self, model: &Model) -> SessionConfig {
        for (i, j) in model.joints().iter().take(6).enumerate() {
            if let Some([lo, hi]) = j.position_limits {
                self.joint_lower_rad[i] = lo;
                self.joint_upper_rad[i] = hi;
            }
        }
        self
    }

    /// Check the configuration.
    pub fn validate(&self) -> Result<(), RsiError> {
        if self.decimals > 9 {
            return Err(RsiError::BadConfig {
                what: "decimals must be at most 9",
            });
        }
        if !(self.range_margin_deg >= 0.0 && self.range_margin_deg <= 360.0) {
            return Err(RsiError::BadConfig {
                what: "range margin must be in [0, 360] deg",
            });
        }
        if self.cycle_ms == 0 {
            return Err(RsiError::BadConfig {
                what: "cycle_ms must be positive",
            });
        }
        for i in 0..6 {
            let (lo, hi) = (self.window_lower_deg[i], self.window_upper_deg[i]);
            if !(lo.is_finite() && hi.is_finite() && lo <= 0.0 && hi >= 0.0) {
                return Err(RsiError::BadConfig {
                    what: "correction window must be finite and contain 0",
                });
            }
            let (lo, hi) = (self.joint_lower_rad[i], self.joint_upper_rad[i]);
            if lo.is_nan() || hi.is_nan() || lo > hi {
                return Err(RsiError::BadConfig {
                    what: "joint limits must satisfy lower <= upper",
                });
            }
        }
        Ok(())
    }
}

/// Counters of a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SessionStats {
    /// Datagrams received (well-formed or not).
    pub datagrams: u64,
    /// Well-formed datagrams.
    pub frames: u64,
    /// Malformed datagrams (HOLDON or no reply).
    pub malformed: u64,
    /// Malformed datagrams answered with the last correction (an IPOC could be read).
    pub held: u64,
    /// Malformed datagrams without a readable IPOC (not answered).
    pub unanswered: u64,
    /// Replies written.
    pub replies: u64,
    /// IPOC advanced by more than one cycle.
    pub ipoc_jumps: u64,
    /// Cycles missing between datagrams, estimated from the IPOC jumps.
    pub missed_cycles: u64,
    /// IPOC did not increase (duplicate or reordered datagram).
    pub ipoc_not_increasing: u64,
    /// The robot's own late-reply counter (`Delay`) in the last well-formed datagram.
    pub robot_delay: u64,
    /// Commands with at least one axis clamped to the correction window.
    pub window_clamped: u64,
    /// Commands with at least one axis clamped to the joint limits.
    pub limit_clamped: u64,
    /// Commands rejected because not finite (the last correction was kept).
    pub rejected: u64,
    /// Well-formed datagrams rejected because an axis value is outside the joint's range
    /// (answered with the last correction; the controller does not tick on them).
    pub rejected_datagrams: u64,
    /// IPOC units per interpolation cycle as detected from the first run (0: not yet): 1 (a
    /// cycle counter) or the cycle in ms.
    pub ipoc_units_per_cycle: u64,
    /// The IPOC steps by a number of ms other than the configured cycle (`cycle_ms`): the
    /// robot's interpolation cycle differs from the scenario's period.
    pub ipoc_step_mismatch: bool,
    /// RSI runs seen (start-pose latches).
    pub runs: u64,
}

/// Which axes a command had clamped (bit `i` = axis `i + 1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Clamped {
    /// Clamped to the joint limits.
    pub limits: u8,
    /// Clamped to the correction window.
    pub window: u8,
}

impl Clamped {
    /// Nothing was clamped.
    pub fn is_none(&self) -> bool {
        self.limits == 0 && self.window == 0
    }
}

/// What [`RsiSession::on_datagram`] made of a datagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Incoming {
    /// Well-formed: set the target, then [`RsiSession::write_reply`].
    Frame {
        /// This datagram latched the start pose.
        first: bool,
    },
    /// Malformed, but its IPOC is known: answer with the last correction
    /// ([`RsiSession::write_reply`] does that).
    HoldOn {
        /// The parse error.
        error: RsiError,
        /// The IPOC to echo.
        ipoc: u64,
    },
    /// Malformed without a readable IPOC: do not reply.
    NoReply {
        /// The parse error.
        error: RsiError,
    },
}

/// The longest interpolation cycle an IPOC step is taken for `[ms]` (RSI runs at 4 or 12 ms).
pub const MAX_IPOC_CYCLE_MS: u64 = 100;

/// Where a run's start pose (the reference of the corrections) came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartSource {
    /// The commanded pose `ASPos` of the run's first datagram.
    ASPos,
    /// Its measured pose `AIPos`: the datagrams carry no `ASPos` (the correction is then
    /// relative to where the robot actually was; under a sagging servo that differs from the
    /// commanded pose by the sag).
    AIPos,
}

impl StartSource {
    /// The element's name.
    pub fn as_str(self) -> &'static str {
        match self {
            StartSource::ASPos => "ASPos",
            StartSource::AIPos => "AIPos",
        }
    }
}

/// The server side of one RSI run (see the module documentation).
#[derive(Debug, Clone)]
pub struct RsiSession {
    cfg: SessionConfig,
    scratch: RobFrame,
    frame: Option<RobFrame>,
    start_deg: Option<[f64; 6]>,
    start_source: Option<StartSource>,
    first_ipoc_gap: Option<u64>,
    correction_deg: [f64; 6],
    reply_ipoc: Option<u64>,
    last_ipoc: Option<u64>,
    last_error: Option<RsiError>,
    stats: SessionStats,
}

impl RsiSession {
    /// A session waiting for its first datagram.
    pub fn new(cfg: SessionConfig) -> Result<RsiSession, RsiError> {
        cfg.validate()?;
        Ok(RsiSession {
            cfg,
            scratch: RobFrame::default(),
            frame: None,
            start_deg: None,
            start_source: None,
            first_ipoc_gap: None,
            correction_deg: [0.0; 6],
            reply_ipoc: None,
            last_ipoc: None,
            last_error: None,
            stats: SessionStats::default(),
        })
    }

    /// Handle one received datagram (never fails, never panics; see [`Incoming`]).
    ///
    /// Well-formed means: [`parse_rob`] succeeds, `AIPos` has all six axes, and — for the first
    /// frame — `ASPos` has all six axes (it is latched as the start pose; later `ASPos` values are
    /// ignored, as in `kuka_rsi_hw_interface`).
    pub fn on_datagram(&mut self, bytes: &[u8]) -> Incoming {
        self.stats.datagrams += 1;
        let parsed = parse_rob(bytes, &self.cfg.tags, &mut self.scratch);
        // A well-formed datagram far from the last IPOC belongs to a new RSI run.
        if let (Ok(()), Some(ipoc), Some(last)) = (&parsed, self.scratch.ipoc, self.last_ipoc) {
            let gap = self.cfg.new_run_gap_ms;
            let step_s = self.ipoc_seconds(0, 1);
            let apart_ms = ipoc.abs_diff(last) as f64 * step_s * 1e3;
            if self.start_deg.is_some() && gap > 0 && apart_ms > gap as f64 {
                self.start_deg = None;
                self.last_ipoc = None;
                // Until the new start pose is latched, any reply holds the robot where it is.
                self.correction_deg = [0.0; 6];
            }
        }
        let latched = self.start_deg.is_some();
        let result = parsed
            .and_then(|()| self.scratch.aipos.require(Element::AIPos, &AXIS_ATTRS))
            .map(|_| ());
        // The start pose: the commanded one (`ASPos`) when the datagram has it, else the
        // measured one (`AIPos`: several public ETHERNET configurations send no ASPos).
        let has_aspos = self
            .scratch
            .aspos
            .require(Element::ASPos, &AXIS_ATTRS)
            .is_ok();
        // Well-formed but implausible: an axis outside its range.
        let range = match result {
            Ok(()) => {
                let aspos =
                    (!latched && has_aspos).then_some((Element::ASPos, &self.scratch.aspos.v));
                [Some((Element::AIPos, &self.scratch.aipos.v)), aspos]
                    .into_iter()
                    .flatten()
                    .find_map(|(element, v)| {
                        self.out_of_range(v).map(|i| RsiError::OutOfRange {
                            element,
                            attribute: AXIS_ATTRS[i],
                        })
                    })
            }
            Err(_) => None,
        };
        let ipoc = self.scratch.ipoc;
        if let Some(i) = ipoc {
            self.track_ipoc(i);
        }
        self.reply_ipoc = ipoc;
        if let Some(error) = range {
            self.stats.rejected_datagrams += 1;
            self.last_error = Some(error);
            return match ipoc {
                Some(ipoc) => Incoming::HoldOn { error, ipoc },
                None => Incoming::NoReply { error },
            };
        }
        match result {
            Ok(()) => {
                self.stats.frames += 1;
                self.stats.robot_delay = self.scratch.delay.unwrap_or(self.stats.robot_delay);
                if !latched {
                    let (start, source) = if has_aspos {
                        (self.scratch.aspos.v, StartSource::ASPos)
                    } else {
                        (self.scratch.aipos.v, StartSource::AIPos)
                    };
                    self.start_deg = Some(start);
                    self.start_source = Some(source);
                    self.correction_deg = [0.0; 6];
                    self.stats.runs += 1;
                }
                self.frame = Some(self.scratch);
                Incoming::Frame { first: !latched }
            }
            Err(error) => {
                self.stats.malformed += 1;
                self.last_error = Some(error);
                match ipoc {
                    Some(ipoc) => {
                        self.stats.held += 1;
                        Incoming::HoldOn { error, ipoc }
                    }
                    None => {
                        self.stats.unanswered += 1;
                        Incoming::NoReply { error }
                    }
                }
            }
        }
    }

    /// The first axis of `deg` outside its joint range (with the margin) or beyond
    /// [`MAX_AXIS_VALUE`].
    fn out_of_range(&self, deg: &[f64; 6]) -> Option<usize> {
        let m = self.cfg.range_margin_deg;
        (0..6).find(|&i| {
            let v = deg[i];
            let lo = self.cfg.joint_lower_rad[i].to_degrees() - m;
            let hi = self.cfg.joint_upper_rad[i].to_degrees() + m;
            !(v.is_finite() && v.abs() <= MAX_AXIS_VALUE && v >= lo && v <= hi)
        })
    }

    fn track_ipoc(&mut self, ipoc: u64) {
        if let Some(prev) = self.last_ipoc {
            if ipoc <= prev {
                self.stats.ipoc_not_increasing += 1;
                return;
            }
            let gap = ipoc - prev;
            // A first step that was neither 1 nor the cycle is held for the step's detection,
            // not judged a jump.
            let deciding = self.detect_ipoc_step(gap);
            let c = self.units_per_cycle();
            if !deciding && gap > c.saturating_add(c / 2) {
                self.stats.ipoc_jumps += 1;
                let missed = gap.saturating_add(c / 2) / c - 1;
                self.stats.missed_cycles = self.stats.missed_cycles.saturating_add(missed);
            }
        }
        self.last_ipoc = Some(ipoc);
    }

    /// The IPOC step, from the first steps of the first run: 1 per cycle (KR C2 on RSI 2.3, the
    /// public simulators) or the cycle in ms (KR C4 on RSI 3.x). A first step that is neither
    /// (a missed cycle) waits for the next one; the smaller of the two decides. A step in ms
    /// other than `cycle_ms` is the robot's cycle ([`SessionStats::ipoc_step_mismatch`]).
    ///
    /// Returns whether `gap` was held to decide (it is then not judged a jump). Steps over
    /// [`MAX_IPOC_CYCLE_MS`] are jumps, never the cycle.
    fn detect_ipoc_step(&mut self, gap: u64) -> bool {
        if self.stats.ipoc_units_per_cycle != 0 || self.start_deg.is_none() {
            return false;
        }
        let c = self.cfg.cycle_ms;
        let decided = match self.first_ipoc_gap {
            _ if gap == 1 || gap == c => Some(gap),
            _ if gap > MAX_IPOC_CYCLE_MS => None,
            None => {
                self.first_ipoc_gap = Some(gap);
                return true;
            }
            Some(first) => Some(first.min(gap)),
        };
        if let Some(step) = decided {
            self.stats.ipoc_units_per_cycle = step;
            if step != 1 && step != c {
                self.stats.ipoc_step_mismatch = true;
            }
        }
        false
    }

    /// IPOC units per interpolation cycle: 1, or the cycle in ms (`cycle_ms` until detected).
    pub fn units_per_cycle(&self) -> u64 {
        match self.stats.ipoc_units_per_cycle {
            0 => self.cfg.cycle_ms,
            u => u,
        }
    }

    /// Robot time between two IPOCs `[s]`: the IPOC in ms, or 1 per cycle of `cycle_ms`.
    pub fn ipoc_seconds(&self, from: u64, to: u64) -> f64 {
        let ms_per_unit = if self.stats.ipoc_units_per_cycle == 1 && self.cfg.cycle_ms > 1 {
            self.cfg.cycle_ms as f64
        } else {
            1.0
        };
        to.saturating_sub(from) as f64 * ms_per_unit * 1e-3
    }

    /// Command the absolute joint position `q_rad` (first six axes, rad): clamps it to the
    /// joint limits, turns it into the correction relative to the latched start pose (deg) and
    /// clamps that to the window. A non-finite `q_rad` keeps the last correction
    /// ([`RsiError::NonFinite`]); before the first well-formed datagram: [`RsiError::NotLatched`].
    pub fn set_target_rad(&mut self, q_rad: &[f64; 6]) -> Result<Clamped, RsiError> {
        let start = self.start_deg.ok_or(RsiError::NotLatched)?;
        if !q_rad.iter().all(|q| q.is_finite()) {
            self.stats.rejected += 1;
            return Err(RsiError::NonFinite);
        }
        let mut clamped = Clamped::default();
        let mut corr = [0.0; 6];
        for i in 0..6 {
            let q = q_rad[i].clamp(self.cfg.joint_lower_rad[i], self.cfg.joint_upper_rad[i]);
            if q != q_rad[i] {
                clamped.limits |= 1 << i;
            }
            corr[i] = q.to_degrees() - start[i];
        }
        clamped.window = self.clamp_window(&mut corr);
        self.count(clamped);
        self.correction_deg = corr;
        Ok(clamped)
    }

    /// Command a correction `[deg]` relative to the start pose directly (clamped to the window
    /// only). Non-finite: [`RsiError::NonFinite`], the last correction is kept.
    pub fn set_correction_deg(&mut self, corr_deg: &[f64; 6]) -> Result<Clamped, RsiError> {
        if !corr_deg.iter().all(|q| q.is_finite()) {
            self.stats.rejected += 1;
            return Err(RsiError::NonFinite);
        }
        let mut corr = *corr_deg;
        let clamped = Clamped {
            limits: 0,
            window: self.clamp_window(&mut corr),
        };
        self.count(clamped);
        self.correction_deg = corr;
        Ok(clamped)
    }

    /// Command the actual position of the last well-formed datagram (stop where the robot is).
    pub fn hold_actual(&mut self) -> Result<Clamped, RsiError> {
        let q = self.actual_rad().ok_or(RsiError::NotLatched)?;
        self.set_target_rad(&q)
    }

    fn clamp_window(&self, corr: &mut [f64; 6]) -> u8 {
        let mut mask = 0;
        for (i, c) in corr.iter_mut().enumerate() {
            let v = c.clamp(self.cfg.window_lower_deg[i], self.cfg.window_upper_deg[i]);
            if v != *c {
                mask |= 1 << i;
            }
            *c = v;
        }
        mask
    }

    fn count(&mut self, c: Clamped) {
        if c.limits != 0 {
            self.stats.limit_clamped += 1;
        }
        if c.window != 0 {
            self.stats.window_clamped += 1;
        }
    }

    /// Write the reply to the last datagram: the current correction and its IPOC. Errors:
    /// [`RsiError::NoIpoc`] (the last datagram had none: do not reply), buffer too small.
    pub fn write_reply(&mut self, out: &mut [u8]) -> Result<usize, RsiError> {
        let ipoc = self.reply_ipoc.ok_or(RsiError::NoIpoc)?;
        let reply = Reply {
            ipoc,
            axis_corr_deg: Some(self.correction_deg),
            cart_corr: None,
        };
        let n = write_reply(&reply, &self.cfg.tags, self.cfg.decimals, out)?;
        self.stats.replies += 1;
        Ok(n)
    }

    /// The last well-formed datagram.
    pub fn frame(&self) -> Option<&RobFrame> {
        self.frame.as_ref()
    }

    /// Where the latched start pose came from (`None` before the first well-formed datagram).
    pub fn start_source(&self) -> Option<StartSource> {
        self.start_source
    }

    /// The latched start pose (`ASPos` of the first well-formed datagram, or its `AIPos` when
    /// it has no `ASPos`) `[deg]`.
    pub fn start_deg(&self) -> Option<[f64; 6]> {
        self.start_deg
    }

    /// The latched start pose `[rad]`.
    pub fn start_rad(&self) -> Option<[f64; 6]> {
        self.start_deg.map(|d| d.map(f64::to_radians))
    }

    /// Actual axis positions (`AIPos`) of the last well-formed datagram `[rad]`.
    pub fn actual_rad(&self) -> Option<[f64; 6]> {
        self.frame.map(|f| f.aipos.v.map(f64::to_radians))
    }

    /// The current correction `[deg]` (what the next reply carries).
    pub fn correction_deg(&self) -> [f64; 6] {
        self.correction_deg
    }

    /// The commanded absolute position, start + correction `[rad]`.
    pub fn commanded_rad(&self) -> Option<[f64; 6]> {
        let s = self.start_deg?;
        let mut q = [0.0; 6];
        for i in 0..6 {
            q[i] = (s[i] + self.correction_deg[i]).to_radians();
        }
        Some(q)
    }

    /// IPOC of the last datagram, if it had one (what the next reply echoes).
    pub fn reply_ipoc(&self) -> Option<u64> {
        self.reply_ipoc
    }

    /// The last parse error.
    pub fn last_error(&self) -> Option<RsiError> {
        self.last_error
    }

    /// The counters.
    pub fn stats(&self) -> &SessionStats {
        &self.stats
    }

    /// The configuration.
    pub fn config(&self) -> &SessionConfig {
        &self.cfg
    }
}
