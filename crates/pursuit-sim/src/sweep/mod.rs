//! Parameter sweeps: a base scenario plus axes over any of its keys, expanded into runs (a grid
//! or a seeded random design), run in parallel, gathered into one table.
//!
//! A sweep file (TOML; `docs/python.md` has the full format):
//!
//! ```toml
//! base = "paper.toml"                 # the base scenario, relative to this file
//! metric = "rms_error_after_settle_m" # the summary field the plot shows (optional)
//! [design]
//! kind = "grid"                       # or "random" (with samples = N, seed = S)
//! [[axis]]
//! key = "controller.lambda.max"       # a dotted scenario key
//! values = [8.0, 10.0, 12.0]          # or range = [lo, hi] with steps = N (grid)
//! [[axis]]
//! key = "drive.T"
//! range = [0.018, 0.036]
//! steps = 3
//! ```
//!
//! Every run is the base scenario's TOML with the axis values set at their keys, loaded and
//! validated like a scenario file before anything runs ([`SweepPlan::check`]). The table has a
//! `run` column, one column per axis and one per summary field (nested fields dotted, the run's
//! `wall_time_s` left out): the same sweep gives the same table whatever the number of threads,
//! and whatever executes the runs (the Python package's Ray executor builds it with
//! [`SweepPlan::table_csv`] from the same summaries).

use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::Value as Json;

use crate::scenario::{LoadOptions, Scenario};
use crate::sim::{self, Sample, Summary, TraceSink};

/// At most this many runs in one sweep.
pub const MAX_RUNS: usize = 1_000_000;

/// Errors of a sweep: the file, the key and what is wrong.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// The sweep file is wrong.
    #[error("{path}: {message}")]
    Spec {
        /// Sweep file.
        path: String,
        /// What is wrong (naming the key).
        message: String,
    },
    /// One run's scenario does not load.
    #[error("{path}: run {run} ({values}): {message}")]
    Run {
        /// Sweep file.
        path: String,
        /// Run number (from 0).
        run: usize,
        /// Its axis values, `key = value, ...`.
        values: String,
        /// The scenario error.
        message: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    base: String,
    #[serde(default)]
    metric: Option<String>,
    #[serde(default)]
    design: DesignFile,
    #[serde(default)]
    axis: Vec<AxisFile>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct DesignFile {
    #[serde(default)]
    kind: Option<String>,
    #[serde(default)]
    samples: Option<usize>,
    #[serde(default)]
    seed: Option<u64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisFile {
    key: String,
    #[serde(default)]
    values: Option<Vec<toml::Value>>,
    #[serde(default)]
    range: Option<Vec<f64>>,
    #[serde(default)]
    steps: Option<usize>,
    #[serde(default)]
    integer: bool,
}

/// How the runs are chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Design {
    /// Every combination of the axes' values (the last axis varies fastest).
    Grid,
    /// `samples` runs, each axis drawn independently (uniform in its range, or one of its
    /// values), from a ChaCha8 generator seeded with `seed`.
    Random {
        /// Number of runs.
        samples: usize,
        /// Seed.
        seed: u64,
    },
}

/// One axis of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Dotted scenario key (`controller.lambda.max`).
    pub key: String,
    /// Explicit values (grid: all of them; random: one drawn per run).
    pub values: Option<Vec<toml::Value>>,
    /// Range `[lo, hi]` (grid: `steps` evenly spaced values; random: uniform).
    pub range: Option<(f64, f64)>,
    /// Grid steps over the range (≥ 2).
    pub steps: usize,
    /// Round the range's values to integers (e.g. `measurement.seed`).
    pub integer: bool,
}

/// A parsed sweep file.
#[derive(Debug, Clone)]
pub struct SweepSpec {
    /// Sweep file (for messages).
    pub source: String,
    /// The base scenario's file.
    pub base_path: PathBuf,
    base: toml::Table,
    /// The plotted summary field.
    pub metric: Option<String>,
    /// How runs are chosen.
    pub design: Design,
    /// The axes.
    pub axes: Vec<Axis>,
}

/// One run of a sweep: its axis values and scenario text.
#[derive(Debug, Clone)]
pub struct SweepRun {
    /// Run number (from 0).
    pub index: usize,
    /// One value per axis.
    pub values: Vec<toml::Value>,
    /// The base scenario with the values set (TOML).
    pub scenario: String,
}

/// The runs of a sweep, ready to run.
#[derive(Debug, Clone)]
pub struct SweepPlan {
    /// The sweep.
    pub spec: SweepSpec,
    /// The runs, in order.
    pub runs: Vec<SweepRun>,
}

mod plan;
mod spec;
#[cfg(test)]
mod tests;

pub use plan::*;
use spec::*;
