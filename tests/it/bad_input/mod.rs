//! The mutation corpus of the input parsers: every class of bad input (scenario keys, target
//! expressions, CSV samples, URDF, DH tables, CLI flags) is refused at load with one line naming
//! the file, the line and the key, exit code 2, never a panic.
//!
//! Most cases are generated: for every number of a base scenario, DH table, URDF and CSV file,
//! NaN, ±inf, 1e308 and a wrong type (and 0 and a negative value where the key must be
//! positive); for every fixed-length array, one element more and one less. The generated cases
//! run through the library's loaders in-process (the same functions the binary calls); every
//! seventh of them, and every hand-listed case from issue 12, also through the `pursuit`
//! binary.

use std::path::{Path, PathBuf};

use pursuit_core::{ChainSpec, Model};
use pursuit_sim::scenario::{LoadOptions, Scenario};
use pursuit_sim::target_law::TargetLaw;

use crate::cli::pursuit;

mod bases;
mod issue_cases;
mod mutations;

use bases::*;
use issue_cases::*;
use mutations::*;

/// Which input a case mutates.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// `scenario.toml` (`pursuit run`).
    Scenario,
    /// `robot.toml`, a DH table (`pursuit robot show`).
    Dh,
    /// `robot.urdf` (`pursuit robot show`).
    Urdf,
    /// `law.csv` behind [`CSV_SCENARIO`] (`pursuit run`).
    Csv,
}

/// One bad input and what its one-line error must contain: every group has at least one of
/// its fragments in the line.
#[derive(Debug, Clone)]
struct Case {
    what: String,
    kind: Kind,
    text: String,
    needles: Vec<Vec<String>>,
}

fn case(what: String, kind: Kind, text: String, needles: &[&[&str]]) -> Case {
    Case {
        what,
        kind,
        text,
        needles: needles
            .iter()
            .map(|g| g.iter().map(|s| s.to_string()).collect())
            .collect(),
    }
}

fn file_name(kind: Kind) -> &'static str {
    match kind {
        Kind::Scenario => "scenario.toml",
        Kind::Dh => "robot.toml",
        Kind::Urdf => "robot.urdf",
        Kind::Csv => "law.csv",
    }
}

/// Load one case in-process as the binary would: the one-line message, or `None` if it loaded.
fn load(c: &Case, dir: &Path) -> Option<String> {
    let name = file_name(c.kind);
    match c.kind {
        Kind::Scenario => {
            let opts = LoadOptions {
                base_dir: dir.to_path_buf(),
            };
            Scenario::from_str(&c.text, name, "case", &opts)
                .err()
                .map(|e| e.to_string())
        }
        Kind::Dh => Model::from_dh_toml_str(&c.text, name, &ChainSpec::default())
            .err()
            .map(|e| e.to_string()),
        Kind::Urdf => Model::from_urdf_str(&c.text, name, &ChainSpec::default())
            .err()
            .map(|e| e.to_string()),
        Kind::Csv => TargetLaw::from_csv_str(&c.text, name)
            .err()
            .map(|e| e.to_string()),
    }
}

/// What is wrong with the message of a case, if anything.
fn message_problem(c: &Case, msg: &str) -> Option<String> {
    if msg.trim_end().lines().count() != 1 {
        return Some(format!("{}: not one line: {msg}", c.what));
    }
    if msg.contains("panicked") {
        return Some(format!("{}: {msg}", c.what));
    }
    c.needles
        .iter()
        .find(|group| !group.iter().any(|n| msg.contains(n.as_str())))
        .map(|group| {
            format!(
                "{}: the message does not contain any of {group:?}: {msg}",
                c.what
            )
        })
}

fn check_message(c: &Case, msg: &str) {
    if let Some(p) = message_problem(c, msg) {
        panic!("{p}");
    }
}

/// Run one case through the binary in its own directory: exit code 2, one line.
fn run_cli(c: &Case, dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("two.urdf"), two_joint_urdf()).unwrap();
    std::fs::write(dir.join(file_name(c.kind)), &c.text).unwrap();
    let path = |n: &str| dir.join(n).to_str().unwrap().to_string();
    let out_dir = path("out");
    let args: Vec<String> = match c.kind {
        Kind::Scenario => vec!["run".into(), path("scenario.toml"), "--out".into(), out_dir],
        Kind::Csv => {
            std::fs::write(dir.join("scenario.toml"), CSV_SCENARIO).unwrap();
            vec!["run".into(), path("scenario.toml"), "--out".into(), out_dir]
        }
        Kind::Dh => vec!["robot".into(), "show".into(), path("robot.toml")],
        Kind::Urdf => vec!["robot".into(), "show".into(), path("robot.urdf")],
    };
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = pursuit(&args);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{}: {err}", c.what);
    check_message(c, &err);
    assert!(!dir.join("out").exists(), "{}: a run started", c.what);
}

