//! Issue 15: mimic joints on the chain, a chosen base link (floating joints held at their
//! origin) and the default tip rule, against references computed independently.

use nalgebra::{Matrix3, Matrix4, Matrix6, Matrix6xX, Rotation3, Unit, Vector3};
use pursuit_core::math::so3_log;
use pursuit_core::{kinematics, ChainSpec, Data, Model};

use crate::common::data;

/// A seeded uniform stream in [-1, 1) (splitmix64).
struct Seq(u64);

impl Seq {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

fn rpy(r: f64, p: f64, y: f64) -> Matrix3<f64> {
    *(Rotation3::from_euler_angles(r, p, y)).matrix()
}

fn homogeneous(rot: Matrix3<f64>, t: Vector3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rot);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    m
}

/// The IRB 5400-style chain of tests/data/irb5400_mimic.urdf, written out again by hand:
/// (origin xyz, origin rpy, axis, q as a function of the six joint values).
#[allow(clippy::type_complexity)]
fn irb5400_by_hand(q: &[f64]) -> Matrix4<f64> {
    let joints: [([f64; 3], [f64; 3], [f64; 3], f64); 7] = [
        ([0.0, 0.0, 0.6], [0.0; 3], [0.0, 0.0, 1.0], q[0]),
        ([0.25, 0.02, 0.3], [0.02, 0.0, 0.01], [0.0, 1.0, 0.0], q[1]),
        ([0.0, 0.0, 1.2], [0.0; 3], [0.0, 1.0, 0.0], q[2]),
        ([0.4, 0.0, 0.2], [0.0, 0.1, 0.0], [1.0, 0.0, 0.0], q[3]),
        ([0.8, 0.0, 0.0], [0.0; 3], [0.0, 1.0, 0.0], q[4]),
        // joint5b: mimics joint5, multiplier -1, offset 0.15
        (
            [0.12, 0.01, 0.03],
            [0.0, 0.0, 0.05],
            [0.1, 0.99, 0.05],
            -q[4] + 0.15,
        ),
        ([0.1, 0.0, -0.02], [0.3, 0.0, 0.0], [1.0, 0.0, 0.0], q[5]),
    ];
    let mut t = Matrix4::<f64>::identity();
    for (xyz, r, axis, angle) in joints {
        let origin = homogeneous(rpy(r[0], r[1], r[2]), Vector3::from(xyz));
        let axis = Unit::new_normalize(Vector3::from(axis));
        let motion = homogeneous(
            *Rotation3::from_axis_angle(&axis, angle).matrix(),
            Vector3::zeros(),
        );
        t = t * origin * motion;
    }
    let tool = homogeneous(
        rpy(0.0, std::f64::consts::FRAC_PI_2, 0.0),
        Vector3::new(0.05, 0.0, 0.0),
    );
    t * tool
}

/// The 6×6 Jacobian of [`irb5400_by_hand`] by central differences (linear rows first, the
/// angular rows from the rotation's log; base axes).
fn irb5400_fd_jacobian(q: &[f64]) -> Matrix6xX<f64> {
    let h = 1e-6;
    let mut j = Matrix6xX::zeros(6);
    for c in 0..6 {
        let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
        qp[c] += h;
        qm[c] -= h;
        let (tp, tm) = (irb5400_by_hand(&qp), irb5400_by_hand(&qm));
        let dp = (tp.fixed_view::<3, 1>(0, 3) - tm.fixed_view::<3, 1>(0, 3)) / (2.0 * h);
        let rp: Matrix3<f64> = tp.fixed_view::<3, 3>(0, 0).into_owned();
        let rm: Matrix3<f64> = tm.fixed_view::<3, 3>(0, 0).into_owned();
        let w = so3_log(&Rotation3::from_matrix_unchecked(rp * rm.transpose())) / (2.0 * h);
        for r in 0..3 {
            j[(r, c)] = dp[r];
            j[(r + 3, c)] = w[r];
        }
    }
    j
}

