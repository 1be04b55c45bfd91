//! Tests of the stability analysis.

use super::*;

const ZETA: f64 = 0.55;
const XI: f64 = 0.8;

fn drive(t: f64) -> Servo2 {
    Servo2 { t, zeta: ZETA }
}

fn max_re(drive: Servo2, xi: f64, lambda: f64, gain: f64) -> f64 {
    polynomial_roots(&characteristic_polynomial(drive, xi, lambda, gain))
        .unwrap()
        .iter()
        .map(|s| s.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn closed_form_is_where_the_roots_cross_the_imaginary_axis() {
    for (t, zeta, xi) in [
        (0.018, 0.55, 0.8),
        (0.036, 0.55, 0.8),
        (0.01, 0.3, 1.0),
        (0.1, 0.9, 0.5),
        (0.005, 1.2, 0.7),
        (0.05, 0.65, 2.0),
    ] {
        let d = Servo2 { t, zeta };
        let lc = continuous_critical_lambda(d, xi).unwrap();
        assert!(lc <= zeta / (xi * t) + 1e-12);
        // At λcrit a pair sits on the imaginary axis.
        let roots = polynomial_roots(&characteristic_polynomial(d, xi, lc, 1.0)).unwrap();
        let scale = roots.iter().map(|r| r.norm()).fold(0.0, f64::max);
        let top = roots.iter().map(|r| r.re).fold(f64::NEG_INFINITY, f64::max);
        assert!(
            top.abs() < 1e-7 * scale,
            "T={t}: max Re = {top} at λcrit {lc}"
        );
        assert!(max_re(d, xi, lc * 0.999, 1.0) < 0.0);
        assert!(max_re(d, xi, lc * 1.001, 1.0) > 0.0);
        // The crossing is at ω² = a1/a3 = ξλ/(ζT).
        let w = (xi * lc / (zeta * t)).sqrt();
        assert!(roots.iter().any(|r| (r.im.abs() - w).abs() < 1e-6 * w));
        // Stable everywhere below: check a grid.
        for i in 1..100 {
            assert!(max_re(d, xi, lc * i as f64 / 100.0, 1.0) < 0.0);
        }
    }
}

#[test]
fn paper_values() {
    let l18 = continuous_critical_lambda(drive(0.018), XI).unwrap();
    let l36 = continuous_critical_lambda(drive(0.036), XI).unwrap();
    println!("continuous λcrit: T=0.018 → {l18:.4}, T=0.036 → {l36:.4}");
    assert!((l18 - 25.9).abs() < 0.05, "{l18}");
    assert!((l36 - 13.0).abs() < 0.05, "{l36}");
    // The paper: λmax = 21 stable at T = 0.018, unstable at 0.036; 11 stable at 0.036.
    assert!(21.0 < l18 && 21.0 > l36 && 11.0 < l36);
    let p = LoopParams::continuous(0.036, ZETA, XI);
    assert!(analyse(&p, 11.0).unwrap().stable);
    assert!(!analyse(&p, 21.0).unwrap().stable);
    let p = LoopParams::continuous(0.018, ZETA, XI);
    let a = analyse(&p, 21.0).unwrap();
    assert!(
        a.stable && a.least_damped.damping < 0.15,
        "{:?}",
        a.least_damped
    );
}

#[test]
fn gain_margin_closed_form_matches_the_roots_and_the_discrete_search() {
    let d = drive(0.036);
    for lambda in [2.0, 6.0, 11.0, 12.9] {
        let k = continuous_gain_margin(d, XI, lambda).unwrap().unwrap();
        assert!(k > 1.0);
        assert!(max_re(d, XI, lambda, k * (1.0 - 1e-6)) < 0.0);
        assert!(max_re(d, XI, lambda, k * (1.0 + 1e-6)) > 0.0);
        // A very fast discrete loop has nearly the same margin.
        let p = LoopParams::discrete(0.036, ZETA, XI, 1e-5, 0, Hold::Acceleration);
        let kd = gain_margin(&p, lambda).unwrap().unwrap();
        assert!((kd - k).abs() < 2e-3 * k, "λ={lambda}: {kd} vs {k}");
    }
    assert_eq!(continuous_gain_margin(d, XI, 13.0).unwrap(), None);
    let p = LoopParams::continuous(0.036, ZETA, XI);
    assert_eq!(gain_margin(&p, 21.0).unwrap(), None);
}

#[test]
fn discrete_tends_to_continuous_as_h_goes_to_zero() {
    for t in [0.018, 0.036] {
        let lc = continuous_critical_lambda(drive(t), XI).unwrap();
        for hold in [Hold::Acceleration, Hold::Position] {
            let mut prev_err = f64::INFINITY;
            for h in [1e-3, 1e-4, 1e-5] {
                let s = Sampling {
                    period: h,
                    delay: 0,
                    hold,
                };
                let ld = discrete_critical_lambda(drive(t), XI, s).unwrap();
                let err = (ld - lc).abs() / lc;
                assert!(err < prev_err, "T={t} {hold} h={h}: {ld} vs {lc}");
                prev_err = err;
            }
            assert!(prev_err < 1e-3, "T={t} {hold}: {prev_err}");
        }
    }
}

#[test]
fn critical_lambda_decreases_with_the_delay_and_the_period() {
    for t in [0.018, 0.036] {
        for hold in [Hold::Acceleration, Hold::Position] {
            for h in [0.004, 0.012] {
                let mut prev = continuous_critical_lambda(drive(t), XI).unwrap() * 1.001;
                for d in 0..=4 {
                    let s = Sampling {
                        period: h,
                        delay: d,
                        hold,
                    };
                    let l = discrete_critical_lambda(drive(t), XI, s).unwrap();
                    assert!(l < prev, "T={t} h={h} d={d} {hold}: {l} !< {prev}");
                    prev = l;
                }
            }
        }
    }
}

/// The λcrit table of docs/stability.md.
#[test]
fn table_of_critical_lambdas() {
    println!("| T [s] | continuous | h [ms] | hold | d = 0 | d = 1 | d = 2 |");
    for t in [0.018, 0.036] {
        let lc = continuous_critical_lambda(drive(t), XI).unwrap();
        for h in [0.004, 0.012] {
            for hold in [Hold::Acceleration, Hold::Position] {
                let v: Vec<f64> = (0..3)
                    .map(|d| {
                        discrete_critical_lambda(
                            drive(t),
                            XI,
                            Sampling {
                                period: h,
                                delay: d,
                                hold,
                            },
                        )
                        .unwrap()
                    })
                    .collect();
                println!(
                    "| {t} | {lc:.2} | {} | {hold} | {:.2} | {:.2} | {:.2} |",
                    h * 1e3,
                    v[0],
                    v[1],
                    v[2]
                );
                assert!(v.iter().all(|&x| x > 0.3 * lc && x < 1.01 * lc));
            }
        }
    }
    // h = 4 ms and 12 ms with d = 1 (the validation points).
    for t in [0.018, 0.036] {
        for h in [0.004, 0.012] {
            let p = LoopParams::discrete(t, ZETA, XI, h, 1, Hold::Acceleration);
            let c = critical_lambda(&p).unwrap();
            println!("T={t} h={h} d=1 acceleration: λcrit = {:.3}", c.lambda);
        }
    }
}

/// Independent check of the sampled model: integrate the plant with RK4 (a fine step) and
/// run the law at the ticks with its delay line, in both hold modes; just below λcrit the
/// error decays, just above it grows.
fn rk4_growth(t: f64, h: f64, d: usize, hold: Hold, lambda: f64, duration: f64) -> f64 {
    let (k1, k2) = (2.0 * XI * lambda, lambda * lambda);
    let sub = 40;
    let dt = h / sub as f64;
    let f = |x: [f64; 4], u: f64, w: Option<f64>| {
        // x = [p, ṗ, y, ẏ]; drive input: w (position hold) or p (acceleration hold).
        let inp = w.unwrap_or(x[0]);
        [
            if w.is_some() { 0.0 } else { x[1] },
            if w.is_some() { 0.0 } else { u },
            x[3],
            (inp - x[2] - 2.0 * ZETA * t * x[3]) / (t * t),
        ]
    };
    let mut x = [1.0, 0.0, 1.0, 0.0];
    let mut meas = std::collections::VecDeque::from(vec![(x[2], x[3]); d]);
    let ticks = (duration / h) as usize;
    let (mut early, mut late) = (0.0f64, 0.0f64);
    for k in 0..ticks {
        meas.push_back((x[2], x[3]));
        let (y, yd) = meas.pop_front().unwrap();
        let u = -(k2 * y + k1 * yd);
        let w = match hold {
            Hold::Acceleration => None,
            Hold::Position => {
                x[0] += h * x[1] + 0.5 * h * h * u;
                x[1] += h * u;
                Some(x[0])
            }
        };
        for _ in 0..sub {
            let add = |a: [f64; 4], b: [f64; 4], s: f64| {
                [
                    a[0] + s * b[0],
                    a[1] + s * b[1],
                    a[2] + s * b[2],
                    a[3] + s * b[3],
                ]
            };
            let a1 = f(x, u, w);
            let a2 = f(add(x, a1, dt / 2.0), u, w);
            let a3 = f(add(x, a2, dt / 2.0), u, w);
            let a4 = f(add(x, a3, dt), u, w);
            for i in 0..4 {
                x[i] += dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
            }
        }
        let tk = (k + 1) as f64 * h;
        if tk > 0.3 * duration && tk <= 0.5 * duration {
            early = early.max(x[2].abs());
        }
        if tk > 0.8 * duration {
            late = late.max(x[2].abs());
        }
    }
    late / early
}

#[test]
fn sampled_model_agrees_with_an_independent_rk4_simulation() {
    for (t, h, d, hold) in [
        (0.018, 0.004, 1, Hold::Acceleration),
        (0.018, 0.004, 1, Hold::Position),
        (0.036, 0.012, 1, Hold::Acceleration),
        (0.036, 0.012, 1, Hold::Position),
        (0.018, 0.012, 0, Hold::Position),
        (0.036, 0.004, 2, Hold::Acceleration),
    ] {
        let s = Sampling {
            period: h,
            delay: d,
            hold,
        };
        let lc = discrete_critical_lambda(drive(t), XI, s).unwrap();
        let below = rk4_growth(t, h, d, hold, 0.97 * lc, 8.0);
        let above = rk4_growth(t, h, d, hold, 1.03 * lc, 8.0);
        assert!(
            below < 1.0 && above > 1.0,
            "T={t} h={h} d={d} {hold} λcrit={lc}: growth {below} / {above}"
        );
    }
}

#[test]
fn sampled_plant_matches_rk4_over_one_period() {
    let (t, h) = (0.036, 0.012);
    for hold in [Hold::Acceleration, Hold::Position] {
        let plant = SampledPlant::new(
            drive(t),
            Sampling {
                period: h,
                delay: 0,
                hold,
            },
        )
        .unwrap();
        let x0 = Vector4::new(0.3, -0.7, 0.1, 2.0);
        let u = 5.0;
        let next = plant.phi * x0 + plant.gamma * u;
        // RK4 reference, independent of the matrix exponential.
        let n = 20_000;
        let dt = h / n as f64;
        let mut x = [x0[0], x0[1], x0[2], x0[3]];
        let w = match hold {
            Hold::Acceleration => None,
            Hold::Position => {
                x[0] += h * x[1] + 0.5 * h * h * u;
                x[1] += h * u;
                Some(x[0])
            }
        };
        let f = |x: [f64; 4]| {
            let inp = w.unwrap_or(x[0]);
            [
                if w.is_some() { 0.0 } else { x[1] },
                if w.is_some() { 0.0 } else { u },
                x[3],
                (inp - x[2] - 2.0 * ZETA * t * x[3]) / (t * t),
            ]
        };
        for _ in 0..n {
            let add = |a: [f64; 4], b: [f64; 4], s: f64| {
                [
                    a[0] + s * b[0],
                    a[1] + s * b[1],
                    a[2] + s * b[2],
                    a[3] + s * b[3],
                ]
            };
            let a1 = f(x);
            let a2 = f(add(x, a1, dt / 2.0));
            let a3 = f(add(x, a2, dt / 2.0));
            let a4 = f(add(x, a3, dt));
            for i in 0..4 {
                x[i] += dt / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
            }
        }
        for i in 0..4 {
            assert!(
                (next[i] - x[i]).abs() < 1e-9,
                "{hold} [{i}]: {} vs {}",
                next[i],
                x[i]
            );
        }
    }
}

#[test]
fn recommended_lambda_max_keeps_the_requested_damping() {
    let cases = [
        LoopParams::continuous(0.018, ZETA, XI),
        LoopParams::continuous(0.036, ZETA, XI),
        LoopParams::discrete(0.018, ZETA, XI, 0.004, 1, Hold::Acceleration),
        LoopParams::discrete(0.036, ZETA, XI, 0.012, 1, Hold::Position),
        LoopParams::discrete(0.036, ZETA, XI, 0.012, 2, Hold::Acceleration),
    ];
    for p in &cases {
        for md in [0.0, 0.2, 0.35, 0.5] {
            let req = Requirements {
                min_damping: md,
                ..Requirements::default()
            };
            let r = recommend(p, &req).unwrap();
            assert!(r.lambda_max <= r.lambda_crit && r.lambda_max > 0.0);
            assert!(r.damping_at_max >= md - 1e-9, "{:?} {md}: {r:?}", p.timing);
            for i in 1..=50 {
                let l = r.lambda_max * i as f64 / 50.0;
                assert!(least_damping(p, l).unwrap().damping >= md - 1e-9);
            }
            if md > 0.0 {
                // Tight: a little above λmax the damping is below the requirement.
                let above = least_damping(p, r.lambda_max * 1.001).unwrap().damping;
                assert!(above < md, "{:?} {md}: {above}", p.timing);
            }
        }
    }
    let r = recommend(&cases[0], &Requirements::default()).unwrap();
    println!(
        "T=0.018 continuous, min damping 0.5: λmax = {:.3} (λcrit {:.3})",
        r.lambda_max, r.lambda_crit
    );
}

#[test]
fn lambda_min_meets_the_settling_time() {
    for p in [
        LoopParams::continuous(0.018, ZETA, XI),
        LoopParams::discrete(0.036, ZETA, XI, 0.012, 1, Hold::Position),
    ] {
        let req = Requirements {
            min_damping: 0.3,
            settle_time: Some(1.5),
            settle_band: 0.02,
        };
        let r = recommend(&p, &req).unwrap();
        let lmin = r.lambda_min.expect("reachable");
        assert!(lmin < r.lambda_max);
        let ts = r.settle_time_at_min.unwrap();
        assert!(ts <= 1.5 + 1e-6, "{ts}");
        let slower = settling_time(&p, lmin * 0.99, 0.02).unwrap().unwrap();
        assert!(slower > 1.5, "{slower}");
        println!(
            "{}: λmin = {lmin:.3} (settle {ts:.3} s)",
            p.timing.describe()
        );
        // Unreachable: a warning, no λmin.
        let req = Requirements {
            settle_time: Some(0.01),
            ..req
        };
        let r = recommend(&p, &req).unwrap();
        assert!(r.lambda_min.is_none() && r.warnings.len() == 1, "{r:?}");
    }
}

#[test]
fn settling_time_of_the_error_dynamics() {
    // A fast drive: the loop is nearly ë + 2ξλė + λ²e = 0; for ξ = 0.8 its 2 % settling
    // time is the last time the envelope-free response leaves the band, ~ 4/(ξλ).
    let p = LoopParams::continuous(1e-4, 0.7, 0.8);
    let ts = settling_time(&p, 5.0, 0.02).unwrap().unwrap();
    assert!(ts > 0.5 && ts < 1.2, "{ts}");
    // Same number from the discrete loop at a small period.
    let pd = LoopParams::discrete(1e-4, 0.7, 0.8, 1e-4, 0, Hold::Acceleration);
    let tsd = settling_time(&pd, 5.0, 0.02).unwrap().unwrap();
    assert!((tsd - ts).abs() < 2e-3, "{tsd} vs {ts}");
    // Monotone over a range for the paper's loop.
    let p = LoopParams::continuous(0.036, ZETA, XI);
    let a = settling_time(&p, 2.0, 0.02).unwrap().unwrap();
    let b = settling_time(&p, 4.0, 0.02).unwrap().unwrap();
    assert!(b < a);
    assert_eq!(settling_time(&p, 14.0, 0.02).unwrap(), None);
}

#[test]
fn the_slowest_drive_governs() {
    let p = LoopParams {
        drives: vec![drive(0.018), drive(0.036), drive(0.02)],
        xi: XI,
        timing: Timing::Continuous,
    };
    let c = critical_lambda(&p).unwrap();
    assert_eq!((c.joint, c.slowest_joint), (1, 1));
    assert!((c.lambda - continuous_critical_lambda(drive(0.036), XI).unwrap()).abs() < 1e-12);
    let r = recommend(&p, &Requirements::default()).unwrap();
    assert_eq!(r.governing_joint, 1);
    let p1 = LoopParams::continuous(0.036, ZETA, XI);
    let r1 = recommend(&p1, &Requirements::default()).unwrap();
    assert!((r.lambda_max - r1.lambda_max).abs() < 1e-6);
    // With unequal ζ a faster but lightly damped drive can govern instead.
    let p = LoopParams {
        drives: vec![
            Servo2 {
                t: 0.03,
                zeta: 0.15,
            },
            drive(0.036),
        ],
        xi: XI,
        timing: Timing::Discrete(Sampling {
            period: 0.004,
            delay: 1,
            hold: Hold::Acceleration,
        }),
    };
    let c = critical_lambda(&p).unwrap();
    assert_eq!((c.joint, c.slowest_joint), (0, 1));
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    use StabilityError as E;
    let ok = LoopParams::continuous(0.036, ZETA, XI);
    let mut p = ok.clone();
    p.drives[0].t = 0.0;
    assert!(matches!(
        critical_lambda(&p),
        Err(E::BadTimeConstant { .. })
    ));
    p.drives[0].t = f64::NAN;
    assert!(matches!(
        recommend(&p, &Requirements::default()),
        Err(E::BadTimeConstant { .. })
    ));
    let mut p = ok.clone();
    p.drives[0].zeta = -1.0;
    assert!(matches!(poles(&p, 1.0), Err(E::BadDriveDamping { .. })));
    let mut p = ok.clone();
    p.xi = 0.0;
    assert!(matches!(critical_lambda(&p), Err(E::BadXi { .. })));
    let mut p = ok.clone();
    p.drives.clear();
    assert!(matches!(critical_lambda(&p), Err(E::NoDrives)));
    assert!(matches!(poles(&ok, -1.0), Err(E::BadLambda { .. })));
    assert!(matches!(
        poles(&ok, f64::INFINITY),
        Err(E::BadLambda { .. })
    ));
    assert!(matches!(
        poles_with_gain(&ok, 1.0, 0.0),
        Err(E::BadGain { .. })
    ));
    assert!(matches!(
        Timing::from_options(-0.004, None, None),
        Err(E::BadPeriod { .. })
    ));
    assert!(matches!(
        Timing::from_options(f64::NAN, None, None),
        Err(E::BadPeriod { .. })
    ));
    assert!(matches!(
        Timing::from_options(0.0, Some(1), None),
        Err(E::DelayWithoutPeriod { delay: 1 })
    ));
    assert!(matches!(
        Timing::from_options(0.004, Some(-1), None),
        Err(E::BadDelay { .. })
    ));
    assert!(matches!(
        Timing::from_options(0.004, Some(51), None),
        Err(E::BadDelay { .. })
    ));
    assert_eq!(
        Timing::from_options(0.0, Some(0), None),
        Ok(Timing::Continuous)
    );
    assert!(matches!("zoh".parse::<Hold>(), Err(E::UnknownHold { .. })));
    assert_eq!("Position".parse::<Hold>(), Ok(Hold::Position));
    let mut p = LoopParams::discrete(0.036, ZETA, XI, 0.0, 0, Hold::Position);
    assert!(matches!(critical_lambda(&p), Err(E::BadPeriod { .. })));
    p.timing = Timing::Discrete(Sampling {
        period: 0.004,
        delay: 99,
        hold: Hold::Position,
    });
    assert!(matches!(critical_lambda(&p), Err(E::BadDelay { .. })));
    let bad = |r: Requirements| recommend(&ok, &r).unwrap_err();
    let d = Requirements::default();
    assert!(matches!(
        bad(Requirements {
            min_damping: 1.0,
            ..d
        }),
        E::BadMinDamping { .. }
    ));
    assert!(matches!(
        bad(Requirements {
            min_damping: f64::NAN,
            ..d
        }),
        E::BadMinDamping { .. }
    ));
    assert!(matches!(
        bad(Requirements {
            settle_time: Some(-1.0),
            ..d
        }),
        E::BadSettleTime { .. }
    ));
    assert!(matches!(
        bad(Requirements {
            settle_band: 0.0,
            ..d
        }),
        E::BadSettleBand { .. }
    ));
    // A drive less damped than the requirement.
    let p = LoopParams::continuous(0.036, 0.3, XI);
    assert!(matches!(
        recommend(&p, &d),
        Err(E::DampingUnreachable { joint: 0, .. })
    ));
    // Extreme but valid numbers do not panic.
    for (t, h, dl) in [(1e-9, 10.0, 0), (1e3, 1e-6, 3), (1e-6, 1e-9, 50)] {
        let p = LoopParams::discrete(t, 0.5, 0.8, h, dl, Hold::Acceleration);
        let _ = critical_lambda(&p);
        let _ = recommend(&p, &d);
    }
    for s in [
        E::BadTimeConstant { joint: 0, t: -1.0 }.to_string(),
        E::DelayWithoutPeriod { delay: 1 }.to_string(),
    ] {
        assert_eq!(s.lines().count(), 1);
    }
}
