//! Tests.

use super::*;

fn spec(text: &str) -> Result<SweepSpec, SweepError> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/scenarios");
    SweepSpec::from_str(text, "s.toml", &dir)
}

#[test]
fn grid_expands_in_order_and_sets_keys() {
    let s = spec(
        "base = \"paper.toml\"\n[[axis]]\nkey = \"controller.lambda.max\"\nvalues = [14.0, 21.0]\n\
         [[axis]]\nkey = \"drive.T\"\nrange = [0.018, 0.036]\nsteps = 3\n",
    )
    .unwrap();
    let p = s.plan().unwrap();
    assert_eq!(p.runs.len(), 6);
    assert!((p.runs[1].values[1].as_float().unwrap() - 0.027).abs() < 1e-15);
    assert_eq!(p.runs[1].values[0].as_float(), Some(14.0));
    assert_eq!(
        p.describe(&p.runs[5]),
        "controller.lambda.max = 21.0, drive.T = 0.036"
    );
    let t: toml::Table = toml::from_str(&p.runs[5].scenario).unwrap();
    assert_eq!(t["drive"]["T"].as_float(), Some(0.036));
    assert_eq!(t["controller"]["lambda"]["max"].as_float(), Some(21.0));
    p.check().unwrap();
}

#[test]
fn random_design_is_seeded() {
    let text = "base = \"paper.toml\"\n[design]\nkind = \"random\"\nsamples = 5\nseed = 3\n\
                [[axis]]\nkey = \"drive.T\"\nrange = [0.01, 0.04]\n";
    let a = spec(text).unwrap().plan().unwrap();
    let b = spec(text).unwrap().plan().unwrap();
    assert_eq!(a.runs.len(), 5);
    for (x, y) in a.runs.iter().zip(&b.runs) {
        assert_eq!(x.values, y.values);
    }
    let t = a.runs[0].values[0].as_float().unwrap();
    assert!((0.01..=0.04).contains(&t));
}

#[test]
fn bad_sweeps_name_the_key() {
    let cases = [
        ("base = \"paper.toml\"\n", "at least one axis"),
        ("base = \"nope.toml\"\n[[axis]]\nkey = \"drive.T\"\nvalues = [1.0]\n", "cannot read"),
        ("base = \"paper.toml\"\n[[axis]]\nkey = \"drive.T\"\nrange = [0.1, 0.01]\nsteps = 2\n", "drive.T): range"),
        ("base = \"paper.toml\"\n[[axis]]\nkey = \"drive.T\"\nrange = [0.01, 0.1]\n", "steps: needed"),
        ("base = \"paper.toml\"\n[[axis]]\nkey = \"drive..T\"\nvalues = [1.0]\n", "dotted scenario key"),
        ("base = \"paper.toml\"\n[design]\nkind = \"lhs\"\n[[axis]]\nkey = \"drive.T\"\nvalues = [1.0]\n", "kind: 'lhs'"),
        ("base = \"paper.toml\"\nfoo = 1\n", "unknown field"),
        ("base = \"paper.toml\"\nmetric = \"phi_rise\"\n[[axis]]\nkey = \"drive.T\"\nvalues = [0.02]\n", "metric: 'phi_rise' is not a field of summary.json"),
    ];
    for (text, needle) in cases {
        let e = spec(text)
            .and_then(|s| s.plan().map(|_| ()))
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{text}: {e}");
    }
    // A key the scenario does not know fails at the check, naming the run.
    let s = spec("base = \"paper.toml\"\n[[axis]]\nkey = \"drive.tau\"\nvalues = [1.0]\n").unwrap();
    let e = s.plan().unwrap().check().unwrap_err().to_string();
    assert!(
        e.contains("run 0 (drive.tau = 1.0)") && e.contains("tau"),
        "{e}"
    );
    // A key through a value that is not a table.
    let s =
        spec("base = \"paper.toml\"\n[[axis]]\nkey = \"drive.model.x\"\nvalues = [1.0]\n").unwrap();
    let e = s.plan().unwrap_err().to_string();
    assert!(e.contains("'drive.model' is a string"), "{e}");
}

/// `Summary::FIELDS` (what a sweep's `metric` is checked against) is the serialised summary's
/// field names (as sets: the JSON map may reorder them).
#[test]
fn summary_fields_are_the_serialised_ones() {
    let s =
        spec("base = \"paper.toml\"\n[[axis]]\nkey = \"sim.duration\"\nvalues = [0.01]\n").unwrap();
    let p = s.plan().unwrap();
    let scenarios = p.load().unwrap();
    let summaries = p.run_all(&scenarios, || {}).unwrap();
    let keys: Vec<&str> = summaries[0]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    let mut fields = crate::sim::Summary::FIELDS.to_vec();
    let mut keys_sorted = keys.clone();
    fields.sort_unstable();
    keys_sorted.sort_unstable();
    assert_eq!(keys_sorted, fields);
}
