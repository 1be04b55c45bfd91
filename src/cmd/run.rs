//! `pursuit run SCENARIO.toml --out DIR`: simulate a scenario, write trace, summary, plots and
//! the replay.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use pursuit_sim::output::{run_to_dir_with, RunOutputs};
use pursuit_sim::scenario::Scenario;

#[derive(Args)]
pub struct RunArgs {
    /// Scenario file (TOML; see docs/scenario.md).
    scenario: PathBuf,
    /// Output directory (created): trace.csv, summary.json, plots, replay.gif.
    #[arg(long, default_value = "out/run")]
    out: PathBuf,
    /// Do not draw the replay (replay.gif).
    #[arg(long, conflicts_with_all = ["frames", "at"])]
    no_replay: bool,
    #[command(flatten)]
    draw: super::replay::DrawArgs,
}

pub fn run(a: RunArgs) -> Result<ExitCode> {
    let scenario = Scenario::from_file(&a.scenario)?;
    let outputs = RunOutputs {
        replay: if a.no_replay {
            None
        } else {
            Some(a.draw.options(&scenario.name)?)
        },
        frames: a.draw.frames,
        still_at: a.draw.at,
    };
    super::tell_tip(&scenario.model);
    if let Some(b) = &scenario.lambda_bounds {
        let used = match (b.value, b.min, b.max) {
            (Some(v), _, _) => format!("lambda = {v:.3}"),
            (None, Some(lo), Some(hi)) => format!("lambda in [{lo:.3}, {hi:.3}]"),
            _ => String::new(),
        };
        eprintln!(
            "{}: \"auto\" ({}) resolved: {used} 1/s; lambda_crit = {:.3} ({}), damping at the \
             recommended max {:.3}, governed by joint {} (T = {} s, zeta = {})",
            scenario.name,
            b.auto.join(", "),
            b.lambda_crit,
            b.timing,
            b.damping_at_max,
            b.governing_joint,
            b.governing_drive_t,
            b.governing_drive_zeta
        );
    }
    let (summary, replay) = run_to_dir_with(&scenario, &a.out, &outputs)
        .with_context(|| format!("running {}", a.scenario.display()))?;
    eprintln!(
        "{}: {}, final |e| {:.3e} m, phi rise {:.1} deg{}; wrote {}{}",
        scenario.name,
        summary
            .settle_time_s
            .map_or("never settled".into(), |s| format!("settle {s:.3} s")),
        summary.final_error_m,
        summary.phi_rise_deg,
        summary
            .diverged_reason
            .as_ref()
            .map_or(String::new(), |r| format!(", DIVERGED: {r}")),
        a.out.display(),
        replay.map_or(String::new(), |w| format!(
            " (replay: {} frames in {:.2} s after a {:.2} s run)",
            w.frames, w.seconds, summary.wall_time_s
        ))
    );
    Ok(ExitCode::SUCCESS)
}
