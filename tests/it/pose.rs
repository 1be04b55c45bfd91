//! Issue 5: 6-D pose pursuit, singularities, joint limits, redundancy.

use std::path::PathBuf;

use nalgebra::Vector3;
use proptest::prelude::*;
use pursuit_core::control::controller::{ControllerParams, PhiOn};
use pursuit_core::control::drive::DriveParams;
use pursuit_core::control::lambda::LambdaPolicy;
use pursuit_core::control::law::{LawParams, Task};
use pursuit_core::control::limits::JointLimits;
use pursuit_core::math::rpy_from_rotation;
use pursuit_core::{forward_kinematics, Data, Model};
use pursuit_sim::scenario::{Hold, LoadOptions, Mode, Scenario, TargetSource};
use pursuit_sim::sim::{run, Sample, TraceSink};
use pursuit_sim::target_law::TargetLaw;

use crate::common::{data, example_robots};

fn example(name: &str) -> Scenario {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("examples/scenarios")
        .join(name);
    Scenario::from_file(&p).unwrap_or_else(|e| panic!("{e}"))
}

/// Keeps every trace row.
struct Rows(Vec<Sample>);

impl TraceSink for Rows {
    fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        self.0.push(*s);
        Ok(())
    }
}

/// With ideal drives, fixed λ and a reachable moving target, the 6-D pose error converges to
/// < 1e-6 (m, rad) on every example robot (position error for the 3-axis transport model).
#[test]
fn pose_error_converges_on_every_example_robot() {
    for model in example_robots() {
        let n = model.nq();
        // comfortable configurations, away from singularities and limits
        let q_nom: Vec<f64> = match n {
            3 => vec![0.3, -1.4, 1.6],
            7 => vec![0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785],
            _ if model.name.contains("kr30") => vec![0.3, -1.4, 1.6, 0.4, 0.7, -0.3],
            _ => vec![0.3, -1.2, 1.5, -1.0, -1.2, 0.2],
        };
        let mut d = Data::new(&model);
        forward_kinematics(&model, &mut d, &q_nom).unwrap();
        let p = d.tool_position();
        let rpy = rpy_from_rotation(&d.world_from_tool().rotation);
        let pose = n >= 6;
        let robot = match model.source.strip_prefix("preset:") {
            Some(preset) => format!("preset = \"{preset}\""),
            None => format!("urdf = {:?}\ntip = {:?}", model.source, model.tip_link),
        };
        let rpy_line = if pose {
            format!(
                "rpy = [\"{:?}\", \"{:?} + 0.05*sin(0.6*t)\", \"{:?} + 0.04*t\"]",
                rpy[0], rpy[1], rpy[2]
            )
        } else {
            String::new()
        };
        let text = format!(
            r#"
[robot]
{robot}
[target]
position = ["{:?} + 0.03*sin(0.8*t)", "{:?} + 0.02*t", "{:?}"]
{rpy_line}
[initial]
offset = [0.02, -0.03, 0.02]
{}
guess = {q_nom:?}
[controller]
lambda = {{ mode = "fixed", value = 10.0 }}
[drive]
model = "ideal"
[sim]
duration = 4.0
step = 0.001
"#,
            p.x,
            p.y,
            p.z,
            if pose {
                "rpy_offset = [0.1, -0.08, 0.12]"
            } else {
                ""
            },
        );
        let sc = Scenario::from_str(
            &text,
            "pose.toml",
            "pose",
            &LoadOptions { base_dir: data("") },
        )
        .unwrap_or_else(|e| panic!("{}: {e}\n{text}", model.name));
        assert_eq!(sc.controller.law.task == Task::Pose, pose);
        let s = run(&sc, &mut pursuit_sim::sim::NoTrace).unwrap();
        assert!(!s.diverged, "{}: {:?}", model.name, s.diverged_reason);
        assert!(
            s.final_error_m < 1e-6,
            "{}: position error {}",
            model.name,
            s.final_error_m
        );
        if pose {
            let r = s.orientation_final_error_rad.unwrap();
            assert!(r < 1e-6, "{}: orientation error {r}", model.name);
        }
        assert_eq!(s.limit_violations, 0, "{}", model.name);
    }
}

