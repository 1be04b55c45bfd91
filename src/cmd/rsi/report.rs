//! What `pursuit rsi` says: the session's events on stderr as they happen, and the closing
//! report (stderr and `--stats-json`).

#[allow(unused_imports)]
use super::*;

/// What has been said on stderr during the session (each said once, as it happens).
#[derive(Default)]
pub(super) struct Said {
    announced: u64,
    announced_stop: bool,
    warned_unusable: bool,
    announced_step: bool,
}

impl Said {
    /// After a datagram: a new run's start pose, the IPOC step, unusable datagrams, a stop.
    pub(super) fn after_datagram(
        &mut self,
        server: &RsiServer,
        scenario: &Scenario,
        from: std::net::SocketAddr,
    ) {
        let runs = server.session().stats().runs;
        if runs > self.announced {
            if let Some(s) = server.session().start_deg() {
                self.announced = runs;
                let which = if runs > 1 {
                    format!("new RSI run (#{runs}), ")
                } else {
                    String::new()
                };
                let source = match server.session().start_source() {
                    Some(StartSource::AIPos) => {
                        " from AIPos (the datagrams carry no ASPos: corrections are \
                         relative to the measured pose)"
                    }
                    _ => " from ASPos",
                };
                eprintln!(
                    "pursuit rsi: robot {from}: {which}start pose latched{source} [{}] deg",
                    fmt_deg(&s)
                );
                self.announced_stop = false;
            }
        }
        // Datagrams arrive but none is usable: say so at once, not at exit.
        let st = server.session().stats();
        if !self.announced_step && st.ipoc_units_per_cycle > 0 {
            self.announced_step = true;
            let cycle_ms = (period_s(scenario) * 1e3).round() as u64;
            let u = st.ipoc_units_per_cycle;
            if u == 1 && cycle_ms > 1 {
                eprintln!(
                    "pursuit rsi: IPOC steps by 1 per cycle (a cycle counter, as on a KR C2 \
                     and the public simulators): timing the law at {cycle_ms} ms per step"
                );
            } else if st.ipoc_step_mismatch {
                eprintln!(
                    "pursuit rsi: WARNING: IPOC steps by {u} ms but the scenario's period \
                     (--cycle) is {cycle_ms} ms: the robot's interpolation cycle is {u} ms; \
                     the law is timed by the IPOC, the controller gains assume {cycle_ms} ms \
                     (set [controller] period = {:.3})",
                    u as f64 * 1e-3
                );
            }
        }
        if !self.warned_unusable && st.runs == 0 && st.datagrams >= UNUSABLE_WARN_AFTER {
            self.warned_unusable = true;
            eprintln!(
                "pursuit rsi: WARNING: {} datagrams from {from} and none usable (the \
                 last: {}); the robot is held with zero correction. Check the \
                 ETHERNET configuration's names (--tags, --axis-tag, --sen-type) and \
                 that it sends AIPos",
                st.datagrams,
                server
                    .session()
                    .last_error()
                    .map_or("?".to_string(), |e| e.to_string())
            );
        }
        if !self.announced_stop {
            if let Some(cause) = server.stop_cause() {
                self.announced_stop = true;
                eprintln!(
                    "pursuit rsi: {}: ramping to a stop, then holding",
                    cause.as_str()
                );
            }
        }
    }
}

/// How a session ended, for [`report`].
pub(super) struct SessionEnd<'a> {
    pub(super) exit: &'static str,
    pub(super) stamped: bool,
    pub(super) from_arrival: &'a LatencyHistogram,
    pub(super) rx_counters: Option<ReceiverCounters>,
    pub(super) log_dropped: Option<u64>,
    pub(super) send_errors: u64,
    pub(super) recv_errors: u64,
    pub(super) listen: String,
}

/// The `--stats-json` report: the server's statistics and the session's own figures.
#[derive(Serialize)]
pub(super) struct StatsJson<'a> {
    #[serde(flatten)]
    server: &'a ServerStats,
    #[serde(skip_serializing_if = "Option::is_none")]
    arrival_to_send_p50_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    arrival_to_send_p99_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    arrival_to_send_max_us: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    late_from_arrival: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    measurement_lines: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    malformed_measurement_lines: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    measurement_queue_overflow: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    log_records_dropped: Option<u64>,
    exit_reason: &'a str,
    send_errors: u64,
    recv_errors: u64,
    listen: &'a str,
}

/// The closing lines on stderr and `--stats-json`.
pub(super) fn report(
    server: &RsiServer,
    end: &SessionEnd,
    stats_json: Option<&std::path::Path>,
) -> Result<()> {
    let stats = server.stats();
    eprintln!(
        "pursuit rsi: {}: {} cycles, {} late replies, {} malformed, {} rejected (out of \
         range); reply latency p50 {:.0} us, p99 {:.0} us, max {:.0} us; robot Delay {}",
        end.exit,
        stats.cycles,
        stats.late_replies,
        stats.malformed,
        stats.rejected_datagrams,
        stats.reply_latency_p50_us,
        stats.reply_latency_p99_us,
        stats.reply_latency_max_us,
        stats.robot_delay
    );
    if stats.tracked_cycles > 0 {
        eprintln!(
            "pursuit rsi: tracking |e| rms {:.3e} m, max {:.3e} m, final {:.3e} m, settled {}",
            stats.error_rms_m,
            stats.error_max_m,
            stats.error_final_m,
            stats
                .settle_time_s
                .map_or("never".into(), |s| format!("at {s:.3} s"))
        );
    }
    if let Some(used) = stats.measurements_used {
        let lines = end.rx_counters.map_or(String::new(), |c| {
            format!(
                "; {} lines received, {} malformed, {} dropped (queue full)",
                c.lines, c.malformed, c.queue_overflow
            )
        });
        eprintln!(
            "pursuit rsi: measurements used {used}, rejected {}{lines}",
            stats.measurements_rejected.unwrap_or(0)
        );
    }
    if end.stamped {
        eprintln!(
            "pursuit rsi: from the kernel's arrival time stamp to send: p50 {:.0} us, p99 {:.0} \
             us, max {:.0} us, {} later than the cycle",
            end.from_arrival.quantile_us(0.5),
            end.from_arrival.quantile_us(0.99),
            end.from_arrival.max_us(),
            end.from_arrival.late()
        );
    }
    if let Some(path) = stats_json {
        let arrival = |v: f64| end.stamped.then_some(v);
        let v = StatsJson {
            server: &stats,
            arrival_to_send_p50_us: arrival(end.from_arrival.quantile_us(0.5)),
            arrival_to_send_p99_us: arrival(end.from_arrival.quantile_us(0.99)),
            arrival_to_send_max_us: arrival(end.from_arrival.max_us()),
            late_from_arrival: end.stamped.then(|| end.from_arrival.late()),
            measurement_lines: end.rx_counters.map(|c| c.lines),
            malformed_measurement_lines: end.rx_counters.map(|c| c.malformed),
            measurement_queue_overflow: end.rx_counters.map(|c| c.queue_overflow),
            log_records_dropped: end.log_dropped,
            exit_reason: end.exit,
            send_errors: end.send_errors,
            recv_errors: end.recv_errors,
            listen: &end.listen,
        };
        write_json(path, &serde_json::to_value(&v)?)?;
    }
    Ok(())
}

/// Unusable datagrams (no run started) before the loud warning: 25 cycles, 0.1 s at 4 ms.
pub(super) const UNUSABLE_WARN_AFTER: u64 = 25;
