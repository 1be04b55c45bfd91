//! The integration test binary: every cross-module test of pursuit lives under this one target.

mod alloc_count;
mod bad_input;
mod campaign;
mod chains;
mod cli;
mod common;
mod estimation;
mod golden;
mod identify;
mod kinematics;
mod live_mode;
mod pose;
mod replay;
mod rsi;
mod sim;
mod stability;
mod sweep;
mod tune;
