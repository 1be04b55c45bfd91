//! # pursuit-sim
//!
//! The simulator of the pursuit loop (the paper's Fig. 1), scenario files, target laws,
//! measurement models, run outputs (trace, summary, plots, replays) and the paper's study.
//! Set-up may allocate; a run streams its trace to a [`sim::TraceSink`] and is deterministic.
//!
//! ```
//! use pursuit_sim::scenario::{LoadOptions, Scenario};
//! use pursuit_sim::sim::{run, NoTrace};
//!
//! // the paper's KR 30-3 (three transport axes) chasing a target 10 cm away that moves at
//! // 0.2 m/s, ideal drives, 2 s
//! let text = r#"
//! [robot]
//! preset = "kr30-3-transport"
//! [target]
//! position = ["1.4 + 0.2*t", "0.1", "1.0"]
//! [sim]
//! duration = 2.0
//! "#;
//! let scenario = Scenario::from_str(text, "example.toml", "example", &LoadOptions::default()).unwrap();
//! let summary = run(&scenario, &mut NoTrace).unwrap();
//! assert!(summary.final_error_m < 0.01);
//! ```

// Index loops over joints and matrix rows read like the equations they implement.
#![allow(clippy::needless_range_loop)]
pub mod error_stats;
pub mod eval_estimation;
pub mod identify;
pub mod latency;
pub mod live;
pub mod measured;
pub mod measurement;
pub mod output;
pub mod paper;
pub mod plot;
pub mod plot_locus;
pub mod plot_sweep;
pub mod replay;
pub mod rsi_server;

pub mod scenario;
pub mod sim;
pub mod sweep;
pub mod target_law;
pub mod tune_report;
