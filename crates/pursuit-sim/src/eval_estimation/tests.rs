//! Tests of the evaluation: generators, runs, sweep, report.

use nalgebra::Vector3;

use super::classes::{jerk_path, position, stop_and_go};
use super::pareto::servo_front;
use super::*;

/// Position, velocity, acceleration by central differences of the generator.
fn derivs(class: MotionClass, t: f64, path: &[Vector3<f64>]) -> [Vector3<f64>; 3] {
    let h = 1e-3;
    let p = |t| position(class, t, path);
    [
        p(t),
        (p(t + h) - p(t - h)) / (2.0 * h),
        (p(t + h) - 2.0 * p(t) + p(t - h)) / (h * h),
    ]
}

#[test]
fn conveyor_and_circle_are_c2_with_the_specified_speeds() {
    for class in [MotionClass::Conveyor, MotionClass::Circle] {
        let mut prev = derivs(class, 0.1, &[]);
        let (mut vmax, mut vmin) = (0.0f64, f64::INFINITY);
        let mut t = 0.1;
        while t < 9.0 {
            t += 0.002;
            let d = derivs(class, t, &[]);
            // Continuity of p, v, a at a 2 ms grid: jumps bounded by what a bounded
            // derivative gives (a C² law: |Δa| ≤ max|ȧ|·Δt).
            assert!((d[0] - prev[0]).norm() < 0.002, "{class:?} p at {t}");
            assert!((d[1] - prev[1]).norm() < 0.01, "{class:?} v at {t}");
            assert!((d[2] - prev[2]).norm() < 0.1, "{class:?} a at {t}");
            vmax = vmax.max(d[1].norm());
            vmin = vmin.min(d[1].norm());
            prev = d;
        }
        match class {
            MotionClass::Conveyor => {
                assert!((vmax - 0.3).abs() < 1e-3, "{vmax}");
                assert!(vmin < 1e-6, "rests: {vmin}");
            }
            _ => {
                assert!((vmax - 0.2).abs() < 1e-3, "r·ω = 0.2 m/s: {vmax}");
                assert!(vmin < 1e-3, "reverses: {vmin}");
            }
        }
    }
}

#[test]
fn stop_and_go_rests_for_the_given_time() {
    let s0 = stop_and_go(1.9, 0.3, 1.5, 0.4, 1.2);
    let s1 = stop_and_go(3.1, 0.3, 1.5, 0.4, 1.2);
    assert_eq!(s0, s1);
    assert!((s0 - 0.3 * 1.7).abs() < 1e-12);
    assert!((stop_and_go(3.5, 0.3, 1.5, 0.4, 1.2) - 0.3 * 1.9).abs() < 1e-12);
}

