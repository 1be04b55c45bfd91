//! The plant block: the robot's joints under their drives — what the controller's program
//! becomes. The controller hands it one period of program ([`ProgramSegment`]); the plant
//! advances and is measured ([`Plant::measure`]).
//!
//! Inputs: the program over one period (position setpoint `u(τ)`, `τ ∈ [0, period]`).
//! Outputs: the measured joint state `(q, q̇)` `[rad, rad/s]` at the end of the period.
//!
//! [`DrivePlant`] is the paper's plant: per joint the ideal drive (`y = u`) or the second-order
//! servo `T²ÿ + 2ζTẏ + y = u` ([`crate::control::drive`]), integrated by the one RK4 of the
//! project ([`rk4`]) on sub-steps of at most the simulation step. Anything else that takes a
//! position program and reports joint positions and velocities — a physics engine, a real robot
//! behind its interface — is a plant too: implement [`Plant`].
//!
//! [`DelayLine`] is the one measurement (or command) delay of the project: a fixed ring buffer,
//! allocation-free.

use crate::control::drive::{DriveParams, DriveState};
use crate::model::MAX_DOF;

pub use crate::math::rk4;

/// The program over one period, as the drives see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProgramSegment {
    /// The program acceleration held over the period from the program state at its start:
    /// `u(τ) = q + q̇·τ + ½·q̈·τ²` (the setpoint is a parabola).
    Acceleration {
        /// Program positions at the start `[rad]`.
        q: [f64; MAX_DOF],
        /// Program velocities at the start `[rad/s]`.
        qd: [f64; MAX_DOF],
        /// Program acceleration held `[rad/s²]`.
        qdd: [f64; MAX_DOF],
    },
    /// The position setpoint at the end of the period held over it: `u(τ) = q`.
    Position {
        /// Program positions at the end of the period `[rad]`.
        q: [f64; MAX_DOF],
        /// Program velocities at the end of the period `[rad/s]` (what an ideal drive reports).
        qd: [f64; MAX_DOF],
    },
}

impl ProgramSegment {
    /// The setpoint `u(τ)` (first `n` joints).
    #[inline]
    pub fn at(&self, tau: f64, n: usize) -> [f64; MAX_DOF] {
        let mut u = [0.0; MAX_DOF];
        match self {
            ProgramSegment::Acceleration { q, qd, qdd } => {
                for i in 0..n.min(MAX_DOF) {
                    u[i] = q[i] + qd[i] * tau + 0.5 * qdd[i] * tau * tau;
                }
            }
            ProgramSegment::Position { q, .. } => u[..n.min(MAX_DOF)].copy_from_slice(&q[..n]),
        }
        u
    }

    /// The setpoint that makes the drives `model` follow this program: the program passed
    /// through the model's inverse (drive compensation, `[drive] compensate`). For the
    /// second-order servo `T²ÿ + 2ζTẏ + y = u`, `u = q + 2ζT·q̇ + T²·q̈`: with the
    /// acceleration held the compensated setpoint is again a parabola, from
    /// `q + 2ζT·q̇ + T²·q̈` and `q̇ + 2ζT·q̈` with the same `q̈`, and the drive (started on the
    /// program) follows the program exactly — its lag and overshoot are gone, only the
    /// mismatch between `model` and the real drives is left. With the position held, the
    /// same shift of the end point, with `qdd` the period's program acceleration (the
    /// staircase's own lag of half a period is not compensated). No model (no
    /// `[drive] compensate`) or ideal drives: unchanged. Only an acceleration-level law has
    /// the `q̈` this needs (a velocity servo's program velocity steps every tick).
    pub fn compensated(&self, model: Option<&DriveParams>, qdd: &[f64; MAX_DOF], n: usize) -> Self {
        let Some(DriveParams::Servo2(s)) = model else {
            return *self;
        };
        let n = n.min(MAX_DOF);
        let shift = |q: &[f64; MAX_DOF], qd: &[f64; MAX_DOF]| {
            let (mut qc, mut qdc) = (*q, *qd);
            for i in 0..n {
                let (t, z) = (s[i].t, s[i].zeta);
                qc[i] = q[i] + 2.0 * z * t * qd[i] + t * t * qdd[i];
                qdc[i] = qd[i] + 2.0 * z * t * qdd[i];
            }
            (qc, qdc)
        };
        match self {
            ProgramSegment::Acceleration { q, qd, qdd: a } => {
                let (q, qd) = shift(q, qd);
                ProgramSegment::Acceleration { q, qd, qdd: *a }
            }
            ProgramSegment::Position { q, qd } => {
                let (q, qd) = shift(q, qd);
                ProgramSegment::Position { q, qd }
            }
        }
    }

