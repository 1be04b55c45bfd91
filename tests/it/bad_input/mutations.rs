//! The generated cases: every number of a base input made NaN, ±inf, huge, of a wrong type or
//! out of sign; every fixed-length array one element longer and shorter.

#[allow(unused_imports)]
use super::*;

/// The numbers in a line after `=` (TOML) or in a CSV row: byte ranges, outside strings.
pub(super) fn numbers(line: &str, from: usize) -> Vec<std::ops::Range<usize>> {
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
pub(super) fn subkey(line: &str, at: usize) -> String {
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
pub(super) const POSITIVE: &[&str] = &[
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
pub(super) const NON_NEGATIVE: &[&str] = &["period", "delay", "rms_from", "sigma_threshold"];

/// Mutations of a TOML file: each number → NaN, ±inf, 1e308, a string (and 0, −1 for the
/// keys above); each array → one element more and one less.
pub(super) fn toml_mutations(base: &str, kind: Kind, corpus: &mut Vec<Case>) {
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
pub(super) fn urdf_mutations(corpus: &mut Vec<Case>) {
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
pub(super) fn csv_mutations(corpus: &mut Vec<Case>) {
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