/// Through the wrist singularity (A5 → 0): q̈ stays finite, within the acceleration limits, and
/// changes by at most 5 rad/s² (a quarter of the largest acceleration limit) from one 4 ms tick
/// to the next (after the start transient).
#[test]
fn wrist_singularity_is_passed_smoothly() {
    let sc = example("kr30_wrist_singularity.toml");
    let accel: Vec<f64> = sc
        .model
        .joints()
        .iter()
        .map(|j| j.max_acceleration.unwrap())
        .collect();
    let mut rows = Rows(Vec::new());
    let s = run(&sc, &mut rows).unwrap();
    assert!(!s.diverged, "{:?}", s.diverged_reason);
    assert!(
        s.min_singular_value < 0.01,
        "the path must come close to the singularity: σ_min {}",
        s.min_singular_value
    );
    assert_eq!(s.limit_violations, 0);
    let n = sc.model.nq();
    let mut worst_step: f64 = 0.0;
    for (a, b) in rows.0.iter().zip(rows.0.iter().skip(1)) {
        for (i, accel_i) in accel.iter().enumerate().take(n) {
            assert!(b.qdd[i].is_finite());
            assert!(
                b.qdd[i].abs() <= accel_i * (1.0 + 1e-9),
                "joint {i} at t = {}: q̈ = {}",
                b.t,
                b.qdd[i]
            );
            if a.t >= 0.1 {
                worst_step = worst_step.max((b.qdd[i] - a.qdd[i]).abs());
            }
        }
    }
    assert!(
        worst_step <= 5.0,
        "largest q̈ step between ticks {worst_step} rad/s²"
    );
    assert!(
        s.final_error_m < 1e-3 && s.orientation_final_error_rad.unwrap() < 1e-3,
        "recovers after the pass"
    );
}

/// A target that leaves the workspace: the tool follows to the boundary and ends at rest inside
/// the joint limits.
#[test]
fn out_of_reach_target_ends_at_rest_inside_limits() {
    let sc = example("kr30_out_of_reach.toml");
    let mut rows = Rows(Vec::new());
    let s = run(&sc, &mut rows).unwrap();
    assert_eq!(s.limit_violations, 0);
    assert!(s
        .diverged_reason
        .as_deref()
        .is_none_or(|r| !r.contains("non-finite")));
    let last = rows.0.last().unwrap();
    let n = sc.model.nq();
    for (i, j) in sc.model.joints().iter().enumerate() {
        let [lo, hi] = j.position_limits.unwrap();
        assert!(last.q[i] > lo && last.q[i] < hi);
    }
    let speed = last.qd[..n].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(
        speed < 0.02,
        "not at rest at the end: max joint speed {speed} rad/s"
    );
    assert!(last.e_norm > 1.0, "the target really is out of reach");
}

/// The example scenarios of issue 5 run clean.
#[test]
fn pose_examples_track() {
    for (name, pos_tol, rot_tol) in [
        ("kr30_conveyor_pose.toml", 5e-3, 5e-3),
        ("panda_pose.toml", 1e-4, 1e-4),
    ] {
        let sc = example(name);
        let s = run(&sc, &mut pursuit_sim::sim::NoTrace).unwrap();
        assert!(!s.diverged, "{name}: {:?}", s.diverged_reason);
        assert!(s.final_error_m < pos_tol, "{name}: {}", s.final_error_m);
        assert!(s.orientation_final_error_rad.unwrap() < rot_tol, "{name}");
        assert_eq!(s.limit_violations, 0, "{name}");
    }
}

