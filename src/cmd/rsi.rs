//! `pursuit rsi --listen ADDR:PORT --robot ROBOT --scenario FILE`: the external side of KUKA
//! RSI. A UDP server: each `<Rob>` datagram runs one cycle of `pursuit_sim::rsi_server` and is
//! answered from the same socket to the datagram's source; exits when the robot has been silent
//! for `--idle-timeout` s (or at a second Ctrl-C). See docs/rsi.md.

use std::io::ErrorKind;
use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use pursuit_core::rsi::{StartSource, TagNames};
use pursuit_core::{ChainSpec, Model};
use pursuit_rt::live::{unix_now, MeasurementReceiver, ReceiverCounters};
use pursuit_sim::latency::LatencyHistogram;
use pursuit_sim::rsi_server::{RsiServer, ServerOptions, ServerStats};
use pursuit_sim::scenario::{Mode, Scenario};
use serde::Serialize;

use super::{interrupts, parse_axis_values, realtime_options, write_json};

/// Tag-name dialect of the reply (must match the robot's ETHERNET configuration).
#[derive(Clone, Copy, ValueEnum)]
pub enum TagsKey {
    /// `<Sen Type="ImFree"><AK A1..A6/>` (ROS-Industrial's kuka_rsi_hw_interface).
    Ak,
    /// `<AKorr A1..A6/>` (KUKA's RSI 3 examples).
    Akorr,
}

impl TagsKey {
    pub fn tags(self) -> TagNames {
        match self {
            TagsKey::Ak => TagNames::kuka_rsi_hw_interface(),
            TagsKey::Akorr => TagNames::rsi3(),
        }
    }
}

/// The reply's names: a dialect, and overrides for ETHERNET configs that differ from it.
#[derive(Args, Clone)]
pub struct TagArgs {
    /// Tag-name dialect of the reply.
    #[arg(long, value_enum, default_value = "ak")]
    tags: TagsKey,
    /// The reply's `Type` attribute (the ETHERNET config's SENTYPE) [default: ImFree].
    #[arg(long, value_name = "NAME")]
    sen_type: Option<String>,
    /// The axis-correction element (the RECEIVE tags `NAME.A1`..) [default: of --tags].
    #[arg(long, value_name = "NAME")]
    axis_tag: Option<String>,
}

impl TagArgs {
    /// The tag names these options give.
    pub fn names(&self) -> Result<TagNames> {
        let mut t = self.tags.tags();
        if let Some(v) = &self.sen_type {
            t = t
                .with_sen_type(v)
                .map_err(|_| anyhow::anyhow!("--sen-type '{v}': not a valid attribute value (up to 32 printable ASCII characters, no quote, < or &)"))?;
        }
        if let Some(v) = &self.axis_tag {
            t = t.with_axis_corr(v).map_err(|_| {
                anyhow::anyhow!("--axis-tag '{v}': not a valid XML element name (1 to 32 letters, digits, _ - ., not starting with a digit)")
            })?;
        }
        Ok(t)
    }
}

