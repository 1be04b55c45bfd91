//! Issue 12 (control half): singular starts move and converge, unreachable targets end at rest
//! at the boundary, the *actual* joints (drive outputs) stay inside their limits — the four
//! cases of the issue with default settings, and a seeded property campaign over random robots,
//! start configurations (exactly singular ones included), targets, drives and modes.

use nalgebra::Vector3;
use pursuit_core::control::controller::ControllerParams;
use pursuit_core::control::drive::DriveParams;
use pursuit_core::control::law::Task;
use pursuit_core::math::rpy_from_rotation;
use pursuit_core::{forward_kinematics, kinematics, ChainSpec, Data, Model};
use pursuit_sim::scenario::{Hold, LoadOptions, Mode, Scenario, TargetSource};
use pursuit_sim::sim::{run, Sample, Summary, TraceSink};
use pursuit_sim::target_law::TargetLaw;

use crate::common::{data, urdf_robot};

/// Largest actual joint speed from `from` on, and whether any value was not finite; and the
/// largest rate at which the target's direction, seen from the robot's base, turns there
/// (`|ṙ_d|/|r_d|`): a target still leaving moves the boundary point nearest to it, and
/// following that is correct.
struct Tail {
    from: f64,
    max_speed: f64,
    non_finite: bool,
    dump: bool,
    /// `CAMPAIGN_WINDOW=t0,t1`: every sample in `[t0, t1]`.
    window: Option<(f64, f64)>,
    last_target: Option<(f64, Vector3<f64>)>,
    max_turn_rate: f64,
}

impl TraceSink for Tail {
    fn sample(&mut self, s: &Sample) -> std::io::Result<()> {
        let finite =
            s.q.iter().chain(&s.qd).chain(&s.qdd).all(|v| v.is_finite()) && s.e_norm.is_finite();
        self.non_finite |= !finite;
        if let Some((a, b)) = self.window {
            if s.t >= a && s.t <= b {
                eprintln!(
                    "t {:.2} e {:.4} σ {:.1e} q {:.3?} q̇ {:.3?} q̈ {:.1?} rot {:.3?}",
                    s.t,
                    s.e_norm,
                    s.sigma_min,
                    &s.q[..6],
                    &s.qd[..6],
                    &s.qdd[..6],
                    s.e_rot
                );
            }
        } else if self.dump && ((s.t * 100.0).round() as i64) % 25 == 0 {
            eprintln!(
                "t {:.2} e {:.4} σ {:.1e} λ {:.1} q {:.3?} q̇ {:.3?}",
                s.t, s.e_norm, s.sigma_min, s.lambda, &s.q, &s.qd
            );
        }
        if s.t >= self.from {
            for v in &s.qd {
                self.max_speed = self.max_speed.max(v.abs());
            }
            if let Some((t0, p0)) = self.last_target {
                if s.t > t0 {
                    let v = (s.target - p0).norm() / (s.t - t0);
                    let d = s.target.norm().max(0.5);
                    self.max_turn_rate = self.max_turn_rate.max(v / d);
                }
            }
        }
        self.last_target = Some((s.t, s.target));
        Ok(())
    }
}

fn run_tail(sc: &Scenario) -> (Summary, Tail) {
    let mut tail = Tail {
        from: sc.duration - 1.5,
        max_speed: 0.0,
        non_finite: false,
        dump: std::env::var_os("CAMPAIGN_DUMP").is_some(),
        window: std::env::var("CAMPAIGN_WINDOW").ok().and_then(|w| {
            let v: Vec<f64> = w.split(',').filter_map(|x| x.parse().ok()).collect();
            (v.len() == 2).then(|| (v[0], v[1]))
        }),
        last_target: None,
        max_turn_rate: 0.0,
    };
    let s = run(sc, &mut tail).unwrap();
    (s, tail)
}

fn scenario(text: &str) -> Scenario {
    Scenario::from_str(
        text,
        "case.toml",
        "case",
        &LoadOptions { base_dir: data("") },
    )
    .unwrap_or_else(|e| panic!("{e}\n{text}"))
}

