//! `pursuit rsi-sim --connect ADDR:PORT`: a simulated KUKA robot controller running RSI
//! (`pursuit_core::rsi::RobotControllerSim`) on a monotonic clock: a `<Rob>` datagram every
//! cycle, the replies applied through the servo drives, late or missing replies counted, and
//! RSI stopped after `--max-late` of them like the real controller. See docs/rsi.md.

use std::fs::File;
#[cfg(not(unix))]
use std::io::ErrorKind;
use std::io::{BufWriter, Write};
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use pursuit_core::control::drive::DriveParams;
use pursuit_core::rsi::{
    DatagramBuf, LateCounting, ReplyOutcome, RobotControllerSim, SimConfig, SimStatus,
    SimStopReason, MAX_PIPELINE_DELAY,
};
use pursuit_core::tomlx::num;
use pursuit_core::{ChainSpec, Model};
use pursuit_sim::latency::LatencyHistogram;
use pursuit_sim::scenario::{DRIVE_T_STEPS, MAX_DRIVE_T, MAX_DRIVE_ZETA};
use serde::Serialize;

use super::rsi::{fmt_deg, TagArgs};
use super::{interrupts, parse_axis_values, parse_values, realtime_options, write_json};

#[derive(Clone, Copy, ValueEnum)]
enum LateKey {
    /// Stop after --max-late late cycles in a row.
    Consecutive,
    /// Stop after --max-late late cycles in total.
    Total,
}

#[derive(Args)]
pub struct RsiSimArgs {
    /// The server (`pursuit rsi --listen`).
    #[arg(long, value_name = "ADDR:PORT")]
    connect: String,
    /// The robot (checks the start pose against its joint limits; six axes).
    #[arg(long, default_value = "kr30-3")]
    robot: String,
    /// Start pose A1..A6 [deg] (ASPos, and AIPos at rest).
    #[arg(
        long,
        default_value = "0,-90,90,0,90,0",
        value_name = "A1,..,A6",
        allow_hyphen_values = true
    )]
    start_deg: String,
    /// Servo time constant T of every axis [s] (0: ideal drives).
    #[arg(long = "T", default_value_t = 0.018, value_name = "S")]
    t: f64,
    /// Servo damping ratio ζ.
    #[arg(long, default_value_t = 0.55)]
    zeta: f64,
    /// Interpolation cycle [ms] (4: KR C4, 12: KR C2); the IPOC step.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=1000))]
    cycle_ms: u64,
    /// Cycles between a reply and the setpoint using it (1: applied at the next cycle).
    #[arg(long, default_value_t = 1)]
    delay_cycles: u32,
    /// Run this long, then stop sending [s] (default: until RSI stops or Ctrl-C).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// AXISCORR limits around the start pose, ± per axis: one value or six [deg].
    #[arg(long, default_value = "90", value_name = "DEG[,..]")]
    window_deg: String,
    /// A constant offset of the actual position (AIPos) from the commanded one, one value or
    /// six [deg]: a position servo's sag under gravity (e.g. 0,-0.6,-0.9,0,0,0).
    #[arg(
        long,
        default_value = "0",
        value_name = "DEG[,..]",
        allow_hyphen_values = true
    )]
    actual_offset_deg: String,
    /// Late replies after which RSI stops (the ETHERNET object's Timeout).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u32).range(1..))]
    max_late: u32,
    /// Send no ASPos (AIPos, Delay and IPOC only), as the public Ethernet configurations that
    /// never send the setpoint; the server then latches the first AIPos.
    #[arg(long)]
    no_aspos: bool,
    /// IPOC increment per cycle (0: the cycle in ms, as a KR C4 on RSI 3.x; 1: a cycle
    /// counter, as a KR C2 on RSI 2.3 and the public simulators).
    #[arg(long, default_value_t = 0, value_name = "N")]
    ipoc_step: u64,
    /// How late replies add up to the stop.
    #[arg(long, value_enum, default_value = "consecutive")]
    late_counting: LateKey,
    /// Names expected in the reply (must match the server's).
    #[command(flatten)]
    tags: TagArgs,
    /// Busy-wait the last part of each cycle for an accurate period [µs].
    #[arg(long, default_value_t = 100)]
    spin_us: u64,
    /// Write the run's statistics here (JSON).
    #[arg(long, value_name = "FILE")]
    stats_json: Option<PathBuf>,
    /// Write a CSV of t [s] (from the IPOC) and AIPos A1..A6 [deg] per cycle.
    #[arg(long, value_name = "FILE")]
    trace: Option<PathBuf>,
    /// Run the cycle at real-time priority (Linux SCHED_FIFO 1..=99, memory locked); a
    /// failure is a warning.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i32).range(1..=99))]
    rt_priority: Option<i32>,
    /// Run the cycle only on this CPU (Linux); see `pursuit rt-check` for choosing one.
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// Wait for each cycle's reply (up to --reply-timeout-ms) instead of ending the cycle at
    /// its deadline, so that the exchange is the same whatever the load on this machine: for
    /// tests and debugging (a real controller never waits). A reply that is not accepted
    /// (malformed, wrong names) ends its cycle as a late one, as on the robot.
    #[arg(long)]
    lockstep: bool,
    /// With --lockstep: a reply not in by then is missing [ms].
    #[arg(
        long,
        default_value_t = 2000,
        value_name = "MS",
        requires = "lockstep",
        value_parser = clap::value_parser!(u64).range(1..=60_000)
    )]
    reply_timeout_ms: u64,
    /// With --lockstep: send each cycle as soon as the previous reply is in, not on the
    /// --cycle-ms schedule (the IPOC still steps by the cycle).
    #[arg(long, requires = "lockstep")]
    no_pacing: bool,
}