#[derive(Args)]
pub struct RsiArgs {
    /// Address and UDP port to listen on (the robot's ETHERNET config: IP_NUMBER, PORT).
    #[arg(long, value_name = "ADDR:PORT")]
    listen: String,
    /// The robot (preset, URDF or DH table): must be the scenario's robot, six axes.
    #[arg(long)]
    robot: String,
    /// Tip link of the chain (URDF): must be the scenario's `[robot] tip` [default: the
    /// scenario's].
    #[arg(long, value_name = "LINK")]
    tip: Option<String>,
    /// Base link of the chain (URDF): must be the scenario's `[robot] base` [default: the
    /// scenario's].
    #[arg(long, value_name = "LINK")]
    base: Option<String>,
    /// Scenario: target law, controller (discrete, period = RSI cycle, hold = "position").
    #[arg(long)]
    scenario: PathBuf,
    /// Take the target from measurements received here instead of the scenario's law: JSON
    /// lines over UDP as for `pursuit live` (a camera, `pursuit live-send`).
    #[arg(long, value_name = "ADDR:PORT")]
    measurements: Option<String>,
    /// Clock of the measurements' `t` (with --measurements).
    #[arg(long, value_enum, default_value = "unix", requires = "measurements")]
    clock: super::live::ClockArg,
    /// Write the run's statistics here (JSON).
    #[arg(long, value_name = "FILE")]
    stats_json: Option<PathBuf>,
    /// Write a per-cycle CSV here (IPOC, t, reply latency, AIPos, AK, |e|, phase), by a thread
    /// of its own: the cycle never waits for the disk (records are dropped, and counted, if
    /// it falls 4096 behind).
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Correction window around the start pose, ± per axis: one value or six [deg].
    #[arg(long, default_value = "90", value_name = "DEG[,..]")]
    window_deg: String,
    /// Exit after this long without a datagram once the robot has started sending [s].
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    idle_timeout: f64,
    /// Give up if no datagram arrives within this time after start [s] (0: wait forever).
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    first_timeout: f64,
    /// Deceleration of a smooth stop for joints whose model has no acceleration limit [deg/s²].
    #[arg(long, default_value_t = 100.0, value_name = "DEG/S2")]
    stop_decel: f64,
    #[command(flatten)]
    tags: TagArgs,
    /// An IPOC step of more than this starts a new RSI run: re-latch the start pose, correction
    /// from zero [ms] (0: never). Keep it above the controller's Timeout × cycle.
    #[arg(long, default_value_t = 500, value_name = "MS")]
    new_run_gap_ms: u64,
    /// Run the cycle at real-time priority (Linux SCHED_FIFO 1..=99, memory locked); a
    /// failure is a warning.
    #[arg(long, value_name = "N")]
    rt_priority: Option<i32>,
    /// Run the cycle only on this CPU (Linux); see `pursuit rt-check` for choosing one.
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
}

