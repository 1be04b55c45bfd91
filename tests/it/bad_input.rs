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

/// Scenario A: continuous, offset start, adaptive λ, servo drives, limit overrides.
const BASE_A: &str = r#"[robot]
preset = "kr30-3-transport"
tool = { xyz = [0.0, 0.0, 0.1], rpy = [0.0, 0.0, 0.0] }
lock = { a4 = 0.1 }
[target]
position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]
[initial]
offset = [0.0, 0.0, 0.8]
qd = [0.0, 0.0, 0.0]
[controller]
xi = 0.8
period = 0.0
lambda = { mode = "adaptive", min = 3.0, max = 21.0, rate = 80.0, initial = 12.0 }
sigma_threshold = 0.02
max_damping = 0.05
max_error = 0.5
phi_angular_weight = 0.2
[drive]
model = "servo2"
T = [0.018, 0.018, 0.018]
zeta = 0.55
[limits]
speed = [2.0, 2.0, 2.0]
accel = [8.0, 8.0, 8.0]
position = [[-3.0, 3.0], [-2.0, 0.6], [-2.0, 2.7]]
[sim]
duration = 0.5
step = 0.0002
trace_every = 0.01
settle_threshold = 0.01
rms_from = 0.1
"#;

/// Scenario B: discrete, a 6-D pose task from a given q, fixed λ.
const BASE_B: &str = r#"[robot]
preset = "kr30-3"
[target]
position = ["1.2", "0.1*t", "1.0"]
rpy = ["0", "pi/2", "0"]
[initial]
q = [0.0, -1.2, 1.4, 0.0, 0.6, 0.0]
rpy_offset = [0.0, 0.0, 0.0]
[controller]
period = 0.004
delay = 1
velocity = "difference"
lambda = { mode = "fixed", value = 12.0 }
[sim]
duration = 0.5
step = 0.0005
"#;

/// Scenario C: the measured-target mode (camera measurements, Kalman estimator).
const BASE_C: &str = r#"[robot]
preset = "kr30-3-transport"
[target]
position = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"]
[measurement]
rate = 30.0
latency = 0.05
jitter = 0.01
noise_pos = 0.001
noise_rot = 0.001
seed = 1
dropouts = [{ start = 0.2, duration = 0.1 }]
drop_probability = 0.1
start = 0.0
[estimator]
kind = "kalman"
q = 0.001
q_rot = 0.025
gate_chi2 = 16.27
timeout = 0.2
hold = 0.8
reinit_after = 5
reacquire_blend = 0.5
[initial]
offset = [0.0, 0.0, 0.8]
[controller]
period = 0.004
lambda = { mode = "fixed", value = 12.0 }
stop_decel = 2.0
[sim]
duration = 0.5
"#;

/// Scenario D: the target on a conveyor belt.
const BASE_D: &str = r#"[robot]
preset = "kr30-3-transport"
[target]
position = ["1.3", "-0.4", "0.3"]
[conveyor]
direction = [0.0, 1.0, 0.0]
speed = { mean = 0.25, amplitude = 0.05, frequency = 0.5 }
encoder_resolution = 1e-5
encoder_rate = 1000.0
encoder_latency = 0.002
trigger_time = 0.2
camera_latency = 0.05
noise_pos = 0.001
seed = 7
[initial]
offset = [0.0, 0.0, 0.3]
[controller]
period = 0.004
lambda = { mode = "fixed", value = 12.0 }
[sim]
duration = 0.5
step = 0.0004
"#;

/// A DH table (standard convention).
const BASE_DH: &str = r#"name = "dh3"
convention = "standard"
[[joint]]
name = "a1"
theta = 0.0
d = 0.4
a = 0.1
alpha = 1.5707963
sign = 1.0
limits = [-3.0, 3.0]
max_speed = 2.0
max_accel = 10.0
[[joint]]
name = "a2"
theta = 0.0
d = 0.0
a = 0.5
alpha = 0.0
sign = 1.0
limits = [-2.0, 2.0]
max_speed = 2.0
max_accel = 10.0
[[joint]]
name = "a3"
theta = 0.0
d = 0.0
a = 0.4
alpha = 0.0
sign = -1.0
limits = [-2.0, 2.0]
max_speed = 2.0
max_accel = 10.0
[tool]
xyz = [0.0, 0.0, 0.1]
rpy = [0.0, 0.0, 0.0]
"#;

