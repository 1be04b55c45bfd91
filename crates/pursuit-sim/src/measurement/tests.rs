//! Tests.

use super::*;
use pursuit_core::estimator::{
    BeltParams, BeltTracker, Estimator, EstimatorParams, FilterParams, KalmanParams, TrackStatus,
    UpdateOutcome,
};

fn paper_truth(t: f64) -> TargetState {
    TargetState {
        position: Vector3::new(0.25 * (0.5 * t).sin() + 1.25, -0.3 * t + 1.5, 0.3),
        velocity: Vector3::new(0.125 * (0.5 * t).cos(), -0.3, 0.0),
        acceleration: Vector3::new(-0.0625 * (0.5 * t).sin(), 0.0, 0.0),
        orientation: so3_exp(&Vector3::new(0.0, 0.0, 0.2 * t)),
        angular_velocity: Vector3::new(0.0, 0.0, 0.2),
        angular_acceleration: Vector3::zeros(),
    }
}

/// Run the stream at the controller period `h` until `t_end`, collecting everything.
fn collect(params: MeasurementParams, h: f64, t_end: f64) -> Vec<(f64, Measurement)> {
    let mut s = MeasurementStream::new(params).unwrap();
    let mut out = Vec::new();
    let n = (t_end / h).round() as usize;
    for i in 0..=n {
        let t = i as f64 * h;
        while let Some(m) = s.poll(t, &paper_truth) {
            out.push((t, m));
        }
    }
    out
}

#[test]
fn same_seed_same_stream_other_seed_differs() {
    let p = MeasurementParams {
        jitter: 0.01,
        drop_probability: 0.1,
        noise_rot: 0.01,
        ..MeasurementParams::default()
    };
    let a = collect(p.clone(), 0.004, 5.0);
    let b = collect(p.clone(), 0.004, 5.0);
    assert_eq!(a, b);
    let c = collect(MeasurementParams { seed: 2, ..p }, 0.004, 5.0);
    assert_ne!(a, c);
}

#[test]
fn rate_latency_and_bursts_are_respected() {
    let p = MeasurementParams {
        noise_pos: 0.0,
        dropouts: vec![Burst {
            start: 2.0,
            duration: 0.5,
        }],
        ..MeasurementParams::default()
    };
    let h = 0.001;
    let got = collect(p, h, 4.0);
    // 121 samples in [0, 4], 15 of them in [2, 2.5), the last 2 still in flight.
    assert_eq!(got.len(), 121 - 15 - 2);
    for (k, (tick, m)) in got.iter().enumerate() {
        assert!(!(m.t_measured >= 2.0 && m.t_measured < 2.5));
        assert!((m.latency() - 0.05).abs() < 1e-12);
        assert!(*tick >= m.t_arrival && *tick < m.t_arrival + h + 1e-12);
        assert_eq!(m.position, paper_truth(m.t_measured).position);
        if k > 0 {
            let dt = m.t_measured - got[k - 1].1.t_measured;
            assert!((dt - 1.0 / 30.0).abs() < 1e-9 || (dt - 16.0 / 30.0).abs() < 1e-9);
        }
    }
}

#[test]
fn jitter_keep_order_and_reordering() {
    let p = MeasurementParams {
        jitter: 0.1,
        ..MeasurementParams::default()
    };
    let fifo = collect(p.clone(), 0.002, 10.0);
    for w in fifo.windows(2) {
        assert!(w[1].1.t_arrival >= w[0].1.t_arrival);
        assert!(w[1].1.t_measured > w[0].1.t_measured);
    }
    for (_, m) in &fifo {
        assert!(m.latency() >= 0.05 - 1e-12);
    }
    let mut s = MeasurementStream::new(MeasurementParams {
        keep_order: false,
        ..p
    })
    .unwrap();
    let mut last_arrival = f64::NEG_INFINITY;
    for i in 0..=5000 {
        while let Some(m) = s.poll(i as f64 * 0.002, &paper_truth) {
            assert!(m.t_arrival >= last_arrival);
            assert!((0.05 - 1e-12..=0.15 + 1e-12).contains(&m.latency()));
            last_arrival = m.t_arrival;
        }
    }
    assert!(s.stats().reordered > 10, "{:?}", s.stats());
}