/// The singular starts with defaults: the KR 30-3 from KUKA HOME (wrist singular) and
/// the UR5 with the elbow stretched and the wrist singular (q3 = q5 = 0), each to a reachable
/// 6-D target: they move at once and converge (≤ 5 mm, ≤ 0.01 rad).
#[test]
fn singular_starts_move_and_converge_with_defaults() {
    for (name, robot, q0, target) in [
        (
            "KR 30-3 from HOME",
            "preset = \"kr30-3\"",
            "[0.0, -1.5707963267948966, 1.5707963267948966, 0.0, 0.0, 0.0]",
            "position = [\"1.3\", \"0.3\", \"1.2\"]\nrpy = [\"3.0\", \"0.3\", \"0.2\"]",
        ),
        (
            "UR5 stretched",
            "urdf = \"pinocchio/ur5_robot.urdf\"\ntip = \"tool0\"",
            "[0.0, -1.0, 0.0, -1.0, 0.0, 0.0]",
            "position = [\"0.4\", \"0.2\", \"0.3\"]\nrpy = [\"1.0\", \"0.5\", \"0.3\"]",
        ),
    ] {
        for drive in [
            "model = \"ideal\"",
            "model = \"servo2\"\nT = 0.018\nzeta = 0.55",
        ] {
            let sc = scenario(&format!(
                "[robot]\n{robot}\n[target]\n{target}\n[initial]\nq = {q0}\n[drive]\n{drive}\n[sim]\nduration = 6.0\nstep = 0.001\n"
            ));
            let (s, tail) = run_tail(&sc);
            assert!(s.min_singular_value < 1e-9, "{name}: the start is singular");
            assert!(
                !s.diverged && !tail.non_finite,
                "{name}: {:?}",
                s.diverged_reason
            );
            assert!(s.max_joint_speed > 0.1, "{name} ({drive}): never moved");
            assert!(
                s.final_error_m <= 5e-3,
                "{name} ({drive}): |e| = {}",
                s.final_error_m
            );
            let r = s.orientation_final_error_rad.unwrap();
            assert!(r <= 0.01, "{name} ({drive}): orientation error {r}");
            assert_eq!(
                (s.limit_violations, s.actual_limit_violations),
                (0, 0),
                "{name}"
            );
        }
    }
}

/// Targets that leave the workspace, defaults: the KR 30-3 six axes after `x = 1.5 + 0.8t`,
/// the transport axes after `x = 1.4 + 0.5t, y = 0.3t`, and static unreachable targets with
/// servo drives for 30 s: each ends at rest (|q̇| ≤ 0.05 rad/s over the last 1.5 s), the actual
/// joints within their limits, not diverged.
#[test]
fn leaving_targets_end_at_rest_within_limits_with_defaults() {
    let servo = "[drive]\nmodel = \"servo2\"\nT = 0.018\nzeta = 0.55\n";
    for (name, text) in [
        (
            "KR 30-3 six axes, x = 1.5 + 0.8t",
            "[robot]\npreset = \"kr30-3\"\n[target]\nposition = [\"1.5 + 0.8*t\", \"0.0\", \"1.0\"]\nrpy = [\"pi\", \"0.0\", \"0.0\"]\n[sim]\nduration = 12.0\nstep = 0.001\n".to_string(),
        ),
        (
            "KR 30-3 six axes, x = 1.5 + 0.8t, servo",
            format!("[robot]\npreset = \"kr30-3\"\n[target]\nposition = [\"1.5 + 0.8*t\", \"0.0\", \"1.0\"]\nrpy = [\"pi\", \"0.0\", \"0.0\"]\n{servo}[sim]\nduration = 12.0\nstep = 0.001\n"),
        ),
        (
            "transport axes, x = 1.4 + 0.5t, y = 0.3t",
            "[robot]\npreset = \"kr30-3-transport\"\n[target]\nposition = [\"1.4 + 0.5*t\", \"0.3*t\", \"0.9\"]\n[sim]\nduration = 10.0\nstep = 0.001\n".to_string(),
        ),
        (
            "transport axes, x = 1.4 + 0.5t, y = 0.3t, servo, discrete",
            format!("[robot]\npreset = \"kr30-3-transport\"\n[target]\nposition = [\"1.4 + 0.5*t\", \"0.3*t\", \"0.9\"]\n[controller]\nperiod = 0.004\ndelay = 1\nhold = \"position\"\n{servo}[sim]\nduration = 10.0\nstep = 0.001\n"),
        ),
        (
            "KR 30-3 six axes, static unreachable, servo, 30 s",
            format!("[robot]\npreset = \"kr30-3\"\n[target]\nposition = [\"3.0\", \"0.5\", \"1.0\"]\nrpy = [\"pi\", \"0.3\", \"0.0\"]\n[initial]\nq = [0.3, -1.2, 1.3, 0.2, 0.5, 0.1]\n{servo}[sim]\nduration = 30.0\nstep = 0.001\n"),
        ),
        (
            "transport axes, static unreachable, servo, 30 s",
            format!("[robot]\npreset = \"kr30-3-transport\"\n[target]\nposition = [\"3.0\", \"0.5\", \"1.0\"]\n[initial]\nq = [0.3, -1.2, 1.3]\n{servo}[sim]\nduration = 30.0\nstep = 0.001\n"),
        ),
    ] {
        let sc = scenario(&text);
        let (s, tail) = run_tail(&sc);
        assert!(!s.diverged && !tail.non_finite, "{name}: {:?}", s.diverged_reason);
        assert!(s.final_error_m > 0.3, "{name}: the target really is out of reach");
        assert!(
            tail.max_speed <= 0.05,
            "{name}: max |q̇| over the last 1.5 s {} rad/s",
            tail.max_speed
        );
        assert_eq!(
            (s.limit_violations, s.actual_limit_violations),
            (0, 0),
            "{name}"
        );
    }
}

