//! The fits' reports (JSON, TOML, a table) and synthetic responses.

#[allow(unused_imports)]
use super::*;

/// The slowest joint (largest T; first on ties), the model `pursuit tune` governs by when the
/// ζ are equal.
pub fn slowest(fits: &[JointFit]) -> Option<&JointFit> {
    fits.iter().fold(None, |m: Option<&JointFit>, f| match m {
        Some(b) if b.t >= f.t => Some(b),
        _ => Some(f),
    })
}

/// One joint's fit in the JSON report.
#[derive(serde::Serialize)]
struct JointJson<'a> {
    name: &'a str,
    #[serde(rename = "T")]
    t: f64,
    zeta: f64,
    delay_s: f64,
    fit_rms: f64,
}

/// The `[drive]` the report recommends.
#[derive(serde::Serialize)]
struct DriveJson {
    model: &'static str,
    #[serde(rename = "T")]
    t: f64,
    zeta: f64,
}

/// The JSON report (serialized through `serde_json::Value`: keys sorted).
#[derive(serde::Serialize)]
struct IdentifyReport<'a> {
    file: &'a str,
    joints: Vec<JointJson<'a>>,
    drive: Option<DriveJson>,
    slowest_joint: Option<&'a str>,
    delay_s: Option<f64>,
}

/// The JSON of `pursuit identify --json`.
pub fn report_json(file: &str, fits: &[JointFit]) -> serde_json::Value {
    let joints = fits
        .iter()
        .map(|f| JointJson {
            name: &f.name,
            t: f.t,
            zeta: f.zeta,
            delay_s: f.delay_s,
            fit_rms: f.fit_rms,
        })
        .collect();
    let s = slowest(fits);
    let report = IdentifyReport {
        file,
        joints,
        drive: s.map(|s| DriveJson {
            model: "servo2",
            t: s.t,
            zeta: s.zeta,
        }),
        slowest_joint: s.map(|s| s.name.as_str()),
        delay_s: s.map(|s| s.delay_s),
    };
    serde_json::to_value(report).expect("the identify report serializes")
}

/// A `[drive]` section a scenario accepts: the slowest joint's model, the per-joint values in
/// comments.
pub fn report_toml(file: &str, fits: &[JointFit]) -> String {
    let mut o = format!("# pursuit identify {file}\n");
    for f in fits {
        o += &format!(
            "#   {}: T = {:.5} s, zeta = {:.4}, delay = {:.4} s, fit RMS = {:.3e}\n",
            f.name, f.t, f.zeta, f.delay_s, f.fit_rms
        );
    }
    if let Some(s) = slowest(fits) {
        o += &format!(
            "# the slowest joint ({}, largest T); its delay {:.4} s belongs to [controller] delay (ticks)\n\
             [drive]\nmodel = \"servo2\"\nT = {:.6}\nzeta = {:.6}\n",
            s.name, s.delay_s, s.t, s.zeta
        );
    }
    o
}

/// The text table of `pursuit identify`.
pub fn report_table(fits: &[JointFit]) -> String {
    let mut o = format!(
        "{:<10} {:>10} {:>8} {:>10} {:>11} {:>8}\n",
        "joint", "T [s]", "zeta", "delay [s]", "fit RMS", "fit/motion"
    );
    for f in fits {
        o += &format!(
            "{:<10} {:>10.5} {:>8.4} {:>10.4} {:>11.3e} {:>7.2}%\n",
            f.name,
            f.t,
            f.zeta,
            f.delay_s,
            f.fit_rms,
            100.0 * f.fit_rms / f.motion_rms.max(1e-300)
        );
    }
    if let Some(s) = slowest(fits) {
        o += &format!(
            "slowest joint: {} (T = {:.5} s, zeta = {:.4}): pursuit tune --T {:.5} --zeta {:.4}\n",
            s.name, s.t, s.zeta, s.t, s.zeta
        );
    }
    o
}

/// Synthetic responses for tests and examples: the true drive (with `delay` `[s]`) simulated
/// finely on the command held between the sample times `t`, sampled at `t`, plus seeded
/// Gaussian noise of `noise` × the motion's RMS.
pub fn synthesize(
    t: &[f64],
    cmd: &[f64],
    t_const: f64,
    zeta: f64,
    delay: f64,
    noise: f64,
    seed: u64,
) -> Vec<f64> {
    use rand::{RngExt, SeedableRng};
    let d = Drive { t: t_const, zeta };
    // RK4, not the fit's closed form: the test is not the fit's own integrator against itself.
    let y = simulate_rk4(d, t, cmd, delay, Hold::Zoh, 0.01);
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let rms = (y.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n).sqrt();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    y.iter()
        .map(|&v| {
            let e: f64 = rng.sample(rand_distr::StandardNormal);
            v + noise * rms * e
        })
        .collect()
}
