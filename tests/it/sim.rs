//! The simulator and the paper's study: closed-form error dynamics, determinism, the paper's
//! claims, scenario errors.

use std::path::PathBuf;

use nalgebra::Vector3;
use pursuit_sim::paper::{run_study, CaseResult};
use pursuit_sim::scenario::{LoadOptions, Scenario};
use pursuit_sim::sim::{run, Sample, TraceSink};

use crate::cli::{assert_bad_input, pursuit};
use crate::common::data;

/// Keeps (t, target − tool) of every sample.
struct Errors(Vec<(f64, Vector3<f64>)>);

impl TraceSink for Errors {
    fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        self.0.push((s.t, s.target - s.tool));
        Ok(())
    }
}

fn scenario(text: &str) -> Scenario {
    Scenario::from_str(
        text,
        "test.toml",
        "test",
        &LoadOptions { base_dir: data("") },
    )
    .unwrap()
}

fn closed_form_case(robot: &str, target: &str, xi: f64, lambda: f64, initial: &str) {
    let text = format!(
        r#"
[robot]
{robot}
[target]
position = {target}
[initial]
{initial}
[controller]
xi = {xi}
lambda = {{ mode = "fixed", value = {lambda} }}
[drive]
model = "ideal"
[limits]
enforce = false   # the closed form is the unconstrained law's
[sim]
duration = 2.0
step = 0.0005
trace_every = 0.005
"#
    );
    let sc = scenario(&text);
    let mut sink = Errors(Vec::new());
    let summary = run(&sc, &mut sink).unwrap();
    assert!(!summary.diverged, "{robot}: {:?}", summary.diverged_reason);
    let (_, e0) = sink.0[0];
    // ė(0) = ṙ_d(0) − J q̇(0) = ṙ_d(0) (the robot starts at rest)
    let pursuit_sim::scenario::TargetSource::Law(law) = &sc.target;
    let ed0 = law.sample(0.0).velocity;
    let wd = lambda * (1.0 - xi * xi).sqrt();
    let mut worst: f64 = 0.0;
    for &(t, e) in &sink.0 {
        let closed = (e0 * (wd * t).cos() + (ed0 + e0 * xi * lambda) * ((wd * t).sin() / wd))
            * (-xi * lambda * t).exp();
        worst = worst
            .max((e.norm() - closed.norm()).abs())
            .max((e - closed).amax());
    }
    assert!(
        worst < 1e-6,
        "{robot}: max deviation from the closed form {worst:e} m"
    );
}

#[test]
fn ideal_drive_error_obeys_the_reference_dynamics_exactly() {
    let paper = r#"["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]"#;
    closed_form_case(
        "preset = \"kr30-3-transport\"",
        paper,
        0.8,
        12.0,
        "offset = [0.0, 0.0, 0.8]",
    );
    closed_form_case(
        "preset = \"kr30-3-transport\"",
        paper,
        0.5,
        7.0,
        "offset = [0.1, -0.2, 0.3]",
    );
    // six axes, position task: a redundant (3 × 6) pseudo-inverse solve
    closed_form_case(
        "preset = \"kr30-3\"",
        r#"["1.2 + 0.2*cos(t)", "0.3*sin(2*t)", "1.0 + 0.1*t"]"#,
        0.8,
        10.0,
        "offset = [0.0, 0.1, 0.2]",
    );
    closed_form_case(
        "urdf = \"pinocchio/ur5_robot.urdf\"\ntip = \"tool0\"",
        r#"["0.4 + 0.05*sin(3*t)", "0.2 - 0.1*t", "0.3"]"#,
        0.7,
        15.0,
        "q = [0.3, -1.2, 1.5, -1.0, -1.2, 0.2]",
    );
}

#[test]
fn runs_are_bit_identical() {
    let dir = std::env::temp_dir().join(format!("pursuit-det-{}", std::process::id()));
    let scen = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/scenarios/paper.toml");
    let mut traces = Vec::new();
    let mut summaries = Vec::new();
    for k in 0..2 {
        let out = dir.join(format!("run{k}"));
        let o = pursuit(&[
            "run",
            scen.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        traces.push(std::fs::read(out.join("trace.csv")).unwrap());
        let mut v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
        v.as_object_mut().unwrap().remove("wall_time_s");
        summaries.push(v);
        for plot in ["error.svg", "error.png", "phi.svg", "lambda.png"] {
            assert!(out.join(plot).exists(), "{plot}");
        }
    }
    assert!(traces[0].len() > 100_000);
    assert!(traces[0] == traces[1], "traces differ");
    assert_eq!(summaries[0], summaries[1]);
    let header = String::from_utf8_lossy(&traces[0][..200])
        .lines()
        .next()
        .unwrap()
        .to_string();
    for col in [
        "t", "e_norm", "phi_deg", "lambda", "q1", "qd3", "target_x", "tool_z",
    ] {
        assert!(
            header.split(',').any(|c| c == col),
            "missing column {col}: {header}"
        );
    }
}

fn case<'a>(r: &'a [CaseResult], t: f64, mode: &str) -> &'a CaseResult {
    r.iter()
        .find(|c| c.case.drive_t == t && c.case.lambda_mode == mode)
        .unwrap()
}