/// `|q̇|` below which a joint counts as at rest `[rad/s]`.
const REST_SPEED: f64 = 0.05;

/// splitmix64: a seeded, dependency-free stream.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn pick(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// A random six-axis DH arm with a spherical wrist (q5 = 0 is exactly singular).
fn random_dh(rng: &mut Rng) -> Model {
    let (a1, d1, a2, a3, d4, d6) = (
        rng.range(0.05, 0.4),
        rng.range(0.3, 0.8),
        rng.range(0.4, 1.0),
        rng.range(0.0, 0.2),
        rng.range(0.4, 1.0),
        rng.range(0.05, 0.2),
    );
    let speed = rng.range(90.0, 200.0);
    let accel = if rng.unit() < 0.5 {
        format!("max_accel = {}\n", rng.range(200.0, 800.0))
    } else {
        String::new()
    };
    let rows = [
        (0.0, d1, a1, -90.0, 170.0),
        (-90.0, 0.0, a2, 0.0, 120.0),
        (0.0, 0.0, a3, -90.0, 150.0),
        (0.0, d4, 0.0, 90.0, 180.0),
        (0.0, 0.0, 0.0, -90.0, 120.0),
        (0.0, d6, 0.0, 0.0, 350.0),
    ];
    let mut text =
        String::from("name = \"random\"\nconvention = \"standard\"\nangle_unit = \"deg\"\n");
    for (k, (theta, d, a, alpha, lim)) in rows.iter().enumerate() {
        text.push_str(&format!(
            "[[joint]]\nname = \"j{}\"\ntheta = {theta}\nd = {d}\na = {a}\nalpha = {alpha}\nlimits = [{}, {lim}]\nmax_speed = {speed}\n{accel}",
            k + 1,
            -lim
        ));
    }
    Model::from_dh_toml_str(&text, "random_dh.toml", &ChainSpec::default()).unwrap()
}

/// Smallest singular value of the task Jacobian at `q`.
fn sigma_min(model: &Model, d: &mut Data, q: &[f64], rows: usize) -> f64 {
    kinematics(model, d, q, &vec![0.0; q.len()]).unwrap();
    let j = d.jacobian();
    let jt = j.rows(0, rows).into_owned();
    let s = (&jt * jt.transpose()).symmetric_eigenvalues();
    s.iter()
        .fold(f64::INFINITY, |m, v| m.min(*v))
        .max(0.0)
        .sqrt()
}

