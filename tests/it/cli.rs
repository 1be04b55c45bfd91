//! The `pursuit` binary: outputs and error handling (one line, exit code 2, no panic).

use std::process::{Command, Output};

use crate::common::{bin, data};

pub fn pursuit(args: &[&str]) -> Output {
    Command::new(bin())
        .args(args)
        .output()
        .expect("runs pursuit")
}

/// Assert a failure with exit code 2 and a single-line message containing `needle`.
pub fn assert_bad_input(args: &[&str], needle: &str) {
    let out = pursuit(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    assert_eq!(
        err.trim_end().lines().count(),
        1,
        "{args:?}: not one line: {err}"
    );
}

#[test]
fn kinematics_json_matches_the_library() {
    let ur5 = data("pinocchio/ur5_robot.urdf");
    let out = pursuit(&[
        "kinematics",
        ur5.to_str().unwrap(),
        "--tip",
        "tool0",
        "--q",
        "0.1,-0.2,0.3,-0.4,0.5,-0.6",
        "--qd",
        "1,0,0,0,0,-1",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["pose"].as_array().unwrap().len(), 4);
    assert_eq!(v["jacobian"].as_array().unwrap().len(), 6);
    assert_eq!(v["jacobian"][0].as_array().unwrap().len(), 6);
    assert_eq!(v["jacobian_dot"].as_array().unwrap().len(), 6);
    assert_eq!(v["pose"][3][3].as_f64(), Some(1.0));
}

#[test]
fn robot_show_lists_joints_and_limits() {
    let out = pursuit(&["robot", "show", "kr30-3"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in [
        "a1",
        "a6",
        "revolute",
        "-185.00 deg",
        "140.00 deg/s",
        "tool0",
    ] {
        assert!(text.contains(needle), "missing {needle}:\n{text}");
    }
    let out = pursuit(&["robot", "show", "kr30-3-transport"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("3 movable joints") && text.contains("locked at 0"),
        "{text}"
    );
}

/// Issue 15: a mimic chain and a floating base through the CLI; a default tip is told (in
/// `robot show`'s table, on stderr elsewhere).
#[test]
fn mimic_joints_base_links_and_the_default_tip_through_the_cli() {
    let mimic = data("irb5400_mimic.urdf");
    let out = pursuit(&["robot", "show", mimic.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for needle in [
        "(6 movable joints, 1 mimic joint)",
        "joint5b",
        "mimics joint5: q = -1 * q(joint5) + 0.15",
        "tip     tool0 (default: the link named 'tool0'",
    ] {
        assert!(text.contains(needle), "missing {needle}:\n{text}");
    }
    let out = pursuit(&[
        "kinematics",
        mimic.to_str().unwrap(),
        "--q",
        "0.1,0.2,0.3,0.4,0.5,0.6",
        "--json",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.starts_with("tip: tool0 (default: "), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["jacobian"][0].as_array().unwrap().len(), 6);
    let floating = data("floating_base_kr30_3.urdf");
    let out = pursuit(&[
        "robot",
        "show",
        floating.to_str().unwrap(),
        "--base",
        "base_link",
        "--tip",
        "tool0",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    assert!(
        text.contains("chain   base_link -> tool0  (6 movable joints)"),
        "{text}"
    );
    assert!(
        !text.contains("tip     "),
        "a given tip is not told: {text}"
    );
}

#[test]
fn bad_robot_inputs_give_one_line_and_exit_2() {
    let dir = std::env::temp_dir().join(format!("pursuit-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad_urdf = dir.join("bad.urdf");
    std::fs::write(
        &bad_urdf,
        "<robot name='r'><link name='a'/><joint name='j' type='revolute'>",
    )
    .unwrap();
    let bad_toml = dir.join("bad.toml");
    std::fs::write(
        &bad_toml,
        "convention = \"standard\"\n[[joint]]\nname = \"a1\"\nalpha = [1]\n",
    )
    .unwrap();
    let (bu, bt) = (bad_urdf.to_str().unwrap(), bad_toml.to_str().unwrap());
    assert_bad_input(&["robot", "show", "kr99"], "unknown robot 'kr99'");
    assert_bad_input(&["robot", "show", bu], "bad.urdf:1: malformed URDF");
    assert_bad_input(&["robot", "show", bt], "bad.toml:4:");
    assert_bad_input(
        &["robot", "show", "/nonexistent/x.urdf"],
        "/nonexistent/x.urdf: cannot read",
    );
    assert_bad_input(
        &["kinematics", "kr30-3", "--q", "0,0,0"],
        "--q: expected 6 values",
    );
    assert_bad_input(
        &["kinematics", "kr30-3", "--q", "0,0,nan,0,0,0"],
        "not a finite number",
    );
    assert_bad_input(
        &["kinematics", "kr30-3", "--q", "0,0,x,0,0,0"],
        "value 3 'x' is not a number",
    );
    assert_bad_input(
        &["robot", "show", "kr30-3", "--tip", "link_9"],
        "unknown link 'link_9'",
    );
    assert_bad_input(
        &["robot", "show", "kr30-3", "--lock", "a9=0"],
        "joint 'a9' is not on the chain",
    );
}

/// A closed pipe (`pursuit robot show F | head -1`, `... --json | true`) ends the command
/// quietly: no panic, no exit code 101.
#[cfg(unix)]
#[test]
fn a_closed_pipe_is_a_quiet_exit() {
    use std::io::Read;
    use std::process::Stdio;
    let ur5 = data("pinocchio/ur5_robot.urdf");
    let cases: [Vec<&str>; 3] = [
        vec!["robot", "show", ur5.to_str().unwrap()],
        vec!["kinematics", "kr30-3", "--q", "0,0,0,0,0,0", "--json"],
        vec!["tune", "--T", "0.018", "--zeta", "0.55", "--json"],
    ];
    for args in &cases {
        let mut child = Command::new(bin())
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Close the reading end at once, as `| true` does.
        drop(child.stdout.take());
        let mut err = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut err)
            .unwrap();
        let status = child.wait().unwrap();
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{args:?}: {err}"
        );
        assert_ne!(status.code(), Some(101), "{args:?}: {err}");
    }
}

/// `--lock`: a joint locked twice, a fixed joint, a value beyond the limits: one line naming the
/// joint and the fix.
#[test]
fn bad_locks_name_the_joint_and_the_fix() {
    let ur5 = data("pinocchio/ur5_robot.urdf");
    let ur5 = ur5.to_str().unwrap();
    assert_bad_input(
        &[
            "robot", "show", "kr30-3", "--lock", "a4=0.1", "--lock", "a4=0.2",
        ],
        "joint 'a4': locked twice",
    );
    assert_bad_input(
        &[
            "robot",
            "show",
            ur5,
            "--tip",
            "tool0",
            "--lock",
            "wrist_3_link-tool0_fixed_joint=0",
        ],
        "is a fixed joint: there is nothing to lock",
    );
    assert_bad_input(
        &["robot", "show", "kr30-3", "--lock", "a4=10"],
        "joint 'a4': locked at 10 outside its limits",
    );
}

/// A `<limit>` without `velocity` names the joint and the line; a `.xacro` path says to expand it.
#[test]
fn urdf_limit_without_velocity_and_xacro_are_explained() {
    let dir = std::env::temp_dir().join(format!("pursuit-urdfmsg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let urdf = dir.join("novel.urdf");
    std::fs::write(
        &urdf,
        "<?xml version=\"1.0\"?>\n<robot name=\"r\">\n<link name=\"a\"/><link name=\"b\"/>\n\
         <joint name=\"j1\" type=\"revolute\"><parent link=\"a\"/><child link=\"b\"/>\
         <axis xyz=\"0 0 1\"/><limit lower=\"-1\" upper=\"1\" effort=\"1\"/></joint>\n</robot>\n",
    )
    .unwrap();
    let p = urdf.to_str().unwrap().to_string();
    assert_bad_input(
        &["robot", "show", &p],
        &format!("{p}:4: malformed URDF: joint 'j1': <limit> has no velocity="),
    );
    let xacro = dir.join("arm.urdf.xacro");
    std::fs::write(&xacro, "<robot/>").unwrap();
    assert_bad_input(
        &["robot", "show", xacro.to_str().unwrap()],
        "a xacro file: expand it to URDF first",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Argument errors found by clap (type, range, unknown or missing arguments) are one line with
/// exit 2 like every other bad input; the range checks are clap value parsers.
#[test]
fn argument_errors_from_clap_are_one_line() {
    assert_bad_input(
        &["rsi-sim", "--max-late", "0"],
        "invalid value '0' for '--max-late <MAX_LATE>': 0 is not in 1..",
    );
    assert_bad_input(
        &["rsi-sim", "--reply-timeout-ms", "70000", "--lockstep"],
        "'--reply-timeout-ms <MS>': 70000 is not in 1..=60000",
    );
    assert_bad_input(
        &["sweep", "x.toml", "--threads", "0"],
        "'--threads <N>': 0 is not in 1..",
    );
    assert_bad_input(
        &["rt-check", "--reply-us", "nan"],
        "'--reply-us <REPLY_US>': must be >= 0 and finite, got NaN",
    );
    assert_bad_input(
        &["live", "--listen", "127.0.0.1:0", "--rt-priority", "100"],
        "'--rt-priority <1-99>': 100 is not in 1..=99",
    );
    assert_bad_input(&["rsi-sim", "--cycle-ms", "x"], "invalid value 'x'");
    // The simulated drives within the scenario's ranges (10 integration steps at least: RK4
    // is inaccurate below, unstable below a third of a step).
    let sim = ["rsi-sim", "--connect", "127.0.0.1:9", "--robot", "kr30-3"];
    assert_bad_input(
        &[&sim[..], &["--T", "0.001"]].concat(),
        "--T: 0.001 s is outside [0.002, 10] s (0: ideal drives",
    );
    assert_bad_input(
        &[&sim[..], &["--T", "1e9"]].concat(),
        "--T: 1e9 s is outside",
    );
    assert_bad_input(
        &[&sim[..], &["--zeta", "11"]].concat(),
        "--zeta: 11 is above 10",
    );
    assert_bad_input(
        &["run"],
        "the following required arguments were not provided: <SCENARIO>",
    );
    assert_bad_input(
        &["paper", "--outt", "x"],
        "unexpected argument '--outt' found tip: a similar argument exists: '--out'",
    );
    assert_bad_input(&["bogus"], "unrecognized subcommand 'bogus'");
}

/// `pursuit bench --json` on both input sets: the report names its inputs and every stage;
/// `--ticks` runs one stage on the regular set (the instruction-count path); a count of 0 is
/// exit 2. No timing is asserted.
#[test]
fn bench_reports_both_input_sets_and_every_stage() {
    for inputs in ["random", "regular"] {
        let out = pursuit(&[
            "bench",
            "kr30-3",
            "--inputs",
            inputs,
            "--json",
            "--batch",
            "20",
            "--batches",
            "3",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["tick_inputs"], inputs);
        assert_eq!(v["tick_task"], "pose");
        assert!(v["instructions"].is_null(), "not requested");
        for stage in [
            "kinematics",
            "prepare_rest",
            "tune",
            "solve",
            "limits_integrate",
        ] {
            assert!(v["stages_ns"][stage].is_number(), "{stage}: {v}");
        }
        assert!(v["tick_ns"].as_f64().unwrap() > 0.0);
    }
    let out = pursuit(&[
        "bench", "kr30-3", "--inputs", "regular", "--ticks", "50", "--stage", "tick",
    ]);
    assert!(out.status.success());
    assert!(out.stdout.is_empty(), "--ticks prints nothing");
    // A count of 0 is an error, not a silent 1.
    for flag in ["--batch", "--batches", "--instructions"] {
        assert_bad_input(
            &["bench", "kr30-3", flag, "0"],
            "must be an integer ≥ 1, got '0'",
        );
    }
}
