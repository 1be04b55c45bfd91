//! Replays: a run drawn as a 3-D stick figure, as an animated GIF (and PNG stills).
//!
//! The robot is drawn through its joint frames (from [`pursuit_core::kinematics()`]): link
//! segments from the base through every movable joint's frame origin to the tool point, a
//! marker on each joint, the tool frame's axes; the target as a ring with its frame's axes (pose
//! tasks); the target's and the tool's paths as trails; the time and |e| in the corner. Four
//! panels (a perspective view and the front, side and top orthographic views) or one chosen
//! view, with axes fixed over the whole replay so that frames are comparable.
//!
//! A replay is drawn after the run from a decimated series ([`ReplayTrack`], bounded memory),
//! never during it. Drawing uses plotters on an RGB buffer; the GIF is encoded with a fixed
//! palette (the drawing's colours, their blends with white, a grey ramp and a colour cube) and
//! each frame after the first holds only the pixels that changed (the others transparent), so a
//! replay is small, fast to write and bit-identical for the same input.
//!
//! Besides the simulator's series, a replay can be read from a recorded run
//! ([`ReplayTrack::from_log_file`]): the `trace.csv` of `pursuit run` or a `pursuit rsi --log`
//! CSV (axis positions `a1..a6` in degrees).

use std::borrow::Cow;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use nalgebra::{Rotation3, Vector3};
use plotters::backend::RGBPixel;
use plotters::coord::Shift;
use plotters::prelude::*;
use pursuit_core::kinematics::forward_kinematics;
use pursuit_core::{Data, Model, MAX_DOF};

use crate::plot::ensure_font;

mod lzw;

/// Errors of a replay.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// A recorded run could not be read.
    #[error("{path}:{line}: {message}")]
    Log {
        /// File.
        path: String,
        /// Line (1-based).
        line: u64,
        /// What is wrong.
        message: String,
    },
    /// Nothing to draw.
    #[error("{0}: no sample with finite joint positions to replay")]
    Empty(String),
    /// Options out of range.
    #[error("{0}")]
    Options(String),
    /// plotters failed.
    #[error("{path}: cannot draw the replay: {message}")]
    Draw {
        /// Output file.
        path: String,
        /// What failed.
        message: String,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReplayError + '_ {
    move |source| ReplayError::Io {
        path: path.display().to_string(),
        source,
    }
}

mod encode;
mod layout;
mod options;
mod projection;
mod render;
#[cfg(test)]
mod tests;
mod text;
mod track;

use encode::*;
use layout::*;
pub use options::*;
pub use projection::*;
pub use render::*;
pub use track::*;
