//! The stop ramp: bring the program to rest from its current velocity, every joint at a
//! constant deceleration, all joints arriving together (the Cartesian path stays nearly
//! straight), no joint faster than its own deceleration limit.
//!
//! Inputs: the program velocity when the stop begins, the per-joint deceleration limits
//! `aᵢ` `[rad/s²]`. Output per tick: the program acceleration, integrated into the program.
//! Equations: `T = maxᵢ |q̇ᵢ|/aᵢ`; joint i decelerates at `|q̇ᵢ|/T ≤ aᵢ`; the tick in which a
//! joint reaches rest has `q̈ = −q̇/dt`, and a velocity below 10⁻¹⁵ is set to exactly zero.
//! Used by the target-loss supervisor ([`super::tracking`]) and by `pursuit rsi`'s server.

use super::controller::ProgramState;
use crate::model::MAX_DOF;

/// A planned stop: the deceleration of each joint `[rad/s²]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopRamp {
    /// Per-joint deceleration.
    pub decel: [f64; MAX_DOF],
}

impl StopRamp {
    /// Plan a stop of the first `n` joints from velocity `qd` with deceleration limits `limit`
    /// (each > 0). A program already at rest gets the limits themselves (nothing to do).
    pub fn plan(qd: &[f64; MAX_DOF], limit: &[f64; MAX_DOF], n: usize) -> StopRamp {
        let n = n.min(MAX_DOF);
        let mut t_stop: f64 = 0.0;
        for i in 0..n {
            t_stop = t_stop.max(qd[i].abs() / limit[i]);
        }
        let mut decel = *limit;
        if t_stop > 0.0 {
            for i in 0..n {
                decel[i] = qd[i].abs() / t_stop;
            }
        }
        StopRamp { decel }
    }

    /// One tick of `dt`: the acceleration applied (also integrated into `program`).
    pub fn step(&self, program: &mut ProgramState, n: usize, dt: f64) -> [f64; MAX_DOF] {
        let n = n.min(MAX_DOF);
        let mut qdd = [0.0; MAX_DOF];
        if !(dt.is_finite() && dt > 0.0) {
            return qdd;
        }
        for i in 0..n {
            let v = program.qd[i];
            let step = self.decel[i] * dt;
            qdd[i] = if v.abs() <= step {
                -v / dt
            } else {
                -v.signum() * self.decel[i]
            };
        }
        program.integrate(&qdd, n, dt);
        for i in 0..n {
            // Exactly zero once stopped (no rounding residue).
            if program.qd[i].abs() <= 1e-15 {
                program.qd[i] = 0.0;
            }
        }
        qdd
    }

    /// The program of the first `n` joints is at rest.
    pub fn done(program: &ProgramState, n: usize) -> bool {
        program.qd[..n.min(MAX_DOF)].iter().all(|&v| v == 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joints_arrive_together_within_their_limits() {
        let mut p = ProgramState::new(&[0.0, 0.0], &[1.0, -0.5]);
        let limit = [2.0; MAX_DOF];
        let r = StopRamp::plan(&p.qd, &limit, 2);
        assert!((r.decel[0] - 2.0).abs() < 1e-15 && (r.decel[1] - 1.0).abs() < 1e-15);
        let mut ticks = 0;
        while !StopRamp::done(&p, 2) {
            let a = r.step(&mut p, 2, 0.004);
            assert!(a[0].abs() <= 2.0 + 1e-9 && a[1].abs() <= 2.0 + 1e-9);
            ticks += 1;
            assert!(ticks < 1000);
        }
        // 0.5 s to rest: about v²/2a = 0.25 rad for joint 0
        assert_eq!(ticks, 125);
        assert!((p.q[0] - 0.25).abs() < 1e-3, "{}", p.q[0]);
    }
}
