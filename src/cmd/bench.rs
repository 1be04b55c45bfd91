//! `pursuit bench`: median time per FK + J + J̇ of the tool point and per controller tick (and
//! per stage of the tick) on seeded random configurations; `--ticks N --stage S` runs N calls of
//! one stage untimed, for an instruction count by callgrind (`scripts/tick-instructions.sh`).

use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use clap::{Args, ValueEnum};
use nalgebra::{Rotation3, Vector3};
use pursuit_core::control::controller::{accelerate, ControllerState, Shaping};
use pursuit_core::control::controller::{
    ControllerParams, ProgramState, PursuitController, TickInput,
};
use pursuit_core::control::lambda::LambdaTuner;
use pursuit_core::control::law::{prepare, LawInput, Task};
use pursuit_core::{forward_kinematics, kinematics, Data, Model, TargetState};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::RobotArgs;

#[derive(Args)]
pub struct BenchArgs {
    #[command(flatten)]
    robot: RobotArgs,
    /// Calls per timed batch.
    #[arg(long, default_value_t = 1000)]
    batch: usize,
    /// Number of batches (total calls = batch × batches, at least 1e5 by default).
    #[arg(long, default_value_t = 200)]
    batches: usize,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Run this many calls of `--stage` untimed and print nothing else (for an external
    /// instruction count: `scripts/tick-instructions.sh`).
    #[arg(long, value_name = "N")]
    ticks: Option<usize>,
    /// The stage `--ticks` runs.
    #[arg(long, value_enum, default_value_t = Stage::Tick)]
    stage: Stage,
}

/// The stages of a tick, each timed cumulatively (a stage includes the ones before it, so that
/// each runs on the inputs the real tick gives it; the cost of a stage is the difference).
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum, Debug)]
pub enum Stage {
    /// Nothing per call but the loop and the input selection (the floor to subtract).
    Empty,
    /// FK + J + J̇ of the tool point (and the tool twist).
    Kinematics,
    /// The law's first half: kinematics, errors, feed-forward, J̇q̇.
    Prepare,
    /// + the λ tuner.
    Tune,
    /// + the law's second half (the damped solve) without limits.
    Law,
    /// The whole controller tick (+ the joint limits, the program integrator).
    Tick,
}

impl Stage {
    const ALL: [Stage; 6] = [
        Stage::Empty,
        Stage::Kinematics,
        Stage::Prepare,
        Stage::Tune,
        Stage::Law,
        Stage::Tick,
    ];

    fn name(self) -> &'static str {
        match self {
            Stage::Empty => "empty",
            Stage::Kinematics => "kinematics",
            Stage::Prepare => "prepare",
            Stage::Tune => "tune",
            Stage::Law => "law",
            Stage::Tick => "tick",
        }
    }
}

/// The seeded inputs of the tick benchmark.
struct TickBench<'m> {
    ctrl: PursuitController<'m>,
    states: Vec<(Vec<f64>, Vec<f64>)>,
    targets: Vec<TargetState>,
    state: ControllerState,
}

impl TickBench<'_> {
    /// One call of `stage` on input `i`.
    fn call(&mut self, stage: Stage, i: usize) {
        let (q, qd) = &self.states[i % self.states.len()];
        let target = &self.targets[i % self.targets.len()];
        let ctrl = &self.ctrl;
        let st = &mut self.state;
        let law = &ctrl.params.law;
        let law_in = LawInput {
            q,
            qd,
            target,
            lambda: st.lambda.lambda,
        };
        let tuner = LambdaTuner {
            policy: ctrl.params.lambda,
        };
        match stage {
            Stage::Empty => {
                std::hint::black_box((q, qd, target));
            }
            Stage::Kinematics => {
                let r = kinematics(ctrl.model, &mut st.data, std::hint::black_box(q), qd);
                std::hint::black_box(r.is_ok());
            }
            Stage::Prepare => {
                let p = prepare(law, ctrl.model, &mut st.data, std::hint::black_box(&law_in));
                std::hint::black_box(p.ok());
            }
            Stage::Tune => {
                let p = prepare(law, ctrl.model, &mut st.data, std::hint::black_box(&law_in));
                if let Ok(p) = p {
                    let t = tuner.step(&mut st.lambda, &ctrl.tuner_input(&p), 0.004);
                    std::hint::black_box(t);
                }
            }
            Stage::Law => {
                let p = prepare(law, ctrl.model, &mut st.data, std::hint::black_box(&law_in));
                if let Ok(p) = p {
                    let t = tuner.step(&mut st.lambda, &ctrl.tuner_input(&p), 0.004);
                    let shaping = Shaping {
                        limits: None,
                        ramp: 1.0,
                    };
                    let o = accelerate(
                        law,
                        ctrl.model,
                        &st.data,
                        &mut st.law,
                        &p,
                        t.lambda,
                        shaping,
                    );
                    std::hint::black_box(o.ok());
                }
            }
            Stage::Tick => {
                // a tick at this state: the program where the joints are (in a run the
                // program follows the measured state within the drive's lag; left to
                // integrate over unrelated random inputs it winds into the joint limits)
                st.program = ProgramState::new(q, qd);
                let out = ctrl.step(st, &TickInput { q, qd, target }, 0.004);
                std::hint::black_box(out);
            }
        }
    }
}

