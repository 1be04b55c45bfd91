//! # pursuit-core
//!
//! The real-time part of `pursuit`: robot models, kinematics (pose, Jacobian and its time
//! derivative in one allocation-free pass), and — in the `control` modules — the pursuit law,
//! the λ tuner and the drive models.
//!
//! Style follows Pinocchio's model/data split: a [`Model`] is built once and never mutated by
//! algorithms; a [`Data`] workspace sized from the model holds every buffer; algorithms are free
//! functions `algorithm(&model, &mut data, inputs)`.
//!
//! Real-time modules (a call allocates nothing and never panics): `kinematics`, `control`,
//! `estimator`, `rsi`. Offline modules (set-up and analysis; they may allocate): `model`
//! loading, `stability`, `ik`, `tomlx`.
//!
//! ```
//! use nalgebra::Vector3;
//! use pursuit_core::control::controller::{ControllerParams, PursuitController, TickInput};
//! use pursuit_core::{forward_kinematics, Data, Model, TargetState};
//!
//! // the KUKA KR 30-3, its tool 10 cm off at the start
//! let model = Model::preset("kr30-3").unwrap();
//! let q = [0.0, -1.2, 1.3, 0.0, 0.6, 0.0];
//! let mut data = Data::new(&model);
//! forward_kinematics(&model, &mut data, &q).unwrap();
//! let mut target = TargetState::at_rest(data.tool_position() + Vector3::new(0.1, 0.0, 0.0));
//! target.orientation = data.world_from_tool().rotation;
//!
//! // one controller tick of 4 ms: program acceleration, position and velocity
//! let controller = PursuitController::new(&model, ControllerParams::default_for(&model));
//! let mut state = controller.init(&q, &[0.0; 6]);
//! let out = controller.step(&mut state, &TickInput { q: &q, qd: &[0.0; 6], target: &target }, 0.004);
//! assert!(out.qdd[..6].iter().all(|a| a.is_finite()));
//! assert!(out.qdd[..6].iter().any(|a| a.abs() > 0.0));
//! ```

// Index loops over joints and matrix rows read like the equations they implement.
#![allow(clippy::needless_range_loop)]

pub mod check;
pub mod control;
pub mod estimator;
pub mod ik;
pub mod kinematics;
pub mod math;
pub mod model;
pub mod plant;
pub mod rsi;
pub mod stability;
pub mod target;
#[cfg(test)]
mod test_rng;
pub mod tomlx;

pub use kinematics::{forward_kinematics, kinematics, Data, KinematicsError};
pub use math::Iso;
pub use model::{
    ChainSlot, ChainSpec, Joint, JointKind, LockedJoint, MimicJoint, Model, ModelError, MAX_CHAIN,
    MAX_DOF,
};
pub use target::TargetState;

/// Locate a TOML deserialisation error: `(line, message)` where the message names the key
/// (`[table] key: what is wrong`), for one-line errors such as `file.toml:4: [joint] alpha: ...`.
/// The table and key are those of the error's span ([`tomlx::locate`], from the parser's events).
pub fn toml_error_context(text: &str, err: &toml::de::Error) -> (usize, String) {
    let msg = err.message().trim().replace('\n', " ");
    let Some(span) = err.span() else {
        return (0, msg);
    };
    let line = line_of(text, span.start);
    let located = match tomlx::locate(text, span) {
        (Some(t), Some(k)) => format!("[{t}] {k}: {msg}"),
        (None, Some(k)) => format!("{k}: {msg}"),
        (Some(t), None) if msg.starts_with("missing field") => format!("[{t}]: {msg}"),
        _ => msg,
    };
    (line, located)
}

/// 1-based line number of a byte offset in `text` (for error messages).
pub fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}