fn two_joint_urdf() -> String {
    BASE_URDF.replacen(
        "<joint name=\"j3\" type=\"revolute\">",
        "<joint name=\"j3\" type=\"fixed\">",
        1,
    )
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pursuit-bad-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn corpus() -> (Vec<Case>, Vec<Case>) {
    let mut generated = Vec::new();
    toml_mutations(BASE_A, Kind::Scenario, &mut generated);
    toml_mutations(BASE_B, Kind::Scenario, &mut generated);
    toml_mutations(BASE_C, Kind::Scenario, &mut generated);
    toml_mutations(BASE_D, Kind::Scenario, &mut generated);
    toml_mutations(BASE_DH, Kind::Dh, &mut generated);
    urdf_mutations(&mut generated);
    csv_mutations(&mut generated);
    let mut listed = Vec::new();
    issue_cases(&mut listed);
    (generated, listed)
}

#[test]
fn the_base_inputs_load() {
    let dir = temp_dir("base");
    std::fs::write(dir.join("two.urdf"), two_joint_urdf()).unwrap();
    let opts = LoadOptions {
        base_dir: dir.clone(),
    };
    for base in [BASE_A, BASE_B, BASE_C, BASE_D] {
        Scenario::from_str(base, "scenario.toml", "base", &opts).unwrap();
    }
    Model::from_dh_toml_str(BASE_DH, "robot.toml", &ChainSpec::default()).unwrap();
    Model::from_urdf_str(BASE_URDF, "robot.urdf", &ChainSpec::default()).unwrap();
    TargetLaw::from_csv_str(BASE_CSV, "law.csv").unwrap();
    std::fs::write(dir.join("law.csv"), BASE_CSV).unwrap();
    Scenario::from_str(CSV_SCENARIO, "scenario.toml", "base", &opts).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_mutation_is_refused_with_one_line_naming_file_line_and_key() {
    let (generated, listed) = corpus();
    assert!(
        generated.len() >= 500,
        "{} generated cases",
        generated.len()
    );
    let dir = temp_dir("lib");
    std::fs::write(dir.join("two.urdf"), two_joint_urdf()).unwrap();
    std::fs::write(dir.join("law.csv"), BASE_CSV).unwrap();
    let problems: Vec<String> = generated
        .iter()
        .chain(&listed)
        .filter_map(|c| match load(c, &dir) {
            Some(msg) => message_problem(c, &msg),
            None => Some(format!("{}: accepted", c.what)),
        })
        .collect();
    assert!(
        problems.is_empty(),
        "{} of {} cases:\n{}",
        problems.len(),
        generated.len() + listed.len(),
        problems.join("\n")
    );
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!(
        "bad input corpus: {} generated + {} listed cases refused",
        generated.len(),
        listed.len()
    );
}

#[test]
fn the_binary_exits_2_with_one_line_on_a_sample_of_the_corpus() {
    let (generated, listed) = corpus();
    let dir = temp_dir("cli");
    let sample: Vec<&Case> = generated.iter().step_by(7).chain(&listed).collect();
    for (i, c) in sample.iter().enumerate() {
        run_cli(c, &dir.join(i.to_string()));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_cli_flags_exit_2_with_one_line() {
    use crate::cli::assert_bad_input;
    let dir = temp_dir("flags");
    let urdf = dir.join("robot.urdf");
    std::fs::write(&urdf, BASE_URDF).unwrap();
    let u = urdf.to_str().unwrap();
    let q = ["--q", "0,0,0,0,0,0"];
    let kin = |extra: &[&str]| -> Vec<String> {
        let mut v = vec!["kinematics".to_string(), "kr30-3".into()];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            kin(&["--q", "0,0,nan,0,0,0"]),
            "--q: value 3 'nan' is not a finite",
        ),
        (
            kin(&["--q", "0,0,inf,0,0,0"]),
            "--q: value 3 'inf' is not a finite",
        ),
        (kin(&["--q", "0,0,0,0,0,0,0"]), "--q: expected 6 values"),
        (kin(&["--q", "0,0,0,0,0"]), "--q: expected 6 values"),
        (
            kin(&[q[0], q[1], "--qd", "0,0,0,0,0,x"]),
            "--qd: value 6 'x'",
        ),
        (
            kin(&[q[0], q[1], "--tool", "0,0,inf"]),
            "--tool: value 3 'inf'",
        ),
        (
            kin(&[q[0], q[1], "--tool", "0,0,1,2"]),
            "--tool: expected 3 or 6 values",
        ),
        (kin(&[q[0], q[1], "--tool", "0,0,1e308"]), "--tool"),
        (
            kin(&[q[0], q[1], "--lock", "a5=100"]),
            "joint 'a5': locked at 100 outside",
        ),
        (
            kin(&[q[0], q[1], "--lock", "a4=nan"]),
            "--lock: value 1 'nan'",
        ),
        (
            vec![
                "robot".into(),
                "show".into(),
                u.into(),
                "--lock".into(),
                "j2=5".into(),
            ],
            "robot.urdf:14: joint 'j2': locked at 5 outside",
        ),
    ];
    // Issue 15: base links, mimic joints, the default tip of a chain that is too long.
    let mimic = crate::common::data("irb5400_mimic.urdf");
    let floating = crate::common::data("floating_base_kr30_3.urdf");
    let (mimic, floating) = (mimic.to_str().unwrap(), floating.to_str().unwrap());
    let long = dir.join("torso.urdf");
    let mut links = String::from("<link name='l0'/>");
    let mut joints = String::new();
    for i in 1..=9 {
        links.push_str(&format!("<link name='l{i}'/>"));
        joints.push_str(&format!(
            "<joint name='j{i}' type='revolute'><parent link='l{}'/><child link='l{i}'/>\
             <axis xyz='0 0 1'/><limit lower='-1' upper='1' effort='0' velocity='1'/></joint>",
            i - 1
        ));
    }
    std::fs::write(&long, format!("<robot name='t'>{links}{joints}</robot>")).unwrap();
    let show = |extra: &[&str]| -> Vec<String> {
        let mut v = vec!["robot".to_string(), "show".into()];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let dh = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("crates/pursuit-core/robots/kr30-3-dh-standard.toml");
    let mut cases = cases;
    cases.extend([
        (
            show(&[floating, "--base", "nowhere"]),
            "unknown link 'nowhere'",
        ),
        (
            show(&["kr30-3", "--base", "link_3", "--tip", "link_1"]),
            "tip 'link_1' is not below the base link 'link_3'",
        ),
        (
            show(&[mimic, "--lock", "joint5b=0.1"]),
            "joint 'joint5b': is a mimic joint of 'joint5': lock 'joint5' instead",
        ),
        (
            show(&[mimic, "--lock", "joint5=3"]),
            "joint 'joint5': locked at 3 outside its limits",
        ),
        (
            show(&[floating, "--lock", "world-base=0"]),
            "joint 'world-base': is a floating or planar joint, held at its origin",
        ),
        (
            show(&[long.to_str().unwrap()]),
            "every chain from 'l0' has more than 7 movable joints (the chain to 'l9' has 9)",
        ),
        (
            show(&[dh.to_str().unwrap(), "--base", "frame_2"]),
            "a DH table's chain always starts at frame_0",
        ),
    ]);
    let scenario =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/scenarios/rsi_kr30.toml");
    let rsi = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = ["rsi", "--listen", "127.0.0.1:0", "--robot", "kr30-3"]
            .map(String::from)
            .to_vec();
        v.push("--scenario".into());
        v.push(scenario.to_str().unwrap().into());
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    cases.extend([
        (rsi(&["--stop-decel", "1e308"]), "--stop-decel: must be in"),
        (rsi(&["--stop-decel", "NaN"]), "--stop-decel: must be in"),
        (
            rsi(&["--window-deg", "1,2,3"]),
            "--window-deg: expected 1 or 6 values",
        ),
        (rsi(&["--window-deg", "inf"]), "--window-deg: value 1 'inf'"),
    ]);
    for (args, needle) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_bad_input(&args, needle);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn outputs_never_carry_inf_or_nan() {
    // The RSI soak scenario shortened: a discrete 6-D pose task (where row 0 had sigma_min =
    // inf and e_rot could be NaN).
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/scenarios/rsi_kr30_soak.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text
        .lines()
        .map(|l| {
            if l.starts_with("duration") {
                "duration = 0.5"
            } else {
                l
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let opts = LoadOptions {
        base_dir: path.parent().unwrap().to_path_buf(),
    };
    let scenario = Scenario::from_str(&text, "soak.toml", "soak", &opts).unwrap();
    let dir = temp_dir("outputs");
    let summary = pursuit_sim::output::run_to_dir(&scenario, &dir).unwrap();
    assert!(!summary.diverged, "{summary:?}");
    let trace = std::fs::read_to_string(dir.join("trace.csv")).unwrap();
    let header: Vec<&str> = trace.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    for (i, row) in trace.lines().skip(1).enumerate() {
        for cell in row.split(',') {
            let lower = cell.to_ascii_lowercase();
            assert!(
                !lower.contains("inf") && !lower.contains("nan"),
                "row {i}: {row}"
            );
        }
        let cells: Vec<&str> = row.split(',').collect();
        // σ_min is undefined before the first tick (an empty cell), then a number; e_rot
        // is always a number.
        assert_eq!(cells[col("sigma_min")].is_empty(), i == 0, "row {i}: {row}");
        cells[col("e_rot")].parse::<f64>().unwrap();
    }
    let json = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    for key in [
        "final_error_m",
        "min_singular_value",
        "lambda_used_min",
        "lambda_used_max",
        "orientation_final_error_rad",
        "max_joint_speed",
    ] {
        assert!(
            v[key].as_f64().is_some_and(f64::is_finite),
            "{key}: {}",
            v[key]
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
