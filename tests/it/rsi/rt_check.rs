//! `pursuit rt-check`: the host check runs, reports its figures as JSON, and refuses bad input.

use crate::cli::{assert_bad_input, pursuit};

/// The check runs and reports consistent figures (counts and order of quantiles; the
/// figures themselves are this machine's, never a pass/fail criterion).
#[test]
fn short_check_writes_its_figures() {
    let json = std::env::temp_dir().join(format!("pursuit-rtcheck-{}.json", std::process::id()));
    let out = pursuit(&[
        "rt-check",
        "--duration",
        "0.4",
        "--cpu",
        "0",
        "--json",
        json.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("wake-up latency (50 wake-ups)"), "{stdout}");
    assert!(stdout.contains("verdict: "), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    std::fs::remove_file(&json).ok();
    assert_eq!(v["cycle_ms"].as_f64(), Some(4.0));
    assert_eq!(v["wake"]["samples"].as_u64(), Some(50));
    assert_eq!(v["cpu"].as_u64(), Some(0));
    let spun = v["spin_seconds"].as_f64().unwrap();
    assert!(spun > 0.0 && spun.is_finite(), "{spun}");
    let q: Vec<f64> = ["p50_us", "p99_us", "p999_us", "max_us"]
        .iter()
        .map(|k| v["wake"][k].as_f64().unwrap())
        .collect();
    assert!(q[0] >= 0.0 && q.windows(2).all(|w| w[0] <= w[1]), "{q:?}");
    assert!(v["wake"]["over_cycle"].as_u64().unwrap() <= 50);
    let suitable = v["suitable"].as_bool().unwrap();
    let over =
        v["wake"]["over_cycle"].as_u64().unwrap() + v["stall"]["over_cycle"].as_u64().unwrap();
    assert_eq!(suitable, over == 0);
}

#[test]
fn bad_arguments_are_one_line_errors() {
    assert_bad_input(
        &["rt-check", "--cycle-ms", "0"],
        "invalid value '0' for '--cycle-ms <CYCLE_MS>': must be positive and finite, got 0",
    );
    assert_bad_input(&["rt-check", "--duration=-1"], "--duration: must be in");
    assert_bad_input(&["rt-check", "--cpu", "9999"], "--cpu 9999: no such CPU");
    assert_bad_input(
        &["rt-check", "--json", "/nonexistent-dir/x.json"],
        "--json: directory /nonexistent-dir does not exist",
    );
    assert_bad_input(
        &["rt-check", "--rt-priority", "0"],
        "invalid value '0' for '--rt-priority <N>': 0 is not in 1..=99",
    );
}
