//! `pursuit identify`: synthetic responses of known drives (step, chirp, tracking motion; 1 %
//! seeded noise; even and uneven sampling; a `pursuit rsi --log` file) recovered by the CLI, its
//! `[drive]` section accepted by a scenario, and bad input refused with exit code 2.

use std::path::{Path, PathBuf};

use pursuit_sim::identify::synthesize;
use pursuit_sim::scenario::{LoadOptions, Scenario};
use serde_json::Value;

use crate::cli::{assert_bad_input, pursuit};

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("pursuit-identify-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// (T, ζ, delay in samples) per joint.
type Truth = [(f64, f64, usize)];

/// Write `t,cmd..,q..` for `cmds` through the true drives; returns the path.
fn write_response(name: &str, t: &[f64], cmds: &[Vec<f64>], truth: &Truth, dt: f64) -> PathBuf {
    let n = cmds.len();
    let qs: Vec<Vec<f64>> = (0..n)
        .map(|j| {
            let (tc, z, k) = truth[j];
            synthesize(t, &cmds[j], tc, z, k as f64 * dt, 0.01, 7 + j as u64)
        })
        .collect();
    let mut text = String::from("t");
    for j in 1..=n {
        text += &format!(",cmd{j}");
    }
    for j in 1..=n {
        text += &format!(",q{j}");
    }
    text.push('\n');
    for i in 0..t.len() {
        text += &format!("{:.6}", t[i]);
        for c in cmds {
            text += &format!(",{:.9}", c[i]);
        }
        for q in &qs {
            text += &format!(",{:.9}", q[i]);
        }
        text.push('\n');
    }
    let p = dir().join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn identify_json(path: &Path) -> Value {
    let out = pursuit(&["identify", path.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("valid JSON")
}

fn check(v: &Value, truth: &Truth, dt: f64) {
    let joints = v["joints"].as_array().unwrap();
    assert_eq!(joints.len(), truth.len());
    for (j, &(tc, z, k)) in joints.iter().zip(truth) {
        let (ft, fz, fd) = (
            j["T"].as_f64().unwrap(),
            j["zeta"].as_f64().unwrap(),
            j["delay_s"].as_f64().unwrap(),
        );
        assert!((ft / tc - 1.0).abs() < 0.05, "T {ft} vs {tc}: {v}");
        assert!((fz / z - 1.0).abs() < 0.05, "zeta {fz} vs {z}: {v}");
        assert!(
            (fd - k as f64 * dt).abs() <= dt * 1.0001,
            "delay {fd} vs {}: {v}",
            k as f64 * dt
        );
        assert!(j["fit_rms"].as_f64().unwrap() > 0.0);
    }
}

fn grid(duration: f64, dt: f64) -> Vec<f64> {
    (0..=(duration / dt).round() as usize)
        .map(|i| i as f64 * dt)
        .collect()
}

#[test]
fn steps_are_recovered_and_the_slowest_joint_is_the_drive() {
    let dt = 0.004;
    let t = grid(1.5, dt);
    let step = |at: f64, h: f64| t.iter().map(|&s| if s >= at { h } else { 0.0 }).collect();
    let cmds: Vec<Vec<f64>> = vec![step(0.1, 0.2), step(0.2, -0.1), step(0.05, 0.05)];
    let truth = [(0.036, 0.55, 2), (0.018, 0.8, 0), (0.05, 0.35, 5)];
    let p = write_response("step.csv", &t, &cmds, &truth, dt);
    let v = identify_json(&p);
    check(&v, &truth, dt);
    assert_eq!(v["drive"]["model"], "servo2");
    assert_eq!(v["slowest_joint"], "q3");
    let tt = v["drive"]["T"].as_f64().unwrap();
    assert!((tt / 0.05 - 1.0).abs() < 0.05);
    // --joints picks columns; a joint that is not in the file is refused.
    let out = pursuit(&["identify", p.to_str().unwrap(), "--joints", "2", "--json"]);
    assert!(out.status.success());
    let one: Value = serde_json::from_slice(&out.stdout).unwrap();
    check(&one, &truth[1..2], dt);
    assert_bad_input(
        &["identify", p.to_str().unwrap(), "--joints", "4"],
        "--joints: 4 is not a joint of",
    );
    assert_bad_input(
        &["identify", p.to_str().unwrap(), "--joints", "2,2"],
        "--joints: 2 is given twice",
    );
    // The --toml output is a [drive] section a scenario accepts.
    let out = pursuit(&["identify", p.to_str().unwrap(), "--toml"]);
    assert!(out.status.success());
    let section = String::from_utf8(out.stdout).unwrap();
    let scenario = format!(
        "[robot]\npreset = \"kr30-3-transport\"\n[target]\nposition = [\"1.25\", \"1.5\", \"0.3\"]\n\
         [initial]\noffset = [0.0, 0.0, 0.1]\n[controller]\nxi = 0.8\n\
         lambda = {{ mode = \"fixed\", value = 8.0 }}\n{section}[sim]\nduration = 0.1\nstep = 0.0002\n"
    );
    let sc = Scenario::from_str(
        &scenario,
        "identified.toml",
        "identified",
        &LoadOptions { base_dir: dir() },
    );
    assert!(sc.is_ok(), "{section}: {:?}", sc.err());
}

#[test]
fn chirp_and_tracking_motion_on_uneven_samples_are_recovered() {
    let dt = 0.002;
    // Uneven: a seeded ±30 % jitter of each step.
    let mut t = vec![0.0];
    let mut s = 1u64;
    while *t.last().unwrap() < 2.0 {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let j = ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.6;
        t.push(t.last().unwrap() + dt * (1.0 + j));
    }
    let pi2 = 2.0 * std::f64::consts::PI;
    let chirp: Vec<f64> = t
        .iter()
        .map(|&s| 0.1 * (pi2 * (0.5 * s + 3.0 * s * s)).sin())
        .collect();
    // A tracking motion: a smooth pursuit-like program (sum of sines).
    let track: Vec<f64> = t
        .iter()
        .map(|&s| {
            0.3 * (1.3 * s).sin() + 0.05 * (pi2 * 2.1 * s).sin() + 0.02 * (pi2 * 4.7 * s).cos()
        })
        .collect();
    let truth = [(0.018, 0.7, 4), (0.036, 0.55, 6)];
    let p = write_response("chirp_track.csv", &t, &[chirp, track], &truth, dt);
    check(&identify_json(&p), &truth, dt);
}

#[test]
fn an_rsi_log_is_read_directly() {
    // The program (start + correction, degrees) through T = 0.03 s, ζ = 0.6, one cycle late.
    let dt = 0.004;
    let t = grid(1.2, dt);
    let start = [10.0, -90.0, 90.0, 0.0, 0.0, 0.0];
    let corr: Vec<Vec<f64>> = (0..6)
        .map(|j| {
            t.iter()
                .map(|&s| {
                    if s >= 0.1 + 0.02 * j as f64 {
                        2.0 + j as f64
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    let acts: Vec<Vec<f64>> = (0..6)
        .map(|j| {
            let prog: Vec<f64> = corr[j].iter().map(|c| c + start[j]).collect();
            synthesize(&t, &prog, 0.03, 0.6, dt, 0.01, 40 + j as u64)
        })
        .collect();
    let mut text = String::from(
        "ipoc,t_s,reply_latency_us,a1,a2,a3,a4,a5,a6,ak1,ak2,ak3,ak4,ak5,ak6,error_m,phase\n",
    );
    for i in 0..t.len() {
        text += &format!("{},{:.3},12.0", 1000 + 4 * i, t[i]);
        for a in &acts {
            // The first row: the robot at rest at the start pose (as latched).
            text += &format!(",{:.6}", if i == 0 { a[0].round() } else { a[i] });
        }
        for c in &corr {
            text += &format!(",{:.6}", c[i]);
        }
        text += ",1.0e-3,tracking\n";
    }
    let p = dir().join("rsi_log.csv");
    std::fs::write(&p, text).unwrap();
    let v = identify_json(&p);
    check(&v, &[(0.03, 0.6, 1); 6], dt);
    assert_eq!(v["joints"][0]["name"], "a1");
}

#[test]
fn bad_responses_exit_2_naming_file_line_and_column() {
    let d = dir();
    let mut good = String::from("t,cmd1,q1\n");
    for i in 0..40 {
        let s = i as f64 * 0.01;
        good += &format!("{s},{},{}\n", (s * 9.0).sin(), (s * 9.0 - 0.2).sin());
    }
    let cases: [(&str, String, &str); 7] = [
        (
            "nan.csv",
            good.replacen("0.05,", "0.05,nan_x", 1),
            "bad_nan.csv:7: column 2 (cmd1): 'nan_x",
        ),
        (
            "nonmono.csv",
            good.replacen("0.05,", "0.03,", 1),
            "bad_nonmono.csv:7: column 1 (t): time 0.03 does not increase",
        ),
        (
            "short.csv",
            good.lines().take(6).collect::<Vec<_>>().join("\n"),
            "too few samples: 5",
        ),
        (
            "cols.csv",
            good.replacen("t,cmd1,q1", "t,cmd1,cmd2,q1", 1),
            "mismatched columns: 2 command",
        ),
        (
            "ragged.csv",
            good.replacen("0.05,", "0.05,1,", 1),
            "bad_ragged.csv:7: 4 fields, the header has 3",
        ),
        (
            "flat.csv",
            {
                let mut f = String::from("t,cmd1,q1\n");
                for i in 0..40 {
                    f += &format!("{},0.5,0.5\n", i as f64 * 0.01);
                }
                f
            },
            "joint 1 (columns 2 cmd1, 3 q1): no excitation",
        ),
        (
            "header.csv",
            good.replacen("t,cmd1,q1", "x,cmd1,q1", 1),
            "bad_header.csv:1: column 1 (x): expected a header",
        ),
    ];
    for (name, text, needle) in cases {
        let p = d.join(format!("bad_{name}"));
        std::fs::write(&p, text).unwrap();
        assert_bad_input(&["identify", p.to_str().unwrap()], needle);
    }
    assert_bad_input(
        &["identify", d.join("missing.csv").to_str().unwrap()],
        "missing.csv: cannot read",
    );
    let p = d.join("bad_nan.csv");
    assert_bad_input(
        &["identify", p.to_str().unwrap(), "--hold", "cubic"],
        "--hold: 'cubic'",
    );
}
