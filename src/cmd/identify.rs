//! `pursuit identify`: the drive model per joint (T, ζ, a pure delay) fitted to a recorded
//! response — a `t,cmd1..cmdN,q1..qN` CSV or a `pursuit rsi --log` file.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Result};
use clap::Args;
use pursuit_sim::identify::{
    identify, read_response, report_json, report_table, report_toml, Hold, IdentifyOptions,
};

use super::parse_values;

#[derive(Args)]
pub struct IdentifyArgs {
    /// The response: CSV `t,cmd1..cmdN,q1..qN` (rad or m) or a `pursuit rsi --log` file.
    response: PathBuf,
    /// Print JSON: the joints and the slowest joint's `[drive]` model.
    #[arg(long, conflicts_with = "toml")]
    json: bool,
    /// Print a ready `[drive]` section for a scenario.
    #[arg(long)]
    toml: bool,
    /// The command between samples: zoh (held, a setpoint stream) | linear.
    #[arg(long, default_value = "zoh")]
    hold: String,
    /// Largest delay tried [s] (at most a fifth of the record).
    #[arg(long, allow_hyphen_values = true, default_value = "0.1")]
    max_delay: String,
    /// Only these joints (1-based, comma-separated), e.g. the axes a run moved.
    #[arg(long, value_name = "J[,J...]")]
    joints: Option<String>,
}

pub fn run(a: IdentifyArgs) -> Result<ExitCode> {
    let hold: Hold = a
        .hold
        .parse()
        .map_err(|e: String| anyhow::anyhow!("--{e}"))?;
    let max_delay = parse_values(&a.max_delay, "--max-delay")?;
    if max_delay.len() != 1 || !(0.0..=10.0).contains(&max_delay[0]) {
        bail!("--max-delay: expected one value in [0, 10] s");
    }
    let file = a.response.display().to_string();
    let mut resp = read_response(&a.response)?;
    if let Some(j) = &a.joints {
        let n = resp.names.len();
        let mut keep = Vec::new();
        for v in parse_values(j, "--joints")? {
            if v.fract() != 0.0 || v < 1.0 || v > n as f64 {
                bail!("--joints: {v} is not a joint of {file} (1..={n})");
            }
            if keep.contains(&(v as usize - 1)) {
                bail!("--joints: {v} is given twice");
            }
            keep.push(v as usize - 1);
        }
        let pick = |v: &Vec<Vec<f64>>| keep.iter().map(|&i| v[i].clone()).collect::<Vec<_>>();
        resp.cmd = pick(&resp.cmd);
        resp.q = pick(&resp.q);
        resp.names = keep.iter().map(|&i| resp.names[i].clone()).collect();
        resp.columns = keep.iter().map(|&i| resp.columns[i].clone()).collect();
    }
    let opts = IdentifyOptions {
        hold,
        max_delay: max_delay[0],
    };
    let fits = identify(&resp, &file, &opts)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&report_json(&file, &fits))?
        );
    } else if a.toml {
        print!("{}", report_toml(&file, &fits));
    } else {
        print!("{}", report_table(&fits));
    }
    Ok(ExitCode::SUCCESS)
}
