//! `pursuit tune`: critical λ and recommended λ bounds from the drive (linear stability analysis
//! of the pursuit loop, see docs/stability.md).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Args;
use pursuit_core::stability::{
    poles, recommend, Hold, LoopParams, Pole, Recommendation, Requirements, Servo2, Timing,
};
use pursuit_core::tomlx::num;
use pursuit_sim::plot_locus::{
    write_root_locus, Boundary, LocusPoint, Marker, MarkerShape, RootLocusChart,
};
use pursuit_sim::scenario::{MAX_DRIVE_T, MAX_DRIVE_ZETA, MAX_XI};
use pursuit_sim::tune_report::report_json;

use super::parse_values;

#[derive(Args)]
pub struct TuneArgs {
    /// Drive time constant(s) T [s], one per joint, comma-separated (the slowest governs).
    #[arg(
        long = "T",
        visible_alias = "t",
        allow_hyphen_values = true,
        value_name = "T[,T...]"
    )]
    t: String,
    /// Drive damping ratio(s) ζ: one for all joints or one per joint.
    #[arg(long, allow_hyphen_values = true, value_name = "ZETA[,ZETA...]")]
    zeta: String,
    /// Damping ξ of the reference link ë + 2ξλė + λ²e = 0.
    #[arg(long, allow_hyphen_values = true, default_value = "0.8")]
    xi: String,
    /// Controller period h [s]; absent or 0 = continuous controller.
    #[arg(long, allow_hyphen_values = true)]
    period: Option<String>,
    /// Delay between measurement and command, in periods (needs --period).
    #[arg(long, allow_hyphen_values = true)]
    delay: Option<String>,
    /// What the discrete controller holds between ticks: acceleration | position.
    #[arg(long)]
    hold: Option<String>,
    /// Minimum damping ratio of the least damped closed-loop pole up to λmax.
    #[arg(long, allow_hyphen_values = true, default_value = "0.5")]
    min_damping: String,
    /// Required settling time of the initial error [s] (gives λmin).
    #[arg(long, allow_hyphen_values = true)]
    settle_time: Option<String>,
    /// Settling band as a fraction of the initial error.
    #[arg(long, allow_hyphen_values = true, default_value = "0.02")]
    settle_band: String,
    /// Write the root locus as SVG and PNG: FILE.svg or FILE.png gives both.
    #[arg(long, value_name = "FILE")]
    plot: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn one(text: &str, option: &str) -> Result<f64> {
    let v = parse_values(text, option)?;
    if v.len() != 1 {
        bail!("{option}: expected one value, got {}", v.len());
    }
    Ok(v[0])
}

fn integer(text: &str, option: &str) -> Result<i64> {
    text.trim()
        .parse::<i64>()
        .map_err(|_| anyhow::anyhow!("{option}: '{}' is not an integer", text.trim()))
}

/// The shortest and longest controller period the analysis takes `[s]` (100 kHz to 0.1 Hz).
const MIN_PERIOD: f64 = 1e-5;
const MAX_PERIOD: f64 = 10.0;

/// Every one of `values` (of `option`) at most `max`: else "OPTION: value K = V UNIT IS MAX UNIT".
fn at_most(values: &[f64], option: &str, max: f64, is: &str, unit: &str) -> Result<()> {
    match values.iter().position(|v| *v > max) {
        Some(i) => bail!(
            "{option}: value {} = {}{unit} {is} {max}{unit}",
            i + 1,
            num(values[i])
        ),
        None => Ok(()),
    }
}