/// The report of `pursuit bench --json` (through `serde_json::Value`: keys sorted).
#[derive(serde::Serialize)]
struct BenchReport<'a> {
    robot: &'a str,
    nq: usize,
    fk_j_jdot_ns: f64,
    tick_ns: f64,
    fk_j_jdot_solve_ns: Option<f64>,
    tick_task: &'static str,
    tick_limits: bool,
    stages_cumulative_ns: std::collections::BTreeMap<&'static str, f64>,
    stages_ns: std::collections::BTreeMap<&'static str, f64>,
    calls: usize,
}

/// Seeded random (q, q̇) within the joint limits (±π where unlimited), q̇ in ±1 rad/s.
pub fn random_states(model: &Model, count: usize, seed: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let q = model
                .joints()
                .iter()
                .map(|j| {
                    let pi = std::f64::consts::PI;
                    let [lo, hi] = j.position_limits.unwrap_or([-pi, pi]);
                    let (lo, hi) = (lo.max(-pi), hi.min(pi));
                    lo + (hi - lo) * rng.random::<f64>()
                })
                .collect();
            let qd = (0..model.nq())
                .map(|_| 2.0 * rng.random::<f64>() - 1.0)
                .collect();
            (q, qd)
        })
        .collect()
}

/// Median over batches of the mean ns per call of `f(i)`.
pub fn median_ns(batch: usize, batches: usize, mut f: impl FnMut(usize)) -> f64 {
    for i in 0..batch {
        f(i); // warm-up
    }
    let mut per_call: Vec<f64> = (0..batches)
        .map(|b| {
            let t = Instant::now();
            for i in 0..batch {
                f(b * batch + i);
            }
            t.elapsed().as_nanos() as f64 / batch as f64
        })
        .collect();
    per_call.sort_by(f64::total_cmp);
    per_call[per_call.len() / 2]
}

/// Targets near the tool at each state (moving, turning), for the tick benchmark.
fn targets_near_tool(
    model: &Model,
    data: &mut Data,
    states: &[(Vec<f64>, Vec<f64>)],
) -> Vec<TargetState> {
    states
        .iter()
        .map(|(q, qd)| {
            forward_kinematics(model, data, q).ok();
            let tool = data.world_from_tool();
            TargetState {
                position: tool.translation.vector + Vector3::new(0.05, -0.03, 0.02),
                velocity: Vector3::new(0.1 * qd[0], -0.2, 0.05),
                acceleration: Vector3::new(0.3, 0.0, -0.1),
                orientation: tool.rotation * Rotation3::from_euler_angles(0.05, -0.02, 0.03),
                angular_velocity: Vector3::new(0.0, 0.1, -0.1),
                angular_acceleration: Vector3::zeros(),
            }
        })
        .collect()
}

/// Like for like with Pinocchio's fused benchmark: FK + J + J̇, then q̈ = J⁻¹(a − J̇q̇) by a
/// 6×6 LU (square robots only).
fn lu_solve_ns(
    model: &Model,
    data: &mut Data,
    states: &[(Vec<f64>, Vec<f64>)],
    (batch, batches): (usize, usize),
) -> Option<f64> {
    (model.nq() == 6).then(|| {
        let a = nalgebra::Vector6::new(0.1, -0.2, 0.3, 0.0, 0.1, -0.1);
        median_ns(batch, batches, |i| {
            let (q, qd) = &states[i % states.len()];
            if kinematics(model, data, std::hint::black_box(q), qd).is_ok() {
                let (j, jd) = data.jacobian_buf();
                let j6 = j.fixed_columns::<6>(0).into_owned();
                let rhs = a - jd.fixed_columns::<6>(0) * nalgebra::Vector6::from_column_slice(qd);
                std::hint::black_box(j6.lu().solve(&rhs));
            }
        })
    })
}

