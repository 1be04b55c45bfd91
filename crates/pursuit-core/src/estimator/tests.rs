//! Tests.

use super::*;

/// Position, velocity, acceleration.
type Pva = (Vector3<f64>, Vector3<f64>, Vector3<f64>);

fn paper_law(t: f64) -> Pva {
    (
        Vector3::new(0.25 * (0.5 * t).sin() + 1.25, -0.3 * t + 1.5, 0.3),
        Vector3::new(0.125 * (0.5 * t).cos(), -0.3, 0.0),
        Vector3::new(-0.0625 * (0.5 * t).sin(), 0.0, 0.0),
    )
}

fn ca_law(t: f64) -> Pva {
    let p0 = Vector3::new(0.5, -0.2, 0.8);
    let v0 = Vector3::new(0.3, 0.1, -0.2);
    let a = Vector3::new(-0.4, 0.25, 0.1);
    (p0 + v0 * t + a * (0.5 * t * t), v0 + a * t, a)
}

fn run_noise_free(
    params: EstimatorParams,
    law: fn(f64) -> Pva,
    rate: f64,
    t_end: f64,
) -> (f64, f64, f64) {
    let mut est = Estimator::new(params).unwrap();
    let n = (t_end * rate) as usize;
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..=n {
        let t = k as f64 / rate;
        let out = est.update(&Measurement::position_at(t, law(t).0));
        assert!(out.is_used(), "{k}: {out:?}");
        if t < t_end - 5.0 {
            continue;
        }
        // Between samples, as a controller tick would see it.
        let t_now = t + 0.5 / rate;
        let e = est.estimate(t_now);
        assert_eq!(e.status, TrackStatus::Tracking);
        let (p, v, a) = law(t_now);
        worst.0 = worst.0.max((e.target.position - p).norm());
        worst.1 = worst.1.max((e.target.velocity - v).norm());
        worst.2 = worst.2.max((e.target.acceleration - a).norm());
    }
    worst
}

#[test]
fn kalman_noise_free_constant_acceleration_converges() {
    let (ep, ev, ea) = run_noise_free(EstimatorParams::default(), ca_law, 30.0, 10.0);
    assert!(ep < 1e-6 && ev < 1e-5 && ea < 1e-4, "{ep} {ev} {ea}");
}

#[test]
fn kalman_noise_free_paper_law_converges() {
    // Defaults (tuned for 1 mm noise): the jerk of the law leaves a small lag.
    let (ep, ev, ea) = run_noise_free(EstimatorParams::default(), paper_law, 30.0, 20.0);
    assert!(ep < 2e-4 && ev < 3e-3 && ea < 2e-2, "{ep} {ev} {ea}");
    // Tuned for (almost) noise-free data, the lag vanishes.
    let p = EstimatorParams {
        filter: FilterParams::Kalman(KalmanParams {
            noise_pos: 1e-6,
            ..KalmanParams::default()
        }),
        ..EstimatorParams::default()
    };
    let (ep, ev, ea) = run_noise_free(p, paper_law, 30.0, 20.0);
    assert!(ep < 1e-6 && ev < 1e-4 && ea < 2e-3, "{ep} {ev} {ea}");
}

#[test]
fn abg_noise_free_converges() {
    let p = EstimatorParams::abg_default();
    let (ep, ev, ea) = run_noise_free(p, ca_law, 30.0, 10.0);
    assert!(ep < 1e-9 && ev < 1e-8 && ea < 1e-7, "{ep} {ev} {ea}");
    let (ep, ev, ea) = run_noise_free(p, paper_law, 30.0, 20.0);
    assert!(ep < 6e-4 && ev < 8e-3 && ea < 3e-2, "{ep} {ev} {ea}");
    let fast = EstimatorParams {
        filter: FilterParams::Abg(AbgParams {
            gains: AbgGains::from_bandwidth(40.0, 1.0 / 30.0).unwrap(),
            ..AbgParams::default()
        }),
        ..EstimatorParams::default()
    };
    let (ep, ev, ea) = run_noise_free(fast, paper_law, 30.0, 20.0);
    assert!(ep < 1e-5 && ev < 2e-4 && ea < 5e-3, "{ep} {ev} {ea}");
}

