//! `pursuit sweep`: the table does not depend on the number of threads, and bad sweep files
//! are one-line errors with exit code 2.

use std::path::PathBuf;

use crate::cli::{assert_bad_input, pursuit};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn the_table_is_the_same_on_one_and_two_threads() {
    let spec = root().join("python/tests/data/small_sweep.toml");
    let dir = std::env::temp_dir().join(format!("pursuit-sweep-{}", std::process::id()));
    let mut tables = Vec::new();
    for threads in ["1", "2"] {
        let out = dir.join(threads);
        let o = pursuit(&[
            "sweep",
            spec.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--threads",
            threads,
            "--quiet",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        tables.push(std::fs::read_to_string(out.join("results.csv")).unwrap());
        assert!(out.join("plot.svg").exists() && out.join("plot.png").exists());
    }
    assert_eq!(tables[0], tables[1]);
    let rows: Vec<&str> = tables[0].lines().collect();
    assert_eq!(rows.len(), 7, "a header and 6 runs");
    let header: Vec<&str> = rows[0].split(',').collect();
    assert_eq!(&header[..3], ["run", "controller.lambda.max", "drive.T"]);
    assert!(header.contains(&"settle_time_s") && !header.contains(&"wall_time_s"));
    assert!(rows[1].starts_with("0,14.0,0.018,") || rows[1].starts_with("0,14,0.018,"));
    // The runs are the scenario's: run 1 is the paper's adaptive case at T = 0.027 s.
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_sweeps_are_one_line_errors() {
    let dir = std::env::temp_dir().join(format!("pursuit-badsweep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base = root().join("examples/scenarios/paper.toml");
    let base = base.to_str().unwrap();
    let cases = [
        (
            "noaxis.toml",
            format!("base = {base:?}\n"),
            "at least one axis",
        ),
        (
            "key.toml",
            format!("base = {base:?}\n[[axis]]\nkey = \"drive.tau\"\nvalues = [0.01]\n"),
            "run 0 (drive.tau = 0.01)",
        ),
        (
            "range.toml",
            format!("base = {base:?}\n[[axis]]\nkey = \"drive.T\"\nrange = [0.01]\nsteps = 2\n"),
            "range: expected [lo, hi]",
        ),
        (
            "value.toml",
            format!("base = {base:?}\n[[axis]]\nkey = \"drive.T\"\nvalues = [-1.0]\n"),
            "run 0 (drive.T = -1.0)",
        ),
        (
            "syntax.toml",
            format!("base = {base:?}\n[[axis]\n"),
            "syntax.toml: line 2",
        ),
    ];
    for (name, text, needle) in &cases {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let out = dir.join("out");
        assert_bad_input(
            &["sweep", p.to_str().unwrap(), "--out", out.to_str().unwrap()],
            needle,
        );
    }
    assert_bad_input(&["sweep", "/nonexistent.toml"], "cannot read");
    let _ = std::fs::remove_dir_all(&dir);
}
