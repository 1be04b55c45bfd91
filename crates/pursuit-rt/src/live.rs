//! The sockets, threads and clocks of `pursuit live` and `pursuit live-send`: the bound
//! controller ([`Live`]: a UDP socket in, commands out, the loop on the monotonic clock driving
//! the socket-free [`LiveCore`]), the measurement receiver thread ([`MeasurementReceiver`], also
//! used by `pursuit rsi`) and the measurement sender ([`send`]).

use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use pursuit_core::control::controller::PursuitController;
use pursuit_core::control::tracking::{Phase, Tracker};
use pursuit_core::estimator::{Counters, Measurement};
use pursuit_core::tomlx::num;
use pursuit_core::MAX_DOF;
use pursuit_sim::latency::LatencyHistogram;
#[allow(unused_imports)]
use pursuit_sim::live::*;
use pursuit_sim::measurement::{MeasurementParams, MeasurementStream};
use pursuit_sim::target_law::TargetLaw;
use serde::Serialize;

/// Record a duration `[s]` (negative as 0).
fn add_seconds(h: &mut LatencyHistogram, seconds: f64) {
    h.record((seconds * 1e9).max(0.0) as u64);
}

/// The summary of a timing histogram.
fn dist(h: &LatencyHistogram) -> Dist {
    Dist {
        p50_us: h.quantile_us(0.5),
        p99_us: h.quantile_us(0.99),
        max_us: h.max_us(),
        mean_us: h.mean_us(),
    }
}

/// A bound live controller (socket open, threads not yet started).
pub struct Live {
    cfg: LiveConfig,
    socket: UdpSocket,
}

struct Shared {
    commands_dropped: AtomicU64,
}

/// Counters of the receiver thread.
#[derive(Default)]
struct RxShared {
    lines: AtomicU64,
    malformed: AtomicU64,
    overflow: AtomicU64,
    done: AtomicBool,
}

/// Measurement lines received over UDP on a thread of their own, handed to the control loop
/// through a bounded queue (allocated at start-up: taking a measurement allocates nothing).
/// Each is stamped with its arrival on the loop's clock (seconds since `epoch`); its `t` maps
/// to that clock as the [`ClockMode`] says. Malformed lines are counted and logged to stderr
/// (the first 20, then every 100th), never fatal.
pub struct MeasurementReceiver {
    rx: Receiver<Measurement>,
    shared: Arc<RxShared>,
    thread: Option<thread::JoinHandle<()>>,
}

/// What the receiver counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ReceiverCounters {
    /// Lines received.
    pub lines: u64,
    /// Lines that were not a valid measurement.
    pub malformed: u64,
    /// Measurements dropped because the queue was full.
    pub queue_overflow: u64,
}

impl MeasurementReceiver {
    /// Start receiving on `socket` (its read timeout bounds how long [`stop`](Self::stop)
    /// waits; one is set if it has none). `epoch`/`epoch_unix`: the loop's time zero on the
    /// monotonic and the UNIX clock. `future_tolerance` `[s]`: a `t` further in the future of
    /// the arrival is malformed (clocks not synchronised). `capacity`: queue length.
    pub fn spawn(
        socket: UdpSocket,
        epoch: Instant,
        epoch_unix: f64,
        clock: ClockMode,
        future_tolerance: f64,
        capacity: usize,
    ) -> std::io::Result<MeasurementReceiver> {
        if socket.read_timeout()?.is_none() {
            socket.set_read_timeout(Some(Duration::from_millis(50)))?;
        }
        let (tx, rx) = sync_channel::<Measurement>(capacity.max(1));
        let shared = Arc::new(RxShared::default());
        let thread = {
            let shared = Arc::clone(&shared);
            thread::Builder::new()
                .name("measurements-rx".into())
                .spawn(move || {
                    receive(
                        socket,
                        tx,
                        &shared,
                        epoch,
                        epoch_unix,
                        clock,
                        future_tolerance,
                    )
                })?
        };
        Ok(MeasurementReceiver {
            rx,
            shared,
            thread: Some(thread),
        })
    }

    /// The next queued measurement, if any (allocation-free).
    pub fn try_recv(&self) -> Option<Measurement> {
        self.rx.try_recv().ok()
    }