#[test]
fn abg_expanding_start_is_exact_after_three_samples() {
    let mut est = Estimator::new(EstimatorParams::abg_default()).unwrap();
    for k in 0..3 {
        let t = k as f64 / 30.0;
        est.update(&Measurement::position_at(t, ca_law(t).0));
    }
    let e = est.estimate(2.0 / 30.0);
    let (p, v, a) = ca_law(2.0 / 30.0);
    assert!((e.target.position - p).norm() < 1e-12);
    assert!((e.target.velocity - v).norm() < 1e-10);
    assert!((e.target.acceleration - a).norm() < 1e-8);
}

#[test]
fn bandwidth_gains_put_a_triple_pole_at_theta() {
    let (w, t) = (12.0, 1.0 / 30.0);
    let g = AbgGains::from_bandwidth(w, t).unwrap();
    let th = (-w * t).exp();
    let [c2, c1, c0] = g.characteristic_polynomial();
    assert!((c2 + 3.0 * th).abs() < 1e-12, "{c2}");
    assert!((c1 - 3.0 * th * th).abs() < 1e-12, "{c1}");
    assert!((c0 + th * th * th).abs() < 1e-12, "{c0}");
    assert!(AbgGains {
        alpha: 1.5,
        beta: 3.0,
        gamma: 2.0
    }
    .validate()
    .is_err());
}

#[test]
fn orientation_tracks_constant_rate_rotation() {
    let w_true = Vector3::new(0.2, -0.5, 0.9);
    let r0 = so3_exp(&Vector3::new(0.3, 0.1, -0.4));
    for params in [EstimatorParams::default(), EstimatorParams::abg_default()] {
        let mut est = Estimator::new(params).unwrap();
        for k in 0..=300 {
            let t = k as f64 / 30.0;
            let m = Measurement {
                t_measured: t,
                t_arrival: t + 0.05,
                position: Vector3::new(1.0, 0.0, 0.5),
                orientation: Some(so3_exp(&(w_true * t)) * r0),
            };
            assert!(est.update(&m).is_used());
        }
        let t_now = 10.0 + 0.05;
        let e = est.estimate(t_now);
        let r_true = so3_exp(&(w_true * t_now)) * r0;
        let err = so3_log(&(e.target.orientation * r_true.inverse())).norm();
        assert!(e.has_orientation);
        assert!(err < 1e-6, "{params:?}: {err}");
        assert!((e.target.angular_velocity - w_true).norm() < 1e-5);
        assert!(e.target.angular_acceleration.norm() < 1e-4);
        let m = e.target.orientation.matrix();
        assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
    }
}

/// The Kalman defaults with one model (`q` = 1e-3 and its adaptation) instead of the IMM.
fn single_model() -> EstimatorParams {
    let mut p = EstimatorParams::default();
    if let FilterParams::Kalman(k) = &mut p.filter {
        k.n_models = 1;
    }
    p
}

/// The velocity and acceleration variances the estimate carries: the filter's covariance,
/// growing while it is predicted (single model: `q`·adapt; IMM: the mixture's density), for
/// the orientation too; none for α-β-γ, before initialisation or once lost.
#[test]
fn estimate_carries_the_acceleration_variance() {
    for params in [EstimatorParams::default(), single_model()] {
        let mut est = Estimator::new(params).unwrap();
        assert_eq!(est.estimate(0.0).acceleration_var, None);
        for k in 0..60 {
            let t = k as f64 / 30.0;
            let (p, _, _) = paper_law(t);
            let mut m = Measurement::position_at(t, p);
            m.orientation = Some(Rotation3::from_axis_angle(&Vector3::z_axis(), 0.1 * t));
            est.update(&m);
        }
        let t0 = 59.0 / 30.0;
        let e0 = est.estimate(t0);
        let (v0, a0, w0, wd0) = (
            e0.velocity_var.unwrap(),
            e0.acceleration_var.unwrap(),
            e0.angular_velocity_var.unwrap(),
            e0.angular_acceleration_var.unwrap(),
        );
        let e1 = est.estimate(t0 + 0.1);
        assert!(v0 > 0.0 && v0 < 1.0, "{v0}: below the initial 1² m²/s²");
        assert!(a0 > 0.0 && a0 < 9.0, "{a0}: below the initial 3² m²/s⁴");
        assert!(
            w0 > 0.0 && w0 < 4.0 && wd0 > 0.0 && wd0 < 25.0,
            "{w0} {wd0}"
        );
        assert!(e1.velocity_var.unwrap() > v0 && e1.acceleration_var.unwrap() > a0);
        // Predicted over at most one sampling interval (1/30 s): frozen beyond it.
        let e2 = est.estimate(t0 + 0.2);
        assert_eq!(e2.velocity_var, e1.velocity_var);
        assert_eq!(e2.acceleration_var, e1.acceleration_var);
        let e_half = est.estimate(t0 + 0.5 / 30.0);
        assert!(e_half.velocity_var.unwrap() < e1.velocity_var.unwrap());
        // Lost: no rates, no variance.
        let lost = est.estimate(t0 + 100.0);
        assert_eq!(lost.status, TrackStatus::Lost);
        assert_eq!((lost.velocity_var, lost.acceleration_var), (None, None));
        assert_eq!(
            (lost.angular_velocity_var, lost.angular_acceleration_var),
            (None, None)
        );
    }
    let mut abg = Estimator::new(EstimatorParams::abg_default()).unwrap();
    abg.update(&Measurement::position_at(0.0, Vector3::zeros()));
    assert_eq!(abg.estimate(0.0).acceleration_var, None);
    assert_eq!(abg.estimate(0.0).velocity_var, None);
}

