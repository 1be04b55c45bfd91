//! Tests of the law: closed forms, the per-direction solve, the posture and the wrist.

use super::solve::{symmetric_eigen, DESCENT_DAMPING_FLOOR};
use super::*;
use nalgebra::SMatrix;

#[test]
fn jacobi_eigen_decomposes_a_symmetric_matrix() {
    let b =
        SMatrix::<f64, 6, 6>::from_fn(|r, c| ((r * 7 + c * 3) % 5) as f64 - 1.7 + 0.1 * r as f64);
    let a = b * b.transpose();
    let (values, v) = symmetric_eigen::<6>(&a);
    let back = v * SMatrix::<f64, 6, 6>::from_diagonal(&values) * v.transpose();
    assert!(
        (back - a).amax() < 1e-10 * a.amax(),
        "{}",
        (back - a).amax()
    );
    assert!((v.transpose() * v - SMatrix::<f64, 6, 6>::identity()).amax() < 1e-12);
}

/// An exactly singular J (one zero singular value): the regular directions get the full
/// demand, the singular one none.
#[test]
fn only_the_singular_direction_is_attenuated() {
    let mut j = SMatrix::<f64, 6, MAX_DOF>::zeros();
    for k in 0..5 {
        j[(k, k)] = 1.0;
    }
    let b = Vector6::new(0.1, -0.2, 0.3, 0.05, -0.1, 0.2);
    let rhs = TaskRhs {
        drift: Vector6::zeros(),
        commanded: b,
        pull: b,
        damp: Vector6::zeros(),
        error: b * 0.01,
        stiffness: 144.0,
        reach_cap: 1.0,
        attenuate: true,
        cols: MAX_DOF,
        geometry: None,
    };
    let s = solve_task(&j, 6, &rhs, &LawParams::default(), &mut None).unwrap();
    let (y, sigma_min, damping) = (s.y, s.sigma_min, s.damping);
    assert_eq!(sigma_min, 0.0);
    assert!((damping - 0.05).abs() < 1e-12);
    for r in 0..5 {
        assert!((y[(r, 1)] - b[r]).abs() < 1e-12, "row {r}: {}", y[(r, 1)]);
    }
    assert!(y[(5, 1)].abs() < 1e-12);
}

/// The KR 30-3 (six joints) on a position task (three spare joints), at rest at `q` with
/// the target at the tool of a fixed `q0`: `q̈` for a posture objective and |J·q̈| on the
/// task rows.
fn eval(posture: Posture, state: &mut LawState, q: &[f64; 6]) -> ([f64; MAX_DOF], f64) {
    let model = Model::preset("kr30-3").unwrap();
    let mut data = Data::new(&model);
    let q0 = [0.3, -1.2, 1.5, 0.4, 0.9, -0.5];
    crate::forward_kinematics(&model, &mut data, &q0).unwrap();
    let target = TargetState::at_rest(data.world_from_tool().translation.vector);
    let params = LawParams {
        nullspace: Nullspace {
            posture,
            ..Nullspace::default()
        },
        ..LawParams::default()
    };
    let input = LawInput {
        q,
        qd: &[0.0; 6],
        target: &target,
        lambda: 12.0,
    };
    let out = evaluate(&params, &model, &mut data, state, &input).unwrap();
    // J·q̈ on the task rows: the posture term must not disturb the task.
    let (j, _) = data.jacobian_buf();
    let qdd = SVector::<f64, MAX_DOF>::from_column_slice(&out.qdd);
    let task = (j * qdd).fixed_rows::<3>(0).norm();
    (out.qdd, task)
}