/// The least distance from the tool to `target` over the configurations that Levenberg–Marquardt
/// reaches from `q0` inside the joint limits (`range`): the boundary point nearest the target
/// that a local pursuit can reach. 2 000 damped steps `Δq = (J_pᵀJ_p + μI)⁻¹J_pᵀe`, clamped to
/// the limits, μ adapted (halved after a step that helps, ×4 after one that does not).
fn nearest_reachable_distance(
    model: &Model,
    d: &mut Data,
    q0: &[f64],
    target: Vector3<f64>,
    range: impl Fn(usize) -> [f64; 2],
) -> f64 {
    let n = q0.len();
    let dist = |d: &mut Data, q: &[f64]| {
        forward_kinematics(model, d, q).unwrap();
        (target - d.tool_position()).norm()
    };
    let mut q = q0.to_vec();
    let mut best = dist(d, &q);
    let mut mu = 1e-3;
    for _ in 0..2000 {
        kinematics(model, d, &q, &vec![0.0; n]).unwrap();
        let jp = d.jacobian().rows(0, 3).into_owned();
        let e = target - d.tool_position();
        let a = jp.transpose() * &jp + nalgebra::DMatrix::identity(n, n) * mu;
        let Some(step) = a.cholesky().map(|c| c.solve(&(jp.transpose() * e))) else {
            break;
        };
        let trial: Vec<f64> = (0..n)
            .map(|i| {
                let [lo, hi] = range(i);
                (q[i] + step[i]).clamp(lo, hi)
            })
            .collect();
        let dt = dist(d, &trial);
        if dt < best {
            (q, best) = (trial, dt);
            mu = (mu * 0.5).max(1e-12);
        } else {
            mu *= 4.0;
            if mu > 1e6 {
                break;
            }
        }
    }
    best
}

/// What one campaign run pursued.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// A reachable static pose near the start (the path may pass a singularity).
    Reachable,
    /// Leaves the workspace radially and stops outside it.
    LeavesAndStops,
    /// Leaves radially for good.
    LeavesForGood,
}

/// Figures of a campaign.
#[derive(Debug, Default)]
struct Figures {
    runs: usize,
    singular_starts: usize,
    reachable: usize,
    unreachable: usize,
    non_finite: usize,
    actual_limit_violations: usize,
    program_limit_violations: usize,
    reachable_not_converged: usize,
    unreachable_not_at_rest: usize,
    /// Of those, the ones still faster than 0.5 rad/s over the last 1.5 s.
    unreachable_fast: usize,
    singular_never_moved: usize,
    /// Singular starts that stayed at rest where they were, correctly: the start is the
    /// boundary point nearest the target (a critical point of the distance to it).
    singular_at_boundary: usize,
    diverged: usize,
    failures: Vec<String>,
}