#[test]
fn outliers_rejected_counted_and_jump_reinitialises() {
    for params in [single_model(), EstimatorParams::abg_default()] {
        let mut est = Estimator::new(params).unwrap();
        let mut k = 0;
        let mut next = |est: &mut Estimator, offset: Vector3<f64>| {
            let t = k as f64 / 30.0;
            k += 1;
            est.update(&Measurement::position_at(t, paper_law(t).0 + offset))
        };
        for _ in 0..60 {
            assert!(next(&mut est, Vector3::zeros()).is_used());
        }
        let kalman = matches!(params.filter, FilterParams::Kalman(_));
        // Isolated 5 cm outliers: Kalman holds each until the next measurement, which agrees
        // with the filter without it (rejected then); α-β-γ rejects at once.
        for _ in 0..3 {
            let o = next(&mut est, Vector3::new(0.05, 0.0, 0.0));
            if kalman {
                assert_eq!(o, UpdateOutcome::Held);
                assert_eq!(next(&mut est, Vector3::zeros()), UpdateOutcome::Accepted);
            } else {
                assert_eq!(o, UpdateOutcome::Rejected);
                assert_eq!(next(&mut est, Vector3::zeros()), UpdateOutcome::Accepted);
            }
        }
        assert_eq!(est.counters().rejected, 3);
        let jump = Vector3::new(0.0, 0.1, 0.0);
        if kalman {
            // Kalman: a real jump of 10 cm is held once; the second measurement at the jumped
            // place confirms it as a manoeuvre and both are fused: nothing rejected.
            assert_eq!(next(&mut est, jump), UpdateOutcome::Held);
            assert_eq!(next(&mut est, jump), UpdateOutcome::Accepted);
            // The filter rings after the step; the measurements that fail the gate while it
            // settles are held and then fused (they agree with the next ones): none is
            // rejected, no re-initialisation, every measurement ends up used.
            for i in 0..300 {
                let o = next(&mut est, jump);
                assert!(i < 30 || o.is_used(), "{i}: {o:?}");
            }
            assert_eq!(est.counters().rejected, 3, "{:?}", est.counters());
            assert_eq!(est.counters().reinitialised, 0);
            // 60 + 2·3 + 2 + 300 measurements, the three outliers not used.
            assert_eq!(est.counters().accepted, 60 + 3 + 2 + 300);
            let rejected = est.counters().rejected;
            // Failures that do not point the same way (±x, 10 cm) are outliers: each is held,
            // the next disagrees with it and with the filter (rejected, held in its place),
            // and the fifth in a row re-initialises the filter.
            for i in 0..4 {
                let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                assert_eq!(
                    next(&mut est, jump + Vector3::new(0.1 * s, 0.0, 0.0)),
                    UpdateOutcome::Held
                );
            }
            assert_eq!(
                next(&mut est, jump + Vector3::new(0.1, 0.0, 0.0)),
                UpdateOutcome::Reinitialised
            );
            assert_eq!(est.counters().reinitialised, 1);
            assert_eq!(est.counters().rejected, rejected + 4);
            // Back at the jumped position (a 10 cm step from the re-initialisation): settles.
            for i in 0..300 {
                let o = next(&mut est, jump);
                assert!(i < 30 || o.is_used(), "{i}: {o:?}");
            }
        } else {
            // α-β-γ: a real jump of 10 cm is rejected four times, then re-initialised.
            for _ in 0..4 {
                assert_eq!(next(&mut est, jump), UpdateOutcome::Rejected);
            }
            assert_eq!(next(&mut est, jump), UpdateOutcome::Reinitialised);
            assert_eq!(est.counters().reinitialised, 1);
            assert_eq!(est.counters().rejected, 7);
            for _ in 0..300 {
                assert!(next(&mut est, jump).is_used());
            }
        }
        let t = (k - 1) as f64 / 30.0;
        let e = est.estimate(t);
        assert!((e.target.position - paper_law(t).0 - jump).norm() < 5e-4);
    }
}

