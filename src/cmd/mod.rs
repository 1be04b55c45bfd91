//! Subcommands of the `pursuit` binary.

mod bench;
mod eval_estimation;
mod identify;
mod kinematics;
mod live;
mod paper;
mod replay;
mod robot;
mod rsi;
mod rsi_sim;
mod rt_check;
mod run;
mod sweep;
mod tune;

use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use pursuit_core::math::iso_from_xyz_rpy;
use pursuit_core::{ChainSpec, LockedJoint, Model};

/// Real-time kinematic pursuit control of manipulators.
#[derive(Parser)]
#[command(name = "pursuit", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Inspect robot models.
    #[command(subcommand)]
    Robot(robot::RobotCmd),
    /// Tool pose, Jacobian and its time derivative at (q, q̇).
    Kinematics(kinematics::KinematicsArgs),
    /// Reproduce the paper's study (embedded defaults): report, plots, summary.
    Paper(paper::PaperArgs),
    /// Simulate a scenario: trace.csv, summary.json, plots and replay.gif in --out.
    Run(run::RunArgs),
    /// Replay a recorded run (trace.csv or an rsi --log CSV) as an animated GIF.
    Replay(replay::ReplayArgs),
    /// Time the kinematics (and the control tick) on seeded random configurations.
    Bench(bench::BenchArgs),
    /// The controller in real time on measurements received over UDP (docs/live.md).
    Live(live::LiveArgs),
    /// Send target measurements as JSON lines over UDP (a test sender for `live`).
    LiveSend(live::LiveSendArgs),
    /// Fit the drive model (T, ζ, delay) per joint to a recorded response.
    Identify(identify::IdentifyArgs),
    /// Critical λ and recommended λ bounds from the drives (stability analysis, root locus).
    Tune(tune::TuneArgs),
    /// KUKA RSI server: pursue a scenario's target with a robot over UDP (docs/rsi.md).
    Rsi(rsi::RsiArgs),
    /// Simulated KUKA robot controller running RSI, for tests and demos (docs/rsi.md).
    RsiSim(rsi_sim::RsiSimArgs),
    /// Can this host keep the RSI cycle? Wake-up latency and stalls at real-time priority.
    RtCheck(rt_check::RtCheckArgs),
    /// Run a parameter sweep over scenario keys in parallel: results.csv and a plot.
    Sweep(sweep::SweepArgs),
    /// Estimator and laws on generated motion classes against a per-class tuned filter (docs/estimation.md).
    EvalEstimation(eval_estimation::EvalEstimationArgs),
}

/// Which robot, and how to cut its chain: shared by every subcommand that takes a robot.
#[derive(Args, Clone)]
pub struct RobotArgs {
    /// A preset (kr30-3, kr30-3-transport), a URDF file or a DH table (.toml).
    pub robot: String,
    /// Base link of the chain (URDF): the chain starts at its frame, everything above it is
    /// ignored [default: the root link].
    #[arg(long, value_name = "LINK")]
    pub base: Option<String>,
    /// Tip link of the chain (URDF) [default: tool0, flange, a TCP or end-effector link, else
    /// the deepest leaf; printed on stderr].
    #[arg(long, value_name = "LINK")]
    pub tip: Option<String>,
    /// Tool offset from the tip link: x,y,z[,roll,pitch,yaw] (m, rad).
    #[arg(long, value_name = "X,Y,Z[,R,P,Y]")]
    pub tool: Option<String>,
    /// Lock a joint at a value (rad or m): NAME=VALUE; repeatable.
    #[arg(long = "lock", value_name = "NAME=VALUE")]
    pub lock: Vec<String>,
}

impl RobotArgs {
    /// Build the model these arguments name; a default tip is told on stderr.
    pub fn load(&self) -> Result<Model> {
        let m = self.load_quiet()?;
        tell_tip(&m);
        Ok(m)
    }

    /// [`RobotArgs::load`] without the line on stderr.
    pub fn load_quiet(&self) -> Result<Model> {
        let mut spec = ChainSpec {
            base: self.base.clone(),
            tip: self.tip.clone(),
            ..ChainSpec::default()
        };
        if let Some(t) = &self.tool {
            let v = parse_values(t, "--tool")?;
            if v.len() != 3 && v.len() != 6 {
                bail!(
                    "--tool: expected 3 or 6 values (x,y,z[,roll,pitch,yaw]), got {}",
                    v.len()
                );
            }
            let rpy = if v.len() == 6 {
                [v[3], v[4], v[5]]
            } else {
                [0.0; 3]
            };
            let turn = pursuit_core::model::MAX_ROTATIONAL_LIMIT;
            let max = pursuit_sim::scenario::MAX_TOOL_OFFSET;
            if v[..3].iter().any(|x| x.abs() > max) || rpy.iter().any(|x| x.abs() > turn) {
                bail!(
                    "--tool: {t}: offsets must be within ±{max} m and angles within ±{turn:.4} rad"
                );
            }
            spec.tip_from_tool = Some(iso_from_xyz_rpy([v[0], v[1], v[2]], rpy));
        }
        for l in &self.lock {
            let (name, value) = l
                .split_once('=')
                .with_context(|| format!("--lock '{l}': expected NAME=VALUE"))?;
            let value = parse_values(value, "--lock")?;
            if value.len() != 1 {
                bail!("--lock '{l}': expected one value");
            }
            spec.locked.push(LockedJoint {
                name: name.trim().to_string(),
                value: value[0],
            });
        }
        Ok(Model::load(&self.robot, &spec)?)
    }
}

/// One line on stderr when the model's tip was chosen by the default tip rule.
pub fn tell_tip(m: &Model) {
    if let Some(why) = &m.tip_choice {
        eprintln!("tip: {} ({why})", m.tip_link);
    }
}

