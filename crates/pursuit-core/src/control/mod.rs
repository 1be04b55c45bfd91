//! The blocks of the paper's Fig. 1 that run on the controller: the pursuit law, the λ tuner, the
//! program integrator and the drive models. Each block is an immutable params struct plus a
//! state struct; [`controller`] wires law, tuner and integrator into one real-time tick.

pub mod baseline;
pub mod controller;
pub mod drive;
pub mod lambda;
pub mod law;
pub mod limits;
pub mod servo_ff;
pub mod stop;
pub mod tracking;