/// Kalman defaults fed the paper's law at 30 Hz (noise-free, so that each offset below is the
/// whole innovation), `offsets[i]` added to sample `warm-up + i`; the outcomes of those samples
/// and the estimator after them and 30 clean samples more.
fn kalman_with_offsets(
    params: EstimatorParams,
    offsets: &[Vector3<f64>],
) -> (Vec<UpdateOutcome>, Estimator, f64) {
    let mut est = Estimator::new(params).unwrap();
    let mut outcomes = Vec::new();
    let mut t = 0.0;
    for k in 0..(90 + offsets.len() + 30) {
        t = k as f64 / 30.0;
        let off = k
            .checked_sub(90)
            .and_then(|i| offsets.get(i))
            .copied()
            .unwrap_or_else(Vector3::zeros);
        let o = est.update(&Measurement::position_at(t, paper_law(t).0 + off));
        if (90..90 + offsets.len()).contains(&k) {
            outcomes.push(o);
        }
    }
    let err = (est.estimate(t).target.position - paper_law(t).0).norm();
    (outcomes, est, err)
}

#[test]
fn kalman_tells_outliers_from_manoeuvres_and_noise_by_the_next_measurement() {
    // The single model (its outcomes are exact); the IMM below.
    let z = Vector3::zeros();
    let x = Vector3::new(0.02, 0.0, 0.0);
    // Two 20 mm outliers in a row, 45° apart (they look like a manoeuvre's start): fused as
    // one when the second arrives, rolled back when the third agrees with the filter before
    // them. Both counted as rejected, none used.
    let second = Vector3::new(0.02, 0.02, 0.0).normalize() * 0.02;
    let (o, est, err) = kalman_with_offsets(single_model(), &[x, second, z]);
    assert_eq!(
        o,
        [
            UpdateOutcome::Held,
            UpdateOutcome::Accepted,
            UpdateOutcome::Accepted
        ]
    );
    assert_eq!(est.counters().rejected, 2, "{:?}", est.counters());
    assert_eq!(est.counters().accepted, 90 + 1 + 30);
    assert!(err < 1e-3, "{err}");
    // Two in a row pointing apart: the second is held in the first's place, the third
    // rejects it too.
    let (o, est, err) = kalman_with_offsets(single_model(), &[x, -x, z]);
    assert_eq!(
        o,
        [
            UpdateOutcome::Held,
            UpdateOutcome::Held,
            UpdateOutcome::Accepted
        ]
    );
    assert_eq!(est.counters().rejected, 2);
    assert!(err < 1e-3, "{err}");
    // A sample in the noise's tail (5 mm where the filter, tuned for 1 mm, expects ~1 mm: past
    // the gate, within four gates) that the next sample does not contradict: fused, not
    // rejected.
    let (o, est, _) = kalman_with_offsets(single_model(), &[Vector3::new(0.005, 0.0, 0.0), z]);
    assert_eq!(o, [UpdateOutcome::Held, UpdateOutcome::Accepted]);
    assert_eq!(est.counters().rejected, 0);
    assert_eq!(est.counters().accepted, 90 + 2 + 30);
    // A target that leaves its path at 0.6 m/s (20 mm per sample) for 10 samples and comes
    // back: manoeuvres (the samples that fail the gate are held, then fused), none rejected.
    let trip: Vec<Vector3<f64>> = (1..=10)
        .chain((0..10).rev())
        .map(|i| x * i as f64)
        .collect();
    let (o, est, err) = kalman_with_offsets(single_model(), &trip);
    assert_eq!(o[0], UpdateOutcome::Held);
    assert!(
        o.iter().all(|o| o.is_used() || *o == UpdateOutcome::Held),
        "{o:?}"
    );
    assert_eq!(est.counters().rejected, 0, "{:?}", est.counters());
    assert_eq!(est.counters().accepted, 90 + 20 + 30);
    assert!(err < 2e-3, "{err}");
}

