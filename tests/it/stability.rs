//! Validation of the linear stability analysis (`pursuit_core::stability`) against the full
//! nonlinear simulator.
//!
//! For each (T, ζ, h, d, hold) the λ at which the paper's scenario (KR 30-3 transport, target
//! law (9), ξ = 0.8, servo2 drives, no joint limits, fixed λ) stops settling is found by
//! bisection on the simulator and compared with `critical_lambda`. The initial offset is 5 cm
//! instead of the paper's 0.8 m: λcrit is a property of the linearised loop, and with 0.8 m the
//! transient near λcrit is far from small (A3 swings through whole turns); that case is measured
//! by the ignored test `paper_offset_boundary` for docs/stability.md.
//!
//! **"Settles"**: the run does not diverge, and the oscillatory part of the error has a smaller
//! RMS over the last window of the run than over the window before (or is below 10 µrad). The
//! error is taken in joint coordinates, `J(q)⁻¹·e` — the linearised loop is the same in every
//! joint, so the critical mode's amplitude there does not change with the configuration along
//! the track; its oscillatory part is that minus its centred moving average over one period of
//! the critical oscillation (which removes the slowly varying forced tracking error); the two
//! windows span a whole number of half periods each (so the RMS does not depend on the phase)
//! and together the last half of the run. Near λcrit the least damped pair dominates the tail
//! (the others decay at ≥ ≈ ξλ), so the RMS ratio is e^{σ·Δt}: the test decides the sign of
//! its real part σ however slow the decay.

use nalgebra::{Matrix3, Vector3};
use pursuit_core::kinematics::jacobian;
use pursuit_core::stability::{critical_lambda, poles, Hold, LoopParams, Sampling, Servo2, Timing};
use pursuit_core::{Data, Model};
use pursuit_sim::paper::PaperCase;
use pursuit_sim::scenario::{LoadOptions, Scenario};
use pursuit_sim::sim::{run, Sample, TraceSink};

/// Simulated time of one run `[s]`.
const DURATION: f64 = 3.0;
/// Initial offset of the tool above the target in the validation runs `[m]`.
const OFFSET: f64 = 0.05;
/// Bisection steps on [0.6, 1.4]·λcrit: resolution 0.8·λcrit/2¹⁰ ≈ 0.08 %.
const STEPS: usize = 10;
/// Oscillation RMS below which a run counts as settled whatever the ratio `[rad]`.
const FLOOR: f64 = 1e-5;
/// The paper scenario's initial offset (0.8 m above the target).
const PAPER_OFFSET: &str = "offset = [0.0, 0.0, 0.8]";
/// The paper scenario's `[limits]` line.
const NO_LIMITS: &str = "enforce = false\n";
/// The paper scenario's `[sim]` section.
const PAPER_SIM: &str = "[sim]\nduration = 6.0\nstep = 0.0002\ntrace_every = 0.001\n";
/// The moving coordinates of the target law (9).
const MOVING: [&str; 2] = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5"];

/// `[limits]` without joint limits at all. The paper models none; `enforce = false` already
/// leaves the program unconstrained, but the simulator still counts leaving a joint's range as
/// divergence, and near λcrit A2 swings past its 35° stop. The ranges are widened symmetrically
/// (± 4π about the KR 30-3's midpoints), so the IK start (the midpoints) and hence the initial
/// configuration are unchanged.
fn no_position_limits() -> String {
    let model = Model::preset("kr30-3-transport").unwrap();
    let pairs: Vec<String> = model
        .neutral_configuration()
        .iter()
        .map(|m| {
            let w = 4.0 * std::f64::consts::PI;
            format!("[{:?}, {:?}]", m - w, m + w)
        })
        .collect();
    format!("{NO_LIMITS}position = [{}]\n", pairs.join(", "))
}

#[derive(Debug, Clone, Copy)]
struct Case {
    t: f64,
    zeta: f64,
    timing: Timing,
    /// Initial offset of the tool above the target `[m]`.
    offset: f64,
    /// The target law (9) (true) or the target held at its start (false).
    moving: bool,
}