    /// The program's position and velocity at the end of a period `[rad, rad/s]`.
    pub fn end(&self, period: f64, n: usize) -> ([f64; MAX_DOF], [f64; MAX_DOF]) {
        match self {
            ProgramSegment::Acceleration { q, qd, qdd } => {
                let (mut qe, mut qde) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
                for i in 0..n.min(MAX_DOF) {
                    // as the program integrator forms it (`ProgramState::integrate`)
                    qe[i] = q[i] + (qd[i] * period + 0.5 * qdd[i] * period * period);
                    qde[i] = qd[i] + qdd[i] * period;
                }
                (qe, qde)
            }
            ProgramSegment::Position { q, qd } => (*q, *qd),
        }
    }
}

/// What a plant could not do.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlantError {
    /// The plant's state is no longer finite.
    #[error("the plant's state is not finite")]
    NonFinite,
    /// The plant failed in its own terms (a physics engine's warning, a robot's fault).
    #[error("{0}")]
    Other(String),
}

/// A plant: takes one period of position program, is measured at the end of it.
pub trait Plant {
    /// Joints.
    fn dof(&self) -> usize;
    /// The measured joint state now: positions `[rad]`, velocities `[rad/s]` (first `dof`).
    fn measure(&self) -> ([f64; MAX_DOF], [f64; MAX_DOF]);
    /// Advance over `period` `[s]` with the program `segment`.
    fn advance(&mut self, segment: &ProgramSegment, period: f64) -> Result<(), PlantError>;
}

/// The paper's plant: the drive model of every joint ([`DriveParams`]), sub-stepped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrivePlant {
    drive: DriveParams,
    n: usize,
    state: DriveState,
    /// Largest integration sub-step `[s]`.
    step: f64,
}

impl DrivePlant {
    /// `n` joints at rest-or-moving state `(q0, q̇0)`, integrated on sub-steps of at most `step`.
    pub fn new(drive: DriveParams, n: usize, q0: &[f64], qd0: &[f64], step: f64) -> DrivePlant {
        let n = n.min(MAX_DOF);
        let mut state = DriveState::default();
        for i in 0..n {
            state.y[i] = q0.get(i).copied().unwrap_or(0.0);
            state.yd[i] = qd0.get(i).copied().unwrap_or(0.0);
        }
        DrivePlant {
            drive,
            n,
            state,
            step,
        }
    }

    /// The drive state (actual positions and velocities).
    pub fn state(&self) -> &DriveState {
        &self.state
    }

    /// The sub-steps of one period: `(count, length)`.
    pub fn substeps(&self, period: f64) -> (usize, f64) {
        let k = if self.step > 0.0 && self.step.is_finite() {
            (period / self.step).ceil().max(1.0) as usize
        } else {
            1
        };
        (k, period / k as f64)
    }
}

impl Plant for DrivePlant {
    fn dof(&self) -> usize {
        self.n
    }

    fn measure(&self) -> ([f64; MAX_DOF], [f64; MAX_DOF]) {
        (self.state.y, self.state.yd)
    }

    fn advance(&mut self, segment: &ProgramSegment, period: f64) -> Result<(), PlantError> {
        let n = self.n;
        if let DriveParams::Ideal = self.drive {
            let (q, qd) = segment.end(period, n);
            self.state.y = q;
            self.state.yd = qd;
        } else {
            let (count, hs) = self.substeps(period);
            for s in 0..count {
                let tau0 = s as f64 * hs;
                self.drive
                    .step_with(&mut self.state, |tau| segment.at(tau0 + tau, n), n, hs);
            }
        }
        let finite = self.state.y[..n]
            .iter()
            .chain(&self.state.yd[..n])
            .all(|v| v.is_finite());
        if finite {
            Ok(())
        } else {
            Err(PlantError::NonFinite)
        }
    }
}

/// Largest controller delay `[ticks]` the simulator's delay line holds (and the bound a
/// scenario's `[controller] delay` is checked against when it loads).
pub const MAX_DELAY_TICKS: usize = 15;

/// Values delayed by a whole number of ticks (at most `CAP − 2`): a fixed ring buffer, filled
/// with the initial value, pushed once a tick. [`DelayLine::get`] returns the value pushed
/// `age` ticks ago (`age ≤ delay + 1`: the delayed value and the one before it, for a
/// differenced velocity).
#[derive(Debug, Clone, Copy)]
pub struct DelayLine<T: Copy, const CAP: usize> {
    buf: [T; CAP],
    len: usize,
    k: usize,
}

impl<T: Copy, const CAP: usize> DelayLine<T, CAP> {
    /// A line for `delay` ticks filled with `initial`; `None` if `delay + 2 > CAP`.
    pub fn new(delay: usize, initial: T) -> Option<Self> {
        (delay + 2 <= CAP).then_some(DelayLine {
            buf: [initial; CAP],
            len: delay + 2,
            k: 0,
        })
    }

    /// Store this tick's value (the next tick begins).
    pub fn push(&mut self, value: T) {
        self.buf[self.k % self.len] = value;
        self.k = self.k.wrapping_add(1);
    }