#[test]
fn noise_statistics_match_sigma() {
    let (sp, sr) = (0.002, 0.01);
    let p = MeasurementParams {
        rate: 1000.0,
        latency: 0.0,
        noise_pos: sp,
        noise_rot: sr,
        drop_probability: 0.25,
        ..MeasurementParams::default()
    };
    let mut s = MeasurementStream::new(p).unwrap();
    let (mut n, mut sum, mut sum2, mut rsum2) = (0.0, 0.0, 0.0, 0.0);
    while let Some(m) = s.poll(40.0, &paper_truth) {
        let truth = paper_truth(m.t_measured);
        let e = m.position - truth.position;
        let r =
            pursuit_core::math::so3_log(&(m.orientation.unwrap() * truth.orientation.inverse()));
        for i in 0..3 {
            n += 1.0;
            sum += e[i];
            sum2 += e[i] * e[i];
            rsum2 += r[i] * r[i];
        }
    }
    let mean = sum / n;
    let std = (sum2 / n - mean * mean).sqrt();
    let rstd = (rsum2 / n).sqrt();
    assert!((std / sp - 1.0).abs() < 0.02, "{std}");
    assert!((rstd / sr - 1.0).abs() < 0.02, "{rstd}");
    assert!(mean.abs() < 3.0 * sp / n.sqrt());
    let st = s.stats();
    let drop_rate = st.dropped as f64 / st.taken as f64;
    assert!((drop_rate - 0.25).abs() < 0.01, "{drop_rate}");
    assert_eq!(st.taken, 40_001);
}

#[test]
fn bad_params_are_errors() {
    let bad = [
        MeasurementParams {
            rate: 0.0,
            ..MeasurementParams::default()
        },
        MeasurementParams {
            latency: -0.1,
            ..MeasurementParams::default()
        },
        MeasurementParams {
            drop_probability: 1.5,
            ..MeasurementParams::default()
        },
        MeasurementParams {
            latency: 3.0,
            ..MeasurementParams::default()
        },
    ];
    for p in bad {
        assert!(MeasurementStream::new(p).is_err());
    }
}

#[test]
fn params_deserialize_with_issue_keys() {
    let p: MeasurementParams = toml::from_str(
        "rate = 30.0\nlatency = 0.05\njitter = 0.0\nnoise_pos = 0.001\nnoise_rot = 0.0\n\
         seed = 1\ndropouts = [{ start = 2.0, duration = 0.5 }]",
    )
    .unwrap();
    assert_eq!(
        p,
        MeasurementParams {
            dropouts: vec![Burst {
                start: 2.0,
                duration: 0.5
            }],
            ..MeasurementParams::default()
        }
    );
    assert!(toml::from_str::<MeasurementParams>("rte = 30.0").is_err());
    let c: ConveyorParams =
        toml::from_str("speed = { mean = 0.2, amplitude = 0.05, frequency = 0.5 }").unwrap();
    assert!(matches!(c.speed, BeltSpeed::Sine { .. }));
    let c: ConveyorParams = toml::from_str("speed = 0.2\ndirection = [0.0, 1.0, 0.0]").unwrap();
    assert_eq!(c.speed, BeltSpeed::Constant(0.2));
}

/// RMS errors at the controller ticks after `settle` seconds, paper law: position of the
/// latency-compensated estimate, position of the raw latest measurement, orientation of
/// the estimate `[rad]`, orientation of the raw latest measurement.
fn rms_errors(mp: MeasurementParams, ep: EstimatorParams, settle: f64) -> [f64; 4] {
    let mut s = MeasurementStream::new(mp).unwrap();
    let mut est = Estimator::new(ep).unwrap();
    let h = 0.004;
    let mut sums = [0.0; 4];
    let mut n = 0.0;
    let mut last: Option<Measurement> = None;
    for i in 0..=5000 {
        let t = i as f64 * h;
        while let Some(m) = s.poll(t, &paper_truth) {
            est.update(&m);
            last = Some(m);
        }
        if t < settle {
            continue;
        }
        let truth = paper_truth(t);
        let e = est.estimate(t);
        let raw = last.unwrap();
        assert_eq!(e.status, TrackStatus::Tracking);
        let rot_err = |r: &Rotation3<f64>| {
            pursuit_core::math::so3_log(&(r * truth.orientation.inverse())).norm_squared()
        };
        sums[0] += (e.target.position - truth.position).norm_squared();
        sums[1] += (raw.position - truth.position).norm_squared();
        sums[2] += rot_err(&e.target.orientation);
        sums[3] += rot_err(&raw.orientation.unwrap());
        n += 1.0;
    }
    sums.map(|x| (x / n).sqrt())
}

