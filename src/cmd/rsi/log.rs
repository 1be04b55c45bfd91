//! `--log`: one CSV row per cycle, written by a thread of its own.

#[allow(unused_imports)]
use super::*;

/// One cycle of `--log`.
pub(super) struct LogRecord {
    ipoc: u64,
    t: f64,
    latency_ns: u64,
    aipos: [f64; 6],
    correction: [f64; 6],
    error_m: f64,
    phase: &'static str,
}

impl LogRecord {
    /// The record of the datagram just answered (none before the first well-formed one).
    pub(super) fn of(server: &RsiServer, latency_ns: u64) -> Option<LogRecord> {
        let session = server.session();
        Some(LogRecord {
            ipoc: session.reply_ipoc()?,
            t: server.last_t(),
            latency_ns,
            aipos: session.frame()?.aipos.v,
            correction: session.correction_deg(),
            error_m: server.last_error_m().unwrap_or(f64::NAN),
            phase: server.phase_name(),
        })
    }
}

/// The `--log` writer thread: CSV rows until the channel closes.
pub(super) fn write_log(
    file: std::fs::File,
    rx: std::sync::mpsc::Receiver<LogRecord>,
) -> std::io::Result<()> {
    use std::io::Write;
    let mut w = std::io::BufWriter::new(file);
    writeln!(
        w,
        "ipoc,t_s,reply_latency_us,a1,a2,a3,a4,a5,a6,ak1,ak2,ak3,ak4,ak5,ak6,error_m,phase"
    )?;
    while let Ok(r) = rx.recv() {
        write!(w, "{},{:.3},{:.1}", r.ipoc, r.t, r.latency_ns as f64 / 1e3)?;
        for v in r.aipos.iter().chain(&r.correction) {
            write!(w, ",{v:.6}")?;
        }
        if r.error_m.is_finite() {
            writeln!(w, ",{:.6e},{}", r.error_m, r.phase)?;
        } else {
            writeln!(w, ",,{}", r.phase)?;
        }
    }
    w.flush()
}

pub fn fmt_deg(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}