pub fn run(a: RsiArgs) -> Result<ExitCode> {
    let window = check_args(&a)?;
    let (scenario, robot) = scenario_and_robot(&a)?;
    let opts = ServerOptions {
        tags: a.tags.names()?,
        window_deg: window,
        stop_decel: a.stop_decel.to_radians(),
        new_run_gap_ms: a.new_run_gap_ms,
    };
    let mut server = match a.measurements {
        Some(_) => RsiServer::with_live_measurements(&scenario, &opts),
        None => RsiServer::new(&scenario, &opts),
    }
    .with_context(|| format!("{}", a.scenario.display()))?;
    let socket = UdpSocket::bind(&a.listen)
        .with_context(|| format!("--listen {}: cannot bind", a.listen))?;
    let local = socket.local_addr()?;
    let meas_socket = match &a.measurements {
        Some(addr) => Some(
            UdpSocket::bind(addr).with_context(|| format!("--measurements {addr}: cannot bind"))?,
        ),
        None => None,
    };
    let meas_local = meas_socket.as_ref().map(|s| s.local_addr()).transpose()?;
    let interrupts = interrupts()?;
    realtime_options("pursuit rsi", a.cpu, a.rt_priority)?;
    // Poll often enough to see Ctrl-C and the idle timeout; a datagram wakes us at once.
    let poll = Duration::from_secs_f64(a.idle_timeout.min(0.05));
    socket.set_read_timeout(Some(poll))?;
    let target_from = match meas_local {
        Some(m) => format!("measurements on udp {m} (JSON lines)"),
        None => format!("scenario {}", a.scenario.display()),
    };
    eprintln!(
        "pursuit rsi: listening on udp {local} for {} ({}), target from {target_from}",
        robot.name, a.robot,
    );
    // Time zero of the server's clock: measurements are stamped on it as they arrive.
    let epoch = Instant::now();
    let receiver = match meas_socket {
        Some(s) => Some(MeasurementReceiver::spawn(
            s,
            epoch,
            unix_now(),
            a.clock.mode(),
            0.05,
            1024,
        )?),
        None => None,
    };

    let (log_tx, log_thread) = match &a.log {
        Some(path) => {
            let file = std::fs::File::create(path)
                .with_context(|| format!("--log {}: cannot create", path.display()))?;
            let (tx, rx) = std::sync::mpsc::sync_channel::<LogRecord>(4096);
            let thread = std::thread::Builder::new()
                .name("rsi-log".into())
                .spawn(move || write_log(file, rx))?;
            (Some(tx), Some(thread))
        }
        None => (None, None),
    };
    let mut log_dropped = 0u64;
    let stamped = stamp::enable(&socket);
    let mut from_arrival = LatencyHistogram::new(50_000, (period_s(&scenario) * 1e9) as u64);
    let mut buf = [0u8; 65536];
    let started = Instant::now();
    let mut last_rx: Option<Instant> = None;
    let mut send_errors = 0u64;
    let mut recv_errors = 0u64;
    let mut stop_seen = false;
    let mut said = Said::default();
    let exit = loop {
        let sigints = interrupts.load(Ordering::Relaxed);
        if sigints >= 1 && !stop_seen {
            stop_seen = true;
            server.request_stop();
            if last_rx.is_none() {
                break "interrupted before the first datagram";
            }
            eprintln!(
                "pursuit rsi: stop requested (Ctrl-C or SIGTERM): stopping smoothly (again to \
                 exit now)"
            );
        }
        if sigints >= 2 {
            break "interrupted";
        }
        match stamp::recv_from(&socket, &mut buf, stamped) {
            Ok((n, from, waited_ns)) => {
                let t_rx = Instant::now();
                last_rx = Some(t_rx);
                if let Some(r) = &receiver {
                    while let Some(m) = r.try_recv() {
                        server.on_measurement(&m);
                    }
                }
                let now = t_rx.duration_since(epoch).as_secs_f64();
                let sent = server
                    .on_datagram_at(&buf[..n], now)
                    .map(|reply| socket.send_to(reply, from));
                match sent {
                    Some(Ok(_)) => {
                        let ns = t_rx.elapsed().as_nanos() as u64;
                        server.record_latency(ns);
                        if let Some(tx) = &log_tx {
                            if let Some(rec) = LogRecord::of(&server, ns) {
                                if tx.try_send(rec).is_err() {
                                    log_dropped += 1;
                                }
                            }
                        }
                        if let Some(w) = waited_ns {
                            from_arrival.record(w + ns);
                        }
                    }
                    Some(Err(_)) => send_errors += 1,
                    None => {}
                }
                said.after_datagram(&server, &scenario, from);
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            // ICMP errors from an earlier send (e.g. the robot's port closed) and the like.
            Err(_) => recv_errors += 1,
        }
        match last_rx {
            Some(t) if t.elapsed().as_secs_f64() > a.idle_timeout => {
                break "the robot stopped sending";
            }
            None if a.first_timeout > 0.0 && started.elapsed().as_secs_f64() > a.first_timeout => {
                break "no datagram within --first-timeout";
            }
            _ => {}
        }
    };

    let rx_counters = receiver.map(MeasurementReceiver::stop);
    drop(log_tx);
    if let Some(t) = log_thread {
        match t.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => eprintln!("pursuit rsi: --log: write failed: {e}"),
            Err(_) => eprintln!("pursuit rsi: --log: the writer thread failed"),
        }
    }
    if log_dropped > 0 {
        eprintln!("pursuit rsi: --log: {log_dropped} records dropped (the disk fell behind)");
    }
    let end = SessionEnd {
        exit,
        stamped,
        from_arrival: &from_arrival,
        rx_counters,
        log_dropped: a.log.is_some().then_some(log_dropped),
        send_errors,
        recv_errors,
        listen: local.to_string(),
    };
    report(&server, &end, a.stats_json.as_deref())?;
    // A run that never started is a failure, whatever ended the wait.
    if server.session().stats().runs == 0 {
        eprintln!(
            "pursuit rsi: no RSI run started ({exit}; {} datagrams, none usable)",
            server.session().stats().datagrams
        );
        return Ok(ExitCode::from(1));
    }
    Ok(ExitCode::SUCCESS)
}