#[test]
fn latency_compensated_estimate_beats_raw_measurement() {
    // 30 Hz, 50 ms, 1 mm, 5 mrad.
    let mp = MeasurementParams {
        noise_rot: 0.005,
        ..MeasurementParams::default()
    };
    let [kal, raw, kal_rot, raw_rot] = rms_errors(mp.clone(), EstimatorParams::default(), 2.0);
    let [abg, _, abg_rot, _] = rms_errors(mp, EstimatorParams::abg_default(), 2.0);
    println!("RMS position error: kalman {kal:.6} m, abg {abg:.6} m, raw last {raw:.6} m");
    println!(
        "RMS orientation error: kalman {kal_rot:.6} rad, abg {abg_rot:.6} rad, raw last {raw_rot:.6} rad"
    );
    assert!(kal < 1.5e-3, "{kal}");
    assert!(abg < 1.5e-3, "{abg}");
    assert!(raw > 10.0 * kal, "{raw} vs {kal}");
    assert!(kal_rot < 0.5 * raw_rot && abg_rot < 0.5 * raw_rot);
}

#[test]
fn zero_noise_zero_latency_stream_converges() {
    let mp = MeasurementParams {
        latency: 0.0,
        noise_pos: 0.0,
        ..MeasurementParams::default()
    };
    let mut s = MeasurementStream::new(mp).unwrap();
    // Noise-free data: tell the filter (σ = 1 µm) so that it is fast.
    let ep = EstimatorParams {
        filter: FilterParams::Kalman(KalmanParams {
            noise_pos: 1e-6,
            ..KalmanParams::default()
        }),
        ..EstimatorParams::default()
    };
    let mut est = Estimator::new(ep).unwrap();
    for i in 0..=2500 {
        let t = i as f64 * 0.004;
        while let Some(m) = s.poll(t, &paper_truth) {
            assert!(est.update(&m).is_used());
        }
    }
    let e = est.estimate(10.0);
    let truth = paper_truth(10.0);
    assert!((e.target.position - truth.position).norm() < 1e-6);
    assert!((e.target.velocity - truth.velocity).norm() < 1e-4);
    let r = pursuit_core::math::so3_log(&(e.target.orientation * truth.orientation.inverse()));
    assert!(r.norm() < 1e-6);
}

#[test]
fn dropout_burst_extrapolates_and_reacquires() {
    let mp = MeasurementParams {
        dropouts: vec![Burst {
            start: 2.0,
            duration: 0.5,
        }],
        ..MeasurementParams::default()
    };
    let mut s = MeasurementStream::new(mp).unwrap();
    let mut est = Estimator::new(EstimatorParams::default()).unwrap();
    let mut saw_extrapolating = false;
    let mut worst: f64 = 0.0;
    for i in 0..=1000 {
        let t = i as f64 * 0.004;
        while let Some(m) = s.poll(t, &paper_truth) {
            let o = est.update(&m);
            assert!(matches!(
                o,
                UpdateOutcome::Accepted | UpdateOutcome::Initialised
            ));
        }
        let e = est.estimate(t);
        saw_extrapolating |= e.status == TrackStatus::Extrapolating;
        assert_ne!(e.status, TrackStatus::Lost);
        if t > 1.5 {
            worst = worst.max((e.target.position - paper_truth(t).position).norm());
        }
    }
    println!("worst position error around a 0.5 s dropout: {worst:.6} m");
    assert!(saw_extrapolating);
    eprintln!("dropout max error {worst:.5} m");
    assert!(worst < 1e-2, "{worst}");
    assert_eq!(est.counters().rejected, 0);
}