pub fn run(a: RsiSimArgs) -> Result<ExitCode> {
    let cfg = sim_config(&a)?;
    let mut sim = RobotControllerSim::new(cfg).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (socket, target) = connect(&a)?;
    let mut trace = open_trace(&a)?;
    let interrupts = interrupts()?;
    realtime_options("pursuit rsi-sim", a.cpu, a.rt_priority)?;
    eprintln!(
        "pursuit rsi-sim: sending to udp {target} every {} ms from [{}] deg",
        a.cycle_ms,
        fmt_deg(&cfg.start_deg)
    );
    let figures = exchange(&a, &mut sim, &socket, trace.as_mut(), interrupts)?;
    if let Some(mut w) = trace {
        w.flush()?;
    }
    report(&a, &sim, &figures)
}

/// The robot controller the options describe, validated.
fn sim_config(a: &RsiSimArgs) -> Result<SimConfig> {
    let robot = Model::load(&a.robot, &ChainSpec::default())
        .with_context(|| format!("--robot {}", a.robot))?;
    if robot.nq() != 6 {
        bail!(
            "--robot {}: RSI drives six axes; {} has {} joints",
            a.robot,
            robot.name,
            robot.nq()
        );
    }
    let start = parse_values(&a.start_deg, "--start-deg")?;
    if start.len() != 6 {
        bail!(
            "--start-deg: expected 6 values (A1..A6), got {}",
            start.len()
        );
    }
    let mut start_deg = [0.0; 6];
    start_deg.copy_from_slice(&start);
    for (j, &d) in robot.joints().iter().zip(&start_deg) {
        if let Some([lo, hi]) = j.position_limits {
            if !(lo..=hi).contains(&d.to_radians()) {
                bail!(
                    "--start-deg: {} = {d} deg is outside its limits [{:.1}, {:.1}] deg",
                    j.name,
                    lo.to_degrees(),
                    hi.to_degrees()
                );
            }
        }
    }
    if a.delay_cycles > MAX_PIPELINE_DELAY {
        bail!("--delay-cycles: at most {MAX_PIPELINE_DELAY}");
    }
    if let Some(d) = a.duration {
        if !(d > 0.0 && d.is_finite()) {
            bail!("--duration: must be positive and finite, got {d}");
        }
    }
    let drive = if a.t == 0.0 {
        DriveParams::Ideal
    } else {
        // The scenario's physical ranges: T from 10 of the drive's integration steps (RK4 is
        // accurate there; it is unstable below T ≈ step/2.8) to 10 s, ζ ≤ 10.
        let t_min = DRIVE_T_STEPS * a.cycle_ms as f64 * 1e-3 / f64::from(drive_substeps(a));
        if a.t.is_finite() && a.t > 0.0 && !(t_min..=MAX_DRIVE_T).contains(&a.t) {
            bail!(
                "--T: {} s is outside [{}, {MAX_DRIVE_T}] s (0: ideal drives; at least \
                 {DRIVE_T_STEPS} integration steps of {} s)",
                num(a.t),
                num(t_min),
                num(t_min / DRIVE_T_STEPS)
            );
        }
        if a.zeta > MAX_DRIVE_ZETA {
            bail!("--zeta: {} is above {MAX_DRIVE_ZETA}", num(a.zeta));
        }
        DriveParams::servo2_uniform(a.t, a.zeta).map_err(|e| anyhow::anyhow!("--T/--zeta: {e}"))?
    };
    let window = parse_axis_values(&a.window_deg, "--window-deg")?;
    if window.iter().any(|w| !(*w > 0.0 && w.is_finite())) {
        bail!("--window-deg: values must be positive");
    }
    let actual_offset_deg = parse_axis_values(&a.actual_offset_deg, "--actual-offset-deg")?;
    let cfg = SimConfig {
        actual_offset_deg,
        tags: a.tags.names()?,
        cycle_ms: a.cycle_ms,
        start_deg,
        drive,
        window_lower_deg: window.map(|w| -w),
        window_upper_deg: window,
        max_late: a.max_late,
        late_counting: match a.late_counting {
            LateKey::Consecutive => LateCounting::Consecutive,
            LateKey::Total => LateCounting::Total,
        },
        pipeline_delay: a.delay_cycles,
        // 0.2 ms integration steps at 4 ms, like the offline simulation's default step.
        drive_substeps: drive_substeps(a),
        send_aspos: !a.no_aspos,
        ipoc_step: a.ipoc_step,
        ..SimConfig::default()
    };
    Ok(cfg)
}

