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

mod load;
mod log;
mod report;

use load::{load_for_rsi, period_s};
pub use log::fmt_deg;
use log::{write_log, LogRecord};
use report::{report, Said, SessionEnd};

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
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i32).range(1..=99))]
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
    let (log_tx, log_thread) = spawn_log(a.log.as_deref())?;
    let io = Io {
        stamped: stamp::enable(&socket),
        socket: &socket,
        epoch,
        receiver: receiver.as_ref(),
        log_tx: log_tx.as_ref(),
    };
    let mut counts = Counts {
        from_arrival: LatencyHistogram::new(50_000, (period_s(&scenario) * 1e9) as u64),
        log_dropped: 0,
        send_errors: 0,
        recv_errors: 0,
    };
    let exit = serve(&mut server, &io, &a, &scenario, interrupts, &mut counts);
    let stamped = io.stamped;

    let rx_counters = receiver.map(MeasurementReceiver::stop);
    drop(log_tx);
    join_log(log_thread, counts.log_dropped);
    let end = SessionEnd {
        exit,
        stamped,
        from_arrival: &counts.from_arrival,
        rx_counters,
        log_dropped: a.log.is_some().then_some(counts.log_dropped),
        send_errors: counts.send_errors,
        recv_errors: counts.recv_errors,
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

/// The `--log` writer: a bounded channel to a thread of its own (the cycle never waits for
/// the disk).
type LogWriter = (
    Option<std::sync::mpsc::SyncSender<LogRecord>>,
    Option<std::thread::JoinHandle<std::io::Result<()>>>,
);

/// Start the `--log` writer (none without a path).
fn spawn_log(path: Option<&std::path::Path>) -> Result<LogWriter> {
    let Some(path) = path else {
        return Ok((None, None));
    };
    let file = std::fs::File::create(path)
        .with_context(|| format!("--log {}: cannot create", path.display()))?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<LogRecord>(4096);
    let thread = std::thread::Builder::new()
        .name("rsi-log".into())
        .spawn(move || write_log(file, rx))?;
    Ok((Some(tx), Some(thread)))
}

/// Wait for the `--log` writer (its channel closed) and say what went wrong.
fn join_log(thread: Option<std::thread::JoinHandle<std::io::Result<()>>>, dropped: u64) {
    if let Some(t) = thread {
        match t.join() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => eprintln!("pursuit rsi: --log: write failed: {e}"),
            Err(_) => eprintln!("pursuit rsi: --log: the writer thread failed"),
        }
    }
    if dropped > 0 {
        eprintln!("pursuit rsi: --log: {dropped} records dropped (the disk fell behind)");
    }
}

/// What the serving loop reads from and writes to.
struct Io<'a> {
    socket: &'a UdpSocket,
    /// The socket gives kernel receive timestamps.
    stamped: bool,
    /// Time zero of the server's clock.
    epoch: Instant,
    receiver: Option<&'a MeasurementReceiver>,
    log_tx: Option<&'a std::sync::mpsc::SyncSender<LogRecord>>,
}

/// What the serving loop counts.
struct Counts {
    /// Reply latency from the datagram's arrival in the kernel.
    from_arrival: LatencyHistogram,
    log_dropped: u64,
    send_errors: u64,
    recv_errors: u64,
}

/// One datagram received at `t_rx`: the measurements that came first, then the cycle and its
/// reply to `from`, its latency and log record.
fn on_datagram(
    server: &mut RsiServer,
    io: &Io,
    datagram: &[u8],
    from: std::net::SocketAddr,
    (t_rx, waited_ns): (Instant, Option<u64>),
    counts: &mut Counts,
) {
    if let Some(r) = io.receiver {
        while let Some(m) = r.try_recv() {
            server.on_measurement(&m);
        }
    }
    let now = t_rx.duration_since(io.epoch).as_secs_f64();
    let sent = server
        .on_datagram_at(datagram, now)
        .map(|reply| io.socket.send_to(reply, from));
    match sent {
        Some(Ok(_)) => {
            let ns = t_rx.elapsed().as_nanos() as u64;
            server.record_latency(ns);
            if let Some(tx) = io.log_tx {
                if let Some(rec) = LogRecord::of(server, ns) {
                    if tx.try_send(rec).is_err() {
                        counts.log_dropped += 1;
                    }
                }
            }
            if let Some(w) = waited_ns {
                counts.from_arrival.record(w + ns);
            }
        }
        Some(Err(_)) => counts.send_errors += 1,
        None => {}
    }
}

/// Serve datagrams until the session ends; returns why it ended.
fn serve(
    server: &mut RsiServer,
    io: &Io,
    a: &RsiArgs,
    scenario: &Scenario,
    interrupts: &std::sync::atomic::AtomicU32,
    counts: &mut Counts,
) -> &'static str {
    let mut buf = [0u8; 65536];
    let started = Instant::now();
    let mut last_rx: Option<Instant> = None;
    let mut stop_seen = false;
    let mut said = Said::default();
    loop {
        let sigints = interrupts.load(Ordering::Relaxed);
        if sigints >= 1 && !stop_seen {
            stop_seen = true;
            server.request_stop();
            if last_rx.is_none() {
                return "interrupted before the first datagram";
            }
            eprintln!(
                "pursuit rsi: stop requested (Ctrl-C or SIGTERM): stopping smoothly (again to \
                 exit now)"
            );
        }
        if sigints >= 2 {
            return "interrupted";
        }
        match stamp::recv_from(io.socket, &mut buf, io.stamped) {
            Ok((n, from, waited_ns)) => {
                let t_rx = Instant::now();
                last_rx = Some(t_rx);
                on_datagram(server, io, &buf[..n], from, (t_rx, waited_ns), counts);
                said.after_datagram(server, scenario, from);
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            // ICMP errors from an earlier send (e.g. the robot's port closed) and the like.
            Err(_) => counts.recv_errors += 1,
        }
        match last_rx {
            Some(t) if t.elapsed().as_secs_f64() > a.idle_timeout => {
                return "the robot stopped sending";
            }
            None if a.first_timeout > 0.0 && started.elapsed().as_secs_f64() > a.first_timeout => {
                return "no datagram within --first-timeout";
            }
            _ => {}
        }
    }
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
