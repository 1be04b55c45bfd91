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

/// The JSON of `pursuit identify --json`.
pub fn report_json(file: &str, fits: &[JointFit]) -> serde_json::Value {
    use serde_json::json;
    let joints: Vec<_> = fits
        .iter()
        .map(|f| {
            json!({
                "name": f.name,
                "T": f.t,
                "zeta": f.zeta,
                "delay_s": f.delay_s,
                "fit_rms": f.fit_rms,
            })
        })
        .collect();
    let s = slowest(fits);
    json!({
        "file": file,
        "joints": joints,
        "drive": s.map(|s| json!({"model": "servo2", "T": s.t, "zeta": s.zeta})),
        "slowest_joint": s.map(|s| s.name.clone()),
        "delay_s": s.map(|s| s.delay_s),
    })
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

/// Synthetic responses for tests and examples: the true drive (with `delay` [s]) simulated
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
