//! `pursuit eval-estimation [--json] [--out DIR] [--seed N] [--duration S] [--no-limits]
//! [--pareto] [--dc-model T ZETA] [--outliers P SIZE]`: the default estimator and the laws on the project's motion classes against a
//! per-class tuned constant-acceleration Kalman filter, under the KR 30-3's acceleration
//! limits; `--pareto` adds the sweep of tool RMS against RMS joint acceleration per class
//! (docs/estimation.md).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;
use pursuit_sim::eval_estimation::{
    evaluate, outlier_table, pareto, pareto_csv, pareto_table, table, write_pareto_plot,
    write_plot, EvalOptions, ParetoGains, CLASSES,
};

#[derive(Args)]
pub struct EvalEstimationArgs {
    /// Print the report as JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Output directory (created): eval.json, eval.md, eval.svg (grouped bars); with
    /// --pareto also pareto.json, pareto.csv, pareto.md (the verdicts) and pareto_<class>.svg.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run without the acceleration limits (A1..A3 350, 315, 350 °/s², the KR 30-3 preset's):
    /// only the transport preset's speed and position limits and the servo default v_max/(4T).
    #[arg(long)]
    no_limits: bool,
    /// Also sweep the pursuit law over λ (measured and program feedback, and the adaptive λ)
    /// and servo-ff over K per class: tool RMS against RMS actual joint acceleration, worst
    /// joint (files with --out; without it the CSV goes to stderr).
    #[arg(long)]
    pareto: bool,
    /// Seed of the measurement noise and the random path.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulated time per run [s] (RMS from 2 s).
    #[arg(long, default_value_t = 8.0)]
    duration: f64,
    /// The drive model the drive-compensated runs invert, `T ZETA` (default: the plant's own,
    /// 0.018 0.55): the cost of a mis-identified drive.
    #[arg(long, num_args = 2, value_names = ["T", "ZETA"])]
    dc_model: Option<Vec<f64>>,
    /// The outliers of the second camera stream, `P SIZE`: each sample, with probability P,
    /// moved by SIZE [m] in a random direction (default 0.02 0.02: 2 % at 20σ).
    #[arg(long, num_args = 2, value_names = ["P", "SIZE"])]
    outliers: Option<Vec<f64>>,
}

pub fn run(a: EvalEstimationArgs) -> Result<ExitCode> {
    if !(a.duration.is_finite() && a.duration > 2.5 && a.duration <= 600.0) {
        bail!("--duration: must be in (2.5, 600] s, got {}", a.duration);
    }
    let mut opts = EvalOptions {
        seed: a.seed,
        duration: a.duration,
        ..EvalOptions::default()
    };
    if a.no_limits {
        opts.accel_limits = None;
    }
    if let Some(m) = &a.dc_model {
        let (t, zeta) = (m[0], m[1]);
        if !(t.is_finite() && (0.004..=10.0).contains(&t)) {
            bail!("--dc-model: T must be in [0.004, 10] s (10 integration steps), got {t}");
        }
        if !(zeta.is_finite() && zeta > 0.0 && zeta <= 10.0) {
            bail!("--dc-model: ZETA must be in (0, 10], got {zeta}");
        }
        opts.compensation_model = Some((t, zeta));
    }
    if let Some(o) = &a.outliers {
        let (p, size) = (o[0], o[1]);
        if !(p.is_finite() && p > 0.0 && p <= 0.5) {
            bail!("--outliers: P must be in (0, 0.5], got {p}");
        }
        if !(size.is_finite() && size > 0.0 && size <= 1.0) {
            bail!("--outliers: SIZE must be in (0, 1] m, got {size}");
        }
        opts.outliers.probability = p;
        opts.outliers.size_m = size;
    }
    let report = match evaluate(&CLASSES, &opts) {
        Ok(r) => r,
        Err(e) => bail!("eval-estimation: {e}"),
    };
    let json = serde_json::to_string_pretty(&report).context("serialising the report")?;
    let md = format!("{}\n{}", table(&report), outlier_table(&report));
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
    if a.pareto {
        let sweep = match pareto(&CLASSES, &opts, &ParetoGains::default()) {
            Ok(p) => p,
            Err(e) => bail!("eval-estimation --pareto: {e}"),
        };
        let verdicts = pareto_table(&sweep);
        match &a.out {
            Some(dir) => {
                let pj = serde_json::to_string_pretty(&sweep).context("serialising the sweep")?;
                for (name, text) in [
                    ("pareto.json", &pj),
                    ("pareto.csv", &pareto_csv(&sweep)),
                    ("pareto.md", &verdicts),
                ] {
                    let p = dir.join(name);
                    std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
                }
                for c in &sweep {
                    let p = dir.join(format!("pareto_{}.svg", c.class));
                    if let Err(e) = write_pareto_plot(c, &opts, &p) {
                        bail!("{e}");
                    }
                }
            }
            None => eprint!("{}", pareto_csv(&sweep)),
        }
        if !a.json {
            print!("\n{verdicts}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