/// The UDP socket, connected to the server.
fn connect(a: &RsiSimArgs) -> Result<(UdpSocket, SocketAddr)> {
    let target: SocketAddr = a
        .connect
        .to_socket_addrs()
        .with_context(|| format!("--connect {}: not an address", a.connect))?
        .next()
        .with_context(|| format!("--connect {}: not an address", a.connect))?;
    let bind = if target.is_ipv4() {
        "0.0.0.0:0"
    } else {
        "[::]:0"
    };
    let socket = UdpSocket::bind(bind).context("cannot open a UDP socket")?;
    socket
        .connect(target)
        .with_context(|| format!("--connect {}", a.connect))?;
    Ok((socket, target))
}

/// The `--trace` file, header written.
fn open_trace(a: &RsiSimArgs) -> Result<Option<BufWriter<File>>> {
    Ok(match &a.trace {
        Some(p) => {
            let f = File::create(p).with_context(|| format!("--trace {}", p.display()))?;
            let mut w = BufWriter::with_capacity(1 << 16, f);
            writeln!(w, "t,a1,a2,a3,a4,a5,a6,unix")?;
            Some(w)
        }
        None => None,
    })
}

/// What the exchange measured on this side.
struct Figures {
    /// Lateness of our own sends against the ideal deadline.
    lateness: LatencyHistogram,
    /// The robot-side round trip of accepted replies.
    rtt: LatencyHistogram,
    period_dev_max_ns: u64,
    send_errors: u64,
    overruns: u64,
    interrupted: bool,
    elapsed: f64,
}

/// The cycle's schedule: cycle k is due at `base + k·cycle`.
struct Schedule {
    base: Instant,
    cycle: Duration,
    /// Spin (instead of sleeping) this long before a deadline.
    spin: Duration,
}