fn campaign_run(seed: u64, f: &mut Figures) {
    let mut rng = Rng(seed);
    let which = rng.pick(5);
    let model = match which {
        0 => Model::preset("kr30-3").unwrap(),
        1 => Model::preset("kr30-3-transport").unwrap(),
        2 => urdf_robot("pinocchio/ur5_robot.urdf", "tool0"),
        3 => urdf_robot("pinocchio/panda.urdf", "panda_hand_tcp"),
        _ => random_dh(&mut rng),
    };
    let n = model.nq();
    let params = ControllerParams::default_for(&model);
    let pose = params.law.task == Task::Pose;
    let rows = params.law.task.rows();
    let range = |i: usize| model.joints()[i].position_limits.unwrap_or([-3.0, 3.0]);
    // start: random inside the limits (0.2 rad margin), a third exactly (or, for the
    // transport axes' elbow, numerically) singular
    let mut q0: Vec<f64> = (0..n)
        .map(|i| {
            let [lo, hi] = range(i);
            rng.range(lo + 0.2, hi - 0.2).clamp(lo + 0.2, hi - 0.2)
        })
        .collect();
    let singular = rng.unit() < 0.35;
    let mut d = Data::new(&model);
    if singular {
        match which {
            0 | 4 => q0[4] = 0.0,
            2 => {
                if rng.unit() < 0.5 {
                    q0[2] = 0.0
                } else {
                    q0[4] = 0.0
                }
            }
            3 => {
                // Panda: the elbow stretched (q4 at the end of its range is not singular;
                // q2 = q4 = 0 with q3 = 0 aligns the shoulder and the forearm axes)
                q0[1] = 0.0;
                q0[2] = 0.0;
                q0[3] = range(3)[1] - 0.05;
            }
            _ => {
                // transport axes: scan A3 for the stretched elbow
                let [lo, hi] = range(2);
                let mut best = (f64::INFINITY, q0[2]);
                for k in 0..=4000 {
                    let v = lo + 0.05 + (hi - lo - 0.1) * k as f64 / 4000.0;
                    q0[2] = v;
                    let s = sigma_min(&model, &mut d, &q0, rows);
                    if s < best.0 {
                        best = (s, v);
                    }
                }
                q0[2] = best.1;
            }
        }
    }
    let s0 = sigma_min(&model, &mut d, &q0, rows);
    let singular = s0 < 1e-3;
    forward_kinematics(&model, &mut d, &q0).unwrap();
    let p0 = d.tool_position();
    let rpy0 = rpy_from_rotation(&d.world_from_tool().rotation);
    let kind = [Kind::Reachable, Kind::LeavesAndStops, Kind::LeavesForGood][rng.pick(3)];
    let (position, rpy, duration) = match kind {
        Kind::Reachable => {
            // a goal configuration near the start, inside the limits
            let goal: Vec<f64> = (0..n)
                .map(|i| {
                    let [lo, hi] = range(i);
                    (q0[i] + rng.range(-0.5, 0.5)).clamp(lo + 0.25, hi - 0.25)
                })
                .collect();
            forward_kinematics(&model, &mut d, &goal).unwrap();
            let p = d.tool_position();
            let r = rpy_from_rotation(&d.world_from_tool().rotation);
            (
                [p.x, p.y, p.z].map(|v| format!("{v:?}")),
                r.map(|v| format!("{v:?}")),
                6.0,
            )
        }
        Kind::LeavesAndStops | Kind::LeavesForGood => {
            let mut dir = Vector3::new(p0.x, p0.y, 0.0);
            if dir.norm() < 1e-3 {
                dir = Vector3::x();
            }
            let dir = dir.normalize();
            let speed = rng.range(0.2, 0.8);
            let path = if kind == Kind::LeavesAndStops {
                // out 5 s worth of `speed` further (1–4 m), as `tanh(t/2.5 s)`: at rest from
                // about 9 s (below 2 mm/s over the last 1.5 s of the 12)
                let dist = 5.0 * speed;
                format!("{dist:?}*tanh(t/2.5)")
            } else {
                format!("{speed}*t")
            };
            (
                [0, 1, 2].map(|k| format!("{:?} + {:?}*{path}", p0[k], dir[k])),
                rpy0.map(|v| format!("{v:?}")),
                if kind == Kind::LeavesAndStops {
                    12.0
                } else {
                    10.0
                },
            )
        }
    };
    let law = TargetLaw::from_expressions(&position, pose.then_some(&rpy)).unwrap();
    let drive = if rng.unit() < 0.6 {
        DriveParams::servo2_uniform(rng.range(0.01, 0.03), rng.range(0.5, 0.9)).unwrap()
    } else {
        DriveParams::Ideal
    };
    let mode = if rng.unit() < 0.4 {
        Mode::Continuous
    } else {
        Mode::Discrete {
            period: 0.004,
            delay: rng.pick(2),
            hold: if rng.unit() < 0.5 {
                Hold::Position
            } else {
                Hold::Acceleration
            },
            velocity: Default::default(),
        }
    };
    let sc = Scenario {
        name: "campaign".into(),
        target: TargetSource::Law(law),
        measured: None,
        rms_from: None,
        lambda_bounds: None,
        qd0: vec![0.0; n],
        q0: q0.clone(),
        controller: params,
        drive,
        drive_compensation: None,
        mode,
        duration: duration + extend_for_diagnosis(),
        step: 0.002,
        trace_every: 0.01,
        settle_threshold: 0.01,
        model: model.clone(),
    };
    let (s, tail) = run_tail(&sc);
    let drive_text = match drive {
        DriveParams::Ideal => "ideal".to_string(),
        DriveParams::Servo2(s) => format!("servo T {:.3} zeta {:.2}", s[0].t, s[0].zeta),
    };
    let what = format!(
        "seed {seed}: {} {kind:?} singular={singular} {drive_text} {:?} q0={q0:.3?}",
        model.name, mode
    );
    if let Some(path) = std::env::var_os("CAMPAIGN_LOG") {
        // one line a run, to compare campaigns run by run: seed, robot, kind, final distance
        // [m] and orientation error [rad], largest joint speed over the last 1.5 s [rad/s]
        use std::io::Write;
        let line = format!(
            "{seed} {} {kind:?} {:.6} {:.6} {:.4}\n",
            model.name,
            s.final_error_m,
            s.orientation_final_error_rad.unwrap_or(0.0),
            tail.max_speed
        );
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .unwrap();
        file.write_all(line.as_bytes()).unwrap();
    }
    f.runs += 1;
    f.singular_starts += singular as usize;
    let fail = |f: &mut Figures, why: String| f.failures.push(format!("{what}: {why}"));
    if tail.non_finite || !s.max_joint_speed.is_finite() || !s.max_joint_accel.is_finite() {
        f.non_finite += 1;
        fail(f, "non-finite".into());
    }
    if s.diverged {
        f.diverged += 1;
        fail(f, format!("diverged: {:?}", s.diverged_reason));
    }
    if s.actual_limit_violations > 0 {
        f.actual_limit_violations += 1;
        fail(f, format!("actual limits: {}", s.actual_limit_violations));
    }
    if s.limit_violations > 0 {
        f.program_limit_violations += 1;
        fail(f, format!("program limits: {}", s.limit_violations));
    }
    if singular && s.max_joint_speed < 1e-3 {
        // Staying at rest is right when the start is already where the arm must end: the
        // target leaves along the stretched arm, so the start is the boundary point nearest the
        // target, or within the convergence tolerance (5 mm) of the nearest one a local search
        // reaches from it (the orientation held). Those are counted apart; any other singular
        // start that never moves is a failure.
        let target = tail.last_target.map_or(p0, |(_, p)| p);
        kinematics(&model, &mut d, &q0, &vec![0.0; n]).unwrap();
        let jp = d.jacobian().rows(0, 3).into_owned();
        let e = target - p0;
        let gradient = (jp.transpose() * e).norm();
        let nearest = nearest_reachable_distance(&model, &mut d, &q0, target, range);
        if kind != Kind::Reachable && s.final_error_m - nearest <= 5e-3 {
            f.singular_at_boundary += 1;
        } else {
            f.singular_never_moved += 1;
            fail(
                f,
                format!(
                    "singular start never moved (|J_pᵀe| = {gradient:.3e}, final distance {:.4} m, nearest reachable {nearest:.4} m)",
                    s.final_error_m
                ),
            );
        }
    }
    match kind {
        Kind::Reachable => {
            f.reachable += 1;
            let rot = s.orientation_final_error_rad.unwrap_or(0.0);
            if !(s.final_error_m <= 5e-3 && rot <= 0.01) {
                f.reachable_not_converged += 1;
                fail(
                    f,
                    format!("not converged: {} m, {rot} rad", s.final_error_m),
                );
            }
        }
        _ => {
            f.unreachable += 1;
            // at rest: 0.05 rad/s, plus what following the boundary point nearest a target
            // that is still leaving takes (twice its turn rate seen from the base)
            if tail.max_speed > REST_SPEED + 2.0 * tail.max_turn_rate {
                f.unreachable_not_at_rest += 1;
                f.unreachable_fast += (tail.max_speed > 0.5) as usize;
                fail(
                    f,
                    format!(
                        "not at rest: {} rad/s (target turning at {} rad/s)",
                        tail.max_speed, tail.max_turn_rate
                    ),
                );
            }
        }
    }
}

