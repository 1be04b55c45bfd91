//! # pursuit-rt
//!
//! The operating-system side of `pursuit`'s real-time commands, kept apart from the algorithms:
//! sockets and threads of `pursuit live` / `live-send` and the measurement receiver of `pursuit
//! rsi` ([`live`]), and the host's real time — `SCHED_FIFO` with locked memory, CPU pinning and
//! the wake-up/stall check behind `pursuit rt-check` ([`host`]). The per-tick work these drive is
//! socket-free and lives in `pursuit-sim` (`live::LiveCore`, `rsi_server::RsiServer`).
//!
//! ```
//! // A short host check: how late this thread wakes at 4 ms deadlines and how long it is
//! // stalled while it runs (no real-time priority asked for, so it runs anywhere).
//! use pursuit_rt::host::{host_check, CheckParams};
//! let params = CheckParams { wake_duration: 0.05, spin_duration: 0.02, ..CheckParams::default() };
//! let report = host_check(&params, None, |_| {}).unwrap();
//! assert!(report.wake.samples > 0);
//! ```

pub mod host;
pub mod live;