#[test]
fn other_classes_have_the_specified_speeds_and_are_seeded() {
    let path = jerk_path(1, 10.0);
    assert_eq!(path, jerk_path(1, 10.0));
    assert_ne!(path, jerk_path(2, 10.0));
    let speed = |class, t| derivs(class, t, &path)[1].norm();
    let mean = |class| (1..400).map(|i| speed(class, i as f64 * 0.02)).sum::<f64>() / 399.0;
    let smooth = mean(MotionClass::Smooth);
    assert!((0.25..0.4).contains(&smooth), "{smooth}");
    let man = mean(MotionClass::Manoeuvring);
    assert!((0.05..0.4).contains(&man), "{man}");
    // Hand-held: the 2 mm tremor at 2 Hz (4π·2 mm ≈ 25 mm/s peak per axis) over a
    // 0.08 m/s drift.
    let hand = (1..400)
        .map(|i| speed(MotionClass::HandHeld, i as f64 * 0.02))
        .fold(0.0, f64::max);
    assert!((0.03..0.2).contains(&hand), "{hand}");
    // Throw: 2.5 m/s at release, −g in flight.
    let a = derivs(MotionClass::Throw, 2.5 + 0.25 + 0.2, &path)[2].z;
    assert!((a + 9.81).abs() < 1e-6, "{a}");
    let v = derivs(MotionClass::Throw, 2.5 + 0.25, &path)[1].z;
    assert!((v - 2.5).abs() < 1e-2, "{v}");
    // Random path: moves, stays near its centre.
    let far = path
        .iter()
        .map(|p| (p - path[0]).norm())
        .fold(0.0, f64::max);
    assert!((0.02..0.6).contains(&far), "{far}");
    for c in CLASSES {
        assert!(class_law(c, 1, 8.0).is_ok(), "{c:?}");
    }
}
#[test]
fn same_seed_same_report_and_a_short_run_is_sane() {
    let o = EvalOptions {
        duration: 3.0,
        q_grid: vec![1e-3, 1e-1],
        servo_gains: vec![8.0],
        ..EvalOptions::default()
    };
    let a = evaluate(&CLASSES, &o).unwrap();
    let b = evaluate(&CLASSES, &o).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    assert_eq!(a.classes.len(), CLASSES.len());
    for c in &a.classes {
        for v in [
            c.pursuit.tool_mm,
            c.servo_ff.tool_mm,
            c.baseline.tool_mm,
            c.estimator_mm,
            c.reference_mm,
            c.pursuit.actual_accel_rms,
            c.pursuit.program_accel_rms,
            c.servo_ff.actual_accel_rms,
        ] {
            assert!(v.is_finite() && v > 0.0, "{c:?}");
        }
        assert!(
            c.pursuit.used > 0 && c.servo_ff_best.tool_mm <= c.servo_ff.tool_mm,
            "{c:?}"
        );
    }
    let other = evaluate(
        &[MotionClass::Smooth],
        &EvalOptions {
            seed: 2,
            ..o.clone()
        },
    )
    .unwrap();
    assert_ne!(other.classes[0], a.classes[0]);
    assert!(evaluate(&CLASSES, &EvalOptions { duration: 2.0, ..o }).is_err());
    let dir = std::env::temp_dir().join(format!("pursuit-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let svg = dir.join("eval.svg");
    write_plot(&a, &svg).unwrap();
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
    let _ = std::fs::remove_dir_all(&dir);
    assert!(table(&a).lines().count() == CLASSES.len() + 2);
}

/// Issue 14's gate criteria, on every class (seed 1, the evaluation's 8 s): no measurement of
/// a clean stream rejected; with 2 % of the samples 20σ off, the outliers rejected (all but at
/// most one: an outlier in a manoeuvre, where the gate is wide, may pass) and the default
/// pursuit law's tool RMS within 10 % of the clean run's.
#[test]
fn clean_streams_lose_nothing_and_outliers_are_rejected() {
    let o = EvalOptions {
        q_grid: vec![1e-3],
        servo_gains: vec![8.0],
        ..EvalOptions::default()
    };
    let r = evaluate(&CLASSES, &o).unwrap();
    for c in &r.classes {
        // The throw too: its acceleration steps (+10 → −9.8 m/s² within a sample) cost the
        // IMM seven samples before a second miss continuing the first was fused as a step.
        assert_eq!(c.pursuit.rejected, 0, "{}", c.class);
        assert_eq!(c.baseline.rejected, 0, "{}", c.class);
        assert!(c.outliers_injected >= 3, "{}", c.class);
        assert!(
            c.pursuit_outliers.rejected + 1 >= c.outliers_injected,
            "{}: {} of {} rejected",
            c.class,
            c.pursuit_outliers.rejected,
            c.outliers_injected
        );
        let ratio = c.pursuit_outliers.tool_mm / c.pursuit.tool_mm;
        assert!(ratio <= 1.1, "{}: {ratio}", c.class);
    }
    assert!(outlier_table(&r).contains("| smooth |"));
}

/// Smaller, denser outliers (5 % at 8 mm, 8σ: past the gate, within four gates), seed 2, where
/// a noise-tail explanation used to be preferred to the outlier and a pair of them 37° apart
/// was kept as a manoeuvre without a roll-back: the tool RMS 9.7× and 4.4× the clean run's on
/// the smooth and manoeuvring classes, 5 of 13 rejected. Measured after: 1.81× and 1.19×, 12
/// of 13 rejected (issue 14's 10 % is not met for this class of outliers: docs/estimation.md).
#[test]
fn eight_sigma_outliers_are_rejected_not_fused_as_tails() {
    let o = EvalOptions {
        seed: 2,
        q_grid: vec![1e-3],
        servo_gains: vec![8.0],
        outliers: OutlierOptions {
            probability: 0.05,
            size_m: 0.008,
        },
        ..EvalOptions::default()
    };
    let r = evaluate(&[MotionClass::Smooth, MotionClass::Manoeuvring], &o).unwrap();
    for c in &r.classes {
        let ratio = c.pursuit_outliers.tool_mm / c.pursuit.tool_mm;
        assert!(ratio < 2.0, "{}: {ratio}", c.class);
        assert!(
            c.pursuit_outliers.rejected + 2 >= c.outliers_injected,
            "{}: {} of {}",
            c.class,
            c.pursuit_outliers.rejected,
            c.outliers_injected
        );
    }
}

/// A tiny sweep: one class, two gains per law; well-formed points, CSV, plot and verdict.
#[test]
fn pareto_sweep_is_well_formed_and_deterministic() {
    let o = EvalOptions {
        duration: 3.0,
        ..EvalOptions::default()
    };
    let g = ParetoGains {
        lambdas: vec![8.0, 16.0],
        program_lambdas: vec![20.0],
        servo_gains: vec![4.0, 8.0],
        compensated: true,
    };
    let p = pareto(&[MotionClass::Smooth], &o, &g).unwrap();
    assert_eq!(p, pareto(&[MotionClass::Smooth], &o, &g).unwrap());
    assert_eq!(p.len(), 1);
    let laws: Vec<(&str, Option<f64>)> = p[0].points.iter().map(|x| (x.law, x.gain)).collect();
    assert_eq!(
        laws,
        [
            ("pursuit", Some(8.0)),
            ("pursuit", Some(16.0)),
            ("pursuit", None),
            ("pursuit-program", Some(20.0)),
            ("servo-ff", Some(4.0)),
            ("servo-ff", Some(8.0)),
            ("pursuit-dc", Some(8.0)),
            ("pursuit-dc", Some(16.0)),
            ("pursuit-dc", None),
            ("pursuit-program-dc", Some(20.0)),
            ("servo-ff-dc", Some(4.0)),
            ("servo-ff-dc", Some(8.0)),
        ]
    );
    for pt in &p[0].points {
        let f = &pt.figures;
        assert!(f.tool_mm.is_finite() && f.tool_mm > 0.0, "{pt:?}");
        assert!(
            f.actual_accel_rms > 0.0 && f.program_accel_rms > 0.0,
            "{pt:?}"
        );
        assert!(f.actual_accel_peak >= f.actual_accel_rms, "{pt:?}");
    }
    // Under the limits (6.1, 5.5, 6.1 rad/s²), no actual RMS beyond the largest limit.
    let lim = kr30_3_transport_accel();
    assert!((lim[1] - 315f64.to_radians()).abs() < 1e-12);
    for pt in &p[0].points {
        assert!(pt.figures.actual_accel_rms <= lim[0], "{pt:?}");
    }
    let csv = pareto_csv(&p);
    assert_eq!(csv.lines().count(), 1 + laws.len());
    assert!(csv.lines().all(|l| l.split(',').count() == 10), "{csv}");
    assert!(csv.contains("\nsmooth,pursuit,,"), "adaptive λ: empty gain");
    let v = pareto_verdict(&p[0]).unwrap();
    assert!(v.law.starts_with("pursuit") && (v.ratio - v.tool_mm / v.servo_ff_mm).abs() < 1e-12);
    assert_eq!(pareto_table(&p).lines().count(), 3);
    let dir = std::env::temp_dir().join(format!("pursuit-pareto-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in ["p.svg", "p.png"] {
        write_pareto_plot(&p[0], &o, &dir.join(name)).unwrap();
    }
    assert!(std::fs::read_to_string(dir.join("p.svg"))
        .unwrap()
        .contains("<svg"));
    assert!(std::fs::metadata(dir.join("p.png")).unwrap().len() > 1000);
    let _ = std::fs::remove_dir_all(&dir);
}

/// servo-ff's front: dominated points dropped, log–log interpolation between neighbours,
/// flat outside; the verdict picks the pursuit point lowest against it.
#[test]
fn servo_front_and_verdict() {
    let front = [(1.0, 10.0), (4.0, 2.5)];
    assert_eq!(servo_front(&front, 0.5), 10.0);
    assert_eq!(servo_front(&front, 8.0), 2.5);
    assert!((servo_front(&front, 2.0) - 5.0).abs() < 1e-12);
    assert_eq!(servo_front(&[], 1.0), f64::INFINITY);
    let fig = |x: f64, y: f64| RunFigures {
        tool_mm: y,
        program_accel_rms: x,
        actual_accel_rms: x,
        actual_accel_peak: x,
        program_jerk_rms: 0.0,
        actual_jerk_rms: 0.0,
        time_at_limit_s: 0.0,
        rejected: 0,
        used: 1,
    };
    let pt = |law, gain, x, y| ParetoPoint {
        law,
        gain: Some(gain),
        figures: fig(x, y),
    };
    let c = ParetoClass {
        class: "t".into(),
        points: vec![
            pt("pursuit", 8.0, 2.0, 6.0),
            pt("pursuit-program", 20.0, 2.0, 4.0),
            pt("servo-ff", 4.0, 1.0, 10.0),
            // Dominated (more acceleration, more error): not on the front.
            pt("servo-ff", 6.0, 3.0, 12.0),
            pt("servo-ff", 8.0, 4.0, 2.5),
            pt("servo-ff", 64.0, 5.0, f64::INFINITY),
        ],
    };
    let v = pareto_verdict(&c).unwrap();
    assert_eq!((v.law, v.gain), ("pursuit-program", Some(20.0)));
    assert!((v.servo_ff_mm - 5.0).abs() < 1e-12 && (v.ratio - 0.8).abs() < 1e-12);
}