/// After the send at `sent_at` of the cycle due at `deadline`: its lateness and period
/// deviation; returns the end of the cycle. When this process itself is late by more than a
/// quarter cycle (descheduled: the real controller never is), the schedule is shifted so that
/// the server still gets a whole cycle to answer; counted as an overrun.
fn after_send(
    a: &RsiSimArgs,
    deadline: Instant,
    sent_at: Instant,
    prev_send: Option<Instant>,
    sched: &mut Schedule,
    f: &mut Figures,
) -> Instant {
    let cycle = sched.cycle;
    let late_by = sent_at.saturating_duration_since(deadline);
    if !a.no_pacing {
        f.lateness.record(late_by.as_nanos() as u64);
    }
    let end = if a.lockstep {
        deadline + cycle
    } else if late_by > cycle / 4 {
        f.overruns += 1;
        sched.base += late_by;
        sent_at + cycle
    } else {
        deadline + cycle
    };
    if let Some(p) = prev_send {
        let dev = (sent_at - p).as_nanos().abs_diff(cycle.as_nanos()) as u64;
        f.period_dev_max_ns = f.period_dev_max_ns.max(dev);
    }
    end
}

/// One `--trace` row: the time, the actual axes [deg] and the Unix time.
fn write_trace(w: &mut BufWriter<File>, sim: &RobotControllerSim, ipoc_start: u64) -> Result<()> {
    let d = sim.actual_deg();
    let t = (sim.ipoc() - ipoc_start) as f64 * 1e-3;
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    writeln!(
        w,
        "{t:.3},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{unix:.6}",
        d[0], d[1], d[2], d[3], d[4], d[5]
    )?;
    Ok(())
}

/// Replies until the end of the cycle: wait for them until `spin` before it, spin to the end,
/// then take whatever is queued (it arrived before the deadline). If this process wakes up
/// late (it was not running: a real controller never is), the server gets that much more time,
/// up to a cycle, and the schedule shifts (an overrun).
fn take_replies(
    socket: &UdpSocket,
    buf: &mut [u8],
    sim: &mut RobotControllerSim,
    sent_at: Instant,
    mut end: Instant,
    sched: &mut Schedule,
    f: &mut Figures,
) {
    let (cycle, spin) = (sched.cycle, sched.spin);
    let tolerance = cycle / 8;
    loop {
        let now = Instant::now();
        let last = now + spin >= end;
        let wake = if last {
            wait_until(end, spin);
            end
        } else {
            end - spin
        };
        let got = recv_within(socket, buf, wake.saturating_duration_since(now));
        let overslept = Instant::now().saturating_duration_since(wake);
        match got {
            Some(Ok(n)) => {
                if sim.on_reply(&buf[..n]) == ReplyOutcome::Accepted {
                    f.rtt.record(sent_at.elapsed().as_nanos() as u64);
                }
                continue;
            }
            // Port unreachable (no server yet) and the like: the cycle just goes late.
            Some(Err(_)) => continue,
            None => {}
        }
        if overslept > tolerance {
            let grace = overslept.min(cycle);
            end = Instant::now() + grace;
            sched.base += overslept + grace;
            f.overruns += 1;
            continue;
        }
        if last {
            break;
        }
    }
}

