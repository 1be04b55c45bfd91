//! `pursuit eval-estimation [--json] [--out DIR] [--seed N] [--duration S]`: the default
//! estimator and the laws on the project's motion classes against a per-class tuned
//! constant-acceleration Kalman filter (docs/estimation.md).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;
use pursuit_sim::eval_estimation::{evaluate, table, write_plot, EvalOptions, CLASSES};

#[derive(Args)]
pub struct EvalEstimationArgs {
    /// Print the report as JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Output directory (created): eval.json, eval.md, eval.svg (grouped bars).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed of the measurement noise and the random path.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulated time per run [s] (RMS from 2 s).
    #[arg(long, default_value_t = 8.0)]
    duration: f64,
}

pub fn run(a: EvalEstimationArgs) -> Result<ExitCode> {
    if !(a.duration.is_finite() && a.duration > 2.5 && a.duration <= 600.0) {
        bail!("--duration: must be in (2.5, 600] s, got {}", a.duration);
    }
    let opts = EvalOptions {
        seed: a.seed,
        duration: a.duration,
        ..EvalOptions::default()
    };
    let report = match evaluate(&CLASSES, &opts) {
        Ok(r) => r,
        Err(e) => bail!("eval-estimation: {e}"),
    };
    let json = serde_json::to_string_pretty(&report).context("serialising the report")?;
    let md = table(&report);
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).with_context(|| format!("--out {}", dir.display()))?;
        for (name, text) in [("eval.json", &json), ("eval.md", &md)] {
            let p = dir.join(name);
            std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
        }
        if let Err(e) = write_plot(&report, &dir.join("eval.svg")) {
            bail!("{e}");
        }
    }
    if a.json {
        println!("{json}");
    } else {
        print!("{md}");
    }
    Ok(ExitCode::SUCCESS)
}