/// The paper's claims, on `pursuit paper`'s numbers.
#[test]
fn paper_claims_hold() {
    let dir = std::env::temp_dir().join(format!("pursuit-paper-{}", std::process::id()));
    let r = run_study(&dir, &|_| {}).unwrap();
    let settle = |c: &CaseResult| c.summary.settle_time_s.unwrap_or(f64::INFINITY);
    let (lmin, l0, lmax, ad) = (
        case(&r, 0.018, "min"),
        case(&r, 0.018, "nominal"),
        case(&r, 0.018, "max"),
        case(&r, 0.018, "adaptive"),
    );
    // T = 0.018 s: λmax oscillates, λmin is slow
    assert!(
        lmax.summary.phi_rise_deg > 10.0 * l0.summary.phi_rise_deg,
        "{} vs {}",
        lmax.summary.phi_rise_deg,
        l0.summary.phi_rise_deg
    );
    assert!(settle(lmin) > 1.0, "λmin settles in {}", settle(lmin));
    // the adaptive case: within 10 % of λ0's settling time, with a smaller φ rise
    assert!(
        settle(ad) <= 1.1 * settle(l0),
        "{} vs {}",
        settle(ad),
        settle(l0)
    );
    assert!(ad.summary.phi_rise_deg < l0.summary.phi_rise_deg);
    // T = 0.036 s: λ = 21 diverges or never settles, λmax = 11 settles
    let f21 = case(&r, 0.036, "fixed");
    assert!(f21.summary.diverged || f21.summary.settle_time_s.is_none());
    assert!(case(&r, 0.036, "max").summary.settle_time_s.is_some());
    // outputs
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    let cases = summary["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 9);
    for key in [
        "drive_T",
        "lambda_mode",
        "lambda_min",
        "lambda_max",
        "settle_time_s",
        "phi_rise_deg",
        "diverged",
        "ticks",
    ] {
        assert!(cases[0].get(key).is_some(), "summary.json case lacks {key}");
    }
    // the predicted stability edge beside the paper's λmax
    let st = summary["stability"].as_array().unwrap();
    assert_eq!(st.len(), 2);
    let crit = |i: usize| st[i]["lambda_crit"].as_f64().unwrap();
    assert!((crit(0) - 25.94).abs() < 0.01 && (crit(1) - 12.97).abs() < 0.01);
    assert_eq!(st[1]["paper_lambda_max"], 11.0);
    assert!(11.0 < crit(1) && crit(1) < 21.0 && 21.0 < crit(0));
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("## Conclusion 1") && report.contains("## Conclusion 2"));
    assert!(report.contains("## Predicted stability edge") && report.contains("| 12.97 |"));
    assert!(report.contains("λ = 21 > λcrit is unstable"), "{report}");
    assert!(
        dir.join("plots/T018_adaptive.png").exists()
            && dir.join("plots/overlay_T036_error.svg").exists()
    );
    // a replay per case beside its plot, linked from the report
    assert!(report.contains("## Replays"));
    for c in &r {
        let gif = format!("plots/{}_replay.gif", c.case.slug());
        let bytes = std::fs::read(dir.join(&gif)).unwrap();
        assert!(bytes.starts_with(b"GIF89a") && bytes.len() > 1000, "{gif}");
        assert!(report.contains(&format!("]({gif})")), "{gif} not linked");
    }
}

