//! The tuning sweep behind the estimator defaults of docs/estimation.md: the Kalman filter's
//! jerk density q and the α-β-γ filter's bandwidth against the paper's target seen at the
//! default camera (30 Hz, 50 ms, 1 mm), scored by the mean RMS position error of the estimate
//! (no dropout) and the mean worst error with a 0.5 s dropout at t = 5 s, over five seeds.
//!
//! `cargo run --release --example estimator_tuning`

use nalgebra::Vector3;
use pursuit_core::estimator::{
    AbgGains, AbgParams, Estimator, EstimatorParams, FilterParams, KalmanParams,
};
use pursuit_core::TargetState;
use pursuit_sim::measurement::{Burst, MeasurementParams, MeasurementStream};

fn truth(t: f64) -> TargetState {
    TargetState::at_rest(Vector3::new(
        0.25 * (0.5 * t).sin() + 1.25,
        -0.3 * t + 1.5,
        0.3,
    ))
}

/// (RMS, max) position error at 250 Hz ticks after 2 s, over 20 s.
fn run(mp: MeasurementParams, ep: EstimatorParams) -> (f64, f64) {
    let mut s = MeasurementStream::new(mp).expect("valid measurement model");
    let mut est = Estimator::new(ep).expect("valid estimator");
    let (mut se, mut n, mut worst) = (0.0, 0.0, 0.0f64);
    for i in 0..=5000 {
        let t = i as f64 * 0.004;
        while let Some(m) = s.poll(t, &truth) {
            est.update(&m);
        }
        if t < 2.0 {
            continue;
        }
        let e = (est.estimate(t).target.position - truth(t).position).norm();
        se += e * e;
        n += 1.0;
        worst = worst.max(e);
    }
    ((se / n).sqrt(), worst)
}

/// Mean RMS without dropout, mean max error with a 0.5 s dropout at t = 5 s, over 5 seeds.
fn score(ep: EstimatorParams) -> (f64, f64) {
    let (mut rms, mut worst) = (0.0, 0.0);
    for seed in 1..=5 {
        let mp = MeasurementParams {
            seed,
            orientation: false,
            ..MeasurementParams::default()
        };
        rms += run(mp.clone(), ep).0 / 5.0;
        let drop = MeasurementParams {
            dropouts: vec![Burst {
                start: 5.0,
                duration: 0.5,
            }],
            ..mp
        };
        worst += run(drop, ep).1 / 5.0;
    }
    (rms, worst)
}

fn main() {
    for q in [1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 1e-1, 1.0] {
        let ep = EstimatorParams {
            filter: FilterParams::Kalman(KalmanParams {
                q,
                ..KalmanParams::default()
            }),
            ..EstimatorParams::default()
        };
        let (rms, worst) = score(ep);
        println!(
            "kalman q = {q:e}: rms {:.2} mm, dropout max {:.2} mm",
            rms * 1e3,
            worst * 1e3
        );
    }
    for w in [2.0, 3.0, 4.0, 6.0, 8.0, 12.0] {
        let ep = EstimatorParams {
            filter: FilterParams::Abg(AbgParams {
                gains: AbgGains::from_bandwidth(w, 1.0 / 30.0).expect("valid bandwidth"),
                ..AbgParams::default()
            }),
            ..EstimatorParams::default()
        };
        let (rms, worst) = score(ep);
        println!(
            "abg w = {w}: rms {:.2} mm, dropout max {:.2} mm",
            rms * 1e3,
            worst * 1e3
        );
    }
}