    /// The counters so far.
    pub fn counters(&self) -> ReceiverCounters {
        ReceiverCounters {
            lines: self.shared.lines.load(Ordering::Relaxed),
            malformed: self.shared.malformed.load(Ordering::Relaxed),
            queue_overflow: self.shared.overflow.load(Ordering::Relaxed),
        }
    }

    /// Stop the thread and wait for it; returns the final counters.
    pub fn stop(mut self) -> ReceiverCounters {
        self.shutdown();
        self.counters()
    }

    fn shutdown(&mut self) {
        self.shared.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for MeasurementReceiver {
    fn drop(&mut self) {
        self.shutdown();
    }
}

enum OutMsg {
    Command {
        tick: u64,
        t: f64,
        n: usize,
        q: [f64; MAX_DOF],
        qd: [f64; MAX_DOF],
        phase: Phase,
    },
    Stats(TimingStats),
}

/// UNIX time now `[s]`.
pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Try to make the calling thread SCHED_FIFO at `priority` (Linux); false if not permitted.
fn set_rt_priority(priority: i32) -> bool {
    realtime(priority).is_ok()
}

pub use crate::host::realtime;

/// The shortest live controller period `[s]`: below it a general-purpose host cannot keep
/// the loop (every tick missed; `pursuit rt-check` measures this host's wake-up latency),
/// and the run's duration, counted in ticks, would stretch without bound.
pub const MIN_LIVE_PERIOD: f64 = 1e-4;

/// The longest live controller period `[s]`.
pub const MAX_LIVE_PERIOD: f64 = 1.0;

impl Live {
    /// Validate `cfg` and bind the measurement socket at `listen` (port 0: any free port).
    pub fn bind(cfg: LiveConfig, listen: SocketAddr) -> Result<Live, LiveError> {
        let n = cfg.model.nq();
        if !(cfg.period > 0.0 && cfg.period.is_finite()) {
            return Err(LiveError::Config(format!(
                "--period: must be positive, got {}",
                cfg.period
            )));
        }
        if !(MIN_LIVE_PERIOD..=MAX_LIVE_PERIOD).contains(&cfg.period) {
            return Err(LiveError::Config(format!(
                "--period: {} s is outside [{}, {MAX_LIVE_PERIOD}] s (below 0.1 ms a \
                 general-purpose host misses every tick)",
                num(cfg.period),
                num(MIN_LIVE_PERIOD)
            )));
        }
        if cfg.q0.len() != n || cfg.qd0.len() != n {
            return Err(LiveError::Config(format!(
                "initial state: expected {n} joint values"
            )));
        }
        if cfg.delay > MAX_LIVE_DELAY {
            return Err(LiveError::Config(format!(
                "delay of {} ticks exceeds the supported {MAX_LIVE_DELAY}",
                cfg.delay
            )));
        }
        if let Some(d) = cfg.duration {
            if !(d > 0.0 && d.is_finite()) {
                return Err(LiveError::Config(format!(
                    "--duration: must be positive, got {d}"
                )));
            }
        }
        let ctrl = PursuitController::new(&cfg.model, cfg.controller);
        Tracker::new(ctrl, cfg.tracking).map_err(|e| LiveError::Config(e.to_string()))?;
        let socket = UdpSocket::bind(listen)?;
        socket.set_read_timeout(Some(Duration::from_millis(20)))?;
        Ok(Live { cfg, socket })
    }

    /// The address the measurement socket is bound to.
    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Run until `stop` is set (then bring the robot to rest), `duration` has passed (the same)
    /// or the robot is at rest after a loss.
    pub fn run(self, stop: &AtomicBool) -> Result<LiveReport, LiveError> {
        let Live { cfg, socket } = self;
        let h = cfg.period;
        let shared = Arc::new(Shared {
            commands_dropped: AtomicU64::new(0),
        });
        if let Some(cpu) = cfg.cpu {
            crate::host::pin_to_cpu(cpu).map_err(LiveError::Config)?;
        }
        let rt_applied = cfg.rt_priority.is_some_and(set_rt_priority);

        // Set-up: everything the loop needs, allocated now.
        let mut core = LiveCore::new(&cfg)?;
        let (mut records, mut measurements) = recorders(&cfg);
        let mut timing = LoopTiming::new(h);

        let (out_tx, out_rx) = sync_channel::<OutMsg>(4096);
        let epoch = Instant::now();
        let epoch_unix = unix_now();

        let receiver = MeasurementReceiver::spawn(
            socket.try_clone()?,
            epoch,
            epoch_unix,
            cfg.clock,
            cfg.future_tolerance,
            1024,
        )?;
        let writer = spawn_writer(out_rx, &cfg, &shared)?;

        let mut next_stats = cfg.stats_every.unwrap_or(f64::INFINITY);
        loop {
            let (k, t) = (core.next_tick(), core.next_t());
            let (start, lateness) = timing.start_tick(epoch + Duration::from_secs_f64(t));

            if stop.load(Ordering::Relaxed) {
                core.request_stop();
            }
            while let Some(m) = receiver.try_recv() {
                core.measurement(&m);
                if measurements.len() < measurements.capacity() {
                    measurements.push((k, m));
                }
            }
            let tick = core.tick();
            let msg = OutMsg::Command {
                tick: k,
                t,
                n: tick.n,
                q: tick.command.0,
                qd: tick.command.1,
                phase: tick.phase,
            };
            if let Err(TrySendError::Full(_)) = out_tx.try_send(msg) {
                shared.commands_dropped.fetch_add(1, Ordering::Relaxed);
            }
            let compute = timing.end_tick(start);
            if records.len() < records.capacity() {
                records.push(TickRecord {
                    t,
                    lateness,
                    compute,
                    tool: core.tool_position(&tick),
                    estimate: tick.estimate,
                    phase: tick.phase,
                });
            }
            if t >= next_stats {
                next_stats += cfg.stats_every.unwrap_or(f64::INFINITY);
                let _ = out_tx.try_send(OutMsg::Stats(timing.snapshot()));
            }
            if tick.done {
                break;
            }
        }
        drop(out_tx);
        let rx_counters = receiver.stop();
        let _ = writer.join();

        let timing = timing.snapshot();
        let counters: Counters = core.tracking().estimator.counters();
        Ok(LiveReport {
            timing,
            epoch_unix_s: epoch_unix,
            lines: rx_counters.lines,
            malformed: rx_counters.malformed,
            queue_overflow: rx_counters.queue_overflow,
            measurements_used: counters.accepted,
            rejected_measurements: counters.rejected,
            stale_measurements: counters.stale,
            commands_dropped: shared.commands_dropped.load(Ordering::Relaxed),
            target_lost: core.tracking().target_lost_at.is_some(),
            stop_reason: core.stop_reason().map(Into::into),
            ended_at_rest: core.at_rest(),
            rt_priority_applied: rt_applied,
            records,
            measurements,
        })
    }
}

/// The thread writing the commands (and statistics) out, never blocking the loop.
fn spawn_writer(
    out_rx: Receiver<OutMsg>,
    cfg: &LiveConfig,
    shared: &Arc<Shared>,
) -> std::io::Result<thread::JoinHandle<()>> {
    let shared = Arc::clone(shared);
    let out = cfg.out.clone();
    thread::Builder::new()
        .name("live-out".into())
        .spawn(move || write_out(out_rx, out, &shared))
}

/// What `record` keeps, with capacities fixed at set-up: the ticks (up to ten minutes and the
/// stop) and the measurements.
fn recorders(cfg: &LiveConfig) -> (Vec<TickRecord>, Vec<(u64, Measurement)>) {
    let max_ticks_recorded = if cfg.record {
        let d = cfg.duration.unwrap_or(600.0).min(600.0) + cfg.stop_timeout + 1.0;
        (d / cfg.period).ceil() as usize
    } else {
        0
    };
    let records: Vec<TickRecord> = Vec::with_capacity(max_ticks_recorded);
    let measurements: Vec<(u64, Measurement)> = Vec::with_capacity(if cfg.record {
        max_ticks_recorded / 2
    } else {
        0
    });
    (records, measurements)
}

/// The loop's timing: lateness, period jitter and compute time of every tick (allocated at
/// set-up).
struct LoopTiming {
    /// The period `[s]`.
    h: f64,
    lateness: LatencyHistogram,
    jitter: LatencyHistogram,
    compute: LatencyHistogram,
    stats: TimingStats,
    prev_start: Option<Instant>,
}

impl LoopTiming {
    fn new(h: f64) -> LoopTiming {
        LoopTiming {
            h,
            lateness: LatencyHistogram::new(100_000, u64::MAX),
            jitter: LatencyHistogram::new(100_000, u64::MAX),
            compute: LatencyHistogram::new(100_000, u64::MAX),
            stats: TimingStats {
                period_s: h,
                ..TimingStats::default()
            },
            prev_start: None,
        }
    }

    /// Sleep until the tick's `deadline`; the tick's start and lateness `[s]` (recorded, with
    /// the period's jitter).
    fn start_tick(&mut self, deadline: Instant) -> (Instant, f64) {
        let now = Instant::now();
        if now < deadline {
            thread::sleep(deadline - now);
        }
        let start = Instant::now();
        let lateness = start.saturating_duration_since(deadline).as_secs_f64();
        add_seconds(&mut self.lateness, lateness);
        if lateness > self.h {
            self.stats.missed_ticks += 1;
        }
        if let Some(p) = self.prev_start {
            add_seconds(
                &mut self.jitter,
                (start.duration_since(p).as_secs_f64() - self.h).abs(),
            );
        }
        self.prev_start = Some(start);
        (start, lateness)
    }

    /// The tick that began at `start` is done: its compute time `[s]` (recorded).
    fn end_tick(&mut self, start: Instant) -> f64 {
        let compute = start.elapsed().as_secs_f64();
        add_seconds(&mut self.compute, compute);
        if compute > self.h {
            self.stats.overruns += 1;
        }
        self.stats.ticks += 1;
        compute
    }

    /// The statistics with the distributions so far.
    fn snapshot(&mut self) -> TimingStats {
        self.stats.period_jitter = dist(&self.jitter);
        self.stats.lateness = dist(&self.lateness);
        self.stats.compute = dist(&self.compute);
        self.stats
    }
}

/// The receiver thread.
fn receive(
    socket: UdpSocket,
    tx: SyncSender<Measurement>,
    shared: &RxShared,
    epoch: Instant,
    epoch_unix: f64,
    clock: ClockMode,
    future_tolerance: f64,
) {
    let mut buf = vec![0u8; 65536];
    let mut logged = 0u64;
    let mut log = |what: &str, line: &[u8]| {
        let count = shared.malformed.fetch_add(1, Ordering::Relaxed) + 1;
        // The first 20, then every 100th: a flood of garbage does not flood stderr.
        if logged < 20 || count.is_multiple_of(100) {
            let text = String::from_utf8_lossy(&line[..line.len().min(120)]);
            eprintln!("live: malformed line #{count} ({what}): {text}");
            logged += 1;
        }
    };
    while !shared.done.load(Ordering::Relaxed) {
        let len = match socket.recv_from(&mut buf) {
            Ok((len, _)) => len,
            Err(e)
                if e.kind() == std::io::ErrorKind::WouldBlock
                    || e.kind() == std::io::ErrorKind::TimedOut =>
            {
                continue
            }
            Err(e) => {
                eprintln!("live: receive error: {e}");
                continue;
            }
        };
        let arrival = epoch.elapsed().as_secs_f64();
        for raw in buf[..len].split(|&b| b == b'\n') {
            let raw = raw.trim_ascii();
            if raw.is_empty() {
                continue;
            }
            shared.lines.fetch_add(1, Ordering::Relaxed);
            let stamped = parse_line(raw)
                .and_then(|l| stamp_line(l, arrival, epoch_unix, clock, future_tolerance));
            let m = match stamped {
                Ok(m) => m,
                Err(e) => {
                    log(&e, raw);
                    continue;
                }
            };
            if tx.try_send(m).is_err() {
                shared.overflow.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// The writer thread.
fn write_out(rx: Receiver<OutMsg>, out: CommandOut, shared: &Shared) {
    let udp = match &out {
        CommandOut::Udp(_) => UdpSocket::bind("0.0.0.0:0")
            .or_else(|_| UdpSocket::bind("[::]:0"))
            .ok(),
        _ => None,
    };
    let stdout = std::io::stdout();
    let mut buf: Vec<u8> = Vec::with_capacity(512);
    while let Ok(msg) = rx.recv() {
        match msg {
            OutMsg::Command {
                tick,
                t,
                n,
                q,
                qd,
                phase,
            } => {
                if matches!(out, CommandOut::None) {
                    continue;
                }
                buf.clear();
                let _ = write!(buf, "{{\"tick\":{tick},\"t\":{t:.6},\"q\":[");
                for (i, v) in q[..n].iter().enumerate() {
                    let _ = write!(buf, "{}{v:.9}", if i > 0 { "," } else { "" });
                }
                let _ = write!(buf, "],\"qd\":[");
                for (i, v) in qd[..n].iter().enumerate() {
                    let _ = write!(buf, "{}{v:.9}", if i > 0 { "," } else { "" });
                }
                let _ = writeln!(buf, "],\"phase\":\"{}\"}}", phase.as_str());
                let sent = match (&out, &udp) {
                    (CommandOut::Udp(addr), Some(s)) => s.send_to(&buf, addr).is_ok(),
                    (CommandOut::Stdout, _) => {
                        let mut lock = stdout.lock();
                        lock.write_all(&buf).and_then(|_| lock.flush()).is_ok()
                    }
                    _ => false,
                };
                if !sent {
                    shared.commands_dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
            OutMsg::Stats(s) => eprintln!("{}", format_stats(&s)),
        }
    }
}

/// What the test sender sends.
#[derive(Debug, Clone)]
pub struct SendConfig {
    /// The true target motion (sender time `τ`, seconds since the sender started).
    pub law: TargetLaw,
    /// Rate, latency (the sender sends each sample when it "arrives"), noise, dropouts, seed.
    pub measurement: MeasurementParams,
    /// Destination.
    pub to: SocketAddr,
    /// Send for this long `[s]`.
    pub duration: f64,
    /// Put `t` (UNIX time of the pose) in the lines; without it the receiver uses the arrival.
    pub with_time: bool,
    /// Every this many lines, send a malformed one instead (0 = never).
    pub garbage_every: u64,
    /// Polling interval of the stream `[s]` (the send-time resolution).
    pub poll: f64,
}

/// What the sender did.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct SendReport {
    /// Valid lines sent.
    pub sent: u64,
    /// Malformed lines sent.
    pub garbage: u64,
    /// UNIX time of the sender's `τ = 0` `[s]`.
    pub epoch_unix_s: f64,
}

/// Send measurements of `cfg.law` as JSON lines over UDP in real time (the test sender of
/// `pursuit live-send`). Sample `k` is taken at sender time `τ_k = start + k/rate` and sent when
/// the measurement model says it arrives (`τ_k` + latency + jitter), with `t` = the UNIX time of
/// `τ_k`.
pub fn send(cfg: &SendConfig, stop: &AtomicBool) -> Result<SendReport, LiveError> {
    let socket = UdpSocket::bind(if cfg.to.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    })?;
    let mut stream = MeasurementStream::new(cfg.measurement.clone())
        .map_err(|e| LiveError::Config(format!("[measurement] {e}")))?;
    let epoch = Instant::now();
    let epoch_unix = unix_now();
    let truth = |t: f64| cfg.law.sample(t);
    let mut report = SendReport {
        sent: 0,
        garbage: 0,
        epoch_unix_s: epoch_unix,
    };
    let poll = Duration::from_secs_f64(cfg.poll.max(1e-4));
    let mut next = epoch;
    let mut buf: Vec<u8> = Vec::with_capacity(256);
    while !stop.load(Ordering::Relaxed) {
        let tau = epoch.elapsed().as_secs_f64();
        if tau > cfg.duration {
            break;
        }
        while let Some(m) = stream.poll(tau, &truth) {
            buf.clear();
            let lines = report.sent + report.garbage + 1;
            if cfg.garbage_every > 0 && lines.is_multiple_of(cfg.garbage_every) {
                let _ = writeln!(buf, "{{\"t\": oops, \"p\": [1, 2]}}");
                report.garbage += 1;
            } else {
                write_line(&mut buf, &m, cfg.with_time.then_some(epoch_unix));
                report.sent += 1;
            }
            socket.send_to(&buf, cfg.to)?;
        }
        next += poll;
        let now = Instant::now();
        if next > now {
            thread::sleep(next - now);
        }
    }
    Ok(report)
}