fn load(rel_or_text: Result<&str, &str>, spec: &ChainSpec) -> Model {
    match rel_or_text {
        Ok(rel) => Model::from_urdf_file(data(rel), spec).expect("test URDF loads"),
        Err(text) => Model::from_urdf_str(text, "inline.urdf", spec).expect("URDF loads"),
    }
}

fn pose(d: &Data) -> Matrix4<f64> {
    d.world_from_tool().to_homogeneous()
}

#[test]
fn irb5400_mimic_chain_matches_independent_references() {
    let model = load(Ok("irb5400_mimic.urdf"), &ChainSpec::default());
    assert_eq!(
        model.nq(),
        6,
        "the twin adds no column (as Pinocchio: 6 DOF)"
    );
    assert_eq!(model.tip_link, "tool0");
    assert_eq!(model.mimic_joints().len(), 1);
    let mj = &model.mimic_joints()[0];
    assert_eq!(
        (mj.name.as_str(), mj.master, mj.multiplier, mj.offset),
        ("joint5b", 4, -1.0, 0.15)
    );
    // The column-summing reference: the same file with the <mimic> removed is a 7-joint chain;
    // at the expanded q it is the same robot, and J = its J with joint5b's column, times -1,
    // added into joint5's.
    let text = std::fs::read_to_string(data("irb5400_mimic.urdf")).unwrap();
    let plain_text = text.replace(
        r#"<mimic joint="joint5" multiplier="-1" offset="0.15"/>"#,
        "",
    );
    assert_ne!(plain_text, text);
    let plain = load(Err(&plain_text), &ChainSpec::default());
    assert_eq!(plain.nq(), 7);
    let (mut d, mut dp) = (Data::new(&model), Data::new(&plain));
    let mut rng = Seq(15);
    let mut worst = [0.0f64; 5];
    for _ in 0..40 {
        let q: Vec<f64> = (0..6).map(|_| 1.4 * rng.next()).collect();
        let qd: Vec<f64> = (0..6).map(|_| 2.0 * rng.next()).collect();
        kinematics(&model, &mut d, &q, &qd).unwrap();
        let expand = |v: &[f64], o: f64| vec![v[0], v[1], v[2], v[3], v[4], -v[4] + o, v[5]];
        kinematics(&plain, &mut dp, &expand(&q, 0.15), &expand(&qd, 0.0)).unwrap();
        let fold = |m: Matrix6xX<f64>| {
            let mut f = m.clone().remove_column(5);
            for r in 0..6 {
                f[(r, 4)] -= m[(r, 5)];
            }
            f
        };
        let (j, jd) = (d.jacobian().into_owned(), d.jacobian_dot().into_owned());
        let j_ref = fold(dp.jacobian().into_owned());
        let jd_ref = fold(dp.jacobian_dot().into_owned());
        // Independent: the chain written out with nalgebra, J by differences of it, J̇ by
        // differences of our J along q̇.
        let by_hand = irb5400_by_hand(&q);
        let j_fd = irb5400_fd_jacobian(&q);
        let h = 1e-6;
        let at = |s: f64, data: &mut Data| {
            let qs: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + s * b).collect();
            pursuit_core::kinematics::jacobian(&model, data, &qs).unwrap();
            data.jacobian().into_owned()
        };
        let mut tmp = Data::new(&model);
        let jd_fd = (at(h, &mut tmp) - at(-h, &mut tmp)) / (2.0 * h);
        worst[0] = worst[0].max((pose(&d) - by_hand).amax());
        worst[1] = worst[1].max((pose(&d) - pose(&dp)).amax());
        worst[2] = worst[2].max((&j - j_ref).amax().max((&jd - jd_ref).amax()));
        worst[3] = worst[3].max((&j - j_fd).amax());
        worst[4] = worst[4].max((&jd - jd_fd).amax());
        // The tool twist is J q̇.
        let twist = &j * nalgebra::DVector::from_column_slice(&qd);
        assert!((twist - d.tool_twist()).amax() < 1e-12);
    }
    eprintln!("irb5400 mimic: max |Δ| pose vs hand, vs 7-joint, J/J̇ vs column sums, J vs FD, J̇ vs FD = {worst:?}");
    assert!(
        worst[0] < 1e-9 && worst[1] < 1e-9 && worst[2] < 1e-9,
        "{worst:?}"
    );
    assert!(worst[3] < 1e-7 && worst[4] < 1e-7, "{worst:?}");
}