impl Case {
    fn params(&self) -> LoopParams {
        LoopParams {
            drives: vec![Servo2 {
                t: self.t,
                zeta: self.zeta,
            }],
            xi: 0.8,
            timing: self.timing,
        }
    }

    fn sampling(&self) -> Option<Sampling> {
        match self.timing {
            Timing::Continuous => None,
            Timing::Discrete(s) => Some(s),
        }
    }

    /// Integration step: 1 ms (continuous, RK4), or the plant step ≤ min(h/4, 1 ms).
    fn step(&self) -> f64 {
        match self.sampling() {
            None => 0.001,
            Some(s) => s.period / (s.period / 0.001).ceil().max(4.0),
        }
    }

    /// Trace interval: every step (continuous) or every tick (discrete: the state is observed
    /// at the ticks).
    fn sample_every(&self) -> f64 {
        self.sampling().map_or(self.step(), |s| s.period)
    }

    /// The paper's scenario with fixed λ and this case's drive, timing, offset and target.
    fn scenario(&self, lambda: f64) -> Scenario {
        let text = PaperCase {
            drive_t: self.t,
            drive_zeta: self.zeta,
            lambda_mode: "fixed",
            lambda_min: lambda,
            lambda_max: lambda,
            lambda_initial: lambda,
            figure: None,
        }
        .scenario_toml();
        for key in ["period = 0.0\n", PAPER_SIM, NO_LIMITS, PAPER_OFFSET] {
            assert!(text.contains(key), "the paper scenario changed: {key:?}");
        }
        let controller = match self.sampling() {
            None => "period = 0.0\n".to_string(),
            Some(s) => format!(
                "period = {:?}\ndelay = {}\nhold = \"{}\"\n",
                s.period, s.delay, s.hold
            ),
        };
        let sim = format!(
            "[sim]\nduration = {DURATION:?}\nstep = {:?}\ntrace_every = {:?}\n",
            self.step(),
            self.sample_every()
        );
        let mut text = text
            .replace(
                PAPER_OFFSET,
                &format!("offset = [0.0, 0.0, {:?}]", self.offset),
            )
            .replace("period = 0.0\n", &controller)
            .replace(NO_LIMITS, &no_position_limits())
            .replace(PAPER_SIM, &sim);
        if !self.moving {
            text = text.replace(MOVING[0], "1.25").replace(MOVING[1], "1.5");
        }
        Scenario::from_str(
            &text,
            "<validation>",
            "validation",
            &LoadOptions {
                base_dir: Default::default(),
            },
        )
        .unwrap_or_else(|e| panic!("{e}\n{text}"))
    }

    fn describe(&self) -> String {
        format!(
            "T = {}, zeta = {}, {}, offset {} m, {} target",
            self.t,
            self.zeta,
            self.timing.describe(),
            self.offset,
            if self.moving { "moving" } else { "still" }
        )
    }
}

/// Keeps the error of the second half of the run in joint coordinates, `J(q)⁻¹·e`.
struct ErrorTail {
    from: f64,
    model: Model,
    data: Data,
    e: Vec<Vector3<f64>>,
}

impl TraceSink for ErrorTail {
    fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        if s.t >= self.from - 1e-9 {
            jacobian(&self.model, &mut self.data, &s.q[..3]).expect("kinematics");
            let j: Matrix3<f64> = self.data.jacobian().fixed_view::<3, 3>(0, 0).into_owned();
            let dq = j
                .lu()
                .solve(&(s.target - s.tool))
                .unwrap_or_else(|| Vector3::repeat(f64::NAN));
            self.e.push(dq);
        }
        Ok(())
    }
}