/// One datagram a cycle to the server, replies taken as the robot controller takes them, until
/// the duration, an interrupt, or RSI stops.
fn exchange(
    a: &RsiSimArgs,
    sim: &mut RobotControllerSim,
    socket: &UdpSocket,
    mut trace: Option<&mut BufWriter<File>>,
    interrupts: &std::sync::atomic::AtomicU32,
) -> Result<Figures> {
    let cycle = Duration::from_millis(a.cycle_ms);
    let ipoc_start = sim.config().ipoc_start;
    let cycles_max = a
        .duration
        .map(|d| (d * 1000.0 / a.cycle_ms as f64).round() as u64);
    let spin = Duration::from_micros(a.spin_us);
    let (mut rob, mut buf) = (DatagramBuf::<2048>::new(), [0u8; 65536]);
    // Lateness of our own sends against the ideal deadline, and the robot-side round trip.
    let mut f = Figures {
        lateness: LatencyHistogram::new(50_000, u64::MAX),
        rtt: LatencyHistogram::new(50_000, cycle.as_nanos() as u64),
        period_dev_max_ns: 0,
        send_errors: 0,
        overruns: 0,
        interrupted: false,
        elapsed: 0.0,
    };
    let mut prev_send: Option<Instant> = None;
    let t0 = Instant::now();
    let mut sched = Schedule {
        base: t0,
        cycle,
        spin,
    };
    let mut k: u64 = 0;
    loop {
        if cycles_max.is_some_and(|m| k >= m) {
            break;
        }
        if interrupts.load(Ordering::Relaxed) > 0 {
            f.interrupted = true;
            break;
        }
        let deadline = sched.base + Duration::from_nanos(cycle.as_nanos() as u64 * k);
        if !a.no_pacing {
            wait_until(deadline, spin);
        }
        let bytes = match rob.fill(|b| sim.write_datagram(b)) {
            Ok(b) => b,
            Err(_) => break,
        };
        let sent_at = Instant::now();
        if socket.send(bytes).is_err() {
            f.send_errors += 1;
        }
        let end = after_send(a, deadline, sent_at, prev_send, &mut sched, &mut f);
        prev_send = Some(sent_at);
        if let Some(w) = trace.as_mut() {
            write_trace(w, sim, ipoc_start)?;
        }
        if a.lockstep {
            await_reply(
                socket,
                &mut buf,
                sim,
                sent_at,
                Duration::from_millis(a.reply_timeout_ms),
                |rtt_ns| f.rtt.record(rtt_ns),
            );
        } else {
            take_replies(socket, &mut buf, sim, sent_at, end, &mut sched, &mut f);
        }
        k += 1;
        if let SimStatus::Stopped(_) = sim.end_cycle() {
            break;
        }
    }
    f.elapsed = t0.elapsed().as_secs_f64();
    Ok(f)
}

/// The `--stats-json` report.
#[derive(Serialize)]
struct Stats {
    cycles: u64,
    accepted: u64,
    missing_replies: u64,
    late_replies: u64,
    malformed_replies: u64,
    duplicate_replies: u64,
    type_mismatch: u64,
    window_clamped: u64,
    stopped_after_late: Option<u64>,
    interrupted: bool,
    lockstep: bool,
    send_errors: u64,
    elapsed_s: f64,
    send_lateness_p50_us: f64,
    send_lateness_p99_us: f64,
    send_lateness_max_us: f64,
    period_jitter_max_us: f64,
    overruns: u64,
    round_trip_p50_us: f64,
    round_trip_p99_us: f64,
    round_trip_max_us: f64,
    final_deg: [f64; 6],
}

