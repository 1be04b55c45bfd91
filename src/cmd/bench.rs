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
    /// Calls per timed batch (at least 1).
    #[arg(long, default_value_t = 1000, value_parser = at_least_one)]
    batch: usize,
    /// Number of batches (total calls = batch × batches, at least 1e5 by default; at least 1).
    #[arg(long, default_value_t = 200, value_parser = at_least_one)]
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
    /// The inputs the tick stages run on.
    #[arg(long, value_enum, default_value_t = Inputs::Random)]
    inputs: Inputs,
    /// Also count the instructions per call of each stage by callgrind (valgrind on the PATH):
    /// this binary run with `--ticks N` and `--ticks 2N` per stage, the difference divided by
    /// N (the set-up cancels). Deterministic to a few instructions, unlike seconds. At least 1.
    #[arg(long, value_name = "N", value_parser = at_least_one)]
    instructions: Option<usize>,
}

/// A count flag's parser: an integer ≥ 1 (0 would be silently meaningless).
fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("must be an integer ≥ 1, got '{s}'")),
    }
}

/// The input sets of the tick benchmark (1 024 seeded configurations each, targets near the
/// tool).
#[derive(Clone, Copy, PartialEq, Eq, ValueEnum, Debug)]
pub enum Inputs {
    /// Configurations drawn uniformly within the joint limits: many are near a singularity or
    /// a joint limit (the law's spectral path, the limits' braking).
    Random,
    /// Random configurations whose tick is a regular tracking tick: q̇ within ±0.5 rad/s, the
    /// target 5 mm and ≈ 0.5° from the tool and moving with it, every singular value of the task
    /// Jacobian at least 0.1 (5 σ₀, the reach bound's σ_r / 3), no joint limit active (checked
    /// by running the tick: no saturation, damping 0, ρ = 1).
    Regular,
}

impl Inputs {
    /// The name `--inputs` takes (and the report's `tick_inputs`).
    fn name(self) -> &'static str {
        match self {
            Inputs::Random => "random",
            Inputs::Regular => "regular",
        }
    }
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
    /// The input set of the tick stages (`--inputs`).
    tick_inputs: &'static str,
    stages_cumulative_ns: std::collections::BTreeMap<&'static str, f64>,
    stages_ns: std::collections::BTreeMap<&'static str, f64>,
    calls: usize,
    /// Instructions per call (callgrind), with `--instructions`: the whole tick, each stage
    /// alone (as `stages_ns`) and cumulatively; `null` without valgrind.
    instructions: Option<Instructions>,
}

/// Instructions per call of the tick's stages (see [`BenchReport::instructions`]).
#[derive(serde::Serialize)]
struct Instructions {
    tick: i64,
    stages: std::collections::BTreeMap<&'static str, i64>,
    stages_cumulative: std::collections::BTreeMap<&'static str, i64>,
    /// Calls counted per stage (the difference of two runs).
    calls: usize,
    tool: String,
}

/// Joint states `(q, q̇)` of the tick benchmark.
type States = Vec<(Vec<f64>, Vec<f64>)>;

/// Instructions per call of each stage (cumulative) and the tool that counted them.
type StageCounts = (Vec<(Stage, i64)>, String);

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

/// `count` seeded inputs whose tick is a regular tracking tick (see [`Inputs::Regular`]).
fn regular_inputs(
    ctrl: &PursuitController,
    data: &mut Data,
    count: usize,
) -> Result<(States, Vec<TargetState>)> {
    let model = ctrl.model;
    let m = ctrl.params.law.task.rows();
    let (mut states, mut targets) = (Vec::new(), Vec::new());
    for seed in 43u64.. {
        if states.len() == count {
            break;
        }
        anyhow::ensure!(
            seed < 43 + 1000,
            "{}: too few regular configurations (found {} of {count})",
            model.name,
            states.len()
        );
        let mut candidates = random_states(model, 1024, seed);
        for (_, qd) in &mut candidates {
            qd.iter_mut().for_each(|v| *v *= 0.5);
        }
        let near = targets_tracked(model, data, &candidates)?;
        for (state, target) in candidates.into_iter().zip(near) {
            if states.len() == count {
                break;
            }
            let (q, qd) = (&state.0, &state.1);
            let mut st = ctrl.init(q, qd);
            let out = ctrl.step(
                &mut st,
                &TickInput {
                    q,
                    qd,
                    target: &target,
                },
                0.004,
            );
            let regular = out.saturation.is_none()
                && out
                    .law
                    .is_some_and(|l| l.damping == 0.0 && l.reach == 1.0 && l.sigma_min > 0.1);
            // σ_min of the tick is an estimate from above: checked by an SVD
            let regular = regular && {
                kinematics(model, data, q, qd)?;
                let (j, _) = data.jacobian_buf();
                let jm = j.rows(0, m).columns(0, model.nq()).into_owned();
                jm.singular_values().min() >= 0.1
            };
            if regular {
                states.push(state);
                targets.push(target);
            }
        }
    }
    Ok((states, targets))
}

