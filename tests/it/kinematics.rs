//! Kinematics against Pinocchio's reference vectors, finite differences, DH tables and the
//! KR 30-3 data-sheet check values.

use nalgebra::{DMatrix, Vector3};
use proptest::prelude::*;
use pursuit_core::kinematics::jacobian;
use pursuit_core::math::so3_log;
use pursuit_core::model::{KR30_3_DH_MODIFIED, KR30_3_DH_STANDARD};
use pursuit_core::{forward_kinematics, kinematics, ChainSpec, Data, Model};
use serde_json::Value;

use crate::common::{data, example_robots, urdf_robot};

fn matrix(v: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    DMatrix::from_fn(rows.len(), rows[0].len(), |r, c| rows[r][c])
}

fn vector(v: &Value) -> Vec<f64> {
    serde_json::from_value(v.clone()).unwrap()
}

fn check_reference(urdf: &str, json: &str) {
    let text = std::fs::read_to_string(data(json)).unwrap();
    let reference: Value = serde_json::from_str(&text).unwrap();
    let tip = reference["tip_frame"].as_str().unwrap();
    let model = urdf_robot(urdf, tip);
    let names: Vec<String> = serde_json::from_value(reference["joints"].clone()).unwrap();
    let ours: Vec<&str> = model.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(ours, names, "joint order");
    let mut d = Data::new(&model);
    let samples = reference["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 50);
    let mut worst = [0.0f64; 3];
    for s in samples {
        let (q, qd) = (vector(&s["q"]), vector(&s["qdot"]));
        kinematics(&model, &mut d, &q, &qd).unwrap();
        let pose = matrix(&s["pose"]);
        let ours_pose = d.world_from_tool().to_homogeneous();
        let dp = (DMatrix::from_fn(4, 4, |r, c| ours_pose[(r, c)]) - pose).amax();
        let dj = (d.jacobian().into_owned() - matrix(&s["J"])).amax();
        let djd = (d.jacobian_dot().into_owned() - matrix(&s["Jdot"])).amax();
        worst = [worst[0].max(dp), worst[1].max(dj), worst[2].max(djd)];
    }
    assert!(
        worst.iter().all(|&w| w < 1e-9),
        "{json}: max |Δ| pose, J, J̇ = {worst:?}"
    );
}

#[test]
fn ur5_matches_pinocchio() {
    check_reference("pinocchio/ur5_robot.urdf", "pinocchio/ur5.json");
}

#[test]
fn panda_matches_pinocchio() {
    check_reference("pinocchio/panda.urdf", "pinocchio/panda.json");
}

/// Central finite difference of the tool pose along joint direction `dir`: `[Δp; log(ΔR)] / 2h`.
fn fd_twist(model: &Model, q: &[f64], dir: &[f64], h: f64) -> [f64; 6] {
    let mut d = Data::new(model);
    let step = |s: f64| -> Vec<f64> { q.iter().zip(dir).map(|(a, b)| a + s * b).collect() };
    forward_kinematics(model, &mut d, &step(h)).unwrap();
    let plus = *d.world_from_tool();
    forward_kinematics(model, &mut d, &step(-h)).unwrap();
    let minus = *d.world_from_tool();
    let dp = (plus.translation.vector - minus.translation.vector) / (2.0 * h);
    let dr = so3_log(&(plus.rotation * minus.rotation.inverse())) / (2.0 * h);
    [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z]
}

fn random_q(model: &Model, unit: &[f64]) -> Vec<f64> {
    model
        .joints()
        .iter()
        .zip(unit)
        .map(|(j, u)| {
            let [lo, hi] = j.position_limits.unwrap_or([-3.0, 3.0]);
            let (lo, hi) = (lo.max(-3.1), hi.min(3.1));
            lo + (hi - lo) * u
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// J equals the finite difference of FK, and J̇ the finite difference of J along q̇.
    #[test]
    fn jacobian_and_derivative_match_finite_differences(
        robot in 0usize..5,
        unit in prop::collection::vec(0.0f64..1.0, 7),
        qd in prop::collection::vec(-1.5f64..1.5, 7),
    ) {
        let model = &crate::common::example_robots_and_mimic()[robot];
        let n = model.nq();
        let q = random_q(model, &unit[..n]);
        let qd = &qd[..n];
        let mut d = Data::new(model);
        kinematics(model, &mut d, &q, qd).unwrap();
        let h = 1e-6;
        for i in 0..n {
            let mut e = vec![0.0; n];
            e[i] = 1.0;
            let fd = fd_twist(model, &q, &e, h);
            for (r, fd_r) in fd.iter().enumerate() {
                prop_assert!((d.jacobian()[(r, i)] - fd_r).abs() < 1e-7, "J[{r},{i}]");
            }
        }
        // J̇ ≈ (J(q + h q̇) − J(q − h q̇)) / 2h
        let mut dp = Data::new(model);
        let qp: Vec<f64> = q.iter().zip(qd).map(|(a, b)| a + h * b).collect();
        let qm: Vec<f64> = q.iter().zip(qd).map(|(a, b)| a - h * b).collect();
        jacobian(model, &mut dp, &qp).unwrap();
        let jp = dp.jacobian().into_owned();
        jacobian(model, &mut dp, &qm).unwrap();
        let fd = (jp - dp.jacobian().into_owned()) / (2.0 * h);
        let err = (d.jacobian_dot().into_owned() - fd).amax();
        prop_assert!(err < 1e-7, "J̇ vs FD: {err}");
        // twist = J q̇
        let twist = d.jacobian() * nalgebra::DVector::from_column_slice(qd);
        prop_assert!((twist - d.tool_twist()).amax() < 1e-12);
        // the bias acceleration J̇(q, v)·v from the pass's frames: J̇q̇ at v = q̇, and at another
        // v the J̇·v of a pass made with q̇ = v
        let bias = pursuit_core::kinematics::bias_acceleration(model, &d, qd);
        let jdqd = d.jacobian_dot() * nalgebra::DVector::from_column_slice(qd);
        prop_assert!((bias - jdqd).amax() < 1e-12, "bias vs J̇q̇");
        let v: Vec<f64> = qd.iter().rev().map(|x| 0.7 * x - 0.2).collect();
        let mut dv = Data::new(model);
        kinematics(model, &mut dv, &q, &v).unwrap();
        let jdv = dv.jacobian_dot() * nalgebra::DVector::from_column_slice(&v);
        let bias_v = pursuit_core::kinematics::bias_acceleration(model, &d, &v);
        prop_assert!((bias_v - jdv).amax() < 1e-12, "bias(v) vs J̇(v)·v");
    }

    /// Standard and modified DH tables of the KR 30-3 give the URDF chain's tool0 pose and J.
    #[test]
    fn kr30_dh_tables_agree_with_urdf_chain(unit in prop::collection::vec(0.0f64..1.0, 6),
                                           qd in prop::collection::vec(-1.0f64..1.0, 6)) {
        let urdf = Model::preset("kr30-3").unwrap();
        let q = random_q(&urdf, &unit);
        let mut du = Data::new(&urdf);
        kinematics(&urdf, &mut du, &q, &qd).unwrap();
        for table in [KR30_3_DH_STANDARD, KR30_3_DH_MODIFIED] {
            let dh = Model::from_dh_toml_str(table, "dh", &ChainSpec::default()).unwrap();
            let mut dd = Data::new(&dh);
            kinematics(&dh, &mut dd, &q, &qd).unwrap();
            let dpose = (dd.world_from_tool().to_homogeneous() - du.world_from_tool().to_homogeneous()).amax();
            prop_assert!(dpose < 1e-12, "pose differs by {dpose}");
            prop_assert!((dd.jacobian() - du.jacobian()).amax() < 1e-12);
            prop_assert!((dd.jacobian_dot() - du.jacobian_dot()).amax() < 1e-12);
            for (a, b) in dh.joints().iter().zip(urdf.joints()) {
                prop_assert_eq!(a.position_limits.map(|l| l.map(|v| (v * 1e9).round())), b.position_limits.map(|l| l.map(|v| (v * 1e9).round())));
            }
        }
    }
}

/// The data-sheet check values of KR30-3.md, flange and wrist centre, to 0.1 mm.
#[test]
fn kr30_check_values() {
    let cases: [([f64; 6], [f64; 3], [f64; 3]); 5] = [
        (
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [2190.0, 0.0, 960.0],
            [2020.0, 0.0, 960.0],
        ),
        (
            [0.0, -90.0, 90.0, 0.0, 0.0, 0.0],
            [1340.0, 0.0, 1810.0],
            [1170.0, 0.0, 1810.0],
        ),
        (
            [0.0, -90.0, 90.0, 0.0, 90.0, 0.0],
            [1170.0, 0.0, 1640.0],
            [1170.0, 0.0, 1810.0],
        ),
        (
            [30.0, -60.0, 45.0, 20.0, -40.0, 70.0],
            [1429.2, -782.0, 2036.3],
            [1324.6, -764.8, 1903.4],
        ),
        (
            [-100.0, -120.0, 150.0, -200.0, 100.0, 300.0],
            [-75.7, 759.1, 1417.7],
            [-122.9, 696.9, 1266.7],
        ),
    ];
    let models = [
        Model::preset("kr30-3").unwrap(),
        Model::from_dh_toml_str(KR30_3_DH_STANDARD, "std", &ChainSpec::default()).unwrap(),
        Model::from_dh_toml_str(KR30_3_DH_MODIFIED, "mod", &ChainSpec::default()).unwrap(),
    ];
    for model in &models {
        let mut d = Data::new(model);
        for (deg, flange, wrist) in &cases {
            let q: Vec<f64> = deg.iter().map(|v| v.to_radians()).collect();
            forward_kinematics(model, &mut d, &q).unwrap();
            let p = d.tool_position() * 1000.0;
            // the wrist centre is the origin of the A5 frame (A4, A5, A6 axes intersect there)
            let w = d.world_from_joint(4).translation.vector * 1000.0;
            assert!(
                (p - Vector3::from(*flange)).amax() < 0.1,
                "{}: flange at {deg:?}: {p:?}",
                model.source
            );
            assert!(
                (w - Vector3::from(*wrist)).amax() < 0.1,
                "{}: wrist at {deg:?}: {w:?}",
                model.source
            );
        }
    }
    // The transport model's tool point is the flange centre with the wrist locked at zero.
    let transport = Model::preset("kr30-3-transport").unwrap();
    let mut d = Data::new(&transport);
    forward_kinematics(
        &transport,
        &mut d,
        &[0.0, -90f64.to_radians(), 90f64.to_radians()],
    )
    .unwrap();
    assert!((d.tool_position() * 1000.0 - Vector3::new(1340.0, 0.0, 1810.0)).amax() < 0.1);
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let model = Model::preset("kr30-3").unwrap();
    let mut d = Data::new(&model);
    assert!(forward_kinematics(&model, &mut d, &[0.0; 5]).is_err());
    assert!(kinematics(
        &model,
        &mut d,
        &[0.0; 6],
        &[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]
    )
    .is_err());
    let err = Model::from_urdf_str(
        "<robot name='x'><link name='a'/>",
        "bad.urdf",
        &ChainSpec::default(),
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .starts_with("bad.urdf:1: malformed URDF: <robot> is never closed"),
        "{err}"
    );
    let spec = ChainSpec {
        tip: Some("nope".into()),
        ..ChainSpec::default()
    };
    let err = Model::from_urdf_file(data("pinocchio/ur5_robot.urdf"), &spec).unwrap_err();
    assert!(err.to_string().contains("unknown link 'nope'"), "{err}");
    let err = Model::from_dh_toml_str(
        "convention = \"standard\"\n[[joint]]\nname = \"a\"\nd = \"x\"\n",
        "t.toml",
        &ChainSpec::default(),
    )
    .unwrap_err();
    assert!(err.to_string().starts_with("t.toml:4:"), "{err}");
}

#[test]
fn ik_reaches_a_reachable_pose_and_rejects_far_ones() {
    use pursuit_core::ik::{solve_ik, IkError, IkOptions, IkTarget};
    for model in example_robots() {
        let mut d = Data::new(&model);
        let q_true = random_q(&model, &vec![0.3; model.nq()]);
        forward_kinematics(&model, &mut d, &q_true).unwrap();
        let target = if model.nq() >= 6 {
            IkTarget::Pose(*d.world_from_tool())
        } else {
            IkTarget::Position(d.tool_position())
        };
        let q0 = random_q(&model, &vec![0.35; model.nq()]);
        let q = solve_ik(&model, &target, &q0, &IkOptions::default()).unwrap();
        forward_kinematics(&model, &mut d, &q).unwrap();
        let p = match target {
            IkTarget::Pose(t) => t.translation.vector,
            IkTarget::Position(p) => p,
        };
        assert!((d.tool_position() - p).norm() < 1e-9, "{}", model.name);
        let far = IkTarget::Position(Vector3::new(50.0, 0.0, 0.0));
        assert!(matches!(
            solve_ik(&model, &far, &q0, &IkOptions::default()),
            Err(IkError::OutOfReach { .. })
        ));
    }
}
