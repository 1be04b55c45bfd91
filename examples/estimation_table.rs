//! The comparison table of docs/estimation.md: the pursuit law on the Kalman and α-β-γ
//! estimates against the velocity-servo baseline (K = λ = 12 and K = 24), tool RMS error after
//! 2 s, mean over three seeds, on the paper's target and robot (transport axes, servo drives,
//! 4 ms controller) over camera rates, latencies and noise levels.
//!
//! `cargo run --release --example estimation_table`

use std::path::PathBuf;

use pursuit_sim::scenario::{LoadOptions, Scenario};
use pursuit_sim::sim::{run, Sample, TraceSink};

/// The paper's robot and law, a 4 ms controller with servo drives; `extra` adds sections,
/// `controller_extra` controller keys.
fn paper_measured(controller_extra: &str, extra: &str, duration: f64) -> String {
    format!(
        r#"
[robot]
preset = "kr30-3-transport"
[target]
position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]
{extra}
[initial]
offset = [0.0, 0.0, 0.8]
[controller]
xi = 0.8
period = 0.004
delay = 0
hold = "acceleration"
lambda = {{ mode = "fixed", value = 12.0 }}
{controller_extra}
[drive]
model = "servo2"
T = 0.018
zeta = 0.55
[sim]
duration = {duration}
step = 0.0004
trace_every = 0.004
rms_from = 2.0
"#
    )
}

/// No trace: only the summary is used.
struct Discard;

impl TraceSink for Discard {
    fn sample(&mut self, _: &Sample) -> std::io::Result<()> {
        Ok(())
    }
}

/// Tool RMS error after 2 s [mm] of one scenario.
fn rms_of(text: &str) -> f64 {
    let opts = LoadOptions {
        base_dir: PathBuf::from("."),
    };
    let sc =
        Scenario::from_str(text, "table.toml", "table", &opts).unwrap_or_else(|e| panic!("{e}"));
    let s = run(&sc, &mut Discard).expect("runs");
    assert!(!s.diverged, "{:?}", s.diverged_reason);
    s.rms_error_after_settle_m.expect("an RMS after 2 s") * 1e3
}

fn main() {
    let seeds = [1, 2, 3];
    let rms = |controller: &str, meas: &str, estimator: &str| -> f64 {
        let mut sum = 0.0;
        for seed in seeds {
            let mut text = paper_measured(
                &controller.replace("DELAY1", ""),
                &format!("{meas}seed = {seed}\n{estimator}"),
                8.0,
            );
            if controller.contains("DELAY1") {
                text = text.replace("delay = 0", "delay = 1");
            }
            sum += rms_of(&text) / 1e3;
        }
        sum / seeds.len() as f64 * 1e3
    };
    let row = |rate: f64, latency: f64, noise: f64, extra_controller: &str| {
        let meas =
            format!("[measurement]\nrate = {rate}\nlatency = {latency}\nnoise_pos = {noise}\n");
        let kal = rms(extra_controller, &meas, "");
        let abg = rms(extra_controller, &meas, "[estimator]\nkind = \"abg\"\n");
        let base = rms(
            &format!("{extra_controller}\nlaw = \"servo-baseline\""),
            &meas,
            "",
        );
        let base2 = rms(
            &format!("{extra_controller}\nlaw = \"servo-baseline\"\nbaseline_gain = 24.0"),
            &meas,
            "",
        );
        println!(
            "| {rate:.0} | {:.0} | {:.1} | {kal:.2} | {abg:.2} | {base:.1} | {base2:.1} | {:.0}x |",
            latency * 1e3,
            noise * 1e3,
            base / kal
        );
    };
    println!("| rate [Hz] | latency [ms] | noise [mm] | pursuit, Kalman | pursuit, α-β-γ | baseline K = λ = 12 | baseline K = 24 | baseline / pursuit |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for rate in [15.0, 30.0, 60.0] {
        for latency in [0.02, 0.05, 0.1] {
            row(rate, latency, 0.001, "");
        }
    }
    for noise in [0.0, 0.0005, 0.003] {
        row(30.0, 0.05, noise, "");
    }
    println!("delay = 1:");
    row(30.0, 0.05, 0.001, "DELAY1");
}
