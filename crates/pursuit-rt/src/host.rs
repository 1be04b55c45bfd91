//! The host side of real time: `SCHED_FIFO` priority with locked memory, pinning to a CPU, and
//! a check of how well this machine keeps a cycle (`pursuit rt-check`).
//!
//! The check answers the question an integrator asks before putting a PC between a vision
//! system and a robot controller: *can this host answer every 4 ms?* It measures two things,
//! each at the priority and on the CPU the server would use:
//!
//! - **wake-up latency** (as `cyclictest` does): the thread sleeps to absolute deadlines one
//!   cycle apart (`clock_nanosleep(TIMER_ABSTIME)`) and records how late it woke;
//! - **stalls of a running thread** (as `hwlatdetect` does): the thread spins reading the
//!   monotonic clock and records every gap between two readings. A gap is time the CPU was
//!   taken from a runnable real-time thread: interrupts, the kernel, or — on a virtual machine
//!   — the hypervisor running something else on the physical CPU. Spinning runs in bursts of
//!   80 % duty so that the kernel's real-time throttling (`sched_rt_runtime_us`, 95 % by
//!   default) never shows up as a stall.
//!
//! The hypervisor's share is also read from the kernel's per-CPU steal time (`/proc/stat`).
//! Nothing a user-space program does removes a stall of the second kind: a reply being
//! computed when one starts is late by the stall's length.

use std::time::Duration;

use pursuit_sim::latency::LatencyHistogram;
use serde::Serialize;

/// Give the calling thread real-time priority (`SCHED_FIFO` at `priority`, 1..=99) and lock
/// the process's memory (no page faults in the cycle). Not fatal: returns why it failed (e.g.
/// no `CAP_SYS_NICE`), for a warning.
pub fn realtime(priority: i32) -> Result<(), String> {
    if !(1..=99).contains(&priority) {
        return Err(format!("--rt-priority {priority}: must be in 1..=99"));
    }
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: plain system calls on the calling thread/process with a valid argument.
        let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if r != 0 {
            return Err(format!("SCHED_FIFO: {}", std::io::Error::last_os_error()));
        }
        // SAFETY: as above.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            return Err(format!("mlockall: {}", std::io::Error::last_os_error()));
        }
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    {
        Err("real-time priority is only supported on Linux".into())
    }
}

/// Run the calling thread only on CPU `cpu` (Linux `sched_setaffinity`). Fails with the
/// reason (no such CPU, not allowed by the cpuset, not Linux).
pub fn pin_to_cpu(cpu: usize) -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(format!("--cpu {cpu}: no such CPU"));
        }
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET is given an index below
        // CPU_SETSIZE; sched_setaffinity reads exactly size_of::<cpu_set_t>() bytes.
        let r = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if r != 0 {
            return Err(format!("--cpu {cpu}: {}", std::io::Error::last_os_error()));
        }
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    {
        Err(format!("--cpu {cpu}: pinning is only supported on Linux"))
    }
}

/// What `host_check` measures and how.
#[derive(Clone, Debug)]
pub struct CheckParams {
    /// The cycle to keep `[s]` (4 ms: KR C4 RSI; 12 ms: KR C2).
    pub cycle: f64,
    /// Time spent measuring wake-up latency `[s]`.
    pub wake_duration: f64,
    /// Time spent spinning to find stalls `[s]`.
    pub spin_duration: f64,
    /// A gap between two clock readings longer than this is a stall `[s]`.
    pub stall_threshold: f64,
}

impl CheckParams {
    /// Check the parameters: a positive cycle and threshold, durations in [0, 1 day].
    pub fn validate(&self) -> Result<(), String> {
        let finite_pos = |v: f64| v > 0.0 && v.is_finite();
        let duration = |v: f64| (0.0..=86_400.0).contains(&v);
        if !finite_pos(self.cycle) {
            return Err(format!("cycle: must be positive, got {}", self.cycle));
        }
        if !finite_pos(self.stall_threshold) {
            return Err(format!(
                "stall threshold: must be positive, got {}",
                self.stall_threshold
            ));
        }
        if !duration(self.wake_duration) || !duration(self.spin_duration) {
            return Err("durations: must be in [0, 86400] s".into());
        }
        Ok(())
    }
}

impl Default for CheckParams {
    fn default() -> Self {
        CheckParams {
            cycle: 0.004,
            wake_duration: 10.0,
            spin_duration: 10.0,
            stall_threshold: 20e-6,
        }
    }
}

