//! `pursuit rt-check`: can this host keep the RSI cycle? Wake-up latency and stalls of a
//! running real-time thread, measured at the priority and on the CPU the server would use
//! (see `pursuit_rt::host`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use pursuit_rt::host::{host_check, CheckParams, HostReport};

use super::{pin_to_cpu, realtime, write_json};

#[derive(Args)]
pub struct RtCheckArgs {
    /// The cycle to keep, ms (4: KR C4 RSI, 12: KR C2).
    #[arg(long, default_value_t = 4.0, value_parser = super::positive_f64)]
    cycle_ms: f64,
    /// Measuring time, s: half wake-ups, half spinning.
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// Pin to this CPU (as `pursuit rsi --cpu`).
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// SCHED_FIFO priority (as `pursuit rsi --rt-priority`); a failure is a warning.
    #[arg(long, value_name = "N", default_value_t = 10, value_parser = clap::value_parser!(i32).range(1..=99))]
    rt_priority: i32,
    /// Time one reply takes from the datagram to the send, µs (for the expected late replies;
    /// `pursuit rsi` prints its p50).
    #[arg(long, default_value_t = 30.0, value_parser = super::non_negative_f64)]
    reply_us: f64,
    /// Write the figures as JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

pub fn run(a: RtCheckArgs) -> Result<ExitCode> {
    if !(a.duration > 0.0 && a.duration.is_finite() && a.duration <= 86_400.0) {
        bail!("--duration: must be in (0, 86400] s, got {}", a.duration);
    }
    if let Some(dir) = a.json.as_ref().and_then(|p| p.parent()) {
        if !dir.as_os_str().is_empty() && !dir.is_dir() {
            bail!("--json: directory {} does not exist", dir.display());
        }
    }
    if let Some(cpu) = a.cpu {
        pin_to_cpu(cpu).map_err(|e| anyhow::anyhow!(e))?;
    }
    let rt = realtime(a.rt_priority);
    if let Err(e) = &rt {
        eprintln!("pursuit rt-check: warning: no real-time priority ({e}); measuring without");
    }
    let params = CheckParams {
        cycle: a.cycle_ms * 1e-3,
        wake_duration: a.duration / 2.0,
        spin_duration: a.duration / 2.0,
        ..CheckParams::default()
    };
    let bar = ProgressBar::new(1000);
    bar.set_style(
        ProgressStyle::with_template(
            "pursuit rt-check {bar:40} {percent:>3}% {elapsed}/{duration}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let r = host_check(&params, a.cpu, |f| {
        bar.set_position((f.clamp(0.0, 1.0) * 1000.0) as u64)
    })
    .map_err(|e| anyhow::anyhow!(e))?;
    bar.finish_and_clear();

    let where_ = match a.cpu {
        Some(c) => format!("CPU {c}"),
        None => "any CPU".into(),
    };
    let prio = if rt.is_ok() {
        format!("SCHED_FIFO {}", a.rt_priority)
    } else {
        "normal priority".into()
    };
    println!("{} ms cycle, {where_}, {prio}", fmt(r.cycle_ms));
    println!(
        "wake-up latency ({} wake-ups): p50 {} us, p99 {} us, p99.9 {} us, max {} us; {} of \
         them a tenth of the cycle late or more, {} a whole cycle",
        r.wake.samples,
        fmt(r.wake.p50_us),
        fmt(r.wake.p99_us),
        fmt(r.wake.p999_us),
        fmt(r.wake.max_us),
        r.wake.over_tenth_cycle,
        r.wake.over_cycle
    );
    println!(
        "stalls of a running thread ({} s spinning): {} over 20 us, max {} us; {} of a tenth \
         of the cycle or more, {} of a whole cycle ({} per minute); {} % of the time lost",
        fmt(r.spin_seconds),
        r.stall.samples,
        fmt(r.stall.max_us),
        r.stall.over_tenth_cycle,
        r.stall.over_cycle,
        fmt(r.cycle_stalls_per_minute),
        fmt(r.stall_fraction * 100.0)
    );
    if let Some(s) = r.steal_ms {
        println!(
            "steal time (the hypervisor ran something else) on {where_}: {} ms",
            fmt(s)
        );
    }
    println!("{}", verdict(&r, a.reply_us * 1e-6));
    if let Some(path) = &a.json {
        let report = RtCheckJson {
            host: &r,
            cpu: a.cpu,
            rt_priority_applied: rt.is_ok(),
            expected_late_replies_per_10_min: r.expected_late(a.reply_us * 1e-6, 600.0),
            suitable: suitable(&r),
        };
        write_json(path, &serde_json::to_value(&report)?)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The `--json` report: the host check's figures and what this run adds to them.
#[derive(serde::Serialize)]
struct RtCheckJson<'a> {
    #[serde(flatten)]
    host: &'a HostReport,
    /// The CPU the check ran on (`--cpu`).
    cpu: Option<usize>,
    /// Real-time priority was applied.
    rt_priority_applied: bool,
    expected_late_replies_per_10_min: f64,
    /// No wake-up and no stall of a whole cycle.
    suitable: bool,
}

/// No wake-up and no stall of a whole cycle.
fn suitable(r: &HostReport) -> bool {
    r.wake.over_cycle == 0 && r.stall.over_cycle == 0
}

fn verdict(r: &HostReport, reply_s: f64) -> String {
    if suitable(r) {
        return format!(
            "verdict: kept the {} ms cycle throughout (worst wake-up {} us, worst stall {} us)",
            fmt(r.cycle_ms),
            fmt(r.wake.max_us),
            fmt(r.stall.max_us)
        );
    }
    format!(
        "verdict: does not keep the {} ms cycle reliably: wake-ups a whole cycle late: {}, \
         stalls of a whole cycle: {}; at {} us per reply expect about {} late replies per 10 \
         minutes from stalls alone{}",
        fmt(r.cycle_ms),
        r.wake.over_cycle,
        r.stall.over_cycle,
        fmt(reply_s * 1e6),
        fmt(r.expected_late(reply_s, 600.0)),
        match r.steal_ms {
            Some(s) if s > 0.0 => " (steal time says a hypervisor is taking the CPU)",
            _ => "",
        }
    )
}

/// Three significant digits, no exponent.
fn fmt(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let digits = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    format!("{x:.digits$}")
}