/// The loop and requirements the arguments describe (the physical ranges here, the rest
/// validated by the library).
fn params(a: &TuneArgs) -> Result<(LoopParams, Requirements)> {
    let ts = parse_values(&a.t, "--T")?;
    let zetas = parse_values(&a.zeta, "--zeta")?;
    if zetas.len() != 1 && zetas.len() != ts.len() {
        bail!(
            "--zeta: expected 1 or {} values (one per --T), got {}",
            ts.len(),
            zetas.len()
        );
    }
    // The scenario's physical ranges (docs/scenario.md; the library rejects values ≤ 0): the
    // analysis's numerics are not meant for a drive of a billion seconds or a controller of a
    // picosecond.
    at_most(&ts, "--T", MAX_DRIVE_T, "is longer than", " s")?;
    at_most(&zetas, "--zeta", MAX_DRIVE_ZETA, "is above", "")?;
    let drives = ts
        .iter()
        .enumerate()
        .map(|(i, &t)| Servo2 {
            t,
            zeta: zetas[if zetas.len() == 1 { 0 } else { i }],
        })
        .collect();
    let period = match &a.period {
        Some(p) => one(p, "--period")?,
        None => 0.0,
    };
    if period > 0.0 && !(MIN_PERIOD..=MAX_PERIOD).contains(&period) {
        bail!(
            "--period: {} s is neither 0 (continuous) nor in [{}, {MAX_PERIOD}] s",
            num(period),
            num(MIN_PERIOD)
        );
    }
    let delay = a
        .delay
        .as_deref()
        .map(|d| integer(d, "--delay"))
        .transpose()?;
    let hold = a.hold.as_deref().map(str::parse::<Hold>).transpose()?;
    let timing = Timing::from_options(period, delay, hold)?;
    if timing == Timing::Continuous && hold.is_some() {
        bail!("--hold needs --period (a discrete controller)");
    }
    let xi = one(&a.xi, "--xi")?;
    if xi > MAX_XI {
        bail!("--xi: {} is above {MAX_XI}", num(xi));
    }
    let p = LoopParams { drives, xi, timing };
    p.validate()?;
    let req = Requirements {
        min_damping: one(&a.min_damping, "--min-damping")?,
        settle_time: a
            .settle_time
            .as_deref()
            .map(|s| one(s, "--settle-time"))
            .transpose()?,
        settle_band: one(&a.settle_band, "--settle-band")?,
    };
    Ok((p, req))
}

/// Upper half-plane poles (one per conjugate pair, real poles once).
fn upper(poles: &[Pole]) -> impl Iterator<Item = &Pole> {
    poles.iter().filter(|p| p.z.map_or(p.s.im, |z| z.im) >= 0.0)
}

fn pole_text(p: &Pole) -> String {
    let pm = |re: f64, im: f64, digits: usize| {
        if im.abs() < 1e-12 * (1.0 + re.abs()) {
            format!("{re:.digits$}")
        } else {
            format!("{re:.digits$} ± {:.digits$}i", im.abs())
        }
    };
    let s = if p.s.re.is_finite() {
        format!("s = {}", pm(p.s.re, p.s.im, 2))
    } else {
        "s = -inf".into()
    };
    let s = format!("{s:<24} damping {:.3}", p.damping);
    match p.z {
        Some(z) => format!("z = {:<24} |z| = {:.4}   {s}", pm(z.re, z.im, 4), z.norm()),
        None => s,
    }
}

fn print_text(p: &LoopParams, r: &Recommendation) {
    println!("loop: {}, xi = {}", p.timing.describe(), p.xi);
    for (i, d) in p.drives.iter().enumerate() {
        let mut tags = Vec::new();
        if i == r.governing_joint {
            tags.push("governs");
        }
        if i == r.slowest_joint && p.drives.len() > 1 {
            tags.push("slowest");
        }
        println!(
            "  joint {}: T = {} s, zeta = {}: lambda_crit = {:.3} 1/s{}",
            i + 1,
            d.t,
            d.zeta,
            r.per_joint_crit[i],
            if tags.is_empty() {
                String::new()
            } else {
                format!("  [{}]", tags.join(", "))
            }
        );
    }
    let how = match p.timing {
        Timing::Continuous => "closed form zeta*xi/(T*(xi^2+zeta^2))",
        Timing::Discrete(_) => "spectral radius of the sampled loop = 1",
    };
    println!("lambda_crit = {:.3} 1/s ({how})", r.lambda_crit);
    println!(
        "recommended lambda in [{}, {:.3}] 1/s",
        r.lambda_min.map_or("-".into(), |l| format!("{l:.3}")),
        r.lambda_max
    );
    println!(
        "  lambda_max = {:.3}: least damped pole damping {:.3} (required >= {}), gain margin {}, \
         settling ({} %) {}",
        r.lambda_max,
        r.damping_at_max,
        r.requirements.min_damping,
        r.gain_margin_at_max
            .map_or("none (unstable)".into(), |k| if k.is_finite() {
                format!("{k:.2}")
            } else {
                "> 1e4".into()
            }),
        r.requirements.settle_band * 100.0,
        r.settle_time_at_max
            .map_or("never".into(), |t| format!("{t:.3} s"))
    );
    println!("  poles at lambda_max:");
    for pole in upper(&r.poles_at_max) {
        println!("    joint {}: {}", pole.joint + 1, pole_text(pole));
    }
    if let (Some(l), Some(pm)) = (r.lambda_min, &r.poles_at_min) {
        println!(
            "  lambda_min = {l:.3}: settling {} (required <= {} s)",
            r.settle_time_at_min
                .map_or("never".into(), |t| format!("{t:.3} s")),
            r.requirements.settle_time.unwrap_or(f64::NAN)
        );
        println!("  poles at lambda_min:");
        for pole in upper(pm) {
            println!("    joint {}: {}", pole.joint + 1, pole_text(pole));
        }
    } else if r.requirements.settle_time.is_none() {
        println!("  lambda_min: no --settle-time given");
    }
    for w in &r.warnings {
        println!("warning: {w}");
    }
}