/// Latency distribution of one phase of the check, in microseconds.
#[derive(Clone, Debug, Default, Serialize)]
pub struct LatencyFigures {
    /// Samples taken (wake-ups, or stalls above the threshold).
    pub samples: u64,
    /// Median `[µs]`.
    pub p50_us: f64,
    /// 99th percentile `[µs]`.
    pub p99_us: f64,
    /// 99.9th percentile `[µs]`.
    pub p999_us: f64,
    /// Largest `[µs]`.
    pub max_us: f64,
    /// Samples of at least 10 % of the cycle.
    pub over_tenth_cycle: u64,
    /// Samples of at least one cycle: a reply this late misses the cycle.
    pub over_cycle: u64,
}

/// The outcome of `host_check`.
#[derive(Clone, Debug, Serialize)]
pub struct HostReport {
    /// The cycle checked `[ms]`.
    pub cycle_ms: f64,
    /// Wake-up latency at absolute deadlines one cycle apart.
    pub wake: LatencyFigures,
    /// Stalls (gaps above the threshold) seen by a spinning thread; `samples` = stalls.
    pub stall: LatencyFigures,
    /// Seconds actually spent spinning.
    pub spin_seconds: f64,
    /// Time the spinning thread lost to stalls, as a fraction of the spin time.
    pub stall_fraction: f64,
    /// Stalls of at least one cycle per minute of spinning.
    pub cycle_stalls_per_minute: f64,
    /// Steal time the kernel accounted on the CPUs during the check `[ms]` (virtual machines;
    /// `None` where `/proc/stat` is not readable).
    pub steal_ms: Option<f64>,
}

impl HostReport {
    /// Expected replies later than the cycle per `seconds` of serving, if each reply takes
    /// `busy` seconds from the datagram to the send: a stall of a cycle or more that starts
    /// within that window makes the reply late.
    pub fn expected_late(&self, busy: f64, seconds: f64) -> f64 {
        let rate = self.cycle_stalls_per_minute / 60.0; // stalls ≥ cycle per second
        rate * (busy / self.cycle_ms * 1e3).min(1.0) * seconds
    }
}

/// The figures of a [`host_check`] phase.
fn figures(h: &LatencyHistogram, cycle_ns: u64) -> LatencyFigures {
    LatencyFigures {
        samples: h.count(),
        p50_us: h.quantile_us(0.5),
        p99_us: h.quantile_us(0.99),
        p999_us: h.quantile_us(0.999),
        max_us: h.max_us(),
        over_tenth_cycle: h.at_least(cycle_ns / 10),
        over_cycle: h.at_least(cycle_ns),
    }
}

/// Monotonic clock in nanoseconds.
fn now_ns() -> u64 {
    #[cfg(unix)]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid out-pointer.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
    }
    #[cfg(not(unix))]
    {
        use std::sync::OnceLock;
        static START: OnceLock<std::time::Instant> = OnceLock::new();
        START
            .get_or_init(std::time::Instant::now)
            .elapsed()
            .as_nanos() as u64
    }
}

/// Sleep until the monotonic clock reads `deadline_ns`.
fn sleep_until_ns(deadline_ns: u64) {
    #[cfg(target_os = "linux")]
    {
        let ts = libc::timespec {
            tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: `ts` is valid; a null remainder is allowed with TIMER_ABSTIME.
        while unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        } == libc::EINTR
        {}
    }
    #[cfg(not(target_os = "linux"))]
    {
        let now = now_ns();
        if deadline_ns > now {
            std::thread::sleep(Duration::from_nanos(deadline_ns - now));
        }
    }
}

/// Total steal time of the CPUs in `/proc/stat` `[ms]`: all CPUs, or only `cpu`.
fn steal_ms(cpu: Option<usize>) -> Option<f64> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    let want = match cpu {
        Some(c) => format!("cpu{c}"),
        None => "cpu".to_string(),
    };
    let line = text
        .lines()
        .find(|l| l.split_whitespace().next() == Some(want.as_str()))?;
    // user nice system idle iowait irq softirq steal …, in USER_HZ ticks.
    let steal: f64 = line.split_whitespace().nth(8)?.parse().ok()?;
    // SAFETY: sysconf has no memory effects.
    #[cfg(unix)]
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    #[cfg(not(unix))]
    let hz = 100.0;
    Some(steal * 1e3 / hz.max(1.0))
}