#[test]
fn hold_latches_the_first_posture_and_centre_aims_at_the_middle() {
    let q0 = [0.3, -1.2, 1.5, 0.4, 0.9, -0.5];
    let norm = |v: &[f64; MAX_DOF]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    // Hold: at the start posture with the task met, nothing moves; the posture is latched.
    let mut st = LawState::default();
    let (qdd, _) = eval(Posture::Hold, &mut st, &q0);
    assert!(norm(&qdd) < 1e-12, "{qdd:?}");
    assert_eq!(&st.posture().unwrap()[..6], &q0);
    // Off: nothing either.
    let (qdd, _) = eval(Posture::Off, &mut LawState::default(), &q0);
    assert!(norm(&qdd) < 1e-12, "{qdd:?}");
    // Centre: the joints away from the middle of their ranges move, in the null space only.
    let (qdd, task) = eval(Posture::Centre, &mut LawState::default(), &q0);
    assert!(norm(&qdd) > 0.1 && task < 1e-9, "{qdd:?} {task}");
    // A posture set elsewhere (wrist A4 0.2 rad further) pulls A4 back, in the null space.
    let mut st = LawState::default();
    let mut p = q0;
    p[3] += 0.2;
    st.set_posture(&p);
    let (qdd, task) = eval(Posture::Hold, &mut st, &q0);
    assert!(qdd[3] > 0.0 && task < 1e-9, "{qdd:?} {task}");
    // Weights: a zero weight frees a joint from the posture.
    let model = Model::preset("kr30-3").unwrap();
    let mut data = Data::new(&model);
    crate::forward_kinematics(&model, &mut data, &q0).unwrap();
    let target = TargetState::at_rest(data.world_from_tool().translation.vector);
    let mut weights = [1.0; MAX_DOF];
    weights[3] = 0.0;
    let params = LawParams {
        nullspace: Nullspace {
            posture: Posture::Hold,
            weights,
            ..Nullspace::default()
        },
        ..LawParams::default()
    };
    let mut st = LawState::default();
    st.set_posture(&p);
    let input = LawInput {
        q: &q0,
        qd: &[0.0; 6],
        target: &target,
        lambda: 12.0,
    };
    let out = evaluate(&params, &model, &mut data, &mut st, &input).unwrap();
    assert!(norm(&out.qdd) < 1e-12, "{:?}", out.qdd);
}

/// Wrist first, against its closed form: on a moving target, at a regular configuration
/// with the joints moving, the tool's acceleration `J·q̈` is that of the plain solve and the
/// wrist's is exactly the posture's, `k_p·(q*_w − q_w) − k_d·q̇_w`.
#[test]
fn wrist_first_gives_the_wrist_its_posture_and_leaves_the_task() {
    let model = Model::preset("kr30-3").unwrap();
    let mut data = Data::new(&model);
    let q = [0.3, -1.2, 1.5, 0.4, 0.9, -0.5];
    let qd = [0.2, -0.1, 0.3, 0.5, -0.4, 0.6];
    let held = [0.0, 0.0, 0.0, 0.5, 0.7, -0.2];
    let target = TargetState {
        position: Vector3::new(1.1, 0.3, 1.2),
        velocity: Vector3::new(0.0, -0.3, 0.1),
        acceleration: Vector3::new(0.2, 0.0, -0.1),
        ..TargetState::at_rest(Vector3::zeros())
    };
    let input = LawInput {
        q: &q,
        qd: &qd,
        target: &target,
        lambda: 12.0,
    };
    let mut run = |wrist_first: bool| {
        let params = LawParams {
            nullspace: Nullspace {
                wrist_first,
                ..Nullspace::default()
            },
            ..LawParams::default()
        };
        let mut st = LawState::default();
        st.set_posture(&held);
        let out = evaluate(&params, &model, &mut data, &mut st, &input).unwrap();
        let (j, _) = data.jacobian_buf();
        let qdd = SVector::<f64, MAX_DOF>::from_column_slice(&out.qdd);
        (out, (j * qdd).fixed_rows::<3>(0).into_owned())
    };
    let (on, tool_on) = run(true);
    let (off, tool_off) = run(false);
    assert_eq!(on.damping, 0.0);
    assert!(
        (tool_on - tool_off).norm() < 1e-9 * tool_off.norm(),
        "{tool_on} {tool_off}"
    );
    let ns = Nullspace::default();
    for i in 3..6 {
        let posture = ns.gain * (held[i] - q[i]) - ns.damping * qd[i];
        assert!(
            (on.qdd[i] - posture).abs() < 1e-9,
            "joint {i}: {} {posture}",
            on.qdd[i]
        );
    }
    // A4 and A5 move the tool point (the flange is off the wrist centre): the plain solve
    // uses them; A6 turns about the tool axis, in the null space either way.
    for i in 3..5 {
        assert!(
            (off.qdd[i] - on.qdd[i]).abs() > 1e-3,
            "joint {i}: the plain solve differs"
        );
    }
    // The parts stay consistent: drift + task = q̈.
    for i in 0..6 {
        assert!((on.qdd_drift[i] + on.qdd_task[i] - on.qdd[i]).abs() < 1e-12);
    }
}

