//! `pursuit live`: the measured-target controller in real time; `pursuit live-send`: a test
//! sender of measurement lines (docs/live.md).

use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use pursuit_core::control::baseline::BaselineParams;
use pursuit_core::control::servo_ff::{ServoFfParams, DEFAULT_SERVO_GAIN};
use pursuit_core::control::tracking::{TrackingLaw, TrackingParams};
use pursuit_core::{ChainSpec, Model};
use pursuit_rt::live::{send, Live, SendConfig};
use pursuit_sim::live::{format_stats, ClockMode, CommandOut, LiveConfig, LiveReport};
use pursuit_sim::measured::baseline_gain_rule;
use pursuit_sim::measurement::MeasurementParams;
use pursuit_sim::scenario::{Scenario, TargetSource};
use pursuit_sim::target_law::TargetLaw;

#[derive(Clone, Copy, ValueEnum)]
pub enum ClockArg {
    /// `t` is UNIX time (s) of the pose (clocks synchronised).
    Unix,
    /// Ignore `t`: the pose is taken to be true at its arrival.
    Arrival,
}

impl ClockArg {
    pub fn mode(self) -> ClockMode {
        match self {
            ClockArg::Unix => ClockMode::Unix,
            ClockArg::Arrival => ClockMode::Arrival,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum LawArg {
    Pursuit,
    ServoBaseline,
    ServoFf,
}

#[derive(Args)]
pub struct LiveArgs {
    /// Robot: a preset, a URDF or a DH table (default: the scenario's).
    #[arg(long)]
    robot: Option<String>,
    /// Listen for measurement lines on this UDP address.
    #[arg(long, value_name = "ADDR:PORT")]
    listen: String,
    /// Controller period, s (default: the scenario's if discrete, else 0.004).
    #[arg(long)]
    period: Option<f64>,
    /// Scenario for the controller, estimator, law, drives and initial state.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Close the loop with the simulated drives (the scenario's [drive]).
    #[arg(long)]
    robot_sim: bool,
    /// Stop the robot after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    /// Print timing statistics to stderr every second.
    #[arg(long)]
    stats: bool,
    /// Write the final statistics as JSON here.
    #[arg(long, value_name = "FILE")]
    stats_json: Option<PathBuf>,
    /// Send the joint commands as JSON lines to this UDP address (default: stdout).
    #[arg(long, value_name = "ADDR:PORT")]
    out_udp: Option<String>,
    /// Do not output joint commands.
    #[arg(long, conflicts_with = "out_udp")]
    no_commands: bool,
    /// Clock of the lines' `t`.
    #[arg(long, value_enum, default_value = "unix")]
    clock: ClockArg,
    /// Override the scenario's [controller] law.
    #[arg(long, value_enum)]
    law: Option<LawArg>,
    /// Deceleration for stopping joints without an acceleration limit, rad/s².
    #[arg(long)]
    stop_decel: Option<f64>,
    /// Run the control loop at this SCHED_FIFO priority (Linux, needs the permission).
    #[arg(long, value_name = "1-99", value_parser = clap::value_parser!(i32).range(1..=99))]
    rt_priority: Option<i32>,
    /// Run the control loop only on this CPU (Linux).
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// Write a per-tick CSV log here (t, lateness, compute, tool, estimate, phase).
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
}

fn resolve_addr(text: &str, option: &str) -> Result<SocketAddr> {
    text.to_socket_addrs()
        .with_context(|| format!("{option} '{text}': not an address"))?
        .next()
        .with_context(|| format!("{option} '{text}': not an address"))
}

fn positive(v: f64, option: &str) -> Result<f64> {
    if v > 0.0 && v.is_finite() {
        Ok(v)
    } else {
        bail!("{option}: must be positive, got {v}")
    }
}

/// The robot and controller: the scenario's (with `--robot` its robot), or the robot's
/// defaults.
fn base_config(a: &LiveArgs) -> Result<LiveConfig> {
    Ok(match (&a.scenario, &a.robot) {
        (Some(path), robot) => {
            let s = Scenario::from_file(path)?;
            if let Some(r) = robot {
                let m = Model::load(r, &ChainSpec::default())?;
                if m.name != s.model.name {
                    bail!(
                        "--robot {r}: differs from the scenario's robot {} ({})",
                        s.model.name,
                        path.display()
                    );
                }
            }
            LiveConfig::from_scenario(&s)
        }
        (None, Some(r)) => LiveConfig::for_model(Model::load(r, &ChainSpec::default())?),
        (None, None) => bail!("give --robot or --scenario"),
    })
}

/// The run's configuration: the base one with the options applied.
fn config(a: &LiveArgs) -> Result<LiveConfig> {
    let mut cfg = base_config(a)?;
    if let Some(p) = a.period {
        cfg.period = positive(p, "--period")?;
    }
    if let Some(d) = a.duration {
        cfg.duration = Some(positive(d, "--duration")?);
    }
    if let Some(d) = a.stop_decel {
        let d = positive(d, "--stop-decel")?;
        cfg.tracking.stop_decel = TrackingParams::stop_decel_for(&cfg.model, d);
    }
    match a.law {
        Some(LawArg::Pursuit) => cfg.tracking.law = TrackingLaw::Pursuit,
        Some(LawArg::ServoBaseline) => {
            cfg.tracking.law = TrackingLaw::ServoBaseline(BaselineParams {
                gain: baseline_gain_rule(&cfg.controller.lambda),
                law: cfg.controller.law,
                limit_velocity: true,
            })
        }
        Some(LawArg::ServoFf) => {
            cfg.tracking.law = TrackingLaw::ServoFf(ServoFfParams {
                gain: DEFAULT_SERVO_GAIN,
                law: cfg.controller.law,
            })
        }
        None => {}
    }
    cfg.robot_sim = a.robot_sim;
    cfg.clock = match a.clock {
        ClockArg::Unix => ClockMode::Unix,
        ClockArg::Arrival => ClockMode::Arrival,
    };
    cfg.out = match (&a.out_udp, a.no_commands) {
        (Some(addr), _) => CommandOut::Udp(resolve_addr(addr, "--out-udp")?),
        (None, true) => CommandOut::None,
        (None, false) => CommandOut::Stdout,
    };
    cfg.stats_every = a.stats.then_some(1.0);
    cfg.rt_priority = a.rt_priority;
    cfg.cpu = a.cpu;
    cfg.record = a.log.is_some();
    Ok(cfg)
}

/// Ctrl-C: the first stops the robot (bounded deceleration), a second exits at once.
fn stop_on_ctrl_c() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let presses = Arc::new(AtomicU32::new(0));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || {
            if presses.fetch_add(1, Ordering::SeqCst) >= 1 {
                std::process::exit(130);
            }
            stop.store(true, Ordering::SeqCst);
        })
        .context("installing the Ctrl-C handler")?;
    }
    Ok(stop)
}