/// Measure how well the calling thread keeps `params.cycle` on this host (see the module
/// docs). Call it after `realtime` and `pin_to_cpu`, as the server would run. `cpu` names the
/// CPU the thread is pinned to, for its steal time (all CPUs if `None`). `progress` is called
/// with the fraction done now and then.
pub fn host_check(
    params: &CheckParams,
    cpu: Option<usize>,
    mut progress: impl FnMut(f64),
) -> Result<HostReport, String> {
    params.validate()?;
    let cycle_ns = (params.cycle * 1e9).round().max(1.0) as u64;
    let total = params.wake_duration + params.spin_duration;
    let steal0 = steal_ms(cpu);

    // Phase 1: wake-ups at absolute deadlines.
    let mut wake = LatencyHistogram::new(20_000, cycle_ns);
    let cycles = (params.wake_duration / params.cycle).round() as u64;
    let mut deadline = now_ns() + cycle_ns;
    for k in 0..cycles {
        sleep_until_ns(deadline);
        let late = now_ns().saturating_sub(deadline);
        wake.record(late);
        deadline += cycle_ns;
        // A wake-up later than a whole cycle skips the deadlines it missed, as a server would.
        let now = now_ns();
        if deadline < now {
            deadline += (now - deadline) / cycle_ns * cycle_ns + cycle_ns;
        }
        if k % 250 == 0 && total > 0.0 {
            progress((k as f64 * params.cycle) / total);
        }
    }

    // Phase 2: spinning in bursts of 8 ms every 10 ms (80 % duty, below RT throttling).
    let mut stall = LatencyHistogram::new(20_000, cycle_ns);
    let threshold_ns = (params.stall_threshold * 1e9).max(1.0) as u64;
    let burst_ns = 8_000_000u64;
    let rest = Duration::from_millis(2);
    let spin_ns_total = (params.spin_duration * 1e9) as u64;
    let mut spun_ns = 0u64;
    let mut lost_ns = 0u64;
    let mut last_progress = 0u64;
    while spun_ns < spin_ns_total {
        let start = now_ns();
        let mut prev = start;
        let end = start + burst_ns.min(spin_ns_total - spun_ns);
        loop {
            let t = now_ns();
            let gap = t - prev;
            if gap >= threshold_ns {
                stall.record(gap);
                lost_ns += gap;
            }
            prev = t;
            if t >= end {
                break;
            }
        }
        spun_ns += prev - start;
        std::thread::sleep(rest);
        if spun_ns - last_progress > 250_000_000 && total > 0.0 {
            last_progress = spun_ns;
            progress((params.wake_duration + spun_ns as f64 / 1e9) / total);
        }
    }
    let steal = match (steal0, steal_ms(cpu)) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    let spin_seconds = spun_ns as f64 / 1e9;
    let stall_figures = figures(&stall, cycle_ns);
    Ok(HostReport {
        cycle_ms: params.cycle * 1e3,
        wake: figures(&wake, cycle_ns),
        cycle_stalls_per_minute: if spin_seconds > 0.0 {
            stall_figures.over_cycle as f64 * 60.0 / spin_seconds
        } else {
            0.0
        },
        stall: stall_figures,
        spin_seconds,
        stall_fraction: if spun_ns > 0 {
            lost_ns as f64 / spun_ns as f64
        } else {
            0.0
        },
        steal_ms: steal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_check_reports_sane_figures() {
        let p = CheckParams {
            cycle: 0.004,
            wake_duration: 0.1,
            spin_duration: 0.05,
            stall_threshold: 20e-6,
        };
        let r = host_check(&p, None, |_| {}).unwrap();
        assert_eq!(r.wake.samples, 25);
        // It spins at least as long as asked (how much longer is the machine's business).
        assert!(
            r.spin_seconds >= 0.05 && r.spin_seconds.is_finite(),
            "{}",
            r.spin_seconds
        );
        assert!(r.stall_fraction >= 0.0 && r.stall_fraction <= 1.0);
        assert!(r.wake.p50_us <= r.wake.max_us);
        let e = r.expected_late(25e-6, 600.0);
        assert!(e >= 0.0 && e.is_finite());
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let p = CheckParams {
                cycle: bad,
                ..CheckParams::default()
            };
            assert!(host_check(&p, None, |_| {}).is_err(), "{bad}");
        }
    }
}