/// A three-joint URDF (one element per line).
const BASE_URDF: &str = r#"<?xml version="1.0"?>
<robot name="r3">
  <link name="base"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="tip"/>
  <joint name="j1" type="revolute">
    <parent link="base"/>
    <child link="l1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="100"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/>
    <child link="l2"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="2" effort="100"/>
  </joint>
  <joint name="j3" type="revolute">
    <parent link="l2"/>
    <child link="tip"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="2" effort="100"/>
  </joint>
</robot>
"#;

/// Target samples.
const BASE_CSV: &str = "t,x,y,z\n0.0,1.0,0.0,0.5\n0.1,1.01,0.0,0.5\n0.2,1.02,0.0,0.5\n0.3,1.03,0.0,0.5\n0.4,1.04,0.0,0.5\n";

/// The scenario that reads the sample file.
const CSV_SCENARIO: &str = "[robot]\npreset = \"kr30-3-transport\"\n[target]\ncsv = \"law.csv\"\n[initial]\noffset = [0.0, 0.0, 0.8]\n[sim]\nduration = 0.5\n";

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

/// The numbers in a line after `=` (TOML) or in a CSV row: byte ranges, outside strings.
fn numbers(line: &str, from: usize) -> Vec<std::ops::Range<usize>> {
    let b = line.as_bytes();
    let mut out = Vec::new();
    let mut i = from;
    let mut in_str = false;
    while i < b.len() {
        let c = b[i];
        if c == b'"' {
            in_str = !in_str;
            i += 1;
            continue;
        }
        let starts =
            c.is_ascii_digit() || (c == b'-' && i + 1 < b.len() && b[i + 1].is_ascii_digit());
        let word_before = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if !in_str && starts && !word_before {
            let s = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_digit()
                    || b[i] == b'.'
                    || b[i] == b'e'
                    || b[i] == b'E'
                    || ((b[i] == b'-' || b[i] == b'+') && matches!(b[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            out.push(s..i);
        } else {
            i += 1;
        }
    }
    out
}

/// The innermost key a number at `at` belongs to: the last `name =` before it on the line.
fn subkey(line: &str, at: usize) -> String {
    let before = &line[..at];
    let eq = before.rfind('=').unwrap_or(0);
    let name: String = before[..eq]
        .trim_end()
        .chars()
        .rev()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect();
    name.chars().rev().collect()
}

/// Keys that must be positive (0 and a negative value are bad too) and keys that must not be
/// negative.
const POSITIVE: &[&str] = &[
    "xi",
    "min",
    "max",
    "rate",
    "initial",
    "value",
    "T",
    "zeta",
    "duration",
    "step",
    "trace_every",
    "settle_threshold",
    "speed",
    "accel",
    "max_damping",
    "max_error",
    "max_speed",
    "max_accel",
];
const NON_NEGATIVE: &[&str] = &["period", "delay", "rms_from", "sigma_threshold"];

/// Mutations of a TOML file: each number → NaN, ±inf, 1e308, a string (and 0, −1 for the
/// keys above); each array → one element more and one less.
fn toml_mutations(base: &str, kind: Kind, corpus: &mut Vec<Case>) {
    let lines: Vec<&str> = base.lines().collect();
    let mut table = String::new();
    for (li, line) in lines.iter().enumerate() {
        let lineno = li + 1;
        let t = line.trim();
        if t.starts_with('[') {
            table = t.trim_matches(|c| c == '[' || c == ']').to_string();
            continue;
        }
        let Some(eq) = line.find('=') else { continue };
        let key = line[..eq].trim().to_string();
        // The fragment the message must contain: `[table] key` (scenario) or the key (DH).
        let key_needle = match kind {
            Kind::Scenario => format!("[{table}] {key}"),
            _ => key.clone(),
        };
        let at_line = format!("{}:{lineno}:", file_name(kind));
        let with = |range: &std::ops::Range<usize>, v: &str| {
            let mut l = lines.clone();
            let new = format!("{}{v}{}", &line[..range.start], &line[range.end..]);
            l[li] = &new;
            let mut s = l.join("\n");
            s.push('\n');
            s
        };
        for r in numbers(line, eq + 1) {
            let sk = subkey(line, r.start);
            let mut values = vec!["nan", "inf", "-inf", "1e308", "\"x\""];
            // Every key refuses 1e308 (a bound on each, e.g. a DH theta by the angle bound).
            if POSITIVE.contains(&sk.as_str()) {
                values.extend(["0", "-1"]);
            } else if NON_NEGATIVE.contains(&sk.as_str()) {
                values.push("-1");
            }
            if key == "sign" {
                values.extend(["0", "2"]);
            }
            for v in values {
                corpus.push(case(
                    format!("{}:{lineno} {key}/{sk} = {v}", file_name(kind)),
                    kind,
                    with(&r, v),
                    &[&[&at_line], &[&key_needle]],
                ));
            }
        }
        // Arrays of a fixed length: one element more, one less (innermost arrays).
        let b = line.as_bytes();
        for (open, _) in line.match_indices('[').filter(|(i, _)| *i > eq) {
            let Some(close_rel) = line[open + 1..].find(']') else {
                continue;
            };
            let close = open + 1 + close_rel;
            let inner = &line[open + 1..close];
            if inner.contains('[') || inner.trim().is_empty() || b[open + 1] == b'[' {
                continue;
            }
            let elems: Vec<&str> = inner.split(',').map(str::trim).collect();
            let more = format!("{}, {}", inner, elems[0]);
            let less = elems[..elems.len() - 1].join(", ");
            for (label, body) in [("one more", more), ("one less", less)] {
                let r = open + 1..close;
                corpus.push(case(
                    format!("{}:{lineno} {key} {label}", file_name(kind)),
                    kind,
                    with(&r, &body),
                    &[&[&at_line], &[&key_needle]],
                ));
            }
        }
        // Outer lists of pairs (`[limits] position`): one pair more and one less.
        if line.contains("[[") {
            let more = line.replacen("[[", "[[-1.0, 1.0], [", 1);
            let cut = line
                .find("], [")
                .map(|i| format!("{}[{}", &line[..eq + 2], &line[i + 4..]));
            for (label, new) in [("one pair more", Some(more)), ("one pair less", cut)] {
                let Some(new) = new else { continue };
                let mut l = lines.clone();
                l[li] = &new;
                corpus.push(case(
                    format!("{}:{lineno} {key} {label}", file_name(kind)),
                    kind,
                    l.join("\n") + "\n",
                    &[&[&at_line], &[&key_needle]],
                ));
            }
        }
        // Expressions: a wrong type instead of a string.
        if kind == Kind::Scenario && (key == "position" || key == "rpy") && line.contains('"') {
            let q = line.find('"').unwrap();
            let end = q + 1 + line[q + 1..].find('"').unwrap();
            // (An angle of 1e308 rad is a rotation like any other: only a position far out.)
            let far = if key == "position" {
                "\"1e308\""
            } else {
                "\"1e308*t/0\""
            };
            for v in ["1.0", "\"1/0\"", "\"ln(t)\"", "\"sin(\"", far] {
                corpus.push(case(
                    format!("scenario.toml:{lineno} {key}[0] = {v}"),
                    kind,
                    with(&(q..end + 1), v),
                    &[&[&at_line], &[&key_needle, "[target] x", "[target] roll"]],
                ));
            }
        }
    }
}

/// Mutations of the URDF: each number of `xyz`, `rpy`, `lower`, `upper`, `velocity` → NaN,
/// ±inf, a word (and 1e308 where it cannot be a legal value, 0 and −5 for `velocity`).
fn urdf_mutations(corpus: &mut Vec<Case>) {
    let lines: Vec<&str> = BASE_URDF.lines().collect();
    let mut joint = String::new();
    for (li, line) in lines.iter().enumerate() {
        let lineno = li + 1;
        if let Some(p) = line.find("<joint name=\"") {
            joint = line[p + 13..].split('"').next().unwrap().to_string();
        }
        for attr in ["xyz", "rpy", "lower", "upper", "velocity"] {
            let Some(p) = line.find(&format!(" {attr}=\"")) else {
                continue;
            };
            if !line.contains("<origin") && !line.contains("<axis") && !line.contains("<limit") {
                continue;
            }
            let vstart = p + attr.len() + 3;
            let vend = vstart + line[vstart..].find('"').unwrap();
            let element = if line.contains("<axis") {
                "axis"
            } else {
                "other"
            };
            for r in numbers(&line[..vend], vstart) {
                let mut values = vec!["nan", "inf", "-inf", "x"];
                if element != "axis" {
                    values.push("1e308");
                }
                if attr == "velocity" {
                    values.extend(["0", "-5"]);
                }
                for v in values {
                    let new = format!("{}{v}{}", &line[..r.start], &line[r.end..]);
                    let mut l = lines.clone();
                    l[li] = &new;
                    let joint_needle = format!("joint '{joint}'");
                    let attr_needle = format!("{attr}=");
                    corpus.push(case(
                        format!("robot.urdf:{lineno} {joint} {attr} = {v}"),
                        Kind::Urdf,
                        l.join("\n") + "\n",
                        &[
                            &[&format!("robot.urdf:{lineno}:")],
                            &[&joint_needle, &attr_needle],
                        ],
                    ));
                }
            }
        }
    }
}

/// Mutations of the CSV: each cell → NaN, ±inf, a word (1e308 for positions); each `t` → the
/// previous row's `t` and 1e-15 s after it; a row with one field more.
fn csv_mutations(corpus: &mut Vec<Case>) {
    let lines: Vec<&str> = BASE_CSV.lines().collect();
    let columns = ["t", "x", "y", "z"];
    for li in 1..lines.len() {
        let lineno = li + 1;
        let cells: Vec<&str> = lines[li].split(',').collect();
        for (c, col) in columns.iter().enumerate() {
            let mut values: Vec<String> = ["nan", "inf", "-inf", "abc"].map(String::from).to_vec();
            if c > 0 {
                values.push("1e308".into());
            } else if li > 1 {
                let prev: f64 = lines[li - 1].split(',').next().unwrap().parse().unwrap();
                values.push(format!("{prev}"));
                values.push(format!("{}", prev + 1e-15));
            }
            for v in values {
                let mut cells2 = cells.clone();
                cells2[c] = &v;
                let row = cells2.join(",");
                let mut l = lines.clone();
                l[li] = &row;
                let quoted = format!("'{col}'");
                let of = format!("of {col}");
                corpus.push(case(
                    format!("law.csv:{lineno} {col} = {v}"),
                    Kind::Csv,
                    l.join("\n") + "\n",
                    &[&[&format!("law.csv:{lineno}:")], &[&quoted, &of, "t = "]],
                ));
            }
        }
        let row = format!("{},0.0", lines[li]);
        let mut l = lines.clone();
        l[li] = &row;
        corpus.push(case(
            format!("law.csv:{lineno} one field more"),
            Kind::Csv,
            l.join("\n") + "\n",
            &[&[&format!("law.csv:{lineno}:")], &["fields"]],
        ));
    }
}

/// The hand-listed cases of issue 12 that the generator does not produce as such.
fn issue_cases(corpus: &mut Vec<Case>) {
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
        "<child link=\"l2\"/>",
        &[&["robot.urdf:23:"], &["joint 'j3'", "child of two joints"]],
    ));
    // CSV: rows 1e-15 s apart.
    corpus.push(case(
        "CSV rows 1e-15 s apart".into(),
        Kind::Csv,
        BASE_CSV.replacen("0.2,1.02", "0.10000000000000101,1.02", 1),
        &[&["law.csv:4:"], &["apart"]],
    ));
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