/// `CAMPAIGN_EXTEND=s` runs every campaign run `s` seconds longer (the rest window stays the
/// last 1.5 s), to tell slow settling from motion that does not end. Diagnosis only: the
/// figures in docs/control-robustness.md are without it.
fn extend_for_diagnosis() -> f64 {
    env_value("CAMPAIGN_EXTEND")
        .filter(|v: &f64| v.is_finite() && *v >= 0.0)
        .unwrap_or(0.0)
}

/// The environment variable `name` parsed as a `T`; `None` when unset or not a `T`.
fn env_value<T: std::str::FromStr>(name: &str) -> Option<T> {
    std::env::var(name).ok().and_then(|v| v.parse().ok())
}

fn campaign(runs: u64, seed: u64) -> Figures {
    campaign_from(0, runs, seed)
}

/// Runs `from .. from + runs` of the campaign with `seed` (split a long campaign over
/// processes: the union is the same runs).
fn campaign_from(from: u64, runs: u64, seed: u64) -> Figures {
    let mut f = Figures::default();
    for k in from..from + runs {
        campaign_run(seed.wrapping_mul(1_000_003).wrapping_add(k), &mut f);
    }
    f
}

fn report(f: &Figures) -> String {
    format!(
        "runs {} (singular starts {}, reachable {}, unreachable {}): non-finite {}, diverged {}, actual-limit violations {}, program-limit violations {}, reachable-not-converged {}, unreachable-not-at-rest {} (of which > 0.5 rad/s: {}), singular-start-never-moved {} (at rest at the nearest boundary point, correctly: {})\n{}",
        f.runs,
        f.singular_starts,
        f.reachable,
        f.unreachable,
        f.non_finite,
        f.diverged,
        f.actual_limit_violations,
        f.program_limit_violations,
        f.reachable_not_converged,
        f.unreachable_not_at_rest,
        f.unreachable_fast,
        f.singular_never_moved,
        f.singular_at_boundary,
        // the asserted properties first, then the open ones
        f.failures
            .iter()
            .filter(|l| !l.contains("not at rest") && !l.contains("not converged"))
            .chain(
                f.failures
                    .iter()
                    .filter(|l| l.contains("not at rest") || l.contains("not converged"))
            )
            .take(200)
            .cloned()
            .collect::<Vec<_>>()
            .join("\n")
    )
}