/// The same cases with the default interacting multiple models: the counts and the
/// estimate (the outcomes differ: the IMM's mixture gate may hold a measurement the single
/// model fuses, and the reverse).
#[test]
fn imm_tells_outliers_from_manoeuvres_and_noise() {
    let p = EstimatorParams::default();
    let z = Vector3::zeros();
    let x = Vector3::new(0.02, 0.0, 0.0);
    let second = Vector3::new(0.02, 0.02, 0.0).normalize() * 0.02;
    // Two outliers in a row: at random, the same way and of one size, the same way and
    // growing as a step would (fused as one, then rolled back by the third measurement).
    for pair in [[x, second, z], [x, -x, z], [x, x * 1.1, z], [x, x * 2.5, z]] {
        let (_, est, err) = kalman_with_offsets(p, &pair);
        assert_eq!(est.counters().rejected, 2, "{pair:?}: {:?}", est.counters());
        assert_eq!(est.counters().accepted, 90 + 1 + 30);
        assert!(err < 1e-3, "{err}");
    }
    let (o, est, _) = kalman_with_offsets(p, &[Vector3::new(0.005, 0.0, 0.0), z]);
    assert_eq!(o, [UpdateOutcome::Held, UpdateOutcome::Accepted]);
    assert_eq!(est.counters().rejected, 0);
    // An 8 mm sample (past the gate, within four gates) followed by one back on the filter:
    // the tail explains the second only at a cost the outlier does not pay; rejected. A pair
    // of them 37° apart (within the 60° of a manoeuvre's start): fused, then rolled back by
    // the third. Before the tail was weighed by the evidence, the single model fused the one
    // and the IMM the pair (the estimate kicked by 0.1 mm here, by 20-40 mm at the
    // evaluation's 60 ms latency).
    let e8 = Vector3::new(0.008, 0.0, 0.0);
    for params in [p, single_model()] {
        let (_, est, err) = kalman_with_offsets(params, &[e8, z]);
        assert_eq!(est.counters().rejected, 1, "{:?}", est.counters());
        assert!(err < 1e-4, "{err}");
        let pair = [e8, Vector3::new(0.0064, 0.0048, 0.0), z];
        let (_, est, err) = kalman_with_offsets(params, &pair);
        assert_eq!(est.counters().rejected, 2, "{:?}", est.counters());
        assert!(err < 1e-4, "{err}");
    }
    let trip: Vec<Vector3<f64>> = (1..=10)
        .chain((0..10).rev())
        .map(|i| x * i as f64)
        .collect();
    // The trip's velocity steps (0 → 0.6 → −0.6 m/s within one sample) are beyond what the
    // IMM's mixing lets its agile model follow at once; each second miss continues the first
    // as a step does, and both are fused (before that rule: the first sample of the
    // departure and one at the reversal were rejected).
    let (o, est, err) = kalman_with_offsets(p, &trip);
    assert_eq!(est.counters().rejected, 0, "{:?} {o:?}", est.counters());
    assert_eq!(est.counters().reinitialised, 0);
    assert!(err < 2e-3, "{err}");
    // A 10 cm teleport (no motion model explains it): re-initialised at the new place after
    // the failures in a row, then tracked.
    let mut jump = vec![z; 0];
    jump.extend(std::iter::repeat_n(Vector3::new(0.0, 0.1, 0.0), 60));
    let mut est = Estimator::new(p).unwrap();
    let mut t = 0.0;
    for k in 0..(90 + jump.len()) {
        t = k as f64 / 30.0;
        let off = k.checked_sub(90).map_or(z, |i| jump[i]);
        est.update(&Measurement::position_at(t, paper_law(t).0 + off));
    }
    let err = (est.estimate(t).target.position - paper_law(t).0 - jump[0]).norm();
    assert!(err < 1e-3, "{err} {:?}", est.counters());
    assert!(est.counters().reinitialised <= 1, "{:?}", est.counters());
    assert!(est.counters().rejected <= 4, "{:?}", est.counters());
}