/// Whether the run at `lambda` settles, and the RMS ratio of the oscillation (late / early).
fn settles(case: &Case, lambda: f64, period_of_oscillation: f64) -> (bool, f64) {
    let scenario = case.scenario(lambda);
    assert_eq!(scenario.model.nq(), 3, "the transport axes A1-A3");
    let mut tail = ErrorTail {
        from: DURATION / 2.0,
        data: Data::new(&scenario.model),
        model: scenario.model.clone(),
        e: Vec::new(),
    };
    let summary = run(&scenario, &mut tail).expect("run");
    if summary.diverged {
        return (false, f64::INFINITY);
    }
    // Oscillatory part: e minus its centred moving average over one oscillation period.
    let dt = case.sample_every();
    let w = ((period_of_oscillation / dt).round() as usize).max(2);
    let e = &tail.e;
    assert!(
        e.len() > 4 * w,
        "{}: tail too short for the oscillation period",
        case.describe()
    );
    let mut prefix = vec![Vector3::zeros(); e.len() + 1];
    for (i, v) in e.iter().enumerate() {
        prefix[i + 1] = prefix[i] + v;
    }
    let half = w / 2;
    let osc: Vec<f64> = (half..e.len() - (w - half))
        .map(|i| (e[i] - (prefix[i - half + w] - prefix[i - half]) / w as f64).norm_squared())
        .collect();
    // Two adjacent windows at the end, each a whole number of half periods (the period of the
    // squared oscillation), so that the RMS does not depend on the phase.
    let half_period = 0.5 * period_of_oscillation / dt;
    let m = ((osc.len() / 2) as f64 / half_period).floor().max(1.0);
    let len = (m * half_period).round() as usize;
    let late = &osc[osc.len() - len..];
    let early = &osc[osc.len() - 2 * len..osc.len() - len];
    let rms = |s: &[f64]| (s.iter().sum::<f64>() / s.len() as f64).sqrt();
    let ratio = rms(late) / rms(early);
    (
        ratio.is_finite() && (ratio < 1.0 || rms(late) < FLOOR),
        ratio,
    )
}