/// The properties every run must have: no non-finite value, no divergence, actual and program
/// joints inside the model's limits, every singular start moves. (Convergence of the reachable
/// runs — asserted on the 500 runs of `property_campaign` — and rest of the unreachable ones
/// are counted and reported: see docs/control-robustness.md for the open figures.)
fn assert_clean(f: &Figures) {
    eprintln!("{}", report(f));
    assert_eq!(
        (
            f.non_finite,
            f.diverged,
            f.actual_limit_violations,
            f.program_limit_violations,
            f.singular_never_moved
        ),
        (0, 0, 0, 0, 0),
        "{}",
        report(f)
    );
}

/// The campaign: 500 seeded runs with default settings.
#[test]
fn property_campaign() {
    let f = campaign(500, 12);
    assert_eq!(f.runs, 500);
    assert!(f.singular_starts >= 100 && f.reachable >= 100 && f.unreachable >= 200);
    assert_clean(&f);
    // every reachable target reached here (the long campaign still has a few: docs)
    assert_eq!(f.reachable_not_converged, 0, "{}", report(&f));
}

/// The long campaign (10⁵ runs by default, `CAMPAIGN_RUNS` to change, `CAMPAIGN_FROM` to start
/// at another run so that processes can share it; docs/control-robustness.md records its
/// figures; `CAMPAIGN_LOG=file` appends a line a run, to compare two builds run by run):
/// `cargo test --release --test it campaign::long_property_campaign -- --ignored --nocapture`.
#[test]
#[ignore]
fn long_property_campaign() {
    let runs = env_value("CAMPAIGN_RUNS").unwrap_or(100_000);
    let from = env_value("CAMPAIGN_FROM").unwrap_or(0);
    let f = campaign_from(from, runs, 1012);
    assert_clean(&f);
}

/// One campaign run by its seed, with its trace every 0.25 s when `CAMPAIGN_DUMP` is set, or
/// every sample (with the program q̈ and the orientation error) within `CAMPAIGN_WINDOW=t0,t1`:
/// `SEED=… cargo test --release --test it campaign::one -- --ignored --nocapture`.
#[test]
#[ignore]
fn one() {
    let seed: u64 = env_value("SEED").unwrap_or(12);
    let mut f = Figures::default();
    campaign_run(seed, &mut f);
    eprintln!("{}", report(&f));
}