/// What `pursuit bench` measured [ns per call].
struct Timings {
    fk_ns: f64,
    solve_ns: Option<f64>,
    /// Each stage from the same start state, cumulatively.
    stage_ns: Vec<(Stage, f64)>,
}

/// The figures, as JSON or as text.
fn print_timings(
    json_out: bool,
    model: &Model,
    params: &ControllerParams,
    t: &Timings,
    (batch, batches): (usize, usize),
) {
    let Timings {
        fk_ns,
        solve_ns,
        stage_ns,
    } = t;
    let ns_of = |s: Stage| stage_ns.iter().find(|(t, _)| *t == s).map_or(0.0, |x| x.1);
    let tick_ns = ns_of(Stage::Tick);
    let diff = |a: Stage, b: Stage| ns_of(b) - ns_of(a);
    let stages_delta = [
        ("kinematics", diff(Stage::Empty, Stage::Kinematics)),
        ("prepare_rest", diff(Stage::Kinematics, Stage::Prepare)),
        ("tune", diff(Stage::Prepare, Stage::Tune)),
        ("solve", diff(Stage::Tune, Stage::Law)),
        ("limits_integrate", diff(Stage::Law, Stage::Tick)),
    ];
    let calls = batch * batches;
    if json_out {
        println!(
            "{}",
            serde_json::to_value(BenchReport {
                robot: &model.name,
                nq: model.nq(),
                fk_j_jdot_ns: *fk_ns,
                tick_ns,
                fk_j_jdot_solve_ns: *solve_ns,
                tick_task: if params.law.task == Task::Pose {
                    "pose"
                } else {
                    "position"
                },
                tick_limits: params.limits.is_some(),
                stages_cumulative_ns: stage_ns.iter().map(|(s, ns)| (s.name(), *ns)).collect(),
                stages_ns: stages_delta.into_iter().collect(),
                calls,
            })
            .expect("the bench report serializes")
        );
    } else {
        println!(
            "{}: {} joints, {calls} calls per measurement",
            model.name,
            model.nq()
        );
        println!("  FK + J + J̇ of the tool point: {fk_ns:.1} ns (median of {batches} batches)");
        if let Some(ns) = solve_ns {
            println!("  FK + J + J̇ + 6×6 LU solve: {ns:.1} ns");
        }
        println!(
            "  controller tick ({:?} task, adaptive λ, limits): {tick_ns:.1} ns",
            params.law.task
        );
        for (s, ns) in stages_delta {
            println!("    {s}: {ns:.1} ns");
        }
    }
}

pub fn run(a: BenchArgs) -> Result<ExitCode> {
    let model = a.robot.load()?;
    let batch = a.batch.max(1);
    let batches = a.batches.max(1);
    let states = random_states(&model, 1024, 42);
    let mut data = Data::new(&model);
    // A full controller tick: FK + J + J̇ + λ tuning + solve + limits + program integration; a
    // pose task for robots with ≥ 6 joints, position task otherwise; adaptive λ, the model's
    // joint limits, targets near the tool.
    let params = tick_params(&model);
    let ctrl = PursuitController::new(&model, params);
    let targets = targets_near_tool(&model, &mut data, &states);
    let new_bench = |states: Vec<(Vec<f64>, Vec<f64>)>, targets: Vec<TargetState>| TickBench {
        ctrl,
        state: ctrl.init(&states[0].0, &states[0].1),
        states,
        targets,
    };
    if let Some(ticks) = a.ticks {
        let mut b = new_bench(states, targets);
        for i in 0..ticks {
            b.call(a.stage, i);
        }
        return Ok(ExitCode::SUCCESS);
    }
    let fk_ns = median_ns(batch, batches, |i| {
        let (q, qd) = &states[i % states.len()];
        let _ = std::hint::black_box(kinematics(&model, &mut data, std::hint::black_box(q), qd));
    });
    let solve_ns = lu_solve_ns(&model, &mut data, &states, (batch, batches));
    let mut stage_ns = Vec::new();
    for stage in Stage::ALL {
        let mut b = new_bench(states.clone(), targets.clone());
        stage_ns.push((stage, median_ns(batch, batches, |i| b.call(stage, i))));
    }
    let timings = Timings {
        fk_ns,
        solve_ns,
        stage_ns,
    };
    print_timings(a.json, &model, &params, &timings, (batch, batches));
    Ok(ExitCode::SUCCESS)
}

/// The controller configuration timed by `pursuit bench` (and the criterion bench).
pub fn tick_params(model: &Model) -> ControllerParams {
    ControllerParams::default_for(model)
}
