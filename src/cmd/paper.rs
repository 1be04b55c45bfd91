//! `pursuit paper --out DIR`: the paper's study with embedded defaults.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use pursuit_core::stability::Hold;
use pursuit_sim::paper::{discrete_crit, run_study, stability_table, DISCRETE_CONTROLLERS};

#[derive(Args)]
pub struct PaperArgs {
    /// Output directory: summary.json, report.md, plots/, cases/<case>/.
    #[arg(long, default_value = "out/paper")]
    out: PathBuf,
}

pub fn run(a: PaperArgs) -> Result<ExitCode> {
    let t0 = std::time::Instant::now();
    let results = run_study(&a.out, &|r| {
        eprintln!(
            "case T = {} s, {:<8} λ {:>11}: settle {:>8}, φ rise {:>6.1}°, {}",
            r.case.drive_t,
            r.case.lambda_mode,
            if r.case.lambda_min == r.case.lambda_max {
                format!("{}", r.case.lambda_min)
            } else {
                format!("[{}, {}]", r.case.lambda_min, r.case.lambda_max)
            },
            r.summary
                .settle_time_s
                .map_or("never".into(), |s| format!("{s:.3} s")),
            r.summary.phi_rise_deg,
            r.summary.diverged_reason.as_deref().unwrap_or("stable"),
        )
    })
    .with_context(|| format!("writing {}", a.out.display()))?;
    for r in stability_table().context("stability analysis")? {
        let discrete: Vec<String> = DISCRETE_CONTROLLERS
            .iter()
            .map(|&(h, d)| {
                let v = |hold| discrete_crit(&r, h, d, hold).map_or(f64::NAN, |v| v);
                format!(
                    "{} ms d={d}: {:.2}/{:.2}",
                    h * 1e3,
                    v(Hold::Acceleration),
                    v(Hold::Position)
                )
            })
            .collect();
        eprintln!(
            "T = {} s: predicted λcrit = {:.2} 1/s (continuous) vs the paper's λmax = {} ({}, least damping {:.2}); discrete, acceleration/position hold: {}",
            r.drive_t,
            r.lambda_crit,
            r.paper_lambda_max,
            if r.paper_lambda_max < r.lambda_crit { "below: stable" } else { "above: unstable" },
            r.damping_at_paper_max,
            discrete.join(", ")
        );
    }
    eprintln!(
        "{} cases in {:.2} s; wrote {}/report.md",
        results.len(),
        t0.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