/// Targets a tracking tick sees at each state: 5 mm and ≈ 0.5° from the tool, moving with it
/// (the tool's twist plus a few cm/s), accelerating moderately.
fn targets_tracked(
    model: &Model,
    data: &mut Data,
    states: &[(Vec<f64>, Vec<f64>)],
) -> Result<Vec<TargetState>> {
    states
        .iter()
        .map(|(q, qd)| {
            kinematics(model, data, q, qd)?;
            let tool = data.world_from_tool();
            let twist = *data.tool_twist();
            Ok(TargetState {
                position: tool.translation.vector + Vector3::new(0.004, -0.003, 0.002),
                velocity: twist.fixed_rows::<3>(0) + Vector3::new(0.02, -0.01, 0.01),
                acceleration: Vector3::new(0.3, 0.0, -0.1),
                orientation: tool.rotation * Rotation3::from_euler_angles(0.005, -0.004, 0.006),
                angular_velocity: twist.fixed_rows::<3>(3) + Vector3::new(0.0, 0.01, -0.01),
                angular_acceleration: Vector3::zeros(),
            })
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
    /// The input set of the stages.
    inputs: Inputs,
    /// Instructions per call of each stage (cumulative), if counted.
    instructions: Option<(StageCounts, usize)>,
}

/// The five stage increments from cumulative figures (`at(stage)`).
fn stage_deltas<T: Copy + std::ops::Sub<Output = T>>(
    at: impl Fn(Stage) -> T,
) -> [(&'static str, T); 5] {
    let diff = |a: Stage, b: Stage| at(b) - at(a);
    [
        ("kinematics", diff(Stage::Empty, Stage::Kinematics)),
        ("prepare_rest", diff(Stage::Kinematics, Stage::Prepare)),
        ("tune", diff(Stage::Prepare, Stage::Tune)),
        ("solve", diff(Stage::Tune, Stage::Law)),
        ("limits_integrate", diff(Stage::Law, Stage::Tick)),
    ]
}

/// Instructions of `n` calls of `stage` by callgrind on this binary (the whole process).
fn callgrind_count(a: &BenchArgs, stage: Stage, n: usize) -> Result<u64> {
    let exe = std::env::current_exe()?;
    let mut cmd = std::process::Command::new("valgrind");
    cmd.args(["--tool=callgrind", "--callgrind-out-file=/dev/null"])
        .arg(exe)
        .arg("bench")
        .arg(&a.robot.robot);
    if let Some(b) = &a.robot.base {
        cmd.args(["--base", b]);
    }
    if let Some(t) = &a.robot.tip {
        cmd.args(["--tip", t]);
    }
    if let Some(t) = &a.robot.tool {
        cmd.args(["--tool", t]);
    }
    for l in &a.robot.lock {
        cmd.args(["--lock", l]);
    }
    let inputs = a.inputs.name();
    cmd.args(["--ticks", &n.to_string(), "--stage", stage.name()])
        .args(["--inputs", inputs]);
    let out = cmd
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .output()?;
    let text = String::from_utf8_lossy(&out.stderr);
    anyhow::ensure!(
        out.status.success(),
        "valgrind failed: {}",
        text.lines().last().unwrap_or("")
    );
    text.lines()
        .find_map(|l| {
            l.split("Collected :")
                .nth(1)
                .and_then(|v| v.trim().parse::<u64>().ok())
        })
        .ok_or_else(|| anyhow::anyhow!("no instruction count in valgrind's output"))
}

/// Instructions per call of every stage (cumulative), or `None` without valgrind.
fn count_instructions(a: &BenchArgs, n: usize) -> Result<Option<StageCounts>> {
    let version = std::process::Command::new("valgrind")
        .arg("--version")
        .output();
    let Some(version) = version.ok().filter(|o| o.status.success()) else {
        eprintln!("pursuit bench: valgrind not found, no instruction counts");
        return Ok(None);
    };
    let tool = format!(
        "callgrind ({})",
        String::from_utf8_lossy(&version.stdout).trim()
    );
    let mut per = Vec::new();
    for stage in Stage::ALL {
        let once = callgrind_count(a, stage, n)?;
        let twice = callgrind_count(a, stage, 2 * n)?;
        per.push((stage, (twice as i64 - once as i64) / n as i64));
    }
    Ok(Some((per, tool)))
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
        inputs,
        instructions,
    } = t;
    let inputs = inputs.name();
    let ns_of = |s: Stage| stage_ns.iter().find(|(t, _)| *t == s).map_or(0.0, |x| x.1);
    let tick_ns = ns_of(Stage::Tick);
    let stages_delta = stage_deltas(ns_of);
    let instructions = instructions.as_ref().map(|((per, tool), calls)| {
        let at = |s: Stage| per.iter().find(|(t, _)| *t == s).map_or(0, |x| x.1);
        Instructions {
            tick: at(Stage::Tick) - at(Stage::Empty),
            stages: stage_deltas(at).into_iter().collect(),
            stages_cumulative: per.iter().map(|(s, v)| (s.name(), *v)).collect(),
            calls: *calls,
            tool: tool.clone(),
        }
    });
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
                tick_inputs: inputs,
                stages_cumulative_ns: stage_ns.iter().map(|(s, ns)| (s.name(), *ns)).collect(),
                stages_ns: stages_delta.into_iter().collect(),
                calls,
                instructions,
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
            "  controller tick ({:?} task, adaptive λ, limits, {inputs} inputs): {tick_ns:.1} ns",
            params.law.task
        );
        for (s, ns) in stages_delta {
            println!("    {s}: {ns:.1} ns");
        }
        if let Some(i) = instructions {
            println!(
                "  instructions per tick ({}, {} calls): {}",
                i.tool, i.calls, i.tick
            );
            for (s, v) in &i.stages {
                println!("    {s}: {v}");
            }
        }
    }
}