/// The options that need more than their type: timeouts, the stop deceleration, the window.
fn check_args(a: &RsiArgs) -> Result<[f64; 6]> {
    if !(a.idle_timeout > 0.0 && a.idle_timeout.is_finite()) {
        bail!(
            "--idle-timeout: must be positive and finite, got {}",
            a.idle_timeout
        );
    }
    if !(a.first_timeout >= 0.0 && a.first_timeout.is_finite()) {
        bail!(
            "--first-timeout: must be >= 0 (0 = forever), got {}",
            a.first_timeout
        );
    }
    // At most the models' largest joint acceleration (10⁴ rad/s²), in deg/s².
    let max_decel = pursuit_core::model::MAX_JOINT_ACCEL.to_degrees();
    if !(a.stop_decel > 0.0 && a.stop_decel <= max_decel) {
        bail!(
            "--stop-decel: must be in (0, {max_decel:.0}] deg/s², got {}",
            a.stop_decel
        );
    }
    let window = parse_axis_values(&a.window_deg, "--window-deg")?;
    if window.iter().any(|w| !(*w > 0.0 && *w <= 360.0)) {
        bail!("--window-deg: values must be in (0, 360] deg");
    }
    Ok(window)
}

/// The scenario and the `--robot` it must agree with (chain, tip, base, joints).
fn scenario_and_robot(a: &RsiArgs) -> Result<(Scenario, Model)> {
    let scenario = load_for_rsi(&a.scenario)?;
    // Without --tip/--base, the scenario's chain: the robot must be the same one.
    let spec = ChainSpec {
        tip: a
            .tip
            .clone()
            .or_else(|| Some(scenario.model.tip_link.clone())),
        base: a
            .base
            .clone()
            .or_else(|| Some(scenario.model.base_link.clone())),
        ..ChainSpec::default()
    };
    let robot = Model::load(&a.robot, &spec).with_context(|| {
        let mut what = format!("--robot {}", a.robot);
        if let Some(t) = &a.tip {
            what.push_str(&format!(" --tip {t}"));
        }
        if let Some(b) = &a.base {
            what.push_str(&format!(" --base {b}"));
        }
        what
    })?;
    if let Some(base) = &a.base {
        if robot.base_link != scenario.model.base_link {
            bail!(
                "--base {base}: {} starts the chain at '{}' ([robot] base); give the same base",
                a.scenario.display(),
                scenario.model.base_link
            );
        }
    }
    super::tell_tip(&scenario.model);
    if let Some(tip) = &a.tip {
        if robot.tip_link != scenario.model.tip_link {
            bail!(
                "--tip {tip}: {} ends the chain at '{}' ([robot] tip); give the same tip",
                a.scenario.display(),
                scenario.model.tip_link
            );
        }
    }
    let same = robot.name == scenario.model.name
        && robot.nq() == scenario.model.nq()
        && robot
            .joints()
            .iter()
            .zip(scenario.model.joints())
            .all(|(x, y)| x.name == y.name);
    if !same {
        bail!(
            "--robot {} ({}, {} joints) is not the robot of {} ({}, {} joints)",
            a.robot,
            robot.name,
            robot.nq(),
            a.scenario.display(),
            scenario.model.name,
            scenario.model.nq()
        );
    }
    Ok((scenario, robot))
}

/// What has been said on stderr during the session (each said once, as it happens).
#[derive(Default)]
struct Said {
    announced: u64,
    announced_stop: bool,
    warned_unusable: bool,
    announced_step: bool,
}