/// A standard-DH arm named `name`, one `(θ, d, a, α)` row a joint (degrees, metres; joints
/// `j1`, `j2`, …, no limits).
fn dh_arm(name: &str, rows: &[(f64, f64, f64, f64)]) -> Model {
    let mut text = format!("name = \"{name}\"\nconvention = \"standard\"\nangle_unit = \"deg\"\n");
    for (k, (theta, d, a, alpha)) in rows.iter().enumerate() {
        text.push_str(&format!(
            "[[joint]]\nname = \"j{}\"\ntheta = {theta}\nd = {d}\na = {a}\nalpha = {alpha}\n",
            k + 1
        ));
    }
    Model::from_dh_toml_str(&text, &format!("{name}.toml"), &crate::ChainSpec::default()).unwrap()
}

/// A three-joint arm: a vertical base joint, then two parallel joints (links 1.0 and 0.8 m),
/// stretched at q3 = 0.
fn rrr_arm() -> Model {
    dh_arm(
        "rrr",
        &[
            (0.0, 0.5, 0.0, 90.0),
            (0.0, 0.0, 1.0, 0.0),
            (0.0, 0.0, 0.8, 0.0),
        ],
    )
}

/// Asserts that `out` is exactly the out-of-reach gradient pull of the shortened error
/// `shortened` (`q̈ = Jᵀ(JJᵀ + (σ_r/2)²)⁻¹·k2·ẽ − k1·q̇`, `j` the task Jacobian at `q`).
fn assert_gradient_pull(
    out: &LawOutput,
    j: nalgebra::DMatrix<f64>,
    shortened: nalgebra::DVector<f64>,
    params: &LawParams,
    lambda: f64,
    qd: &[f64],
) {
    let (k1, k2) = (2.0 * params.xi * lambda, lambda * lambda);
    let mu = 0.5 * params.reach_sigma;
    let a = &j * j.transpose() + nalgebra::DMatrix::identity(j.nrows(), j.nrows()) * (mu * mu);
    let grad = j.transpose() * a.cholesky().unwrap().solve(&(shortened * k2));
    for (c, v) in qd.iter().enumerate() {
        let want = grad[c] - k1 * v;
        assert!(
            (out.qdd[c] - want).abs() < 1e-9,
            "joint {c}: {} against {want}",
            out.qdd[c]
        );
    }
}

/// Far out of reach (a three-joint arm stretched exactly, the target 2 m further along it and
/// 5 cm aside: the radial direction has σ = 0, so `ρ = 0`): the output is exactly the gradient
/// pull of the shortened error, `q̈ = Jᵀ(JJᵀ + (σ_r/2)²)⁻¹·k2·ẽ − k1·q̇`.
#[test]
fn out_of_reach_the_law_is_the_gradient_of_the_shortened_error() {
    let model = rrr_arm();
    let mut data = Data::new(&model);
    let (q, qd) = ([0.3, 0.2, 0.0], [0.1, -0.2, 0.3]);
    // the arm's direction: from the elbow joint's axis (at the end of link 1) to the tool
    crate::forward_kinematics(&model, &mut data, &q).unwrap();
    let tool = data.world_from_tool().translation.vector;
    let shoulder = Vector3::new(0.0, 0.0, 0.5);
    let along = (tool - shoulder).normalize();
    let aside = along.cross(&Vector3::z()).normalize();
    let target = TargetState::at_rest(tool + along * 2.0 + aside * 0.05);
    let params = LawParams::default();
    let lambda = 8.0;
    let input = LawInput {
        q: &q,
        qd: &qd,
        target: &target,
        lambda,
    };
    let out = evaluate(&params, &model, &mut data, &mut LawState::default(), &input).unwrap();
    let e = target.position - tool;
    let shortened = e * (params.reach_error / e.norm());
    let j = data.jacobian().rows(0, 3).into_owned();
    let shortened = nalgebra::DVector::from_column_slice(shortened.as_slice());
    assert_gradient_pull(&out, j, shortened, &params, lambda, &qd);
    assert!(out.sigma_min < 1e-6, "σ_min {}", out.sigma_min);
}