    /// The value pushed `age` ticks before the last push (0: the last one); the initial value
    /// before that many pushes. `age` is taken modulo the line's length.
    pub fn get(&self, age: usize) -> T {
        let last = self.k.wrapping_sub(1);
        let slot = (last % self.len + self.len - age % self.len) % self.len;
        self.buf[slot]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::drive::Servo2;

    /// The compensated setpoint makes the servo follow a program of held accelerations
    /// exactly (to rounding: the drive's solution is the program's parabola, which RK4
    /// integrates exactly); without it the drive trails by ≈ 2ζT·q̇.
    #[test]
    fn compensated_setpoint_makes_the_servo_follow_the_program() {
        let drive = DriveParams::servo2_per_joint(&[
            Servo2 {
                t: 0.018,
                zeta: 0.55,
            },
            Servo2 { t: 0.03, zeta: 0.9 },
        ])
        .unwrap();
        let (period, n) = (0.004, 2);
        for compensate in [true, false] {
            let mut plant = DrivePlant::new(drive, n, &[0.1, -0.2], &[0.0, 0.0], 0.0002);
            let (mut q, mut qd) = ([0.0; MAX_DOF], [0.0; MAX_DOF]);
            (q[0], q[1]) = (0.1, -0.2);
            let mut worst: f64 = 0.0;
            for k in 0..500 {
                let mut qdd = [0.0; MAX_DOF];
                qdd[0] = 6.0 * (0.37 * k as f64).sin();
                qdd[1] = -4.0 * (0.11 * k as f64).cos();
                let seg = ProgramSegment::Acceleration { q, qd, qdd }.compensated(
                    compensate.then_some(&drive),
                    &qdd,
                    n,
                );
                plant.advance(&seg, period).unwrap();
                (q, qd) = ProgramSegment::Acceleration { q, qd, qdd }.end(period, n);
                let (y, yd) = plant.measure();
                for i in 0..n {
                    worst = worst
                        .max((y[i] - q[i]).abs())
                        .max(0.01 * (yd[i] - qd[i]).abs());
                }
            }
            if compensate {
                assert!(worst < 1e-9, "compensated: {worst}");
            } else {
                assert!(worst > 1e-3, "uncompensated: {worst}");
            }
        }
        // Ideal drives: the segment unchanged.
        let seg = ProgramSegment::Position {
            q: [1.0; MAX_DOF],
            qd: [2.0; MAX_DOF],
        };
        assert_eq!(
            seg.compensated(Some(&DriveParams::Ideal), &[3.0; MAX_DOF], 6),
            seg
        );
        assert_eq!(seg.compensated(None, &[3.0; MAX_DOF], 6), seg);
    }

    #[test]
    fn rk4_is_exact_for_a_cubic_in_time() {
        // ẋ = 3τ² → x(1) = 1 exactly (RK4 integrates polynomials of degree ≤ 3 in τ exactly)
        let f = |_: &[f64; 1], tau: f64, d: &mut [f64; 1]| -> Result<(), ()> {
            d[0] = 3.0 * tau * tau;
            Ok(())
        };
        let mut x = [0.0];
        let mut k1 = [0.0];
        f(&x, 0.0, &mut k1).unwrap();
        rk4(&mut x, 1, 0.0, 1.0, &k1, f).unwrap();
        assert!((x[0] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn delay_line_returns_the_value_of_age_ticks_ago() {
        let mut l = DelayLine::<u32, 8>::new(3, 0).unwrap();
        for k in 1..=10u32 {
            l.push(k);
            let want = |age: u32| k.saturating_sub(age);
            assert_eq!(l.get(3), want(3));
            assert_eq!(l.get(4), want(4));
            assert_eq!(l.get(0), k);
        }
        assert!(DelayLine::<u32, 4>::new(3, 0).is_none());
    }

    #[test]
    fn ideal_plant_follows_the_program_and_servo_lags() {
        let seg = ProgramSegment::Acceleration {
            q: [0.0; MAX_DOF],
            qd: [0.0; MAX_DOF],
            qdd: [1.0; MAX_DOF],
        };
        let mut ideal = DrivePlant::new(DriveParams::Ideal, 2, &[0.0; 2], &[0.0; 2], 1e-3);
        ideal.advance(&seg, 0.1).unwrap();
        let (q, qd) = ideal.measure();
        assert!((q[0] - 0.005).abs() < 1e-15 && (qd[1] - 0.1).abs() < 1e-15);
        let servo = DriveParams::servo2_uniform(0.02, 0.7).unwrap();
        let mut p = DrivePlant::new(servo, 2, &[0.0; 2], &[0.0; 2], 1e-3);
        p.advance(&seg, 0.1).unwrap();
        let (q, _) = p.measure();
        assert!(q[0] > 0.0 && q[0] < 0.005);
    }
}