impl Said {
    /// After a datagram: a new run's start pose, the IPOC step, unusable datagrams, a stop.
    fn after_datagram(
        &mut self,
        server: &RsiServer,
        scenario: &Scenario,
        from: std::net::SocketAddr,
    ) {
        let runs = server.session().stats().runs;
        if runs > self.announced {
            if let Some(s) = server.session().start_deg() {
                self.announced = runs;
                let which = if runs > 1 {
                    format!("new RSI run (#{runs}), ")
                } else {
                    String::new()
                };
                let source = match server.session().start_source() {
                    Some(StartSource::AIPos) => {
                        " from AIPos (the datagrams carry no ASPos: corrections are \
                         relative to the measured pose)"
                    }
                    _ => " from ASPos",
                };
                eprintln!(
                    "pursuit rsi: robot {from}: {which}start pose latched{source} [{}] deg",
                    fmt_deg(&s)
                );
                self.announced_stop = false;
            }
        }
        // Datagrams arrive but none is usable: say so at once, not at exit.
        let st = server.session().stats();
        if !self.announced_step && st.ipoc_units_per_cycle > 0 {
            self.announced_step = true;
            let cycle_ms = (period_s(scenario) * 1e3).round() as u64;
            let u = st.ipoc_units_per_cycle;
            if u == 1 && cycle_ms > 1 {
                eprintln!(
                    "pursuit rsi: IPOC steps by 1 per cycle (a cycle counter, as on a KR C2 \
                     and the public simulators): timing the law at {cycle_ms} ms per step"
                );
            } else if st.ipoc_step_mismatch {
                eprintln!(
                    "pursuit rsi: WARNING: IPOC steps by {u} ms but the scenario's period \
                     (--cycle) is {cycle_ms} ms: the robot's interpolation cycle is {u} ms; \
                     the law is timed by the IPOC, the controller gains assume {cycle_ms} ms \
                     (set [controller] period = {:.3})",
                    u as f64 * 1e-3
                );
            }
        }
        if !self.warned_unusable && st.runs == 0 && st.datagrams >= UNUSABLE_WARN_AFTER {
            self.warned_unusable = true;
            eprintln!(
                "pursuit rsi: WARNING: {} datagrams from {from} and none usable (the \
                 last: {}); the robot is held with zero correction. Check the \
                 ETHERNET configuration's names (--tags, --axis-tag, --sen-type) and \
                 that it sends AIPos",
                st.datagrams,
                server
                    .session()
                    .last_error()
                    .map_or("?".to_string(), |e| e.to_string())
            );
        }
        if !self.announced_stop {
            if let Some(cause) = server.stop_cause() {
                self.announced_stop = true;
                eprintln!(
                    "pursuit rsi: {}: ramping to a stop, then holding",
                    cause.as_str()
                );
            }
        }
    }
}

/// How a session ended, for [`report`].
struct SessionEnd<'a> {
    exit: &'static str,
    stamped: bool,
    from_arrival: &'a LatencyHistogram,
    rx_counters: Option<ReceiverCounters>,
    log_dropped: Option<u64>,
    send_errors: u64,
    recv_errors: u64,
    listen: String,
}

/// The `--stats-json` report: the server's statistics and the session's own figures.
#[derive(Serialize)]
struct StatsJson<'a> {
    #[serde(flatten)]
    server: &'a ServerStats,
    #[serde(skip_serializing_if = "Option::is_none")]
    arrival_to_send_p50_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    arrival_to_send_p99_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    arrival_to_send_max_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    late_from_arrival: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    measurement_lines: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    malformed_measurement_lines: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    measurement_queue_overflow: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    log_records_dropped: Option<u64>,
    exit_reason: &'a str,
    send_errors: u64,
    recv_errors: u64,
    listen: &'a str,
}

