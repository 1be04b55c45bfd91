//! Tests.

use super::*;

fn grid(duration: f64, dt: f64) -> Vec<f64> {
    (0..=(duration / dt).round() as usize)
        .map(|i| i as f64 * dt)
        .collect()
}

fn check(t: &[f64], cmd: &[f64], tc: f64, z: f64, k: usize, seed: u64) {
    let dt = t[1] - t[0];
    let q = synthesize(t, cmd, tc, z, k as f64 * dt, 0.01, seed);
    let f = fit_joint("j", t, cmd, &q, &IdentifyOptions::default()).unwrap();
    assert!((f.t / tc - 1.0).abs() < 0.05, "T {} vs {tc}", f.t);
    assert!((f.zeta / z - 1.0).abs() < 0.05, "zeta {} vs {z}", f.zeta);
    assert!(
        (f.delay_samples as i64 - k as i64).abs() <= 1,
        "delay {} vs {k}",
        f.delay_samples
    );
}

#[test]
fn step_response_recovers_t_zeta_delay() {
    let t = grid(1.0, 0.004);
    let cmd: Vec<f64> = t
        .iter()
        .map(|&s| if s >= 0.1 { 0.2 } else { 0.0 })
        .collect();
    check(&t, &cmd, 0.036, 0.55, 3, 1);
}

#[test]
fn chirp_recovers_t_zeta_delay() {
    let t = grid(2.0, 0.002);
    let cmd: Vec<f64> = t
        .iter()
        .map(|&s| 0.1 * (2.0 * std::f64::consts::PI * (0.5 * s + 3.0 * s * s)).sin())
        .collect();
    check(&t, &cmd, 0.018, 0.7, 5, 2);
}

#[test]
fn closed_form_matches_fine_rk4_on_uneven_samples_with_delay() {
    // Uneven grid; a delay that is not a multiple of any step; under-, critically and
    // over-damped; both holds.
    let t: Vec<f64> = (0..300)
        .map(|i| i as f64 * 0.004 + 0.0013 * ((i * 7 % 5) as f64))
        .collect();
    let u: Vec<f64> = t
        .iter()
        .map(|&s| (9.0 * s).sin() + (s > 0.3) as u8 as f64)
        .collect();
    for (tc, z) in [(0.03, 0.3), (0.02, 1.0), (0.02, 1.0 + 1e-6), (0.05, 2.5)] {
        for hold in [Hold::Zoh, Hold::Linear] {
            let d = Drive { t: tc, zeta: z };
            let exact = simulate(d, &t, &u, 0.0107, hold).forced;
            let rk4 = simulate_rk4(d, &t, &u, 0.0107, hold, 0.005);
            let err = exact
                .iter()
                .zip(&rk4)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-8, "T {tc} zeta {z} {hold:?}: {err}");
        }
    }
}

#[test]
fn uninformative_and_short_data_are_refused() {
    let t = grid(1.0, 0.004);
    let flat = vec![0.3; t.len()];
    let e = fit_joint("j", &t, &flat, &flat, &IdentifyOptions::default()).unwrap_err();
    assert!(e.contains("no excitation"), "{e}");
    let e = fit_joint(
        "j",
        &t[..5],
        &flat[..5],
        &flat[..5],
        &IdentifyOptions::default(),
    )
    .unwrap_err();
    assert!(e.contains("too few"), "{e}");
}

#[test]
fn parse_detects_columns_and_reports_lines() {
    let mut text = String::from("time,cmd_a,cmd_b,q_a,q_b\n");
    for i in 0..30 {
        text += &format!("{},{},0,{},0\n", i as f64 * 0.01, i, i);
    }
    let r = parse_response(&text, "f.csv").unwrap();
    assert_eq!(r.names, ["q_a", "q_b"]);
    assert_eq!(r.t.len(), 30);
    let bad = text.replace("0.05,5,0,5,0", "0.05,5,0,nan,0");
    let e = parse_response(&bad, "f.csv").unwrap_err().to_string();
    assert!(e.starts_with("f.csv:7: column 4 (q_a):"), "{e}");
    let bad = text.replace("0.05,", "0.01,");
    let e = parse_response(&bad, "f.csv").unwrap_err().to_string();
    assert!(e.contains(":7:") && e.contains("does not increase"), "{e}");
    let e = parse_response("t,cmd1,q1,q2\n", "f.csv")
        .unwrap_err()
        .to_string();
    assert!(e.contains("mismatched columns"), "{e}");
}

#[test]
fn rsi_log_commands_are_start_plus_correction_in_rad() {
    let mut text = String::from(
        "ipoc,t_s,reply_latency_us,a1,a2,a3,a4,a5,a6,ak1,ak2,ak3,ak4,ak5,ak6,error_m,phase\n",
    );
    for i in 0..25 {
        text += &format!(
            "{},{:.3},10.0,{},-90,90,0,0,0,{},0,0,0,0,0,,tracking\n",
            1000 + 4 * i,
            i as f64 * 0.004,
            10.0 + 0.5 * i as f64,
            i as f64
        );
    }
    let r = parse_response(&text, "log.csv").unwrap();
    assert!(r.rsi_log);
    assert_eq!(r.names.len(), 6);
    assert!((r.cmd[0][4] - (10.0f64 + 4.0).to_radians()).abs() < 1e-12);
    assert!((r.q[1][0] + 90f64.to_radians()).abs() < 1e-12);
}