fn short_run(
    model: &Model,
    q0: Vec<f64>,
    target: [String; 3],
    rpy: Option<[String; 3]>,
    lambda: f64,
) -> pursuit_sim::sim::Summary {
    let law = TargetLaw::from_expressions(&target, rpy.as_ref()).unwrap();
    let task = if law.has_orientation() {
        Task::Pose
    } else {
        Task::Position
    };
    let mut limits = JointLimits::from_model(model);
    for a in limits.acceleration.iter_mut() {
        *a = 10.0;
    }
    let model = model
        .clone()
        .with_joint_limits(|_, j| j.max_acceleration = Some(10.0));
    let n = model.nq();
    let sc = Scenario {
        name: "prop".into(),
        target: TargetSource::Law(law),
        measured: None,
        rms_from: None,
        lambda_bounds: None,
        qd0: vec![0.0; n],
        q0,
        controller: ControllerParams {
            law: LawParams {
                task,
                ..LawParams::default()
            },
            lambda: LambdaPolicy::Fixed(lambda),
            phi_on: PhiOn::Twist {
                angular_weight: 0.2,
            },
            limits: Some(limits),
            lookahead: 0.0,
            ramp: 0.0,
        },
        drive: DriveParams::servo2_uniform(0.018, 0.55).unwrap(),
        drive_compensation: None,
        mode: Mode::Discrete {
            period: 0.004,
            delay: 1,
            hold: Hold::Position,
            velocity: Default::default(),
        },
        duration: 0.3,
        step: 0.001,
        trace_every: 0.01,
        settle_threshold: 0.01,
        model,
    };
    run(&sc, &mut pursuit_sim::sim::NoTrace).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, ..ProptestConfig::default() })]

    /// Thousands of short runs from random start configurations towards random (often
    /// unreachable) moving targets: never a non-finite value, never a program beyond the limits.
    #[test]
    fn random_runs_stay_finite_and_within_limits(
        robot in 0usize..3,
        unit in prop::collection::vec(0.02f64..0.98, 7),
        goal in prop::collection::vec(-2.5f64..2.5, 3),
        vel in prop::collection::vec(-1.0f64..1.0, 3),
        rpy in prop::collection::vec(-3.0f64..3.0, 3),
        lambda in 3.0f64..25.0,
    ) {
        let models = example_robots();
        let model = &models[[0usize, 1, 3][robot]];
        let q0: Vec<f64> = model.joints().iter().zip(&unit).map(|(j, u)| {
            let [lo, hi] = j.position_limits.unwrap_or([-3.0, 3.0]);
            lo + (hi - lo) * u
        }).collect();
        let target = [
            format!("{} + {}*t", goal[0], vel[0]),
            format!("{} + {}*t", goal[1], vel[1]),
            format!("{} + {}*sin(3*t)", goal[2].abs() * 0.6, vel[2]),
        ];
        let rpy = (model.nq() >= 6).then(|| [format!("{}", rpy[0]), format!("{} + 0.5*t", rpy[1]), format!("{}", rpy[2])]);
        let s = short_run(model, q0, target, rpy, lambda);
        prop_assert!(s.diverged_reason.as_deref().is_none_or(|r| !r.contains("non-finite") && !r.contains("fault")), "{:?}", s.diverged_reason);
        prop_assert_eq!(s.limit_violations, 0);
        prop_assert!(s.max_joint_accel.is_finite());
    }
}

#[test]
fn limits_keys_override_the_model() {
    let text = r#"
[robot]
preset = "kr30-3-transport"
[target]
position = ["1.2", "0.3", "0.8"]
[limits]
speed = [0.5, 0.5, 0.5]
accel = [2.0, 2.0, 2.0]
position = [[-1.0, 1.0], [-2.0, 0.5], [-1.5, 2.5]]
"#;
    let sc = Scenario::from_str(text, "l.toml", "l", &LoadOptions { base_dir: data("") }).unwrap();
    let j = &sc.model.joints()[1];
    assert_eq!(
        (j.max_velocity, j.max_acceleration, j.position_limits),
        (Some(0.5), Some(2.0), Some([-2.0, 0.5]))
    );
    let s = run(&sc, &mut pursuit_sim::sim::NoTrace).unwrap();
    assert!(s.max_joint_accel <= 2.0 + 1e-9 && s.limit_violations == 0);
    let _ = Vector3::<f64>::zeros();
}