pub fn run(a: LiveArgs) -> Result<ExitCode> {
    let listen = resolve_addr(&a.listen, "--listen")?;
    let cfg = config(&a)?;
    let stop = stop_on_ctrl_c()?;
    let live = Live::bind(cfg, listen).with_context(|| format!("--listen {listen}"))?;
    eprintln!(
        "live: listening on {}; Ctrl-C (or SIGTERM) stops the robot",
        live.local_addr()?
    );
    let report = live.run(&stop)?;
    eprintln!("{}", format_stats(&report.timing));
    eprintln!(
        "live: {} lines, {} malformed, {} used, {} rejected; {}{}",
        report.lines,
        report.malformed,
        report.measurements_used,
        report.rejected_measurements,
        match &report.stop_reason {
            Some(r) => format!("stopped ({r})"),
            None => "not stopped".into(),
        },
        if report.ended_at_rest {
            ", at rest"
        } else {
            ", NOT at rest"
        }
    );
    if let Some(path) = &a.stats_json {
        std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("--stats-json {}", path.display()))?;
    }
    if let Some(path) = &a.log {
        write_log(path, &report).with_context(|| format!("--log {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn write_log(path: &PathBuf, r: &LiveReport) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        f,
        "t,lateness_us,compute_us,tool_x,tool_y,tool_z,est_x,est_y,est_z,phase"
    )?;
    for k in &r.records {
        writeln!(
            f,
            "{:.6},{:.1},{:.1},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{}",
            k.t,
            k.lateness * 1e6,
            k.compute * 1e6,
            k.tool.x,
            k.tool.y,
            k.tool.z,
            k.estimate.x,
            k.estimate.y,
            k.estimate.z,
            k.phase.as_str()
        )?;
    }
    f.flush()
}

#[derive(Args)]
pub struct LiveSendArgs {
    /// Send to this UDP address.
    #[arg(long, value_name = "ADDR:PORT")]
    to: String,
    /// Scenario whose [target] law and [measurement] model are sent.
    #[arg(long, conflicts_with = "law")]
    scenario: Option<PathBuf>,
    /// Target law x; y; z (expressions in t, separated by ';'); default the paper's.
    #[arg(long)]
    law: Option<String>,
    /// Sample rate, Hz.
    #[arg(long)]
    rate: Option<f64>,
    /// Latency, s (each line is sent this long after its pose time).
    #[arg(long)]
    latency: Option<f64>,
    /// Position noise σ per axis, m.
    #[arg(long)]
    noise: Option<f64>,
    /// Seed of the noise.
    #[arg(long)]
    seed: Option<u64>,
    /// Send for this many seconds.
    #[arg(long, default_value = "10")]
    duration: f64,
    /// Omit `t` (the receiver then uses the arrival time).
    #[arg(long)]
    no_time: bool,
    /// Send a malformed line instead of every N-th line (0 = never).
    #[arg(long, default_value = "0")]
    garbage_every: u64,
}

pub fn run_send(a: LiveSendArgs) -> Result<ExitCode> {
    let to = resolve_addr(&a.to, "--to")?;
    let (law, mut meas) = match &a.scenario {
        Some(path) => {
            let s = Scenario::from_file(path)?;
            let TargetSource::Law(law) = s.target;
            let meas = s.measured.and_then(|m| m.measurement).unwrap_or_default();
            (law, meas)
        }
        None => {
            let text = a
                .law
                .clone()
                .unwrap_or("0.25*sin(0.5*t) + 1.25; -0.3*t + 1.5; 0.3".into());
            let parts: Vec<String> = text.split(';').map(|s| s.trim().to_string()).collect();
            let Ok(xyz) = <[String; 3]>::try_from(parts) else {
                bail!("--law '{text}': expected three expressions separated by ';'");
            };
            let law = TargetLaw::from_expressions(&xyz, None).context("--law")?;
            let meas = MeasurementParams {
                orientation: false,
                ..MeasurementParams::default()
            };
            (law, meas)
        }
    };
    if let Some(r) = a.rate {
        meas.rate = r;
    }
    if let Some(l) = a.latency {
        meas.latency = l;
    }
    if let Some(n) = a.noise {
        meas.noise_pos = n;
    }
    if let Some(s) = a.seed {
        meas.seed = s;
    }
    meas.validate().context("measurement model")?;
    let cfg = SendConfig {
        law,
        measurement: meas,
        to,
        duration: positive(a.duration, "--duration")?,
        with_time: !a.no_time,
        garbage_every: a.garbage_every,
        poll: 0.0005,
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    let r = send(&cfg, &stop)?;
    eprintln!(
        "live-send: {} lines ({} malformed) to {to}; time zero of the law at UNIX {:.6} s",
        r.sent + r.garbage,
        r.garbage,
        r.epoch_unix_s
    );
    Ok(ExitCode::SUCCESS)
}