/// Predicted λcrit, and the λ at which the simulation stops settling (bisection).
fn validate(case: &Case) -> (f64, f64) {
    let p = case.params();
    let predicted = critical_lambda(&p).expect("analysis").lambda;
    // The critical oscillation: the least stable pole at λcrit.
    let crit_pole = poles(&p, predicted)
        .expect("poles")
        .into_iter()
        .max_by(|a, b| a.s.re.total_cmp(&b.s.re))
        .expect("a pole");
    let period = 2.0 * std::f64::consts::PI / crit_pole.s.im.abs();
    let (mut lo, mut hi) = (0.6 * predicted, 1.4 * predicted);
    let (ok_lo, r_lo) = settles(case, lo, period);
    let (ok_hi, r_hi) = settles(case, hi, period);
    assert!(
        ok_lo && !ok_hi,
        "{}: [{lo:.2}, {hi:.2}] does not bracket the edge (ratios {r_lo:.3}, {r_hi:.3})",
        case.describe()
    );
    for _ in 0..STEPS {
        let mid = 0.5 * (lo + hi);
        if settles(case, mid, period).0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (predicted, 0.5 * (lo + hi))
}

fn cases(offset: f64, moving: bool) -> Vec<Case> {
    let cont = |t, zeta| Case {
        t,
        zeta,
        timing: Timing::Continuous,
        offset,
        moving,
    };
    let disc = |t, zeta, h, d, hold| Case {
        t,
        zeta,
        timing: Timing::Discrete(Sampling {
            period: h,
            delay: d,
            hold,
        }),
        offset,
        moving,
    };
    vec![
        cont(0.018, 0.55),
        cont(0.036, 0.55),
        disc(0.036, 0.55, 0.004, 1, Hold::Acceleration),
        disc(0.036, 0.55, 0.012, 1, Hold::Acceleration),
        disc(0.018, 0.55, 0.004, 1, Hold::Position),
        disc(0.018, 0.55, 0.012, 1, Hold::Acceleration),
        disc(0.036, 0.55, 0.012, 1, Hold::Position),
        disc(0.025, 0.7, 0.004, 2, Hold::Acceleration),
        disc(0.018, 0.4, 0.012, 0, Hold::Position),
    ]
}

/// Validate every case (on up to two threads), print the markdown table, return
/// `(case, predicted, simulated)` in case order.
fn validate_all(offset: f64, moving: bool) -> Vec<(Case, f64, f64)> {
    let all = cases(offset, moving);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get().clamp(1, 2));
    let mut results: Vec<(usize, f64, f64)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|k| {
                let all = &all;
                s.spawn(move || {
                    (0..all.len())
                        .filter(|i| i % threads == k)
                        .map(|i| {
                            let (p, m) = validate(&all[i]);
                            (i, p, m)
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("validation thread"))
            .collect()
    });
    results.sort_by_key(|r| r.0);
    println!(
        "initial offset {offset} m, {} target:",
        if moving { "moving" } else { "still" }
    );
    println!("| T [s] | ζ | h [ms] | d | hold | predicted λcrit | simulated | error |");
    println!("|---|---|---|---|---|---|---|---|");
    results
        .into_iter()
        .map(|(i, predicted, simulated)| {
            let c = all[i];
            let (h, d, hold) =
                c.sampling()
                    .map_or(("–".into(), "–".into(), "–".into()), |s| {
                        (
                            format!("{}", s.period * 1e3),
                            s.delay.to_string(),
                            s.hold.to_string(),
                        )
                    });
            println!(
                "| {} | {} | {h} | {d} | {hold} | {predicted:.2} | {simulated:.2} | {:+.1} % |",
                c.t,
                c.zeta,
                100.0 * (simulated / predicted - 1.0)
            );
            (c, predicted, simulated)
        })
        .collect()
}

fn failures(results: &[(Case, f64, f64)], tolerance: f64) -> Vec<String> {
    results
        .iter()
        .filter(|(_, p, m)| ((m - p) / p).abs() > tolerance)
        .map(|(c, p, m)| format!("{}: predicted {p:.3}, simulated {m:.3}", c.describe()))
        .collect()
}

/// The criterion: the paper's (moving) target, within 5 %.
#[test]
fn the_simulator_stops_settling_at_the_predicted_critical_lambda() {
    let bad = failures(&validate_all(OFFSET, true), 0.05);
    assert!(bad.is_empty(), "{bad:#?}");
}

/// With the target at rest the linearisation is exact up to the amplitude: the simulator and
/// the analysis (same discrete model) agree to 0.5 %. The moving target's deviation (≈ −0.4 to
/// −2 %) comes from the velocity-dependent terms of the nonlinear law along the track.
#[test]
fn with_a_still_target_the_edge_is_exact() {
    let bad = failures(&validate_all(OFFSET, false), 0.005);
    assert!(bad.is_empty(), "{bad:#?}");
}

/// Informative (docs/stability.md): the same bisection with the paper's 0.8 m initial offset,
/// where the transient near λcrit is large and the loop stops settling earlier. Run with
/// `cargo test --release --test it paper_offset -- --ignored --nocapture`.
#[test]
#[ignore]
fn paper_offset_boundary() {
    for (c, p, m) in validate_all(0.8, true) {
        assert!(m < 1.05 * p, "{}: {m} vs {p}", c.describe());
    }
}

// ---------------------------------------------------------------------------------------------
// `lambda = { ..., max = "auto" }` in scenario files

/// The paper's scenario (T = 0.036 s) with `lambda`, the controller timing lines (replacing
/// `period = 0.0`; empty: continuous) and the `[drive]` lines (empty: the paper's).
fn auto_scenario(lambda: &str, controller: &str, drive: &str) -> String {
    let text = PaperCase {
        drive_t: 0.036,
        drive_zeta: 0.55,
        lambda_mode: "fixed",
        lambda_min: 12.0,
        lambda_max: 12.0,
        lambda_initial: 12.0,
        figure: None,
    }
    .scenario_toml();
    let fixed = "lambda = { mode = \"fixed\", value = 12.0 }";
    assert!(text.contains(fixed));
    let mut text = text.replace(fixed, &format!("lambda = {lambda}"));
    if !controller.is_empty() {
        text = text.replace("period = 0.0\n", controller);
    }
    if !drive.is_empty() {
        let servo = "model = \"servo2\"\nT = 0.036\nzeta = 0.55\n";
        assert!(text.contains(servo));
        text = text.replace(servo, drive);
    }
    text.replace(PAPER_SIM, "[sim]\nduration = 3.0\nstep = 0.001\n")
}

fn load(text: &str) -> Result<Scenario, String> {
    Scenario::from_str(
        text,
        "auto.toml",
        "auto",
        &LoadOptions {
            base_dir: Default::default(),
        },
    )
    .map_err(|e| e.to_string())
}

#[test]
fn auto_lambda_bounds_come_from_the_analysis_and_reach_summary_json() {
    use pursuit_core::control::lambda::LambdaPolicy;
    use pursuit_core::stability::{recommend, Requirements};
    // adaptive, both bounds auto, continuous (the paper's model)
    let text = auto_scenario(
        "{ mode = \"adaptive\", min = \"auto\", max = \"auto\", rate = 80.0, min_damping = 0.1, settle_time = 1.5 }",
        "",
        "",
    );
    let sc = load(&text).unwrap();
    let rec = recommend(
        &LoopParams::continuous(0.036, 0.55, 0.8),
        &Requirements {
            min_damping: 0.1,
            settle_time: Some(1.5),
            ..Requirements::default()
        },
    )
    .unwrap();
    let LambdaPolicy::Adaptive(a) = sc.controller.lambda else {
        panic!("adaptive expected")
    };
    assert_eq!((a.min, a.max), (rec.lambda_min.unwrap(), rec.lambda_max));
    assert_eq!(a.initial, 0.5 * (a.min + a.max));
    assert!(a.max < 12.97 && a.max > 10.0, "{}", a.max);
    let b = sc.lambda_bounds.as_ref().unwrap();
    assert_eq!(b.auto, ["max", "min"]);
    assert!((b.lambda_crit - 12.968).abs() < 1e-3);
    assert!(b.damping_at_max >= 0.1 - 1e-9);
    assert_eq!(b.governing_joint, 1);
    let summary = run(&sc, &mut pursuit_sim::sim::NoTrace).unwrap();
    assert!(!summary.diverged && summary.settle_time_s.is_some());
    let json = serde_json::to_value(&summary).unwrap();
    let lb = &json["lambda_bounds"];
    for key in [
        "lambda_crit",
        "damping_at_max",
        "governing_joint",
        "min",
        "max",
        "lambda_max_recommended",
        "lambda_min_recommended",
    ] {
        assert!(!lb[key].is_null(), "summary.json lambda_bounds.{key}: {lb}");
    }

    // fixed value = "auto": the recommended λmax for the default min_damping 0.5
    let sc = load(&auto_scenario(
        "{ mode = \"fixed\", value = \"auto\" }",
        "",
        "",
    ))
    .unwrap();
    let rec = recommend(
        &LoopParams::continuous(0.036, 0.55, 0.8),
        &Requirements::default(),
    )
    .unwrap();
    assert_eq!(sc.controller.lambda, LambdaPolicy::Fixed(rec.lambda_max));
    assert_eq!(
        sc.lambda_bounds.as_ref().unwrap().value,
        Some(rec.lambda_max)
    );

    // discrete 12 ms, d = 1, position hold; per-joint drives: the slowest link governs
    let sc = load(&auto_scenario(
        "{ mode = \"adaptive\", min = 3, max = \"auto\", rate = 80.0, min_damping = 0.05 }",
        "period = 0.012\ndelay = 1\nhold = \"position\"\n",
        "model = \"servo2\"\nT = [0.018, 0.036, 0.025]\nzeta = 0.55\n",
    ))
    .unwrap();
    let b = sc.lambda_bounds.unwrap();
    let lc = critical_lambda(&LoopParams::discrete(
        0.036,
        0.55,
        0.8,
        0.012,
        1,
        Hold::Position,
    ))
    .unwrap()
    .lambda;
    assert!((b.lambda_crit - lc).abs() < 1e-9 * lc);
    assert_eq!(b.governing_joint, 2);
    assert_eq!(b.governing_drive_t, 0.036);
    assert_eq!(b.min, Some(3.0));
    assert!(b.timing.contains("12 ms") && b.timing.contains("position"));

    // no "auto": no lambda_bounds
    let sc = load(&auto_scenario("{ mode = \"fixed\", value = 7 }", "", "")).unwrap();
    assert!(sc.lambda_bounds.is_none());
}

#[test]
fn auto_lambda_errors_name_file_line_and_key() {
    let adaptive = |extra: &str| {
        format!("{{ mode = \"adaptive\", min = 3.0, max = \"auto\", rate = 80.0{extra} }}")
    };
    let line = |text: &str| {
        text.lines()
            .position(|l| l.starts_with("lambda = "))
            .unwrap()
            + 1
    };
    for (text, needle) in [
        (
            auto_scenario(&adaptive(""), "", "model = \"ideal\"\n"),
            "lambda.max = \"auto\": needs servo drives",
        ),
        (
            auto_scenario(&adaptive(""), "", "model = \"servo2\"\nT = 0.036\nzeta = 0.4\n"),
            "min damping = 0.5 is unreachable",
        ),
        (
            auto_scenario(
                "{ mode = \"adaptive\", min = \"auto\", max = \"auto\", rate = 80.0 }",
                "",
                "",
            ),
            "lambda.min = \"auto\": needs settle_time",
        ),
        (
            auto_scenario(
                "{ mode = \"adaptive\", min = \"auto\", max = \"auto\", rate = 80.0, settle_time = 0.01 }",
                "",
                "",
            ),
            "no lambda up to the recommended max",
        ),
        (
            auto_scenario("{ mode = \"fixed\", value = 5.0, min_damping = 0.3 }", "", ""),
            "lambda.min_damping: only used with \"auto\"",
        ),
        (
            auto_scenario(&adaptive(", min_damping = 1.5"), "", ""),
            "min damping = 1.5 must be in [0, 1)",
        ),
        (
            auto_scenario(
                "{ mode = \"adaptive\", min = 20.0, max = \"auto\", rate = 80.0 }",
                "",
                "",
            ),
            "after resolving \"auto\"",
        ),
    ] {
        let Err(e) = load(&text) else {
            panic!("expected an error: {needle}")
        };
        let prefix = format!("auto.toml:{}: ", line(&text));
        assert!(e.starts_with(&prefix), "{e}\n(expected {prefix})");
        assert!(e.contains(needle), "{e}\n(expected {needle})");
        assert_eq!(e.lines().count(), 1, "{e}");
    }
    // not a number and not "auto": a parse error at the key
    let Err(e) = load(&auto_scenario(
        "{ mode = \"fixed\", value = \"automatic\" }",
        "",
        "",
    )) else {
        panic!("\"automatic\" accepted")
    };
    assert!(e.contains("auto.toml:") && e.contains("\"auto\""), "{e}");
}

#[test]
fn pursuit_run_rejects_an_unresolvable_auto_with_exit_code_2() {
    let dir = std::env::temp_dir().join(format!("pursuit-auto-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ideal_auto.toml");
    std::fs::write(
        &path,
        auto_scenario(
            "{ mode = \"fixed\", value = \"auto\" }",
            "",
            "model = \"ideal\"\n",
        ),
    )
    .unwrap();
    crate::cli::assert_bad_input(
        &[
            "run",
            path.to_str().unwrap(),
            "--out",
            dir.join("out").to_str().unwrap(),
        ],
        "ideal_auto.toml:",
    );
    std::fs::remove_dir_all(&dir).ok();
}
