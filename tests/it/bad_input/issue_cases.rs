//! The hand-listed cases of issue 12 that the generator does not produce as such.

#[allow(unused_imports)]
use super::*;

/// The hand-listed cases of issue 12 that the generator does not produce as such.
pub(super) fn issue_cases(corpus: &mut Vec<Case>) {
    let sc = |what: &str, edit: &dyn Fn(&str) -> String, needles: &[&[&str]]| {
        case(what.into(), Kind::Scenario, edit(BASE_A), needles)
    };
    let a = |from: &str, to: &str| {
        let (from, to) = (from.to_string(), to.to_string());
        move |s: &str| {
            assert!(s.contains(&from), "{from}");
            s.replacen(&from, &to, 1)
        }
    };
    corpus.push(sc(
        "[initial] q outside the joint limits",
        &a("offset = [0.0, 0.0, 0.8]", "q = [0.0, 0.0, 2.9]"),
        &[&["scenario.toml:8:"], &["[initial] q[2]", "outside"]],
    ));
    corpus.push(sc(
        "a law not finite at t = 0 with q given",
        &|s| {
            a("offset = [0.0, 0.0, 0.8]", "q = [0.0, -1.0, 1.0]")(s)
                .replacen("\"0.3\"]", "\"1/0\"]", 1)
        },
        &[
            &["scenario.toml:6:"],
            &["[target] position", "not finite at t = 0"],
        ],
    ));
    corpus.push(sc(
        "delay = 16",
        &a("period = 0.0", "period = 0.004\ndelay = 16"),
        &[
            &["scenario.toml:13:"],
            &["[controller] delay", "at most 15"],
        ],
    ));
    corpus.push(sc(
        "lock a5 = 100 outside ±119°",
        &|s| {
            a("preset = \"kr30-3-transport\"", "preset = \"kr30-3\"")(s).replacen(
                "lock = { a4 = 0.1 }",
                "lock = { a4 = 0.0, a5 = 100.0, a6 = 0.0 }",
                1,
            )
        },
        &[
            &["scenario.toml:4:"],
            &["[robot] lock.a5", "outside its limits"],
        ],
    ));
    corpus.push(sc(
        "lambda.value = 1e308",
        &a(
            "lambda = { mode = \"adaptive\", min = 3.0, max = 21.0, rate = 80.0, initial = 12.0 }",
            "lambda = { mode = \"fixed\", value = 1e308 }",
        ),
        &[
            &["scenario.toml:13:"],
            &["[controller] lambda.value", "(0, 1000]"],
        ],
    ));
    corpus.push(sc(
        "drive.zeta = 61",
        &a("zeta = 0.55", "zeta = 61"),
        &[&["scenario.toml:21:"], &["[drive] zeta"]],
    ));
    corpus.push(sc(
        "drive.T = 1e-308",
        &a("T = [0.018, 0.018, 0.018]", "T = 1e-308"),
        &[&["scenario.toml:20:"], &["[drive] T", "integration steps"]],
    ));
    corpus.push(sc(
        "period = 1e-12",
        &a("period = 0.0", "period = 1e-12"),
        &[&["scenario.toml:12:"], &["[controller] period", "ticks"]],
    ));
    corpus.push(sc(
        "step = 5e-10",
        &a("step = 0.0002", "step = 5e-10"),
        &[&["scenario.toml:28:"], &["[sim] step", "steps"]],
    ));
    corpus.push(sc(
        "5 position expressions",
        &a("\"0.3\"]", "\"0.3\", \"1\", \"2\"]"),
        &[&["scenario.toml:6:"], &["[target] position", "exactly 3"]],
    ));
    corpus.push(sc(
        "offset = [0, 0, 0.8, 99]",
        &a("offset = [0.0, 0.0, 0.8]", "offset = [0, 0, 0.8, 99]"),
        &[&["scenario.toml:8:"], &["[initial] offset", "exactly 3"]],
    ));
    corpus.push(sc(
        "3-element limit pairs",
        &a("[-2.0, 0.6]", "[-2.0, 0.6, 1.0]"),
        &[&["scenario.toml:25:"], &["[limits] position", "exactly 2"]],
    ));
    corpus.push(sc(
        "4-element tool rpy",
        &a("rpy = [0.0, 0.0, 0.0]", "rpy = [0.0, 0.0, 0.0, 0.0]"),
        &[&["scenario.toml:3:"], &["[robot] tool", "exactly 3"]],
    ));
    corpus.push(sc(
        "[target] rpy with 4 expressions",
        &a("\"0.3\"]", "\"0.3\"]\nrpy = [\"0\", \"0\", \"0\", \"0\"]"),
        &[&["scenario.toml:7:"], &["[target] rpy", "exactly 3"]],
    ));
    corpus.push(sc(
        "tool xyz inf",
        &a("xyz = [0.0, 0.0, 0.1]", "xyz = [0.0, 0.0, inf]"),
        &[
            &["scenario.toml:3:"],
            &["[robot] tool.xyz[2]", "not a finite"],
        ],
    ));
    corpus.push(sc(
        "lock a4 = nan",
        &a("lock = { a4 = 0.1 }", "lock = { a4 = nan }"),
        &[&["scenario.toml:4:"], &["[robot] lock.a4"]],
    ));
    corpus.push(sc(
        "limits [-inf, inf]",
        &a("[-3.0, 3.0]", "[-inf, inf]"),
        &[&["scenario.toml:25:"], &["[limits] position"]],
    ));
    // A 2-joint URDF with a position task: the message is about the position task.
    corpus.push(case(
        "a 2-joint URDF with a position task".into(),
        Kind::Scenario,
        "[robot]\nurdf = \"two.urdf\"\n[target]\nposition = [\"0.3\", \"0\", \"1\"]\n[initial]\nq = [0.0, 0.1]\n".into(),
        &[
            &["scenario.toml:4:"],
            &["[target] position: a 3-D position task needs at least 3 joints"],
        ],
    ));
    // DH: [tool] xyz NaN, limits [-inf, inf], limits with 3 elements.
    let dh = |from: &str, to: &str, needles: &[&[&str]]| {
        case(
            format!("DH {from} -> {to}"),
            Kind::Dh,
            BASE_DH.replacen(from, to, 1),
            needles,
        )
    };
    corpus.push(dh(
        "xyz = [0.0, 0.0, 0.1]",
        "xyz = [0.0, nan, 0.1]",
        &[&["robot.toml:34:"], &["tool.xyz[1]"]],
    ));
    corpus.push(dh(
        "limits = [-3.0, 3.0]",
        "limits = [-inf, inf]",
        &[&["robot.toml:10:"], &["limits"]],
    ));
    corpus.push(dh(
        "limits = [-3.0, 3.0]",
        "limits = [1, 2, 3]",
        &[&["robot.toml:10:"], &["limits", "exactly 2"]],
    ));
    // A joint name given twice or empty (scenarios and locks refer to joints by name); a rate
    // limit reported in the file's units.
    corpus.push(dh(
        "name = \"a2\"",
        "name = \"a1\"",
        &[&["robot.toml:14:"], &["joint name 'a1' is used twice"]],
    ));
    corpus.push(dh(
        "name = \"a2\"",
        "name = \"\"",
        &[&["robot.toml:14:"], &["a joint needs a name"]],
    ));
    corpus.push(case(
        "DH max_speed in deg/s".into(),
        Kind::Dh,
        BASE_DH
            .replacen(
                "convention = \"standard\"",
                "convention = \"standard\"\nangle_unit = \"deg\"",
                1,
            )
            .replacen("max_speed = 2.0", "max_speed = -140.0", 1),
        &[
            &["robot.toml:12:"],
            &["max_speed = -140 deg/s", "(100 rad/s)"],
        ],
    ));
    // URDF: the axis that overflows, velocity NaN/-5/0, lower -inf, trailing garbage.
    let urdf = |from: &str, to: &str, needles: &[&[&str]]| {
        case(
            format!("URDF {from} -> {to}"),
            Kind::Urdf,
            BASE_URDF.replacen(from, to, 1),
            needles,
        )
    };
    corpus.push(urdf(
        "<axis xyz=\"0 1 0\"/>",
        "<axis xyz=\"1e308 1e308 0\"/>",
        &[&["robot.urdf:18:"], &["joint 'j2'", "axis"]],
    ));
    for v in ["nan", "-5", "0"] {
        corpus.push(urdf(
            "lower=\"-2\" upper=\"2\" velocity=\"2\"",
            &format!("lower=\"-2\" upper=\"2\" velocity=\"{v}\""),
            &[&["robot.urdf:19:"], &["joint 'j2'", "velocity"]],
        ));
    }
    corpus.push(urdf(
        "lower=\"-3\"",
        "lower=\"-inf\"",
        &[&["robot.urdf:12:"], &["joint 'j1'", "not finite"]],
    ));
    corpus.push(urdf(
        "</robot>\n",
        "</robot>\n<joint name=\"x\"/>\n",
        &[&["robot.urdf:29:"], &["after </robot>"]],
    ));
    corpus.push(urdf(
        "<limit lower=\"-2\" upper=\"2\" velocity=\"2\" effort=\"100\"/>\n  </joint>\n  <joint name=\"j3\"",
        "<limit lower=\"-2\" upper=\"2\" velocity=\"2\" effort=\"100\">\n  </joint>\n  <joint name=\"j3\"",
        &[&["robot.urdf:20:"], &["</joint>"]],
    ));
    corpus.push(urdf(
        "<parent link=\"l1\"/>",
        "<parent link=\"nope\"/>",
        &[
            &["robot.urdf:15:"],
            &["joint 'j2'", "undefined link 'nope'"],
        ],
    ));
    corpus.push(urdf(
        "<child link=\"tip\"/>",
        "<child link=\"l1\"/>",
        &[&["robot.urdf:23:"], &["joint 'j3'", "child of two joints"]],
    ));
    corpus.push(urdf(
        "<parent link=\"l2\"/>",
        "<parent link=\"tip\"/>",
        &[
            &["robot.urdf:22:"],
            &["joint 'j3'", "both its parent and its child"],
        ],
    ));
    // A name given twice (scenarios, tip/base and locks refer to joints and links by name),
    // and an effort that is no limit (not used, but a broken file).
    corpus.push(urdf(
        "<joint name=\"j3\"",
        "<joint name=\"j2\"",
        &[&["robot.urdf:21:"], &["joint name 'j2' is used twice"]],
    ));
    corpus.push(urdf(
        "<link name=\"l2\"/>",
        "<link name=\"l1\"/>",
        &[&["robot.urdf:5:"], &["link name 'l1' is used twice"]],
    ));
    corpus.push(urdf(
        "<joint name=\"j2\"",
        "<joint name=\"\"",
        &[&["robot.urdf:14:"], &["a joint without a name"]],
    ));
    for v in ["-100", "nan"] {
        corpus.push(urdf(
            "upper=\"2\" velocity=\"2\" effort=\"100\"",
            &format!("upper=\"2\" velocity=\"2\" effort=\"{v}\""),
            &[&["robot.urdf:19:"], &["joint 'j2'", "effort"]],
        ));
    }
    // CSV: rows 1e-15 s apart.
    corpus.push(case(
        "CSV rows 1e-15 s apart".into(),
        Kind::Csv,
        BASE_CSV.replacen("0.2,1.02", "0.10000000000000101,1.02", 1),
        &[&["law.csv:4:"], &["apart"]],
    ));
}