/// The rrr arm with a spherical wrist and a 0.1 m flange: six joints, the elbow stretched at
/// q3 = 0 (a singularity of the whole 6-D Jacobian whose lost direction is the radial
/// translation).
fn rrr_wrist_arm() -> Model {
    dh_arm(
        "rrr-wrist",
        &[
            (0.0, 0.5, 0.0, 90.0),
            (0.0, 0.0, 1.0, 0.0),
            (90.0, 0.0, 0.0, 90.0),
            (0.0, 0.8, 0.0, -90.0),
            (0.0, 0.0, 0.0, 90.0),
            (0.0, 0.1, 0.0, 0.0),
        ],
    )
}

/// Far out of reach with a far-off orientation (the six-joint arm stretched exactly, the target
/// 2 m further along it and turned 1 rad): the output is the gradient pull of the error with
/// both parts capped at `E₀` — the position shortened to `E₀`, the orientation's gradient
/// `min(sin θ, E₀)·n` — so an orientation the arm must give up pulls no harder than the
/// position (uncapped, `sin 1 = 0.84` would pull 17 times harder).
#[test]
fn out_of_reach_the_orientation_pulls_no_harder_than_the_position() {
    let model = rrr_wrist_arm();
    let mut data = Data::new(&model);
    let q = [0.3, 0.2, 0.0, 0.4, 0.7, -0.2];
    let qd = [0.1, -0.2, 0.3, 0.0, 0.2, -0.1];
    crate::forward_kinematics(&model, &mut data, &q).unwrap();
    let tool = *data.world_from_tool();
    let shoulder = Vector3::new(0.0, 0.0, 0.5);
    // the wrist centre is 0.1 m back from the tool along its approach axis
    let wrist = tool.translation.vector - tool.rotation * Vector3::z() * 0.1;
    let along = (wrist - shoulder).normalize();
    let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8));
    let mut target = TargetState::at_rest(tool.translation.vector + along * 2.0);
    target.orientation = nalgebra::Rotation3::from_axis_angle(&axis, 1.0) * tool.rotation;
    let params = LawParams {
        task: Task::Pose,
        ..LawParams::default()
    };
    let lambda = 8.0;
    let input = LawInput {
        q: &q,
        qd: &qd,
        target: &target,
        lambda,
    };
    let out = evaluate(&params, &model, &mut data, &mut LawState::default(), &input).unwrap();
    assert!(out.sigma_min < 1e-6, "σ_min {}", out.sigma_min);
    assert_eq!(out.reach, 0.0);
    let e_p = target.position - tool.translation.vector;
    let mut shortened = Vector6::zeros();
    shortened
        .fixed_rows_mut::<3>(0)
        .copy_from(&(e_p * (params.reach_error / e_p.norm())));
    shortened
        .fixed_rows_mut::<3>(3)
        .copy_from(&(axis.into_inner() * params.reach_error));
    let j = data.jacobian().rows(0, 6).into_owned();
    let shortened = nalgebra::DVector::from_column_slice(shortened.as_slice());
    assert_gradient_pull(&out, j, shortened, &params, lambda, &qd);
}

