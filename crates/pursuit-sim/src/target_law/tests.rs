//! Tests of the target block.

use super::*;
use proptest::prelude::*;
use pursuit_core::math::so3_log;

const PAPER: [&str; 3] = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"];

fn jet(text: &str, t: f64) -> Jet {
    match Expression::parse(text) {
        Ok(e) => e.eval(t),
        Err(err) => panic!("{text}: {err}"),
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

fn check(text: &str, f: impl Fn(f64) -> [f64; 3], ts: &[f64]) {
    for &t in ts {
        let j = jet(text, t);
        let want = f(t);
        let got = [j.value, j.first, j.second];
        for k in 0..3 {
            assert!(
                close(got[k], want[k], 1e-12),
                "{text} at t = {t}: derivative {k}: got {} want {}",
                got[k],
                want[k]
            );
        }
    }
}

fn law(position: [&str; 3], rpy: Option<[&str; 3]>) -> TargetLaw {
    match TargetLaw::from_expressions(&position, rpy.as_ref()) {
        Ok(l) => l,
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn paper_law_exact_derivatives() {
    let l = law(PAPER, None);
    assert!(!l.has_orientation());
    for i in 0..=60 {
        let t = i as f64 * 0.1;
        let s = l.sample(t);
        let p = Vector3::new(0.25 * (0.5 * t).sin() + 1.25, -0.3 * t + 1.5, 0.3);
        let v = Vector3::new(0.125 * (0.5 * t).cos(), -0.3, 0.0);
        let a = Vector3::new(-0.0625 * (0.5 * t).sin(), 0.0, 0.0);
        assert!((s.position - p).norm() < 1e-12);
        assert!((s.velocity - v).norm() < 1e-12);
        assert!((s.acceleration - a).norm() < 1e-12);
        assert_eq!(s.orientation, Rotation3::identity());
        assert_eq!(s.angular_velocity, Vector3::zeros());
    }
}

/// Polynomials, exponentials, roots, logarithms and tanh, against closed forms.
#[test]
fn derivatives_match_closed_forms() {
    let ts = [0.3, 0.7, 1.1, 2.5];
    check("t^3", |t| [t.powi(3), 3.0 * t * t, 6.0 * t], &ts);
    check(
        "t**2.5",
        |t| [t.powf(2.5), 2.5 * t.powf(1.5), 3.75 * t.sqrt()],
        &ts,
    );
    check(
        "exp(-2*t)*cos(3*t)",
        |t| {
            let (e, c, s) = ((-2.0 * t).exp(), (3.0 * t).cos(), (3.0 * t).sin());
            [e * c, e * (-2.0 * c - 3.0 * s), e * (-5.0 * c + 12.0 * s)]
        },
        &ts,
    );
    check(
        "sqrt(1 + t^2)",
        |t| {
            let r = (1.0 + t * t).sqrt();
            [r, t / r, 1.0 / (r * r * r)]
        },
        &ts,
    );
    check(
        "ln(1+t)",
        |t| {
            [
                (1.0 + t).ln(),
                1.0 / (1.0 + t),
                -1.0 / ((1.0 + t) * (1.0 + t)),
            ]
        },
        &ts,
    );
    check(
        "tanh(t)",
        |t| {
            let th = t.tanh();
            [th, 1.0 - th * th, -2.0 * th * (1.0 - th * th)]
        },
        &ts,
    );
    check(
        "2^t",
        |t| {
            let l = 2f64.ln();
            [2f64.powf(t), 2f64.powf(t) * l, 2f64.powf(t) * l * l]
        },
        &ts,
    );
}

/// The trigonometric, absolute-value, power and logarithm families, against closed forms.
#[test]
fn derivatives_of_trig_powers_and_logs_match_closed_forms() {
    let ts = [0.3, 0.7, 1.1, 2.5];
    check(
        "atan2(sin(t), cos(t)) + atan(t) - asin(0.3*t) + acos(0.2*t)",
        |t| {
            let u = 0.3 * t;
            let w = 0.2 * t;
            let ru = (1.0 - u * u).sqrt();
            let rw = (1.0 - w * w).sqrt();
            [
                t + t.atan() - u.asin() + w.acos(),
                1.0 + 1.0 / (1.0 + t * t) - 0.3 / ru - 0.2 / rw,
                -2.0 * t / ((1.0 + t * t) * (1.0 + t * t))
                    - 0.09 * u / (ru * ru * ru)
                    - 0.04 * w / (rw * rw * rw),
            ]
        },
        &ts,
    );
    check(
        "abs(t - 1)",
        |t| {
            let s = (t - 1.0).signum();
            [(t - 1.0).abs(), s, 0.0]
        },
        &ts,
    );
    check(
        "1/t + pow(t, 3) - 4/t^2",
        |t| {
            [
                1.0 / t + t.powi(3) - 4.0 / (t * t),
                -1.0 / (t * t) + 3.0 * t * t + 8.0 / t.powi(3),
                2.0 / t.powi(3) + 6.0 * t - 24.0 / t.powi(4),
            ]
        },
        &ts,
    );
    check(
        "t^t",
        |t| {
            let f = t.powf(t);
            let g = t.ln() + 1.0;
            [f, f * g, f * (g * g + 1.0 / t)]
        },
        &ts,
    );
    check(
        "sinh(t)*cosh(t) - tan(t) + log10(t) + log2(t) + cbrt(t)",
        |t| {
            let c = t.cos();
            let ln10 = 10f64.ln();
            let ln2 = 2f64.ln();
            [
                t.sinh() * t.cosh() - t.tan() + t.log10() + t.log2() + t.cbrt(),
                (2.0 * t).cosh() - 1.0 / (c * c)
                    + 1.0 / (t * ln10)
                    + 1.0 / (t * ln2)
                    + t.powf(-2.0 / 3.0) / 3.0,
                2.0 * (2.0 * t).sinh()
                    - 2.0 * t.tan() / (c * c)
                    - 1.0 / (t * t * ln10)
                    - 1.0 / (t * t * ln2)
                    - 2.0 / 9.0 * t.powf(-5.0 / 3.0),
            ]
        },
        &ts,
    );
    // Powers at zero and of negative bases with integer exponents.
    check(
        "t^2.5",
        |t| [t.powf(2.5), 2.5 * t.powf(1.5), 3.75 * t.sqrt()],
        &[0.0],
    );
    check(
        "(t-2)^3",
        |t| [(t - 2.0).powi(3), 3.0 * (t - 2.0).powi(2), 6.0 * (t - 2.0)],
        &ts,
    );
}

#[test]
fn syntax_and_precedence() {
    let value = |s: &str| jet(s, 2.0).value;
    assert_eq!(value("-2^2"), -4.0);
    assert_eq!(value("-t^2"), -4.0);
    assert_eq!(value("2^3^2"), 512.0);
    assert_eq!(value("2^-1"), 0.5);
    assert_eq!(value("3 - 2 - 1"), 0.0);
    assert_eq!(value("8 / 4 / 2"), 1.0);
    assert_eq!(value("1e-3 * t + .5 + 2E1"), 20.502);
    assert_eq!(value("+t * -t"), -4.0);
    assert_eq!(value("((t))"), 2.0);
    assert_eq!(value("pi"), PI);
    assert_eq!(value("tau / 2 - pi"), 0.0);
    assert_eq!(value("e"), E);
    assert_eq!(value("t - 1 - 1"), 0.0);
    assert_eq!(value("2 * t * 3"), 12.0);
    assert!(Expression::parse("0.3").is_ok_and(|e| e.is_constant()));
    assert!(Expression::parse("sin(pi/2) * 2^3").is_ok_and(|e| e.is_constant()));
    assert!(Expression::parse("0*t").is_ok_and(|e| !e.is_constant()));
    // A deep but legal expression evaluates on the large stack.
    let deep = format!("{}t{}", "(t+".repeat(20), ")".repeat(20));
    assert_eq!(jet(&deep, 1.0).value, 21.0);
    assert_eq!(jet(&deep, 1.0).first, 21.0);
}

#[test]
fn expression_errors() {
    let err = |s: &str| match Expression::parse(s) {
        Ok(_) => panic!("{s:?} parsed"),
        Err(e) => e,
    };
    assert_eq!(
        err("-0.3*x + 1.5"),
        ExprError::UnknownVariable {
            name: "x".into(),
            column: 6
        }
    );
    assert_eq!(err("sin(t"), ExprError::UnclosedParen { column: 4 });
    assert_eq!(err("(1 + sin(t)"), ExprError::UnclosedParen { column: 1 });
    assert_eq!(err("t)"), ExprError::UnmatchedParen { column: 2 });
    assert_eq!(err(")"), ExprError::UnmatchedParen { column: 1 });
    assert_eq!(err(""), ExprError::Empty);
    assert_eq!(err("   "), ExprError::Empty);
    assert!(matches!(err("2t"), ExprError::Unexpected { column: 2, .. }));
    assert!(matches!(
        err("t +"),
        ExprError::Unexpected { column: 4, .. }
    ));
    assert!(matches!(
        err("3 + * 4"),
        ExprError::Unexpected { column: 5, .. }
    ));
    assert!(matches!(err("()"), ExprError::Unexpected { column: 2, .. }));
    assert!(matches!(
        err("foo(t)"),
        ExprError::UnknownFunction { column: 1, .. }
    ));
    assert!(matches!(
        err("sin t"),
        ExprError::MissingCall { column: 1, .. }
    ));
    assert!(matches!(
        err("atan2(t)"),
        ExprError::Arity {
            expected: 2,
            found: 1,
            ..
        }
    ));
    assert!(matches!(err("sin()"), ExprError::Arity { found: 0, .. }));
    assert!(matches!(
        err("1..2"),
        ExprError::InvalidNumber { column: 1, .. }
    ));
    assert!(matches!(
        err("t $ 2"),
        ExprError::UnexpectedChar { ch: '$', column: 3 }
    ));
    assert!(matches!(
        err("π*t"),
        ExprError::UnexpectedChar {
            ch: 'π', column: 1
        }
    ));
    assert!(matches!(
        err("2*π"),
        ExprError::UnexpectedChar {
            ch: 'π', column: 3
        }
    ));
    let deep = format!("{}t{}", "(".repeat(100), ")".repeat(100));
    assert!(matches!(err(&deep), ExprError::TooDeep { .. }));
    let long_chain = "-".repeat(100_000) + "t";
    assert!(matches!(err(&long_chain), ExprError::TooDeep { .. }));
    // Messages name what is wrong.
    assert_eq!(
        err("t*y").to_string(),
        "unknown variable 'y' at column 3 (the only variable is 't')"
    );
    assert_eq!(
        err("2t").to_string(),
        "expected an operator or the end of the expression at column 2, found 't'"
    );
}

#[test]
fn law_errors_name_the_component() {
    let e = TargetLaw::from_expressions(&["t", "-0.3*x", "0"], None).unwrap_err();
    assert!(matches!(
        e,
        TargetLawError::Expression {
            component: Component::Position(1),
            ..
        }
    ));
    assert_eq!(
        e.to_string(),
        "position[1] = \"-0.3*x\": unknown variable 'x' at column 6 (the only variable is 't')"
    );
    let e = TargetLaw::from_expressions(&["t", "t", "t"], Some(&["0", "0", "sin(t"])).unwrap_err();
    assert!(e
        .to_string()
        .starts_with("rpy[2] = \"sin(t\": unbalanced parenthesis"));
}

#[test]
fn long_chains_do_not_overflow() {
    // Left-associative chains are flat: no recursion in evaluation or drop.
    let text = vec!["t"; 20_000].join(" + ");
    let j = jet(&text, 1.5);
    assert_eq!(j.value, 30_000.0);
    assert_eq!(j.first, 20_000.0);
    // Many pending operands at once are rejected, not overflowed.
    let nested = "t + t * atan2(t, ".repeat(50) + "t" + &")".repeat(50);
    assert!(matches!(
        Expression::parse(&nested),
        Err(ExprError::TooComplex { .. })
    ));
}

#[test]
fn rotation_matches_urdf_rpy() {
    for &(r, p, y) in &[(0.3, -0.4, 1.2), (-2.0, 1.2, 3.0), (0.0, 0.0, 0.0)] {
        let j = |v| Jet {
            value: v,
            first: 0.0,
            second: 0.0,
        };
        let (rot, w, dw) = rotation_from_rpy(j(r), j(p), j(y));
        let want = Rotation3::from_euler_angles(r, p, y);
        assert!((rot.matrix() - want.matrix()).norm() < 1e-15);
        assert_eq!(w, Vector3::zeros());
        assert_eq!(dw, Vector3::zeros());
    }
}

#[test]
fn angular_velocity_and_acceleration_match_finite_differences() {
    let rpy = [
        "0.4*sin(1.3*t) + 0.1",
        "0.5*cos(0.7*t) - 0.2*t",
        "1.5*t - 0.3*t^2",
    ];
    let l = law(PAPER, Some(rpy));
    assert!(l.has_orientation());
    let h = 1e-5;
    for i in 0..20 {
        let t = 0.37 * i as f64;
        let s = l.sample(t);
        let (a, b) = (l.sample(t + h), l.sample(t - h));
        let w_fd = so3_log(&(a.orientation * b.orientation.inverse())) / (2.0 * h);
        assert!(
            (s.angular_velocity - w_fd).norm() < 1e-6,
            "t = {t}: ω {} vs FD {}",
            s.angular_velocity,
            w_fd
        );
        let dw_fd = (a.angular_velocity - b.angular_velocity) / (2.0 * h);
        assert!(
            (s.angular_acceleration - dw_fd).norm() < 1e-6,
            "t = {t}: ω̇ {} vs FD {}",
            s.angular_acceleration,
            dw_fd
        );
        // Orientation is the rpy rotation.
        let want = Rotation3::from_euler_angles(
            0.4 * (1.3 * t).sin() + 0.1,
            0.5 * (0.7 * t).cos() - 0.2 * t,
            1.5 * t - 0.3 * t * t,
        );
        assert!((s.orientation.matrix() - want.matrix()).norm() < 1e-12);
    }
}

#[test]
fn fixed_law() {
    let p = Vector3::new(1.0, 2.0, 3.0);
    let l = TargetLaw::fixed(p, None);
    assert!(!l.has_orientation());
    assert_eq!(l.sample(5.0), TargetState::at_rest(p));
    let r = Rotation3::from_euler_angles(0.1, 0.2, 0.3);
    let l = TargetLaw::fixed(p, Some(r));
    assert!(l.has_orientation());
    assert_eq!(l.sample(-1.0).orientation, r);
    assert_eq!(l.time_range(), None);
}

#[test]
fn non_finite_is_reported_not_panicking() {
    let l = law(["ln(t)", "1/t", "sqrt(t)"], None);
    assert!(!l.sample(0.0).is_finite());
    assert!(l.sample(1.0).is_finite());
    assert!(!l.sample(f64::NAN).is_finite());
}

// --- spline and CSV ---

fn csv_of(f: impl Fn(f64) -> [f64; 3], t0: f64, dt: f64, n: usize) -> String {
    let mut s = String::from("t,x,y,z\n");
    for i in 0..n {
        let t = t0 + dt * i as f64;
        let p = f(t);
        s += &format!("{t},{},{},{}\n", p[0], p[1], p[2]);
    }
    s
}

fn samples(text: &str) -> TargetLaw {
    match TargetLaw::from_csv_str(text, "test.csv") {
        Ok(l) => l,
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn spline_reproduces_cubic_in_the_interior() {
    let f = |t: f64| [t * t * t - 2.0 * t * t + 0.5 * t + 1.0, 2.0 * t - 1.0, 0.0];
    let df = |t: f64| [3.0 * t * t - 4.0 * t + 0.5, 2.0, 0.0];
    let ddf = |t: f64| [6.0 * t - 4.0, 0.0, 0.0];
    // Irregular knots: 0, 0.05, ... with a wobble.
    let n = 81;
    let mut text = String::from("t,x,y,z\n");
    let mut knots = Vec::new();
    for i in 0..n {
        let t = 0.05 * i as f64 + 0.01 * ((i * 7 % 5) as f64 - 2.0) * 0.2;
        knots.push(t);
        let p = f(t);
        text += &format!("{t:.17},{:.17},{:.17},{:.17}\n", p[0], p[1], p[2]);
    }
    let l = samples(&text);
    assert_eq!(l.time_range(), Some((knots[0], knots[n - 1])));
    // Samples are reproduced at every knot.
    for &t in &knots {
        let s = l.sample(t);
        assert!((s.position.x - f(t)[0]).abs() < 1e-12, "t = {t}");
        // A straight line is reproduced with its derivatives everywhere.
        assert!((s.velocity.y - 2.0).abs() < 1e-9);
        assert!(s.acceleration.y.abs() < 1e-8);
    }
    // Interior, 20+ knots from the ends: the natural end conditions' error has decayed.
    for i in 0..200 {
        let t = knots[20] + (knots[n - 21] - knots[20]) * i as f64 / 199.0;
        let s = l.sample(t);
        assert!((s.position.x - f(t)[0]).abs() < 1e-12, "t = {t}");
        assert!(
            (s.velocity.x - df(t)[0]).abs() < 1e-9,
            "t = {t}: {} vs {}",
            s.velocity.x,
            df(t)[0]
        );
        assert!((s.acceleration.x - ddf(t)[0]).abs() < 1e-8, "t = {t}");
    }
    // Natural end conditions: zero second derivative at the first and last sample.
    assert!(l.sample(knots[0]).acceleration.x.abs() < 1e-12);
    assert!(l.sample(knots[n - 1]).acceleration.x.abs() < 1e-9);
}

#[test]
fn spline_is_c2_and_matches_the_paper_law() {
    let paper = law(PAPER, None);
    let text = csv_of(|t| paper.sample(t).position.into(), 0.0, 0.01, 601);
    let l = samples(&text);
    assert!(!l.has_orientation());
    for i in 0..500 {
        let t = 0.5 + 5.0 * i as f64 / 500.0 + 1e-3;
        let (s, want) = (l.sample(t), paper.sample(t));
        assert!((s.position - want.position).norm() < 1e-9);
        assert!((s.velocity - want.velocity).norm() < 1e-7);
        assert!((s.acceleration - want.acceleration).norm() < 1e-4);
    }
    // Continuity of position, velocity and acceleration across a knot.
    let (a, b) = (l.sample(3.0 - 1e-9), l.sample(3.0 + 1e-9));
    assert!((a.position - b.position).norm() < 1e-9);
    assert!((a.velocity - b.velocity).norm() < 1e-8);
    assert!((a.acceleration - b.acceleration).norm() < 1e-6);
    // Outside the range: the end samples at rest.
    let before = l.sample(-1.0);
    assert_eq!(before.position, Vector3::new(1.25, 1.5, 0.3));
    assert_eq!(before.velocity, Vector3::zeros());
    assert_eq!(before.acceleration, Vector3::zeros());
    let after = l.sample(100.0);
    assert!((after.position - paper.sample(6.0).position).norm() < 1e-12);
    assert_eq!(after.velocity, Vector3::zeros());
    // At the first sample the spline (not the hold) applies.
    assert!(l.sample(0.0).velocity.norm() > 0.1);
    assert!(!l.sample(f64::NAN).is_finite());
}

#[test]
fn csv_orientation_unwraps_angles() {
    // Yaw turns at 1 rad/s through ±π; the file wraps it to (−π, π].
    let mut text = String::from("# comment\n t , x , y , z , roll , pitch , yaw \n");
    for i in 0..=100 {
        let t = 0.05 * i as f64;
        let yaw = 2.0 + t;
        let wrapped = yaw - TAU * ((yaw + PI) / TAU).floor();
        text += &format!("{t},0,0,0,0.1,-0.2,{wrapped}\n");
    }
    let l = samples(&text);
    assert!(l.has_orientation());
    for i in 0..100 {
        let t = 1.0 + 3.0 * i as f64 / 100.0;
        let s = l.sample(t);
        let want = Rotation3::from_euler_angles(0.1, -0.2, 2.0 + t);
        assert!(
            (s.orientation.matrix() - want.matrix()).norm() < 1e-9,
            "t = {t}"
        );
        // Constant roll and pitch: ω = γ̇ ez.
        assert!((s.angular_velocity - Vector3::z()).norm() < 1e-9, "t = {t}");
        assert!(s.angular_acceleration.norm() < 1e-8);
    }
}

fn csv_err(text: &str) -> (usize, CsvProblem) {
    match TargetLaw::from_csv_str(text, "law.csv") {
        Err(TargetLawError::Csv {
            file,
            line,
            problem,
        }) => {
            assert_eq!(file, "law.csv");
            (line, problem)
        }
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("parsed: {text}"),
    }
}

#[test]
fn csv_errors_give_line_and_problem() {
    let ok_rows = "0,0,0,0\n1,1,1,1\n2,2,2,2\n3,3,3,3\n";
    assert_eq!(csv_err(""), (1, CsvProblem::Empty));
    assert_eq!(
        csv_err(&format!("t,x,y\n{ok_rows}")),
        (1, CsvProblem::MissingColumn { column: "z" })
    );
    assert_eq!(
        csv_err(&format!("t,x,y,z,roll,yaw,pitch2\n{ok_rows}")),
        (
            1,
            CsvProblem::UnknownColumn {
                column: "pitch2".into()
            }
        )
    );
    assert_eq!(
        csv_err("t,x,y,z,roll\n0,0,0,0,0\n"),
        (1, CsvProblem::MissingColumn { column: "pitch" })
    );
    assert_eq!(
        csv_err("t,x,y,z,X\n"),
        (1, CsvProblem::DuplicateColumn { column: "X".into() })
    );
    assert_eq!(
        csv_err("t,x,y,z\n0,0,0,0\n0.1,0,0,0\n0.2,0,abc,0\n0.3,0,0,0\n"),
        (
            4,
            CsvProblem::NonNumeric {
                column: "y",
                value: "abc".into()
            }
        )
    );
    assert_eq!(
        csv_err("# header follows\n\nt,x,y,z\n0,0,0,0\n# skipped\n0.1,0,0,0\n0.1,0,0,0\n"),
        (
            7,
            CsvProblem::TimeNotIncreasing {
                previous: 0.1,
                time: 0.1
            }
        )
    );
    assert_eq!(
        csv_err("t,x,y,z\n0,0,0,0\n1,0,0\n"),
        (
            3,
            CsvProblem::FieldCount {
                expected: 4,
                found: 3
            }
        )
    );
    assert_eq!(
        csv_err("t,x,y,z\n0,0,0,nan\n"),
        (
            2,
            CsvProblem::NonFinite {
                column: "z",
                value: "nan".into()
            }
        )
    );
    assert_eq!(
        csv_err("t,x,y,z\n0,0,0,0\n1,0,0,0\n\n2,0,0,0\n"),
        (5, CsvProblem::TooFewRows { rows: 3, min: 4 })
    );
    // Line numbers survive blank lines, comments and CRLF line ends.
    assert_eq!(
        csv_err("\r\n\r\nt,x,y,z\r\n0,0,0,0\r\n\r\n# c\r\n1,0,q,0\r\n").0,
        7
    );
    assert_eq!(csv_err("\n\n# c\nt,x,y\n").0, 4);
    assert_eq!(csv_err("t,x,y,z\n\n\n\n1,0,0,0\n1,0,0,0\n").0, 6);
    // A file without a header: the first row is read as one and rejected.
    assert_eq!(
        csv_err(ok_rows).1,
        CsvProblem::UnknownColumn { column: "0".into() }
    );
    let e =
        TargetLaw::from_csv_str("t,x,y,z\n0,0,0,0\n0.1,0,0,0\n0.2,0,abc,0\n", "a.csv").unwrap_err();
    assert_eq!(
        e.to_string(),
        "a.csv:4: non-numeric value 'abc' in column 'y'"
    );
    // Column order is free and names are case-insensitive.
    let l = samples("Z,y,X,T\n0,0,0,0\n0,0,1,1\n0,0,2,2\n0,0,3,3\n");
    assert!((l.sample(1.5).velocity.x - 1.0).abs() < 1e-12);
}

#[test]
fn csv_file_errors_name_the_path() {
    let e = TargetLaw::from_csv_file("/nonexistent/dir/law.csv").unwrap_err();
    assert!(matches!(e, TargetLawError::Io { .. }));
    assert!(e
        .to_string()
        .starts_with("/nonexistent/dir/law.csv: cannot read:"));
    let dir = std::env::temp_dir().join(format!("pursuit-target-law-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.csv");
    std::fs::write(&path, "t,x,y,z\n0,0,0,0\nx,0,0,0\n").unwrap();
    let e = TargetLaw::from_csv_file(&path).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("{}:3: non-numeric value 'x' in column 't'", path.display())
    );
    std::fs::write(&path, csv_of(|t| [t, 0.0, 0.0], 0.0, 0.1, 10)).unwrap();
    assert!(TargetLaw::from_csv_file(&path).is_ok());
    let _ = std::fs::remove_dir_all(&dir);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn random_expressions_never_panic(text in "[-+*/^(),. 0-9a-z_tπ$]{0,40}") {
        if let Ok(e) = Expression::parse(&text) {
            let _ = e.eval(0.7);
            let _ = e.eval(f64::NAN);
        }
    }

    #[test]
    fn random_token_soup_never_panics(
        parts in proptest::collection::vec(
            prop_oneof![
                Just("t"), Just("+"), Just("-"), Just("*"), Just("/"), Just("^"), Just("**"),
                Just("("), Just(")"), Just(","), Just("sin"), Just("atan2"), Just("pow"),
                Just("pi"), Just("2"), Just("0.5"), Just("1e-3"), Just("x"), Just("abs"),
            ],
            0..30,
        )
    ) {
        let text = parts.concat();
        if let Ok(e) = Expression::parse(&text) {
            let j = e.eval(1.3);
            // A valid expression's derivative agrees with a finite difference where smooth.
            let (a, b) = (e.eval(1.3 + 1e-6).value, e.eval(1.3 - 1e-6).value);
            let fd = (a - b) / 2e-6;
            if j.value.is_finite() && fd.is_finite() && j.first.is_finite() && j.first.abs() < 1e3 {
                prop_assert!((fd - j.first).abs() < 1e-3 * (1.0 + j.first.abs()), "{} : {} vs {}", text, j.first, fd);
            }
        }
    }

    #[test]
    fn random_csv_never_panics(text in "[-t,xyzrolpichaw0-9.e\n# ]{0,120}") {
        if let Ok(l) = TargetLaw::from_csv_str(&text, "p.csv") {
            let _ = l.sample(0.5);
        }
    }
}