#[test]
fn a_locked_master_locks_its_mimic_and_a_locked_mimic_is_refused() {
    let spec = ChainSpec {
        locked: vec![pursuit_core::LockedJoint {
            name: "joint5".into(),
            value: 0.3,
        }],
        ..ChainSpec::default()
    };
    let locked = load(Ok("irb5400_mimic.urdf"), &spec);
    assert_eq!(locked.nq(), 5);
    assert!(locked.mimic_joints().is_empty());
    let twin = locked
        .locked_joints()
        .iter()
        .find(|l| l.name == "joint5b")
        .expect("the twin is locked with its master");
    assert!((twin.value - (-0.3 + 0.15)).abs() < 1e-15);
    let full = load(Ok("irb5400_mimic.urdf"), &ChainSpec::default());
    let (mut a, mut b) = (Data::new(&locked), Data::new(&full));
    let q5 = [0.1, -0.2, 0.3, 0.4, -0.5];
    kinematics(&locked, &mut a, &q5, &[0.0; 5]).unwrap();
    let q6 = [0.1, -0.2, 0.3, 0.4, 0.3, -0.5];
    kinematics(&full, &mut b, &q6, &[0.0; 6]).unwrap();
    assert!((pose(&a) - pose(&b)).amax() < 1e-12);

    let spec = ChainSpec {
        locked: vec![pursuit_core::LockedJoint {
            name: "joint5b".into(),
            value: 0.3,
        }],
        ..ChainSpec::default()
    };
    let e = Model::from_urdf_file(data("irb5400_mimic.urdf"), &spec)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("joint 'joint5b'") && e.contains("lock 'joint5' instead"),
        "{e}"
    );
}

/// A joint off the chain (from link_1 to a leaf `side`).
fn with_side_branch(urdf: &str) -> String {
    urdf.replace(
        "</robot>",
        r#"<link name="side"/><joint name="side_joint" type="revolute"><parent link="link_1"/><child link="side"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="0" velocity="1"/></joint></robot>"#,
    )
}

#[test]
fn mimic_of_a_joint_off_the_chain_follows_it_locked() {
    let text = std::fs::read_to_string(data("irb5400_mimic.urdf")).unwrap();
    let urdf = with_side_branch(&text.replace(
        r#"<mimic joint="joint5" multiplier="-1" offset="0.15"/>"#,
        r#"<mimic joint="side_joint" multiplier="2"/>"#,
    ));
    let lock = |v: f64| ChainSpec {
        tip: Some("tool0".into()),
        locked: vec![pursuit_core::LockedJoint {
            name: "side_joint".into(),
            value: v,
        }],
        ..ChainSpec::default()
    };
    let m = Model::from_urdf_str(&urdf, "m.urdf", &lock(0.25)).unwrap();
    assert_eq!(m.nq(), 6);
    let twin = m.locked_joints().iter().find(|l| l.name == "joint5b");
    assert_eq!(twin.map(|l| l.value), Some(0.5));
    let e = Model::from_urdf_str(&urdf, "m.urdf", &lock(3.0))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("joint 'side_joint': locked at 3 outside its limits"),
        "{e}"
    );
}

