//! Criterion benchmark of the target block: one full sample (position, velocity, acceleration,
//! orientation, ω, ω̇) of an expression law on dual numbers and of a CSV law by cubic spline,
//! against the paper's law written out by hand. `cargo bench --bench target_law`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use pursuit_core::TargetState;
use pursuit_sim::target_law::TargetLaw;

const PAPER: [&str; 3] = ["0.25*sin(0.5*t) + 1.25", "-0.3*t + 1.5", "0.3"];

fn csv_law(rows: usize) -> TargetLaw {
    let mut s = String::from("t,x,y,z\n");
    for i in 0..rows {
        let t = 0.01 * i as f64;
        s += &format!("{t},{},{t},0.3\n", t.sin());
    }
    TargetLaw::from_csv_str(&s, "bench.csv").expect("valid CSV")
}

fn bench_target_law(c: &mut Criterion) {
    let cases = [
        (
            "paper position",
            TargetLaw::from_expressions(&PAPER, None).expect("valid law"),
        ),
        (
            "paper position + rpy",
            TargetLaw::from_expressions(&PAPER, Some(&["0.1*sin(t)", "0.2*cos(0.5*t)", "0.3*t"]))
                .expect("valid law"),
        ),
        ("csv 601 rows, position", csv_law(601)),
    ];
    let mut group = c.benchmark_group("target_law_sample");
    for (name, law) in &cases {
        let mut k = 0u64;
        group.bench_function(*name, |b| {
            b.iter(|| {
                k += 1;
                let t = black_box((k % 400_000) as f64 * 1.3e-5);
                black_box(law.sample(t))
            })
        });
    }
    let mut k = 0u64;
    group.bench_function("reference: the paper law by hand", |b| {
        b.iter(|| {
            k += 1;
            let t = black_box((k % 400_000) as f64 * 1.3e-5);
            let (s, c) = (0.5 * t).sin_cos();
            black_box(TargetState {
                position: Vector3::new(0.25 * s + 1.25, -0.3 * t + 1.5, 0.3),
                velocity: Vector3::new(0.125 * c, -0.3, 0.0),
                acceleration: Vector3::new(-0.0625 * s, 0.0, 0.0),
                ..TargetState::at_rest(Vector3::zeros())
            })
        })
    });
    group.finish();
}

criterion_group!(benches, bench_target_law);
criterion_main!(benches);
