//! `pursuit robot show`: the joint table of a model.

use std::process::ExitCode;

use anyhow::Result;
use clap::Subcommand;
use pursuit_core::math::rpy_from_rotation;
use pursuit_core::JointKind;

use super::RobotArgs;

#[derive(Subcommand)]
pub enum RobotCmd {
    /// Print the joint table: names, types, axes, limits, speeds.
    Show(RobotArgs),
    /// List the built-in presets.
    List,
}

pub fn run(cmd: RobotCmd) -> Result<ExitCode> {
    match cmd {
        RobotCmd::List => {
            for p in pursuit_core::model::PRESETS {
                println!("{:<18} {}", p.name, p.description);
            }
        }
        RobotCmd::Show(args) => {
            let m = args.load_quiet()?;
            println!("robot   {} ({})", m.name, m.source);
            let mimics = match m.mimic_joints().len() {
                0 => String::new(),
                1 => ", 1 mimic joint".to_string(),
                k => format!(", {k} mimic joints"),
            };
            println!(
                "chain   {} -> {}  ({} movable joints{mimics})",
                m.base_link,
                m.tip_link,
                m.nq()
            );
            if let Some(why) = &m.tip_choice {
                println!("tip     {} ({why})", m.tip_link);
            }
            println!();
            println!(
                "{:>2}  {:<22} {:<10} {:<22} {:>10} {:>10} {:>12} {:>12}",
                "#",
                "joint",
                "type",
                "axis (joint frame)",
                "lower",
                "upper",
                "max speed",
                "max accel"
            );
            for (i, j) in m.joints().iter().enumerate() {
                let (unit, scale) = match j.kind {
                    JointKind::Prismatic => ("m", 1.0),
                    _ => ("deg", 180.0 / std::f64::consts::PI),
                };
                let fmt = |v: Option<f64>, suffix: &str| {
                    v.map_or("-".to_string(), |v| format!("{:.2} {suffix}", v * scale))
                };
                let a = j.axis;
                println!(
                    "{:>2}  {:<22} {:<10} {:<22} {:>10} {:>10} {:>12} {:>12}",
                    i + 1,
                    j.name,
                    j.kind.as_str(),
                    format!("[{:.3}, {:.3}, {:.3}]", a.x, a.y, a.z),
                    fmt(j.position_limits.map(|l| l[0]), unit),
                    fmt(j.position_limits.map(|l| l[1]), unit),
                    fmt(j.max_velocity, &format!("{unit}/s")),
                    fmt(j.max_acceleration, &format!("{unit}/s²")),
                );
            }
            for mj in m.mimic_joints() {
                let master = &m.joints()[mj.master].name;
                let a = mj.axis;
                println!(
                    "    {:<22} {:<10} {:<22} mimics {master}: q = {} * q({master}) + {}",
                    mj.name,
                    mj.kind.as_str(),
                    format!("[{:.3}, {:.3}, {:.3}]", a.x, a.y, a.z),
                    mj.multiplier,
                    mj.offset
                );
            }
            for l in m.locked_joints() {
                println!("    {:<22} locked at {}", l.name, l.value);
            }
            let t = m.tip_from_tool();
            let rpy = rpy_from_rotation(&t.rotation);
            println!();
            println!(
                "tool    offset from {}: xyz [{:.4}, {:.4}, {:.4}] m, rpy [{:.4}, {:.4}, {:.4}] rad",
                m.tip_link, t.translation.x, t.translation.y, t.translation.z, rpy[0], rpy[1], rpy[2]
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