/// The closing lines on stderr and `--stats-json`.
fn report(
    server: &RsiServer,
    end: &SessionEnd,
    stats_json: Option<&std::path::Path>,
) -> Result<()> {
    let stats = server.stats();
    eprintln!(
        "pursuit rsi: {}: {} cycles, {} late replies, {} malformed, {} rejected (out of \
         range); reply latency p50 {:.0} us, p99 {:.0} us, max {:.0} us; robot Delay {}",
        end.exit,
        stats.cycles,
        stats.late_replies,
        stats.malformed,
        stats.rejected_datagrams,
        stats.reply_latency_p50_us,
        stats.reply_latency_p99_us,
        stats.reply_latency_max_us,
        stats.robot_delay
    );
    if stats.tracked_cycles > 0 {
        eprintln!(
            "pursuit rsi: tracking |e| rms {:.3e} m, max {:.3e} m, final {:.3e} m, settled {}",
            stats.error_rms_m,
            stats.error_max_m,
            stats.error_final_m,
            stats
                .settle_time_s
                .map_or("never".into(), |s| format!("at {s:.3} s"))
        );
    }
    if let Some(used) = stats.measurements_used {
        let lines = end.rx_counters.map_or(String::new(), |c| {
            format!(
                "; {} lines received, {} malformed, {} dropped (queue full)",
                c.lines, c.malformed, c.queue_overflow
            )
        });
        eprintln!(
            "pursuit rsi: measurements used {used}, rejected {}{lines}",
            stats.measurements_rejected.unwrap_or(0)
        );
    }
    if end.stamped {
        eprintln!(
            "pursuit rsi: from the kernel's arrival time stamp to send: p50 {:.0} us, p99 {:.0} \
             us, max {:.0} us, {} later than the cycle",
            end.from_arrival.quantile_us(0.5),
            end.from_arrival.quantile_us(0.99),
            end.from_arrival.max_us(),
            end.from_arrival.late()
        );
    }
    if let Some(path) = stats_json {
        let arrival = |v: f64| end.stamped.then_some(v);
        let v = StatsJson {
            server: &stats,
            arrival_to_send_p50_us: arrival(end.from_arrival.quantile_us(0.5)),
            arrival_to_send_p99_us: arrival(end.from_arrival.quantile_us(0.99)),
            arrival_to_send_max_us: arrival(end.from_arrival.max_us()),
            late_from_arrival: end.stamped.then(|| end.from_arrival.late()),
            measurement_lines: end.rx_counters.map(|c| c.lines),
            malformed_measurement_lines: end.rx_counters.map(|c| c.malformed),
            measurement_queue_overflow: end.rx_counters.map(|c| c.queue_overflow),
            log_records_dropped: end.log_dropped,
            exit_reason: end.exit,
            send_errors: end.send_errors,
            recv_errors: end.recv_errors,
            listen: &end.listen,
        };
        write_json(path, &serde_json::to_value(&v)?)?;
    }
    Ok(())
}

/// Unusable datagrams (no run started) before the loud warning: 25 cycles, 0.1 s at 4 ms.
const UNUSABLE_WARN_AFTER: u64 = 25;

/// One cycle of `--log`.
struct LogRecord {
    ipoc: u64,
    t: f64,
    latency_ns: u64,
    aipos: [f64; 6],
    correction: [f64; 6],
    error_m: f64,
    phase: &'static str,
}

impl LogRecord {
    /// The record of the datagram just answered (none before the first well-formed one).
    fn of(server: &RsiServer, latency_ns: u64) -> Option<LogRecord> {
        let session = server.session();
        Some(LogRecord {
            ipoc: session.reply_ipoc()?,
            t: server.last_t(),
            latency_ns,
            aipos: session.frame()?.aipos.v,
            correction: session.correction_deg(),
            error_m: server.last_error_m().unwrap_or(f64::NAN),
            phase: server.phase_name(),
        })
    }
}

