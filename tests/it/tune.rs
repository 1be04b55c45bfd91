//! `pursuit tune`: the stability analysis from the command line.

use pursuit_core::stability::{critical_lambda, Hold, LoopParams};
use serde_json::Value;

use crate::cli::{assert_bad_input, pursuit};

fn tune_json(args: &[&str]) -> Value {
    let mut all = vec!["tune"];
    all.extend_from_slice(args);
    all.push("--json");
    let out = pursuit(&all);
    assert!(
        out.status.success(),
        "{all:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("valid JSON")
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number: {v}"))
}

#[test]
fn continuous_json_has_the_keys_and_the_paper_numbers() {
    let v = tune_json(&["--T", "0.036", "--zeta", "0.55", "--xi", "0.8"]);
    for key in [
        "lambda_crit",
        "lambda_max_recommended",
        "lambda_min_recommended",
        "damping_at_max",
        "poles_at_max",
        "mode",
        "governing_joint",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {v}");
    }
    assert_eq!(v["mode"], "continuous");
    let lc = f(&v, "lambda_crit");
    assert!((lc - 13.0).abs() < 0.05, "{lc}");
    assert!(11.0 < lc, "the paper's lambda_max = 11 is stable");
    let lmax = f(&v, "lambda_max_recommended");
    assert!(lmax > 0.0 && lmax <= lc);
    assert!(f(&v, "damping_at_max") >= 0.5 - 1e-9);
    assert!(v["lambda_min_recommended"].is_null());
    assert_eq!(v["poles_at_max"].as_array().unwrap().len(), 4);
    assert_eq!(v["governing_joint"], 1);
    let v = tune_json(&["--T", "0.018", "--zeta", "0.55"]);
    assert!((f(&v, "lambda_crit") - 25.9).abs() < 0.05);
}

#[test]
fn discrete_json_matches_the_library() {
    let v = tune_json(&[
        "--T",
        "0.036",
        "--zeta",
        "0.55",
        "--xi",
        "0.8",
        "--period",
        "0.012",
        "--delay",
        "1",
        "--hold",
        "position",
        "--min-damping",
        "0.4",
        "--settle-time",
        "1.5",
    ]);
    assert_eq!(v["mode"], "discrete");
    assert_eq!(v["hold"], "position");
    assert_eq!(v["delay"], 1);
    let p = LoopParams::discrete(0.036, 0.55, 0.8, 0.012, 1, Hold::Position);
    let lc = critical_lambda(&p).unwrap().lambda;
    assert!((f(&v, "lambda_crit") - lc).abs() < 1e-9 * lc);
    let (lmin, lmax) = (
        f(&v, "lambda_min_recommended"),
        f(&v, "lambda_max_recommended"),
    );
    assert!(
        0.0 < lmin && lmin < lmax && lmax <= lc,
        "{lmin} {lmax} {lc}"
    );
    assert!(f(&v, "damping_at_max") >= 0.4 - 1e-9);
    assert!(f(&v, "settle_time_at_min") <= 1.5 + 1e-6);
    // One pole per state: 4 + delay.
    assert_eq!(v["poles_at_max"].as_array().unwrap().len(), 5);
    assert!(v["poles_at_max"][0]["z_abs"].as_f64().unwrap() < 1.0);
}

#[test]
fn the_slowest_joint_governs() {
    let v = tune_json(&["--T", "0.018,0.036,0.02", "--zeta", "0.55"]);
    assert_eq!(v["governing_joint"], 2);
    assert_eq!(v["slowest_joint"], 2);
    assert_eq!(v["lambda_crit_per_joint"].as_array().unwrap().len(), 3);
    let one = tune_json(&["--T", "0.036", "--zeta", "0.55"]);
    assert_eq!(v["lambda_crit"], one["lambda_crit"]);
    let out = pursuit(&["tune", "--T", "0.018,0.036", "--zeta", "0.55"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("joint 2") && text.contains("[governs, slowest]"),
        "{text}"
    );
    assert!(text.contains("lambda_crit = 12.968"), "{text}");
}

#[test]
fn plot_writes_svg_and_png() {
    let dir = std::env::temp_dir().join(format!("pursuit-tune-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (name, extra) in [
        ("cont.svg", vec![]),
        ("disc.png", vec!["--period", "0.004", "--delay", "1"]),
    ] {
        let file = dir.join(name);
        let mut args = vec![
            "tune",
            "--T",
            "0.036",
            "--zeta",
            "0.55",
            "--plot",
            file.to_str().unwrap(),
        ];
        args.extend(extra);
        let out = pursuit(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        for ext in ["svg", "png"] {
            let path = file.with_extension(ext);
            let len = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            assert!(len > 10_000, "{}: {len} bytes", path.display());
        }
    }
}

#[test]
fn bad_arguments_give_one_line_and_exit_2() {
    let base = ["tune", "--T", "0.036", "--zeta", "0.55"];
    let with = |extra: &[&'static str]| {
        let mut v: Vec<&str> = base.to_vec();
        v.extend_from_slice(extra);
        v
    };
    assert_bad_input(
        &["tune", "--T", "0", "--zeta", "0.55"],
        "T = 0 s must be positive",
    );
    assert_bad_input(
        &["tune", "--T", "-0.01", "--zeta", "0.55"],
        "T = -0.01 s must be positive",
    );
    assert_bad_input(
        &["tune", "--T", "0.036", "--zeta", "0"],
        "zeta = 0 must be positive",
    );
    assert_bad_input(
        &["tune", "--T", "0.036", "--zeta", "-0.5"],
        "zeta = -0.5 must be positive",
    );
    assert_bad_input(&with(&["--xi", "0"]), "xi = 0 must be positive");
    assert_bad_input(&with(&["--xi", "nan"]), "not a finite number");
    assert_bad_input(
        &["tune", "--T", "NaN", "--zeta", "0.55"],
        "not a finite number",
    );
    assert_bad_input(&with(&["--xi", "abc"]), "'abc' is not a number");
    assert_bad_input(
        &with(&["--period", "-0.004"]),
        "period = -0.004 s must be positive",
    );
    assert_bad_input(&with(&["--delay", "1"]), "needs a controller period");
    assert_bad_input(
        &with(&["--period", "0.004", "--delay", "-1"]),
        "delay = -1 periods",
    );
    assert_bad_input(
        &with(&["--period", "0.004", "--delay", "1.5"]),
        "'1.5' is not an integer",
    );
    assert_bad_input(
        &with(&["--period", "0.004", "--hold", "zoh"]),
        "expected 'acceleration' or 'position'",
    );
    assert_bad_input(&with(&["--hold", "position"]), "--hold needs --period");
    assert_bad_input(&with(&["--min-damping", "1"]), "min damping = 1");
    assert_bad_input(&with(&["--settle-time", "0"]), "settle time = 0 s");
    assert_bad_input(
        &["tune", "--T", "0.036", "--zeta", "0.3"],
        "min damping = 0.5 is unreachable",
    );
    assert_bad_input(
        &["tune", "--T", "0.036,0.02", "--zeta", "0.5,0.5,0.5"],
        "--zeta: expected 1 or 2 values",
    );
    // Beyond the scenario's physical ranges (the analysis's numerics failed or gave
    // nonsense there: a picosecond period "did not converge", T = 1e9 s "damping -1").
    assert_bad_input(
        &with(&["--period", "1e-12"]),
        "--period: 1e-12 s is neither 0 (continuous) nor in [1e-5, 10] s",
    );
    assert_bad_input(
        &["tune", "--T", "0.036,1e9", "--zeta", "0.55"],
        "--T: value 2 = 1e9 s is longer than 10 s",
    );
    assert_bad_input(
        &["tune", "--T", "0.036", "--zeta", "1e9"],
        "--zeta: value 1 = 1e9 is above 10",
    );
    assert_bad_input(&with(&["--xi", "100"]), "--xi: 100 is above 10");
}