#[test]
fn mimic_errors_name_the_joint_and_the_cause() {
    let text = std::fs::read_to_string(data("irb5400_mimic.urdf")).unwrap();
    let mimic = r#"<mimic joint="joint5" multiplier="-1" offset="0.15"/>"#;
    let cases = [
        (
            text.replace(mimic, r#"<mimic joint="nowhere"/>"#),
            "<mimic joint=\"nowhere\">: no joint of that name",
        ),
        (
            text.replace(mimic, r#"<mimic joint="link_6-tool0"/>"#),
            "mimics 'link_6-tool0', which does not move (type fixed)",
        ),
        (
            with_side_branch(&text.replace(mimic, r#"<mimic joint="side_joint"/>"#)),
            "mimics 'side_joint', which is not on the chain base_link -> tool0: lock it",
        ),
        (
            text.replace(
                r#"<limit lower="-3" upper="3" effort="0" velocity="4"/>"#,
                r#"<limit lower="-3" upper="3" effort="0" velocity="4"/><mimic joint="joint5b"/>"#,
            ),
            "mimics 'joint5b', itself a mimic joint (of 'joint5')",
        ),
    ];
    for (urdf, needle) in cases {
        let e = Model::from_urdf_str(&urdf, "m.urdf", &ChainSpec::default())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("m.urdf:") && e.contains(needle), "{e}");
        assert_eq!(e.lines().count(), 1);
    }
}

#[test]
fn a_floating_base_arm_matches_the_plain_arm() {
    let plain = Model::preset("kr30-3").unwrap();
    let based = load(
        Ok("floating_base_kr30_3.urdf"),
        &ChainSpec {
            base: Some("base_link".into()),
            ..ChainSpec::default()
        },
    );
    let held = load(Ok("floating_base_kr30_3.urdf"), &ChainSpec::default());
    for m in [&based, &held] {
        assert_eq!(m.tip_link, "tool0", "the camera frame is skipped");
        assert_eq!(m.nq(), 6);
        let why = m.tip_choice.as_deref().unwrap();
        assert!(why.starts_with("default: the link named 'tool0'"), "{why}");
    }
    assert_eq!(based.base_link, "base_link");
    assert_eq!(held.base_link, "world");
    // The floating joint's origin: base_link in world.
    let f = homogeneous(rpy(0.1, -0.05, 0.7), Vector3::new(1.5, -0.4, 0.25));
    let r = f.fixed_view::<3, 3>(0, 0).into_owned();
    let mut rr = Matrix6::<f64>::zeros();
    rr.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    rr.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    let (mut dp, mut db, mut dh) = (Data::new(&plain), Data::new(&based), Data::new(&held));
    let mut rng = Seq(5400);
    let mut worst = [0.0f64; 2];
    for _ in 0..30 {
        let q: Vec<f64> = (0..6).map(|_| 1.5 * rng.next()).collect();
        let qd: Vec<f64> = (0..6).map(|_| 2.0 * rng.next()).collect();
        kinematics(&plain, &mut dp, &q, &qd).unwrap();
        kinematics(&based, &mut db, &q, &qd).unwrap();
        kinematics(&held, &mut dh, &q, &qd).unwrap();
        let (j, jd) = (dp.jacobian().into_owned(), dp.jacobian_dot().into_owned());
        worst[0] = worst[0]
            .max((pose(&db) - pose(&dp)).amax())
            .max((db.jacobian().into_owned() - &j).amax())
            .max((db.jacobian_dot().into_owned() - &jd).amax());
        worst[1] = worst[1]
            .max((pose(&dh) - f * pose(&dp)).amax())
            .max((dh.jacobian().into_owned() - rr * &j).amax())
            .max((dh.jacobian_dot().into_owned() - rr * &jd).amax());
    }
    eprintln!("floating base: max |Δ| with base_link, held at origin = {worst:?}");
    assert!(worst[0] < 1e-9 && worst[1] < 1e-9, "{worst:?}");
}

#[test]
fn a_base_above_nothing_and_a_tip_off_the_base_are_refused() {
    let spec = |base: &str, tip: Option<&str>| ChainSpec {
        base: Some(base.into()),
        tip: tip.map(String::from),
        ..ChainSpec::default()
    };
    let path = data("floating_base_kr30_3.urdf");
    let e = Model::from_urdf_file(&path, &spec("link_3", Some("link_1")))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("tip 'link_1' is not below the base link 'link_3'"),
        "{e}"
    );
    let e = Model::from_urdf_file(&path, &spec("no_such", None))
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown link 'no_such'"), "{e}");
    let e = Model::from_urdf_file(&path, &spec("tool0", None))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no link below 'tool0' is moved by a joint"),
        "{e}"
    );
    // A chain from link_3: A4..A6.
    let m = Model::from_urdf_file(&path, &spec("link_3", None)).unwrap();
    assert_eq!((m.nq(), m.tip_link.as_str()), (3, "tool0"));
}

/// The default tip rule: tool0 over a deeper gripper finger and over a sensor frame; a chain
/// of more than 7 movable joints is reported as such.
#[test]
fn the_default_tip_rule() {
    let joint = |name: &str, parent: &str, child: &str, kind: &str| {
        format!(
            r#"<joint name="{name}" type="{kind}"><origin xyz="0 0 0.1"/><parent link="{parent}"/><child link="{child}"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="0" velocity="1"/></joint>"#
        )
    };
    let mut links = vec!["base".to_string()];
    let mut joints = Vec::new();
    for i in 1..=6 {
        links.push(format!("l{i}"));
        let parent = if i == 1 {
            "base".into()
        } else {
            format!("l{}", i - 1)
        };
        joints.push(joint(
            &format!("j{i}"),
            &parent,
            &format!("l{i}"),
            "revolute",
        ));
    }
    links.extend(["tool0", "finger", "cam_optical_frame"].map(String::from));
    joints.push(joint("t", "l6", "tool0", "fixed"));
    joints.push(joint("f", "l6", "finger", "prismatic"));
    joints.push(joint("c", "l6", "cam_optical_frame", "revolute"));
    let urdf = |links: &[String], joints: &[String]| {
        format!(
            "<robot name='t'>{}{}</robot>",
            links
                .iter()
                .map(|l| format!("<link name='{l}'/>"))
                .collect::<String>(),
            joints.concat()
        )
    };
    let m = Model::from_urdf_str(&urdf(&links, &joints), "t.urdf", &ChainSpec::default()).unwrap();
    assert_eq!(m.tip_link, "tool0");
    // Without tool0: the finger (7 joints) over the camera frame (7 joints, a sensor).
    let m = Model::from_urdf_str(
        &urdf(&links, &joints)
            .replace("'tool0'", "'plate'")
            .replace("\"tool0\"", "\"plate\""),
        "t.urdf",
        &ChainSpec::default(),
    )
    .unwrap();
    assert_eq!(m.tip_link, "finger", "{:?}", m.tip_choice);
    // Two more joints above the arm: every chain has 8 or 9; the message says so.
    links.extend(["torso", "world"].map(String::from));
    joints.push(joint("w", "world", "torso", "revolute"));
    joints.push(joint("b", "torso", "base", "revolute"));
    let e = Model::from_urdf_str(&urdf(&links, &joints), "t.urdf", &ChainSpec::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("every chain from 'world' has more than 7 movable joints")
            && e.contains("has 9"),
        "{e}"
    );
    // A chosen base cures it.
    let m = Model::from_urdf_str(
        &urdf(&links, &joints),
        "t.urdf",
        &ChainSpec {
            base: Some("base".into()),
            ..ChainSpec::default()
        },
    )
    .unwrap();
    assert_eq!((m.tip_link.as_str(), m.nq()), ("tool0", 6));
}