/// The `--log` writer thread: CSV rows until the channel closes.
fn write_log(file: std::fs::File, rx: std::sync::mpsc::Receiver<LogRecord>) -> std::io::Result<()> {
    use std::io::Write;
    let mut w = std::io::BufWriter::new(file);
    writeln!(
        w,
        "ipoc,t_s,reply_latency_us,a1,a2,a3,a4,a5,a6,ak1,ak2,ak3,ak4,ak5,ak6,error_m,phase"
    )?;
    while let Ok(r) = rx.recv() {
        write!(w, "{},{:.3},{:.1}", r.ipoc, r.t, r.latency_ns as f64 / 1e3)?;
        for v in r.aipos.iter().chain(&r.correction) {
            write!(w, ",{v:.6}")?;
        }
        if r.error_m.is_finite() {
            writeln!(w, ",{:.6e},{}", r.error_m, r.phase)?;
        } else {
            writeln!(w, ",,{}", r.phase)?;
        }
    }
    w.flush()
}

pub fn fmt_deg(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// What RSI implies for the controller and a scenario need not say: the 4 ms cycle, position
/// hold (the robot takes a position correction), q̇ by differencing `AIPos` (RSI sends
/// positions only).
const RSI_IMPLIES: [(&str, &str); 3] = [
    ("period", "0.004"),
    ("hold", "\"position\""),
    ("velocity", "\"difference\""),
];

/// Load the scenario with what RSI implies filled in where `[controller]` does not say it
/// (announced once); what it does say is kept, and a contradiction is refused by the server.
/// The keys are inserted after the `[controller]` header (or a new section at the end), and
/// error lines are mapped back to the file's own.
fn load_for_rsi(path: &std::path::Path) -> Result<Scenario> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(Scenario::from_file(path)?);
    };
    let Ok(table) = text.parse::<toml::Table>() else {
        return Ok(Scenario::from_file(path)?);
    };
    let given = table.get("controller").and_then(|c| c.as_table());
    // A continuous controller (period = 0) contradicts RSI: nothing to fill in, the server says
    // what to set.
    let continuous = given
        .and_then(|c| c.get("period"))
        .and_then(|p| p.as_float().or(p.as_integer().map(|i| i as f64)))
        .is_some_and(|p| p <= 0.0);
    if continuous {
        return Ok(Scenario::from_file(path)?);
    }
    let missing: Vec<String> = RSI_IMPLIES
        .iter()
        .filter(|(k, _)| given.is_none_or(|c| !c.contains_key(*k)))
        .map(|(k, v)| format!("{k} = {v}"))
        .collect();
    if missing.is_empty() {
        return Ok(Scenario::from_file(path)?);
    }
    let lines: Vec<&str> = text.lines().collect();
    let header = lines.iter().position(|l| l.trim() == "[controller]");
    let (edited, at, added) = match header {
        Some(h) => {
            let mut out: Vec<String> = lines[..=h].iter().map(|l| l.to_string()).collect();
            out.extend(missing.iter().cloned());
            out.extend(lines[h + 1..].iter().map(|l| l.to_string()));
            (out.join("\n") + "\n", h + 1, missing.len())
        }
        None => (
            format!("{text}\n[controller]\n{}\n", missing.join("\n")),
            usize::MAX,
            0,
        ),
    };
    let base_dir = path
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_default();
    let name = path
        .file_stem()
        .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
    let scenario = Scenario::from_str(
        &edited,
        &path.display().to_string(),
        &name,
        &pursuit_sim::scenario::LoadOptions { base_dir },
    )
    .map_err(|mut e| {
        if e.line > at {
            e.line -= added;
        }
        e
    })?;
    eprintln!(
        "pursuit rsi: RSI implies [controller] {} (not in {})",
        missing.join(", "),
        path.display()
    );
    Ok(scenario)
}

fn period_s(s: &Scenario) -> f64 {
    match s.mode {
        Mode::Discrete { period, .. } => period,
        Mode::Continuous => 0.004,
    }
}