/// A joint that a position limit holds counts as gone for the reach: an error the other joints
/// cannot remove along some direction is out of reach (`ρ < 1`), and the law blends towards its
/// gradient; with no joint held, the same error is within reach.
#[test]
fn a_held_joint_takes_its_reach_away() {
    let model = rrr_arm();
    let mut data = Data::new(&model);
    let q = [0.3, 0.6, 0.9];
    crate::forward_kinematics(&model, &mut data, &q).unwrap();
    let target = TargetState::at_rest(
        data.world_from_tool().translation.vector + Vector3::new(0.1, -0.2, 0.15),
    );
    let params = LawParams::default();
    let input = LawInput {
        q: &q,
        qd: &[0.0; 3],
        target: &target,
        lambda: 8.0,
    };
    let mut state = LawState::default();
    let free = evaluate(&params, &model, &mut data, &mut state, &input).unwrap();
    assert_eq!(free.reach, 1.0);
    for _ in 0..100 {
        state.record_held(&[false, true, false]);
    }
    let held = evaluate(&params, &model, &mut data, &mut state, &input).unwrap();
    assert!(held.reach < 0.1, "ρ = {}", held.reach);
    assert!(held.qdd.iter().all(|v| v.is_finite()));
    // released: the indicator decays and the reach comes back
    for _ in 0..200 {
        state.record_held(&[false, false, false]);
    }
    let back = evaluate(&params, &model, &mut data, &mut state, &input).unwrap();
    assert_eq!(back.reach, 1.0);
    assert_eq!(back.qdd, free.qdd);
}

/// ρ does not depend on which basis the eigen-decomposition picks for a (nearly) degenerate
/// eigenspace: two joints held out of a 6-D task leave a two-dimensional space of σ ≈ 0,
/// mixed positional and angular, whose eigenvectors a perturbation of 10⁻⁶ turns at will.
#[test]
fn the_reach_does_not_depend_on_the_basis_of_a_degenerate_space() {
    use super::solve::reach_without;
    // an orthogonal 6×6 from the QR of a fixed matrix
    let a = SMatrix::<f64, 6, 6>::from_fn(|r, c| {
        ((r * 5 + c * 7) % 11) as f64 + 0.3 * f64::from(u8::from(r == c))
    });
    let rot = a.qr().q();
    let mut j = SMatrix::<f64, 6, MAX_DOF>::zeros();
    for c in 0..4 {
        j.set_column(c, &(rot.column(c) * 0.8));
    }
    let (n1, n2) = (rot.column(4).into_owned(), rot.column(5).into_owned());
    let error = n1 * 0.3 + n2 * 0.2 + rot.column(0) * 0.01;
    let params = LawParams::default();
    let rho: Vec<f64> = [0.0f64, 0.7, 1.3, 2.2]
        .iter()
        .map(|t| {
            let mut jt = j;
            jt.set_column(4, &((n1 * t.cos() + n2 * t.sin()) * 1e-6));
            reach_without(
                &jt,
                6,
                &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                &error,
                &params,
            )
        })
        .collect();
    assert!(rho[0] < 1.0, "out of reach: {rho:?}");
    for r in &rho {
        assert!((r - rho[0]).abs() < 1e-6, "ρ depends on the basis: {rho:?}");
    }
}

/// Near a stretched elbow the radial direction has σ ≈ 0, and to first order an error along
/// it is out of reach whichever its side. The second-order term tells the sides apart: 7 mm
/// towards the shoulder is within reach (bending the elbow), and the law pulls the tool there
/// at full stiffness (ρ = 1); 7 mm outwards, beyond the stretched arm, stays out of reach.
#[test]
fn a_target_inside_a_stretched_arm_is_within_reach_by_the_curvature() {
    let model = rrr_arm();
    let mut data = Data::new(&model);
    let q = [0.3, 0.2, 0.01];
    crate::forward_kinematics(&model, &mut data, &q).unwrap();
    let tool = data.world_from_tool().translation.vector;
    let radial = (tool - Vector3::new(0.0, 0.0, 0.5)).normalize();
    let params = LawParams::default();
    let reach = |offset: f64, geometry: bool| {
        let target = TargetState::at_rest(tool + radial * offset);
        let input = LawInput {
            q: &q,
            qd: &[0.0; 3],
            target: &target,
            lambda: 8.0,
        };
        let mut d = data.clone();
        if geometry {
            evaluate(&params, &model, &mut d, &mut LawState::default(), &input)
                .unwrap()
                .reach
        } else {
            // the same solve without the model: first order only
            let p = super::prepare(&params, &model, &mut d, &input).unwrap();
            let (j, _) = d.jacobian_buf();
            let rhs = TaskRhs {
                drift: -p.jdot_qd,
                commanded: p.error * 64.0,
                pull: p.error * 64.0,
                damp: Vector6::zeros(),
                error: p.error,
                stiffness: 64.0,
                reach_cap: 1.0,
                attenuate: true,
                cols: 3,
                geometry: None,
            };
            solve_task(j, 3, &rhs, &params, &mut None).unwrap().reach
        }
    };
    assert!(reach(-0.007, false) < 0.1, "first order: out of reach");
    assert_eq!(reach(-0.007, true), 1.0, "inwards: within reach");
    assert!(reach(0.007, true) < 0.1, "outwards: out of reach");
    assert!(reach(0.007, false) < 0.1);
    // far inside, beyond what the curvature gives over half a radian: out of reach (to this
    // order) again
    assert!(reach(-0.5, true) < 1.0);
}

