//! # pursuit-sim
//!
//! The simulator of the pursuit loop (the paper's Fig. 1), scenario files, target laws,
//! measurement models, run outputs (trace, summary, plots, replays) and the paper's study.

// Index loops over joints and matrix rows read like the equations they implement.
#![allow(clippy::needless_range_loop)]
pub mod identify;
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
pub mod rt;
pub mod scenario;
pub mod sim;
pub mod sweep;
pub mod target_law;
pub mod tune_report;