/// FILE.svg / FILE.png → FILE; any other name is the stem itself.
fn stem_of(file: &Path) -> PathBuf {
    match file.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("svg") || e.eq_ignore_ascii_case("png") => {
            file.with_extension("")
        }
        _ => file.to_path_buf(),
    }
}

/// Root locus: poles for λ from λcrit/100 to 1.5·λcrit, markers at λmin, λmax and λcrit.
fn plot(file: &Path, p: &LoopParams, r: &Recommendation) -> Result<()> {
    let discrete = matches!(p.timing, Timing::Discrete(_));
    let xy = |pole: &Pole| match pole.z {
        Some(z) if discrete => (z.re, z.im),
        _ => (pole.s.re, pole.s.im),
    };
    let n = 300;
    let (l0, l1) = (r.lambda_crit / 100.0, 1.5 * r.lambda_crit);
    let mut points = Vec::new();
    for i in 0..=n {
        let l = l0 + (l1 - l0) * i as f64 / n as f64;
        for pole in poles(p, l)? {
            let (re, im) = xy(&pole);
            points.push(LocusPoint { re, im, lambda: l });
        }
    }
    let mut markers = vec![Marker {
        label: format!(
            "λmax = {:.2} (damping {:.2})",
            r.lambda_max, r.damping_at_max
        ),
        shape: MarkerShape::Cross,
        points: r.poles_at_max.iter().map(xy).collect(),
    }];
    if let (Some(l), Some(pm)) = (r.lambda_min, &r.poles_at_min) {
        markers.push(Marker {
            label: format!("λmin = {l:.2}"),
            shape: MarkerShape::Triangle,
            points: pm.iter().map(xy).collect(),
        });
    }
    markers.push(Marker {
        label: format!("λcrit = {:.2}", r.lambda_crit),
        shape: MarkerShape::Square,
        points: poles(p, r.lambda_crit)?.iter().map(xy).collect(),
    });
    let drives = p
        .drives
        .iter()
        .map(|d| format!("T = {} s, ζ = {}", d.t, d.zeta))
        .collect::<Vec<_>>()
        .join("; ");
    let timing = match p.timing {
        Timing::Continuous => "continuous".to_string(),
        Timing::Discrete(s) => format!(
            "h = {} ms, d = {}, {} hold",
            s.period * 1e3,
            s.delay,
            s.hold
        ),
    };
    let chart = RootLocusChart {
        title: format!("Root locus: {drives}, ξ = {}; {timing}", p.xi),
        focus: true,
        points: &points,
        boundary: if discrete {
            Boundary::UnitCircle
        } else {
            Boundary::ImaginaryAxis
        },
        markers,
    };
    let stem = stem_of(file);
    if let Some(dir) = stem.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create directory", dir.display()))?;
    }
    write_root_locus(&stem, &chart)?;
    Ok(())
}

pub fn run(a: TuneArgs) -> Result<ExitCode> {
    let (p, req) = params(&a)?;
    let r = recommend(&p, &req)?;
    if let Some(file) = &a.plot {
        plot(file, &p, &r)?;
    }
    if a.json {
        println!("{}", report_json(&p, &r));
    } else {
        print_text(&p, &r);
        if let Some(file) = &a.plot {
            let stem = stem_of(file).display().to_string();
            println!("root locus: {stem}.svg and {stem}.png");
        }
    }
    Ok(ExitCode::SUCCESS)
}