/// A throw (issue 14's class; noise-free, 30 Hz, on the paper's law): thrown up at 10 m/s²
/// for 0.25 s, ballistic, caught at 10 m/s² over 0.25 s, from 13 ms after a sample. Its
/// acceleration steps (10 and 20 m/s² within a sample) are beyond what the agile model
/// follows in one sample, and no explanation of the first miss lets the second through: the
/// second continues the first as a step does, and both are fused. Before that rule each
/// step lost its first sample (3 per throw) and the estimate lagged.
#[test]
fn a_throw_loses_no_sample() {
    let (a, v1, g) = (10.0, 2.5, 9.81);
    let (t1, t_fall) = (0.25, 2.0 * 2.5 / 9.81);
    let height = |s: f64| -> f64 {
        let z1 = 0.5 * a * t1 * t1;
        if s <= 0.0 {
            0.0
        } else if s < t1 {
            0.5 * a * s * s
        } else if s < t1 + t_fall {
            let u = s - t1;
            z1 + v1 * u - 0.5 * g * u * u
        } else if s < 2.0 * t1 + t_fall {
            let u = s - t1 - t_fall;
            z1 - v1 * u + 0.5 * a * u * u
        } else {
            0.0
        }
    };
    let throw: Vec<Vector3<f64>> = (0..36)
        .map(|i| Vector3::z() * height(i as f64 / 30.0 - 0.013))
        .collect();
    for p in [EstimatorParams::default(), single_model()] {
        let (o, est, err) = kalman_with_offsets(p, &throw);
        let c = est.counters();
        assert_eq!((c.rejected, c.reinitialised), (0, 0), "{c:?} {o:?}");
        assert!(err < 1e-3, "{err}");
    }
}

#[test]
fn timeout_extrapolates_then_lost_then_reacquires() {
    let mut est = Estimator::new(EstimatorParams::default()).unwrap();
    assert_eq!(est.estimate(0.0).status, TrackStatus::NotInitialised);
    for k in 0..=300 {
        let t = k as f64 / 30.0;
        est.update(&Measurement::position_at(t, paper_law(t).0));
    }
    let t_last = 10.0;
    let e = est.estimate(t_last + 0.1);
    assert_eq!(e.status, TrackStatus::Tracking);
    let e = est.estimate(t_last + 0.5);
    assert_eq!(e.status, TrackStatus::Extrapolating);
    // Still a good prediction half a second on.
    assert!((e.target.position - paper_law(t_last + 0.5).0).norm() < 5e-3);
    assert!(e.target.velocity.norm() > 0.1);
    let lost = est.estimate(t_last + 1.5);
    assert_eq!(lost.status, TrackStatus::Lost);
    assert_eq!(lost.target.velocity, Vector3::zeros());
    assert_eq!(lost.target.acceleration, Vector3::zeros());
    // Frozen at the prediction at the moment of loss.
    let at_loss = est.estimate(t_last + 1.0);
    assert!((lost.target.position - at_loss.target.position).norm() < 1e-12);
    assert_eq!(est.estimate(t_last + 100.0).target, lost.target);
    // Re-acquisition re-initialises.
    let t = 15.0;
    let out = est.update(&Measurement::position_at(t, paper_law(t).0));
    assert_eq!(out, UpdateOutcome::Reacquired);
    assert_eq!(est.counters().reacquired, 1);
    let e = est.estimate(t);
    assert_eq!(e.status, TrackStatus::Tracking);
    assert!((e.target.position - paper_law(t).0).norm() < 1e-12);
}