/// Receiving with the kernel's arrival time stamp (Linux `SO_TIMESTAMPNS`), to see how long a
/// datagram waited before this process ran: the part of the reply latency that user-space
/// clocks cannot see (scheduling).
#[cfg(target_os = "linux")]
mod stamp {
    use std::io;
    use std::mem::{size_of, zeroed};
    use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6, UdpSocket};
    use std::os::fd::AsRawFd;

    /// Ask the kernel for arrival time stamps; false if it refuses.
    pub fn enable(socket: &UdpSocket) -> bool {
        let on: libc::c_int = 1;
        // SAFETY: a valid socket and a pointer to a c_int of the given size.
        unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_TIMESTAMPNS,
                (&on as *const libc::c_int).cast(),
                size_of::<libc::c_int>() as libc::socklen_t,
            ) == 0
        }
    }

    /// `recv_from`, plus how long the datagram had been waiting `[ns]` if it was stamped.
    pub fn recv_from(
        socket: &UdpSocket,
        buf: &mut [u8],
        stamped: bool,
    ) -> io::Result<(usize, SocketAddr, Option<u64>)> {
        if !stamped {
            return socket.recv_from(buf).map(|(n, a)| (n, a, None));
        }
        // SAFETY: every pointer in `msg` refers to a local that outlives the call, with its
        // true size; the control messages are walked with the libc macros within
        // `msg_controllen`, and the time stamp is read unaligned.
        unsafe {
            let mut addr: libc::sockaddr_storage = zeroed();
            let mut iov = libc::iovec {
                iov_base: buf.as_mut_ptr().cast(),
                iov_len: buf.len(),
            };
            let mut control = [0u64; 16];
            let mut msg: libc::msghdr = zeroed();
            msg.msg_name = (&mut addr as *mut libc::sockaddr_storage).cast();
            msg.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            msg.msg_iov = &mut iov;
            msg.msg_iovlen = 1;
            msg.msg_control = control.as_mut_ptr().cast();
            msg.msg_controllen = size_of::<[u64; 16]>() as _;
            let n = libc::recvmsg(socket.as_raw_fd(), &mut msg, 0);
            if n < 0 {
                return Err(io::Error::last_os_error());
            }
            let mut now: libc::timespec = zeroed();
            libc::clock_gettime(libc::CLOCK_REALTIME, &mut now);
            let mut waited = None;
            let mut c = libc::CMSG_FIRSTHDR(&msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                    let ts: libc::timespec =
                        std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>());
                    let d = (now.tv_sec - ts.tv_sec) as i128 * 1_000_000_000
                        + (now.tv_nsec - ts.tv_nsec) as i128;
                    waited = Some(d.clamp(0, u64::MAX as i128) as u64);
                }
                c = libc::CMSG_NXTHDR(&msg, c);
            }
            let from = match addr.ss_family as libc::c_int {
                libc::AF_INET => {
                    let a = &*(&addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>();
                    SocketAddr::V4(SocketAddrV4::new(
                        Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr)),
                        u16::from_be(a.sin_port),
                    ))
                }
                libc::AF_INET6 => {
                    let a = &*(&addr as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>();
                    SocketAddr::V6(SocketAddrV6::new(
                        Ipv6Addr::from(a.sin6_addr.s6_addr),
                        u16::from_be(a.sin6_port),
                        a.sin6_flowinfo,
                        a.sin6_scope_id,
                    ))
                }
                _ => return Err(io::Error::other("datagram from an unknown address family")),
            };
            Ok((n as usize, from, waited))
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod stamp {
    use std::io;
    use std::net::{SocketAddr, UdpSocket};

    pub fn enable(_socket: &UdpSocket) -> bool {
        false
    }

    pub fn recv_from(
        socket: &UdpSocket,
        buf: &mut [u8],
        _stamped: bool,
    ) -> io::Result<(usize, SocketAddr, Option<u64>)> {
        socket.recv_from(buf).map(|(n, a)| (n, a, None))
    }
}