pub fn run(a: BenchArgs) -> Result<ExitCode> {
    let model = a.robot.load()?;
    let (batch, batches) = (a.batch, a.batches);
    let mut data = Data::new(&model);
    // A full controller tick: FK + J + J̇ + λ tuning + solve + limits + program integration; a
    // pose task for robots with ≥ 6 joints, position task otherwise; adaptive λ, the model's
    // joint limits, targets near the tool.
    let params = tick_params(&model);
    let ctrl = PursuitController::new(&model, params);
    let (states, targets) = match a.inputs {
        Inputs::Random => {
            let states = random_states(&model, 1024, 42);
            let targets = targets_near_tool(&model, &mut data, &states);
            (states, targets)
        }
        Inputs::Regular => regular_inputs(&ctrl, &mut data, 1024)?,
    };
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
    let instructions = match a.instructions {
        Some(n) => count_instructions(&a, n)?.map(|counts| (counts, n)),
        None => None,
    };
    let mut stage_ns = Vec::new();
    for stage in Stage::ALL {
        let mut b = new_bench(states.clone(), targets.clone());
        stage_ns.push((stage, median_ns(batch, batches, |i| b.call(stage, i))));
    }
    let timings = Timings {
        fk_ns,
        solve_ns,
        stage_ns,
        inputs: a.inputs,
        instructions,
    };
    print_timings(a.json, &model, &params, &timings, (batch, batches));
    Ok(ExitCode::SUCCESS)
}

/// The controller configuration timed by `pursuit bench` (and the criterion bench).
pub fn tick_params(model: &Model) -> ControllerParams {
    ControllerParams::default_for(model)
}
