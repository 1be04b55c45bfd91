//! `pursuit sweep SWEEP.toml --out DIR`: a base scenario plus axes over its keys, run in
//! parallel on all cores; one table (results.csv) and a plot of the chosen metric.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use pursuit_sim::plot_sweep::{write_sweep_chart, SweepChart};
use pursuit_sim::sweep::{Design, SweepSpec};

#[derive(Args)]
pub struct SweepArgs {
    /// Sweep file (TOML: base scenario, design, axes; docs/python.md).
    sweep: PathBuf,
    /// Output directory (created): results.csv, plot.svg / plot.png, runs.json.
    #[arg(long, default_value = "out/sweep")]
    out: PathBuf,
    /// Worker threads (default: all cores). The table does not depend on it.
    #[arg(long, value_name = "N", value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: SweepArgs) -> Result<ExitCode> {
    let spec = SweepSpec::from_file(&a.sweep)?;
    let plan = spec.plan()?;
    let scenarios = plan.load()?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("--out {}", a.out.display()))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads.unwrap_or(0))
        .build()
        .context("starting the worker threads")?;
    let bar = if a.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(plan.runs.len() as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} runs, {elapsed} ({eta} left)")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = std::time::Instant::now();
    let summaries = pool.install(|| plan.run_all(&scenarios, || bar.inc(1)))?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let table = plan.table_csv(&summaries)?;
    let csv = a.out.join("results.csv");
    std::fs::write(&csv, &table).with_context(|| format!("writing {}", csv.display()))?;
    if let Some((name, values)) = plan.metric_values(&summaries) {
        let points: Vec<Vec<f64>> = plan
            .runs
            .iter()
            .map(|r| {
                r.values
                    .iter()
                    .map(|v| {
                        v.as_float()
                            .or(v.as_integer().map(|i| i as f64))
                            .unwrap_or(f64::NAN)
                    })
                    .collect()
            })
            .collect();
        let metric: Vec<f64> = values.iter().map(|v| v.unwrap_or(f64::NAN)).collect();
        let axes: Vec<String> = spec.axes.iter().map(|x| x.key.clone()).collect();
        write_sweep_chart(
            &a.out.join("plot"),
            &SweepChart {
                title: format!("{}: {name}", a.sweep.display()),
                axes: &axes,
                points: &points,
                metric: &metric,
                metric_name: &name,
                grid: spec.design == Design::Grid,
            },
        )?;
    }
    let threads = pool.current_num_threads();
    eprintln!(
        "pursuit sweep: {} runs on {threads} threads in {wall:.2} s ({:.1} runs/s); wrote {}",
        plan.runs.len(),
        plan.runs.len() as f64 / wall.max(1e-9),
        csv.display()
    );
    Ok(ExitCode::SUCCESS)
}