#[test]
fn bad_scenarios_name_file_line_and_key() {
    let dir = std::env::temp_dir().join(format!("pursuit-badscen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let base = "[robot]\npreset = \"kr30-3-transport\"\n[target]\nposition = [\"1.2\", \"0.3*t\", \"0.5\"]\n";
    let cases = [
        (write("syntax.toml", "[robot\npreset = 1\n"), "syntax.toml:1:"),
        (write("unknown.toml", &format!("{base}[sim]\nduraton = 3.0\n")), "unknown.toml:6: [sim] duraton: unknown field"),
        (write("expr.toml", "[robot]\npreset = \"kr30-3-transport\"\n[target]\nposition = [\"1.2\", \"0.3*x\", \"0.5\"]\n"), "expr.toml:4: [target] position[1]"),
        (write("q.toml", &format!("{base}[initial]\nq = [0.0, 0.1]\n")), "q.toml:6: [initial] q: expected 3 values"),
        (write("lam.toml", &format!("{base}[controller]\nlambda = {{ mode = \"adaptive\", min = 5.0, max = 2.0, rate = 80.0 }}\n")), "lambda: need 0 < min"),
        (write("drive.toml", &format!("{base}[drive]\nmodel = \"servo2\"\nT = -0.01\nzeta = 0.5\n")), "drive.toml:7: [drive] T: -0.01 s is outside"),
        (write("far.toml", "[robot]\npreset = \"kr30-3-transport\"\n[target]\nposition = [\"9.0\", \"0\", \"0.5\"]\n"), "out of reach"),
        (write("ns.toml", &format!("{base}[controller]\nnull_space = \"middle\"\n")), "ns.toml:6: [controller] null_space: unknown variant `middle`"),
        (write("nsw.toml", &format!("{base}[controller]\nnull_space_weights = [1.0, 1.0]\n")), "nsw.toml:6: [controller] null_space_weights: expected 3 values"),
        (write("nsw2.toml", &format!("{base}[controller]\nnull_space_weights = [1.0, -1.0, 1.0]\n")), "nsw2.toml:6: [controller] null_space_weights: values must be >= 0"),
        (write("nsg.toml", &format!("{base}[controller]\nnull_space_gain = -4.0\n")), "nsg.toml:6: [controller] null_space_gain: must be >= 0"),
        (write("preset.toml", "[robot]\npreset = \"kr99\"\n[target]\nposition = [\"1\", \"0\", \"0.5\"]\n"), "unknown robot 'kr99'"),
    ];
    for (path, needle) in &cases {
        let out_dir = dir.join("out");
        assert_bad_input(&["run", path, "--out", out_dir.to_str().unwrap()], needle);
    }
    assert_bad_input(
        &["run", "/nonexistent/s.toml"],
        "/nonexistent/s.toml: cannot read",
    );
}

/// With one tick of measurement delay the controller sees a state 4 ms old; predicting it forward
/// with the program (`compensate_delay`) recovers the no-delay tracking: the paper's law measured
/// at 30 Hz / 50 ms / 1 mm stays within 2 mm RMS after settling.
#[test]
fn delay_compensation_recovers_no_delay_tracking() {
    let base = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/scenarios/measured.toml"),
    )
    .unwrap();
    let rms = |text: &str| {
        let sc = Scenario::from_str(
            text,
            "measured.toml",
            "measured",
            &LoadOptions { base_dir: data("") },
        )
        .unwrap();
        run(&sc, &mut pursuit_sim::sim::NoTrace)
            .unwrap()
            .rms_error_after_settle_m
            .unwrap()
    };
    let none = rms(&base);
    let late = rms(&base.replace("delay = 0", "delay = 1"));
    let fixed = rms(&base.replace("delay = 0", "delay = 1\ncompensate_delay = true"));
    assert!(late > none, "a delay costs accuracy: {late} vs {none}");
    assert!(fixed < 0.002, "compensated: {fixed} m");
    assert!(
        (fixed - none).abs() < 0.1 * none,
        "compensated {fixed} vs no delay {none}"
    );
}

/// A CSV target (the paper's law sampled at 100 Hz, spline-interpolated) tracks like the
/// expression law it was sampled from.
#[test]
fn csv_target_tracks_like_the_expression_law() {
    let dir = std::env::temp_dir().join(format!("pursuit-csv-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut csv = String::from("t,x,y,z\n");
    for k in 0..=700 {
        let t = k as f64 * 0.01;
        csv.push_str(&format!(
            "{t},{},{},0.3\n",
            0.25 * (0.5 * t).sin() + 1.25,
            -0.3 * t + 1.5
        ));
    }
    std::fs::write(dir.join("paper.csv"), csv).unwrap();
    let body = |target: &str| {
        format!(
            "[robot]\npreset = \"kr30-3-transport\"\n[target]\n{target}\n[initial]\noffset = [0.0, 0.0, 0.8]\n\
             [controller]\nlambda = {{ mode = \"fixed\", value = 12.0 }}\n[drive]\nmodel = \"servo2\"\nT = 0.018\nzeta = 0.55\n\
             [limits]\nenforce = false\n[sim]\nduration = 6.0\nstep = 0.0005\n"
        )
    };
    let run_text = |text: String| {
        let sc = Scenario::from_str(
            &text,
            "csv.toml",
            "csv",
            &LoadOptions {
                base_dir: dir.clone(),
            },
        )
        .unwrap();
        run(&sc, &mut pursuit_sim::sim::NoTrace).unwrap()
    };
    let from_csv = run_text(body("csv = \"paper.csv\""));
    let from_expr = run_text(body(
        r#"position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]"#,
    ));
    let (a, b) = (
        from_csv.settle_time_s.unwrap(),
        from_expr.settle_time_s.unwrap(),
    );
    assert!((a - b).abs() < 0.01, "settle {a} vs {b}");
    assert!(from_csv.final_error_m < 1e-4, "{}", from_csv.final_error_m);
}