/// The same stretched arm, the target 7 mm towards the shoulder, the law closed on a double
/// integrator (1 ms, ideal joints, λ = 8): the second-order pull bends the elbow and the tool
/// reaches the target. To first order the radial direction (σ ≈ 4·10⁻⁴, below σ₀) only creeps:
/// its pull is `~σ·c/μ²` and the singularity slowdown `(σ/σ₀)²` on top.
#[test]
fn a_stretched_arm_bends_to_a_target_inside_its_reach() {
    let model = rrr_arm();
    let mut data = Data::new(&model);
    let (mut q, mut qd) = ([0.3, 0.2, 0.001], [0.0; 3]);
    crate::forward_kinematics(&model, &mut data, &q).unwrap();
    let tool = data.world_from_tool().translation.vector;
    let radial = (tool - Vector3::new(0.0, 0.0, 0.5)).normalize();
    let target = TargetState::at_rest(tool - radial * 0.007);
    let params = LawParams::default();
    let mut state = LawState::default();
    let dt = 1e-3;
    let mut last = f64::INFINITY;
    for _ in 0..3000 {
        let input = LawInput {
            q: &q,
            qd: &qd,
            target: &target,
            lambda: 8.0,
        };
        let out = evaluate(&params, &model, &mut data, &mut state, &input).unwrap();
        assert!(out.qdd.iter().all(|v| v.is_finite() && v.abs() < 50.0));
        for c in 0..3 {
            qd[c] += out.qdd[c] * dt;
            q[c] += qd[c] * dt;
        }
        last = out.error.fixed_rows::<3>(0).norm();
    }
    assert!(last < 1e-4, "error after 3 s: {last} m");
    assert!(q[2].abs() > 0.05, "the elbow bent: q3 = {}", q[2]);
}