/// Issue 15: in a position task on a six- or seven-axis arm the wrist holds its posture first
/// (`Nullspace::wrist_first`, a task-priority solve in the null space): on moving targets
/// (≈ 0.15–0.3 m/s, from a start offset) the wrist joints stay within 1°, where the plain
/// null-space posture term let them move 7–18°, and the tracking is that of the plain solve.
#[test]
fn a_position_task_moves_the_arm_not_the_wrist() {
    let opts = LoadOptions {
        base_dir: PathBuf::from(env!("CARGO_MANIFEST_DIR")),
    };
    let cases = [
        (
            "kr30-3",
            "preset = \"kr30-3\"",
            "[\"0.25*sin(0.5*t) + 1.25\", \"-0.3*t + 1.5\", \"0.3\"]",
            "offset = [0.0, 0.0, 0.1]",
            6.0,
        ),
        (
            "ur5",
            "urdf = \"tests/data/pinocchio/ur5_robot.urdf\"",
            "[\"0.4 + 0.1*sin(0.8*t)\", \"0.15*t - 0.3\", \"0.4 + 0.05*cos(t)\"]",
            "offset = [0.05, -0.03, 0.05]\nguess = [0.0, -1.2, 1.5, -1.9, -1.57, 0.0]",
            4.0,
        ),
        (
            "panda",
            "urdf = \"tests/data/pinocchio/panda.urdf\"\ntip = \"panda_hand_tcp\"",
            "[\"0.45 + 0.08*cos(0.7*t)\", \"0.3*t - 0.3\", \"0.35 + 0.05*sin(1.4*t)\"]",
            "offset = [0.03, -0.02, 0.05]\nguess = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785]",
            2.0,
        ),
    ];
    for (name, robot, position, initial, duration) in cases {
        let text = format!(
            "[robot]\n{robot}\n[target]\nposition = {position}\n[initial]\n{initial}\n\
             [controller]\nxi = 0.8\nperiod = 0.002\nlambda = {{ mode = \"fixed\", value = 10.0 }}\n\
             [drive]\nmodel = \"servo2\"\nT = 0.012\nzeta = 0.7\n\
             [sim]\nduration = {duration}\nstep = 0.0005\n"
        );
        let mut outcome = Vec::new();
        for wrist_first in [true, false] {
            let mut s = Scenario::from_str(&text, "wrist.toml", name, &opts).unwrap();
            let n = s.model.nq();
            s.controller.law.nullspace.wrist_first = wrist_first;
            let mut rows = Rows(Vec::new());
            let summary = run(&s, &mut rows).unwrap();
            let range = |i: usize| {
                let v = rows.0.iter().map(|r| r.q[i]);
                (v.clone().fold(f64::MIN, f64::max) - v.fold(f64::MAX, f64::min)).to_degrees()
            };
            let wrist: Vec<f64> = (n - 3..n).map(range).collect();
            outcome.push((summary, wrist));
        }
        let ((on, w_on), (off, w_off)) = (&outcome[0], &outcome[1]);
        let rms = |s: &pursuit_sim::sim::Summary| s.rms_error_after_settle_m.unwrap();
        println!(
            "{name}: wrist range (deg) wrist-first {w_on:.2?}, plain {w_off:.2?}; rms after \
             settling {:.4} / {:.4} mm, final |e| {:.2e} / {:.2e} m",
            rms(on) * 1e3,
            rms(off) * 1e3,
            on.final_error_m,
            off.final_error_m
        );
        assert!(
            w_on.iter().all(|w| *w < 1.0),
            "{name}: wrist moved {w_on:?}"
        );
        assert!(
            w_off.iter().fold(0.0f64, |a, b| a.max(*b)) > 5.0,
            "{name}: {w_off:?}"
        );
        // The same tracking: the correction moves only in the null space of the task.
        assert!(
            rms(on) < 1.02 * rms(off) && on.final_error_m < 1e-3,
            "{name}: {on:?} against {off:?}"
        );
    }
}