#[test]
fn stale_and_invalid_are_counted_not_fatal() {
    let mut est = Estimator::new(EstimatorParams::default()).unwrap();
    est.update(&Measurement::position_at(1.0, Vector3::zeros()));
    assert_eq!(
        est.update(&Measurement::position_at(0.9, Vector3::zeros())),
        UpdateOutcome::Stale
    );
    assert_eq!(
        est.update(&Measurement::position_at(1.0, Vector3::zeros())),
        UpdateOutcome::Stale
    );
    assert_eq!(
        est.update(&Measurement::position_at(
            1.1,
            Vector3::new(f64::NAN, 0.0, 0.0)
        )),
        UpdateOutcome::Invalid
    );
    assert_eq!(
        est.update(&Measurement::position_at(f64::INFINITY, Vector3::zeros())),
        UpdateOutcome::Invalid
    );
    let c = est.counters();
    assert_eq!((c.accepted, c.stale, c.invalid), (1, 2, 2));
    assert!(est.estimate(f64::NAN).target.is_finite());
}

#[test]
fn bad_parameters_are_errors() {
    let p = EstimatorParams {
        reinit_after: 0,
        ..EstimatorParams::default()
    };
    assert_eq!(Estimator::new(p), Err(EstimatorError::ReinitAfterZero));
    let p = EstimatorParams {
        timeout: -1.0,
        ..EstimatorParams::default()
    };
    assert!(Estimator::new(p).is_err());
    let p = EstimatorParams {
        filter: FilterParams::Kalman(KalmanParams {
            noise_pos: 0.0,
            ..KalmanParams::default()
        }),
        ..EstimatorParams::default()
    };
    assert!(Estimator::new(p).is_err());
    assert!(AbgGains::from_bandwidth(f64::NAN, 0.03).is_err());
}

#[test]
fn config_parses_and_rejects_keys_of_the_other_kind() {
    let c: EstimatorConfig =
        toml::from_str("kind = \"abg\"\nbandwidth = 8.0\nperiod = 0.02").expect("parse");
    let p = c.to_params().unwrap();
    let FilterParams::Abg(a) = p.filter else {
        panic!("kind")
    };
    assert_eq!(a.gains, AbgGains::from_bandwidth(8.0, 0.02).unwrap());
    let c: EstimatorConfig = toml::from_str("kind = \"kalman\"\nalpha = 0.5").unwrap();
    assert!(matches!(
        c.to_params(),
        Err(EstimatorError::KeyForOtherKind { key: "alpha", .. })
    ));
    assert!(toml::from_str::<EstimatorConfig>("kind = \"kalman\"\nqq = 1.0").is_err());
    assert_eq!(
        EstimatorConfig::default().to_params().unwrap(),
        EstimatorParams::default()
    );
}

#[test]
fn belt_tracker_follows_the_part() {
    let params = BeltParams {
        direction: Vector3::new(0.0, -2.0, 0.0),
        ..BeltParams::default()
    };
    let mut bt = BeltTracker::new(params).unwrap();
    let speed = 0.25;
    let travel = |t: f64| speed * t;
    let p0 = Vector3::new(0.8, 0.4, 0.1);
    let part = |t: f64| p0 - Vector3::y() * travel(t);
    assert_eq!(bt.estimate(0.0).status, TrackStatus::NotInitialised);
    let rate = 1000.0;
    let mut out = UpdateOutcome::Invalid;
    for k in 0..=2000 {
        let t = k as f64 / rate;
        let count = (travel(t) / params.resolution).floor() as i64;
        out = bt.encoder(t, count);
        if k == 500 {
            let m = Measurement {
                t_measured: 0.45,
                t_arrival: 0.5,
                position: part(0.45),
                orientation: Some(so3_exp(&Vector3::new(0.0, 0.0, 0.3))),
            };
            assert_eq!(bt.trigger(&m, None), UpdateOutcome::Initialised);
        }
    }
    assert_eq!(out, UpdateOutcome::Accepted);
    let e = bt.estimate(2.003);
    assert_eq!(e.status, TrackStatus::Tracking);
    assert!((e.target.position - part(2.003)).norm() < 3e-5, "{e:?}");
    assert!((e.target.velocity - Vector3::new(0.0, -speed, 0.0)).norm() < 1e-3);
    assert_eq!(bt.estimate(10.0).status, TrackStatus::Lost);
    assert!(BeltTracker::new(BeltParams {
        direction: Vector3::zeros(),
        ..params
    })
    .is_err());
}