/// The second-order pull comes and goes continuously. The law's `q̈` on the stretched arm is
/// swept over the target (radially, from 15 cm inside to 1 cm outside, 10 µm steps) and over
/// the elbow (0 to 0.05 rad, across σ₀, 5 µrad steps). At the steepest step of each sweep the
/// change shrinks with the step (a thousandth of the step: under a hundredth of the change),
/// where a switch would keep its jump (`λ²·δ*`, ≈ 10 rad/s² here). The steepest steps are where
/// the pull fades in: near `c = 0`, over `2σ²/h` ≈ 1 µm of error, and near σ = 10⁻⁶.
#[test]
fn the_second_order_pull_is_continuous() {
    let model = rrr_arm();
    let params = LawParams::default();
    let mut data = Data::new(&model);
    crate::forward_kinematics(&model, &mut data, &[0.3, 0.2, 0.001]).unwrap();
    let tool = data.world_from_tool().translation.vector;
    let radial = (tool - Vector3::new(0.0, 0.0, 0.5)).normalize();
    let qdd = |q3: f64, offset: f64| {
        let mut data = Data::new(&model);
        let target = TargetState::at_rest(tool + radial * offset);
        let input = LawInput {
            q: &[0.3, 0.2, q3],
            qd: &[0.0, 0.01, -0.02],
            target: &target,
            lambda: 8.0,
        };
        evaluate(&params, &model, &mut data, &mut LawState::default(), &input)
            .unwrap()
            .qdd
    };
    let jump = |a: [f64; MAX_DOF], b: [f64; MAX_DOF]| {
        a.iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    // (input of the steepest step, its jump) over a sweep of `f` on `start + step·k`
    let steepest = |f: &dyn Fn(f64) -> [f64; MAX_DOF], start: f64, step: f64, n: u32| {
        let mut prev = f(start);
        let (mut at, mut worst) = (start, 0.0f64);
        for k in 1..=n {
            let x = start + step * f64::from(k);
            let now = f(x);
            if jump(prev, now) > worst {
                (at, worst) = (x, jump(prev, now));
            }
            prev = now;
        }
        (at, worst)
    };
    let by_target = |x: f64| qdd(0.001, x);
    let (at, worst) = steepest(&by_target, -0.15, 1e-5, 16_000);
    let fine = jump(by_target(at - 1e-8), by_target(at));
    assert!(
        fine < 0.01 * worst,
        "target {at}: {worst} over 10 µm, {fine} over 10 nm"
    );
    let by_elbow = |x: f64| qdd(x, -0.007);
    let (at, worst) = steepest(&by_elbow, 0.0, 5e-6, 10_000);
    let fine = jump(by_elbow(at - 5e-9), by_elbow(at));
    assert!(
        fine < 0.01 * worst,
        "elbow {at}: {worst} over 5 µrad, {fine} over 5 nrad"
    );
    assert!(worst < 2.0, "elbow: {worst} rad/s² over 5 µrad");
}

/// Near the target and out of reach in a weak direction (a goal just beyond the linear reach of
/// σ = 0.1), the descent's damping along that direction is the critical one, `2·√K` with
/// `K = k2·σ²/(σ² + μ_g²)` (closed form), not the whole `k1`; the regular directions keep
/// `k1`; from twice `E₀` off the target the whole `k1` stands again.
#[test]
fn near_the_target_the_descent_damps_a_weak_direction_critically() {
    let params = LawParams::default();
    let sigma = 0.1;
    let mut j = SMatrix::<f64, 6, MAX_DOF>::zeros();
    (j[(0, 0)], j[(1, 1)], j[(2, 2)]) = (1.0, 1.0, sigma);
    let (lambda, qd) = (12.0, [0.2, -0.1, 0.3]);
    let (k1, k2) = (2.0 * params.xi * lambda, lambda * lambda);
    let descent_damping = |error_z: f64| {
        let error = Vector6::new(0.0, 0.0, error_z, 0.0, 0.0, 0.0);
        let tool_velocity = Vector6::new(qd[0], qd[1], sigma * qd[2], 0.0, 0.0, 0.0);
        let solve = |damp: Vector6<f64>| {
            let rhs = TaskRhs {
                drift: Vector6::zeros(),
                commanded: error * k2 + damp,
                pull: error * k2,
                damp,
                error,
                stiffness: k2,
                reach_cap: 1.0,
                attenuate: true,
                cols: 3,
                geometry: None,
            };
            let s = solve_task(&j, 3, &rhs, &params, &mut None).unwrap();
            assert!(
                s.reach < 1.0,
                "out of reach in the weak direction: {}",
                s.reach
            );
            s.y
        };
        // the damping's part of the descent's joint acceleration: Jᵀ·(y₃(damp) − y₃(0))
        let dy = solve(-tool_velocity * k1) - solve(Vector6::zeros());
        [0, 1, 2].map(|c| j[(c, c)] * dy[(c, 3)])
    };
    let mu_g2 = (0.5 * params.reach_sigma).powi(2);
    let keep = (sigma * sigma / (sigma * sigma + mu_g2)).sqrt() / params.xi;
    assert!(keep > DESCENT_DAMPING_FLOOR && keep < 1.0, "{keep}");
    // 45 mm: beyond the linear reach σ·π·(σ/σ_r)² = 35 mm, within E₀ = 50 mm
    let near = descent_damping(0.045);
    // given back: (1 − keep)·k1·q̇ along the weak joint, none along the regular ones
    let given_back = (1.0 - keep) * k1 * qd[2];
    assert!(
        (near[2] - given_back).abs() < 1e-9 * given_back.abs(),
        "{near:?} vs {given_back}"
    );
    assert!(near[0].abs() < 1e-12 && near[1].abs() < 1e-12, "{near:?}");
    // twice E₀ off: the whole k1 (nothing given back)
    let far = descent_damping(0.1);
    assert!(far.iter().all(|v| v.abs() < 1e-12), "{far:?}");
}