#[test]
fn conveyor_source_and_belt_tracker() {
    let cp: ConveyorParams = toml::from_str(
        "direction = [0.0, -1.0, 0.0]\nspeed = { mean = 0.2, amplitude = 0.05, frequency = 0.5 }\n\
         trigger_time = 0.5\nnoise_pos = 0.0005",
    )
    .unwrap();
    let r0 = so3_exp(&Vector3::new(0.0, 0.0, 0.7));
    let mut src = ConveyorSource::new(cp, Vector3::new(0.9, 0.6, 0.05), r0).unwrap();
    let mut bt = BeltTracker::new(BeltParams {
        direction: src.direction(),
        resolution: cp.encoder_resolution,
        ..BeltParams::default()
    })
    .unwrap();
    let mut trig = None;
    let mut worst: f64 = 0.0;
    for i in 0..=1000 {
        let t = i as f64 * 0.004;
        while let Some(ev) = src.poll(t) {
            match ev {
                ConveyorEvent::Trigger { measurement, count } => {
                    assert!((measurement.t_arrival - 0.55).abs() < 1e-12);
                    assert_eq!(
                        bt.trigger(&measurement, Some(count)),
                        UpdateOutcome::Initialised
                    );
                    trig = Some((measurement, count));
                }
                ConveyorEvent::Encoder {
                    t_measured, count, ..
                } => {
                    bt.encoder(t_measured, count);
                }
            }
        }
        let e = bt.estimate(t);
        if t < 0.55 {
            assert_eq!(e.status, TrackStatus::NotInitialised);
        } else {
            assert_eq!(e.status, TrackStatus::Tracking);
            let truth = src.truth(t);
            if t > 1.0 {
                worst = worst.max((e.target.position - truth.position).norm());
                assert!((e.target.velocity - truth.velocity).norm() < 2e-3);
            }
            // The ideal "pose at trigger + belt travel" with the true travel.
            let (m, c) = trig.unwrap();
            let ideal = belt_target(
                &m,
                c as f64 * cp.encoder_resolution,
                &src.direction(),
                src.travel(t),
            );
            assert!((ideal.position - truth.position).norm() < 0.0005 * 6.0 + 2e-5);
        }
    }
    // Camera noise (0.5 mm σ) dominates.
    assert!(worst < 3e-3, "{worst}");
}

#[test]
fn outliers_are_the_given_size_and_leave_the_other_samples_alone() {
    let clean = MeasurementParams {
        noise_rot: 0.005,
        drop_probability: 0.05,
        ..MeasurementParams::default()
    };
    let dirty = MeasurementParams {
        outlier_probability: 0.1,
        outlier_pos: 0.02,
        outlier_rot: 0.1,
        ..clean.clone()
    };
    let a = collect(clean, 0.004, 20.0);
    let b = collect(dirty.clone(), 0.004, 20.0);
    assert_eq!(a.len(), b.len());
    let mut outliers = 0;
    for ((ta, ma), (tb, mb)) in a.iter().zip(&b) {
        assert_eq!(
            (ta, ma.t_measured, ma.t_arrival),
            (tb, mb.t_measured, mb.t_arrival)
        );
        let dp = (mb.position - ma.position).norm();
        if dp == 0.0 {
            assert_eq!(ma, mb);
        } else {
            outliers += 1;
            assert!((dp - 0.02).abs() < 1e-12, "{dp}");
            let (ra, rb) = (ma.orientation.unwrap(), mb.orientation.unwrap());
            assert!(((rb * ra.inverse()).angle() - 0.1).abs() < 1e-9);
        }
    }
    // 570 delivered samples at 10 %: 57 expected.
    assert!((35..=80).contains(&outliers), "{outliers}");
    let mut s = MeasurementStream::new(dirty.clone()).unwrap();
    while s.poll(20.0, &paper_truth).is_some() {}
    assert_eq!(s.stats().outliers, outliers);
    for bad in [-0.1, 1.5, f64::NAN] {
        let e = MeasurementStream::new(MeasurementParams {
            outlier_probability: bad,
            ..dirty.clone()
        })
        .unwrap_err();
        assert_eq!(e.key(), "outlier_probability");
    }
    let e = MeasurementStream::new(MeasurementParams {
        outlier_pos: -1.0,
        ..dirty
    })
    .unwrap_err();
    assert_eq!(e.key(), "outlier_pos");
}