/// A part that starts to turn: still at first, then the rate about z ramps (C¹, 0.2 s) to
/// `w1` at 2 s; camera 25 Hz, 60 ms late, 1 mm / 5 mrad noise (a fixed xorshift stream).
/// Returns the RMS orientation error at the ticks from 1.5 s [rad], the final rate error
/// [rad/s] and the counters.
fn start_turning(w1: f64) -> (f64, f64, Counters) {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut gauss = move || {
        let mut u = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (a, b) = (u().max(1e-300), u());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    };
    let angle = |t: f64| -> f64 {
        let (t0, d) = (2.0, 0.2);
        if t < t0 {
            0.0
        } else if t < t0 + d {
            let u = (t - t0) / d;
            w1 * d * (u.powi(3) - 0.5 * u.powi(4))
        } else {
            w1 * (0.5 * d + t - t0 - d)
        }
    };
    let mut est = Estimator::new(EstimatorParams::default()).unwrap();
    let (mut sum, mut n) = (0.0, 0);
    let mut rate_err = 0.0;
    for k in 0..=150 {
        let t = k as f64 / 25.0;
        let nr = Vector3::new(gauss(), gauss(), gauss());
        let np = Vector3::new(gauss(), gauss(), gauss());
        let m = Measurement {
            t_measured: t,
            t_arrival: t + 0.06,
            position: Vector3::new(1.0, 0.0, 0.5) + np * 0.001,
            orientation: Some(so3_exp(&(nr * 0.005)) * so3_exp(&(Vector3::z() * angle(t)))),
        };
        est.update(&m);
        if t > 1.5 {
            let e = est.estimate(t + 0.06);
            let truth = so3_exp(&(Vector3::z() * angle(t + 0.06)));
            sum += so3_log(&(e.target.orientation * truth.inverse())).norm_squared();
            n += 1;
            rate_err = (e.target.angular_velocity - Vector3::z() * w1).norm();
        }
    }
    ((sum / n as f64).sqrt(), rate_err, est.counters())
}

#[test]
fn a_part_that_starts_to_turn_is_followed_without_rejections() {
    // Before the orientation had its own manoeuvre handling and adaptive noise, each of these
    // lost four measurements and re-initialised the filter (rates and position velocity
    // zeroed): 20, 32, 56, 87 mrad RMS.
    // Measured: 6, 12, 22, 26, 49 mrad; the final rate within 0.06-0.08 rad/s (the rate
    // estimate's own noise: 0.075 rad/s for the part that never turns).
    for (w1, bound) in [
        (0.0, 0.01),
        (0.5, 0.015),
        (1.0, 0.03),
        (2.0, 0.035),
        (4.0, 0.06),
    ] {
        let (rms, rate_err, c) = start_turning(w1);
        assert_eq!((c.rejected, c.reinitialised), (0, 0), "{w1}: {c:?}");
        assert!(rms < bound, "{w1}: {rms}");
        assert!(rate_err < 0.15, "{w1}: {rate_err}");
    }
    // Orientation outliers (0.1 rad, about alternating axes; the position clean) on a part
    // turning at 1 rad/s: each held, then rejected; the turn is followed through them.
    let mut est = Estimator::new(EstimatorParams::default()).unwrap();
    let turn = |t: f64| so3_exp(&(Vector3::z() * t));
    for k in 0..=300 {
        let t = k as f64 / 25.0;
        let bad = k % 20 == 10;
        let axis = if k % 40 == 10 {
            Vector3::x()
        } else {
            -Vector3::y()
        };
        let r = if bad {
            so3_exp(&(axis * 0.1)) * turn(t)
        } else {
            turn(t)
        };
        let m = Measurement {
            t_measured: t,
            t_arrival: t,
            position: Vector3::new(1.0, 0.0, 0.5),
            orientation: Some(r),
        };
        let o = est.update(&m);
        assert_eq!(o == UpdateOutcome::Held, bad && k > 0, "{k}: {o:?}");
    }
    assert_eq!(est.counters().rejected, 15, "{:?}", est.counters());
    let e = est.estimate(12.0);
    assert!(so3_log(&(e.target.orientation * turn(12.0).inverse())).norm() < 1e-3);
}