/// clap value parser: a positive, finite number (`must be positive and finite, got …`).
pub fn positive_f64(text: &str) -> std::result::Result<f64, String> {
    let v: f64 = text.trim().parse().map_err(|e| format!("{e}"))?;
    (v > 0.0 && v.is_finite())
        .then_some(v)
        .ok_or_else(|| format!("must be positive and finite, got {v}"))
}

/// clap value parser: a finite number ≥ 0 (`must be >= 0 and finite, got …`).
pub fn non_negative_f64(text: &str) -> std::result::Result<f64, String> {
    let v: f64 = text.trim().parse().map_err(|e| format!("{e}"))?;
    (v >= 0.0 && v.is_finite())
        .then_some(v)
        .ok_or_else(|| format!("must be >= 0 and finite, got {v}"))
}

/// Parse comma-separated finite numbers, naming the option in errors.
pub fn parse_values(text: &str, option: &str) -> Result<Vec<f64>> {
    text.split(',')
        .enumerate()
        .map(|(i, s)| {
            let s = s.trim();
            let v: f64 = s
                .parse()
                .map_err(|_| anyhow::anyhow!("{option}: value {} '{s}' is not a number", i + 1))?;
            if !v.is_finite() {
                bail!("{option}: value {} '{s}' is not a finite number", i + 1);
            }
            Ok(v)
        })
        .collect()
}

/// Parse a joint vector for `model`, checking its length.
pub fn parse_joint_values(text: &str, option: &str, model: &Model) -> Result<Vec<f64>> {
    let v = parse_values(text, option)?;
    if v.len() != model.nq() {
        bail!(
            "{option}: expected {} values for {} ({}), got {}",
            model.nq(),
            model.name,
            model
                .joints()
                .iter()
                .map(|j| j.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            v.len()
        );
    }
    Ok(v)
}

/// A closed pipe ends an inspection command quietly, as it does `cat` or `head`: the default
/// SIGPIPE action (Rust ignores the signal, so printing to a closed pipe would panic). The
/// real-time commands (`live`, `rsi`, `rsi-sim`, `live-send`, `rt-check`) keep it ignored: a
/// consumer that goes away must not kill a process that steers a robot; they handle the write
/// error themselves.
fn quiet_on_closed_pipe(command: &Command) {
    let inspection = !matches!(
        command,
        Command::Live(_)
            | Command::LiveSend(_)
            | Command::Rsi(_)
            | Command::RsiSim(_)
            | Command::RtCheck(_)
    );
    #[cfg(unix)]
    if inspection {
        // SAFETY: setting a signal's disposition to its default, before any thread is started.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    #[cfg(not(unix))]
    let _ = inspection;
}

pub fn run(cli: Cli) -> Result<ExitCode> {
    quiet_on_closed_pipe(&cli.command);
    match cli.command {
        Command::Robot(c) => robot::run(c),
        Command::Kinematics(a) => kinematics::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Run(a) => run::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Paper(a) => paper::run(a),
        Command::Live(a) => live::run(a),
        Command::LiveSend(a) => live::run_send(a),
        Command::Identify(a) => identify::run(a),
        Command::Tune(a) => tune::run(a),
        Command::Rsi(a) => rsi::run(a),
        Command::RsiSim(a) => rsi_sim::run(a),
        Command::RtCheck(a) => rt_check::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::EvalEstimation(a) => eval_estimation::run(a),
    }
}

/// One value for all six axes or six values.
pub fn parse_axis_values(text: &str, option: &str) -> Result<[f64; 6]> {
    let v = parse_values(text, option)?;
    match v.len() {
        1 => Ok([v[0]; 6]),
        6 => {
            let mut o = [0.0; 6];
            o.copy_from_slice(&v);
            Ok(o)
        }
        n => bail!("{option}: expected 1 or 6 values, got {n}"),
    }
}

/// Write pretty JSON to `path`, naming it in errors.
pub fn write_json(path: &std::path::Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("cannot write {}", path.display()))
}

/// The number of stop signals received (SIGINT = Ctrl-C, SIGTERM, SIGHUP); the handler is
/// installed on first use.
pub fn interrupts() -> Result<&'static std::sync::atomic::AtomicU32> {
    use std::sync::atomic::{AtomicU32, Ordering};
    use std::sync::OnceLock;
    static COUNT: AtomicU32 = AtomicU32::new(0);
    static INSTALLED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    INSTALLED
        .get_or_init(|| {
            ctrlc::set_handler(|| {
                COUNT.fetch_add(1, Ordering::Relaxed);
            })
            .map_err(|e| e.to_string())
        })
        .clone()
        .map_err(|e| anyhow::anyhow!("cannot install the Ctrl-C handler: {e}"))?;
    Ok(&COUNT)
}

pub use pursuit_rt::host::{pin_to_cpu, realtime};

/// `--cpu` and `--rt-priority` of a real-time command (`who` names it in the warning): pin to
/// the CPU (refused: an error), then `SCHED_FIFO` with locked memory (out of range: an error;
/// not permitted: a warning, the command runs on).
pub fn realtime_options(who: &str, cpu: Option<usize>, priority: Option<i32>) -> Result<()> {
    if let Some(cpu) = cpu {
        pin_to_cpu(cpu).map_err(|e| anyhow::anyhow!(e))?;
    }
    if let Some(p) = priority {
        // the range 1..=99 is checked by the option's value parser
        if let Err(e) = realtime(p) {
            eprintln!("{who}: warning: no real-time priority ({e}); timing may suffer");
        }
    }
    Ok(())
}