/// The closing line on stderr, `--stats-json`, and the exit code (1 if RSI stopped).
fn report(a: &RsiSimArgs, sim: &RobotControllerSim, f: &Figures) -> Result<ExitCode> {
    let (lateness, rtt, overruns, interrupted, elapsed) =
        (&f.lateness, &f.rtt, f.overruns, f.interrupted, f.elapsed);
    let s = *sim.stats();
    let stopped = match sim.status() {
        SimStatus::Running => None,
        SimStatus::Stopped(SimStopReason::LateReplies { count }) => Some(count),
    };
    eprintln!(
        "pursuit rsi-sim: {} cycles in {elapsed:.3} s, {} accepted, {} missing, {} late, {} \
         malformed; send lateness p99 {:.0} us, max {:.0} us ({overruns} overruns); round trip \
         p50 {:.0} us, p99 {:.0} us, max {:.0} us{}",
        s.cycles,
        s.accepted,
        s.late_total,
        s.stale,
        s.malformed,
        lateness.quantile_us(0.99),
        lateness.max_us(),
        rtt.quantile_us(0.5),
        rtt.quantile_us(0.99),
        rtt.max_us(),
        match stopped {
            Some(c) => format!("; RSI STOPPED after {c} late replies"),
            None if interrupted => "; interrupted".into(),
            None => String::new(),
        }
    );
    if let Some(path) = &a.stats_json {
        let v = Stats {
            cycles: s.cycles,
            accepted: s.accepted,
            missing_replies: s.late_total,
            late_replies: s.stale,
            malformed_replies: s.malformed,
            duplicate_replies: s.duplicates,
            type_mismatch: s.type_mismatch,
            window_clamped: s.window_clamped,
            stopped_after_late: stopped,
            interrupted,
            lockstep: a.lockstep,
            send_errors: f.send_errors,
            elapsed_s: elapsed,
            send_lateness_p50_us: lateness.quantile_us(0.5),
            send_lateness_p99_us: lateness.quantile_us(0.99),
            send_lateness_max_us: lateness.max_us(),
            period_jitter_max_us: f.period_dev_max_ns as f64 / 1000.0,
            overruns,
            round_trip_p50_us: rtt.quantile_us(0.5),
            round_trip_p99_us: rtt.quantile_us(0.99),
            round_trip_max_us: rtt.max_us(),
            final_deg: sim.actual_deg(),
        };
        write_json(path, &serde_json::to_value(&v)?)?;
    }
    Ok(if stopped.is_some() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// `--lockstep`: take replies until one ends the cycle (accepted, or refused as malformed) or
/// `timeout` after `sent_at` passes; stale replies and duplicates are counted by the simulator
/// and skipped. `on_accepted` gets the round trip [ns].
fn await_reply(
    socket: &UdpSocket,
    buf: &mut [u8],
    sim: &mut RobotControllerSim,
    sent_at: Instant,
    timeout: Duration,
    mut on_accepted: impl FnMut(u64),
) {
    let limit = sent_at + timeout;
    loop {
        let now = Instant::now();
        if now >= limit {
            return;
        }
        match recv_within(socket, buf, limit - now) {
            Some(Ok(n)) => match sim.on_reply(&buf[..n]) {
                ReplyOutcome::Accepted => {
                    on_accepted(sent_at.elapsed().as_nanos() as u64);
                    return;
                }
                ReplyOutcome::Malformed(_) | ReplyOutcome::Stopped => return,
                ReplyOutcome::Stale { .. } | ReplyOutcome::Duplicate => {}
            },
            // Port unreachable (no server yet): wait a little for it.
            Some(Err(_)) => std::thread::sleep(Duration::from_millis(1)),
            None => return,
        }
    }
}

/// Receive one datagram if one arrives within `timeout` (zero: only if one is queued). Uses
/// `ppoll`, whose timeout is precise (a socket's `SO_RCVTIMEO` is rounded to the kernel tick,
/// 4 ms at HZ = 250: a whole RSI cycle).
#[cfg(unix)]
fn recv_within(
    socket: &UdpSocket,
    buf: &mut [u8],
    timeout: Duration,
) -> Option<std::io::Result<usize>> {
    use std::os::fd::AsRawFd;
    let mut fd = libc::pollfd {
        fd: socket.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: `fd` is one valid pollfd and `ts` a valid timespec, both alive for the call;
    // no signal mask is passed.
    let ready = unsafe { libc::ppoll(&mut fd, 1, &ts, std::ptr::null()) };
    if ready <= 0 {
        return None;
    }
    // Readable (or an error is pending): recv returns at once.
    Some(socket.recv(buf))
}

/// Portable fallback: the socket's read timeout (coarser on some systems).
#[cfg(not(unix))]
fn recv_within(
    socket: &UdpSocket,
    buf: &mut [u8],
    timeout: Duration,
) -> Option<std::io::Result<usize>> {
    let r = if timeout.is_zero() {
        socket.set_nonblocking(true).and_then(|_| {
            let r = socket.recv(buf);
            socket.set_nonblocking(false).map(|_| r)
        })
    } else {
        socket
            .set_read_timeout(Some(timeout))
            .map(|_| socket.recv(buf))
    };
    match r {
        Ok(Ok(n)) => Some(Ok(n)),
        Ok(Err(e)) | Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
            None
        }
        Ok(Err(e)) | Err(e) => Some(Err(e)),
    }
}

/// Sleep until `spin` before `t`, then busy-wait to `t` (monotonic clock).
fn wait_until(t: Instant, spin: Duration) {
    let now = Instant::now();
    if t > now + spin {
        std::thread::sleep(t - now - spin);
    }
    while Instant::now() < t {
        std::hint::spin_loop();
    }
}

/// The simulated drives' integration steps per cycle (0.2 ms each).
fn drive_substeps(a: &RsiSimArgs) -> u32 {
    (a.cycle_ms * 5) as u32
}
