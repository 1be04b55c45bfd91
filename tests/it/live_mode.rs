//! `pursuit live` (issue 9): its per-tick core against the offline simulation of the same data,
//! and the binaries over UDP.

#[allow(unused_imports)]
use crate::cli::assert_bad_input;
#[allow(unused_imports)]
use crate::estimation::*;

/// `pursuit live`'s per-tick core on a simulated clock, fed the sender's measurements through
/// the wire format (written as `live-send` writes them, parsed and stamped as the receiver
/// does, every 25th line garbage), against the offline simulation of the same data: the same
/// law (shifted to the loop's clock), the same seeded noise draws per sample, the same drives
/// and initial state. The simulated clock makes the run the same whatever the machine's load;
/// the UDP path itself is covered by `live_cli_runs_counts_malformed_lines_and_stops_on_ctrl_c`.
#[test]
fn live_matches_the_offline_simulation_of_the_same_data() {
    use pursuit_sim::live::{parse_line, stamp_line, write_line, ClockMode, LiveConfig, LiveCore};
    use pursuit_sim::measurement::{MeasurementParams, MeasurementStream};
    use pursuit_sim::scenario::TargetSource;

    let (duration, noise, seed) = (3.0, 0.001, 7u64);
    let q0 = load(&paper_measured("", "", 1.0)).q0;
    let initial = format!("[initial]\nq = {q0:?}\n");
    let with_initial =
        |text: String| text.replace("[initial]\noffset = [0.0, 0.0, 0.8]\n", &initial);
    let meas = |start: f64| {
        format!("[measurement]\nrate = 30.0\nlatency = 0.0\nnoise_pos = {noise}\nseed = {seed}\norientation = false\nstart = {start}\n")
    };
    let sc = load(&with_initial(paper_measured("", &meas(0.0), duration)));
    let TargetSource::Law(law) = &sc.target;
    let mut stream = MeasurementStream::new(MeasurementParams {
        rate: 30.0,
        latency: 0.0,
        noise_pos: noise,
        orientation: false,
        seed,
        ..MeasurementParams::default()
    })
    .unwrap();
    let mut cfg = LiveConfig::from_scenario(&sc);
    cfg.robot_sim = true;
    cfg.duration = Some(duration);
    // The sender starts `d` after the loop (its τ = 0 is the loop's t = d); both clocks are
    // UNIX time, as on a real cell.
    let (epoch_unix, d, every) = (1.7e9, 0.1037, 25u64);
    let sender_epoch = epoch_unix + d;
    let send_until = duration - 0.2;
    let mut core = LiveCore::new(&cfg).unwrap();
    let (mut lines, mut garbage, mut malformed, mut sent) = (0u64, 0u64, 0u64, 0u64);
    let mut buf = Vec::with_capacity(256);
    let mut records = Vec::new();
    loop {
        let t = core.next_t();
        let tau = t - d;
        if (0.0..=send_until).contains(&tau) {
            while let Some(m) = stream.poll(tau, &|t| law.sample(t)) {
                lines += 1;
                buf.clear();
                if lines % every == 0 {
                    buf.extend_from_slice(b"{\"t\": oops, \"p\": [1, 2]}\n");
                    garbage += 1;
                } else {
                    write_line(&mut buf, &m, Some(sender_epoch));
                    sent += 1;
                }
                let line = buf.trim_ascii();
                match parse_line(line)
                    .and_then(|l| stamp_line(l, t, epoch_unix, ClockMode::Unix, 0.05))
                {
                    Ok(m) => core.measurement(&m),
                    Err(_) => malformed += 1,
                }
            }
        }
        if t >= duration - 0.6 {
            // Ctrl-C shortly before the end of the data.
            core.request_stop();
        }
        let tick = core.tick();
        records.push((tick.t, core.tool_position(&tick)));
        if tick.done {
            break;
        }
        assert!(records.len() < 10_000, "the run does not end");
    }
    assert_eq!(malformed, garbage);
    assert!(garbage >= 2);
    assert_eq!(core.counters().accepted, sent);
    assert!(core.at_rest() && core.stop_reason() == Some("requested"));

    // The samples replaced by garbage are missing offline too (the noise draws per sample do
    // not depend on drops).
    let bursts: Vec<String> = (1..=lines)
        .filter(|line| line % every == 0)
        .map(|line| {
            format!(
                "{{ start = {}, duration = 0.001 }}",
                d + (line - 1) as f64 / 30.0 - 0.0005
            )
        })
        .collect();
    let offline_meas = format!("{}dropouts = [{}]\n", meas(d), bursts.join(", "));
    let shifted = paper_measured("", &offline_meas, duration)
        .replace("0.5*t)", &format!("0.5*(t - {d}))"))
        .replace("-0.3*t", &format!("-0.3*(t - {d})"));
    let (_, offline) = simulate(&with_initial(shifted));
    let truth = |t: f64| law.sample(t - d).position;
    let (t0, t1) = (d + 1.0, duration - 0.65);
    let (mut sq_live, mut sq_sim, mut worst, mut count) = (0.0, 0.0, 0.0f64, 0);
    for (k, (t, tool)) in records.iter().enumerate() {
        if *t < t0 || *t > t1 {
            continue;
        }
        assert!((offline.t[k] - t).abs() < 1e-9);
        let e_live = (truth(*t) - tool).norm();
        let e_sim = offline.e[k];
        sq_live += e_live * e_live;
        sq_sim += e_sim * e_sim;
        worst = worst.max((e_live - e_sim).abs());
        count += 1;
    }
    let (rms_live, rms_sim) = (
        (sq_live / count as f64).sqrt(),
        (sq_sim / count as f64).sqrt(),
    );
    eprintln!(
        "live vs offline over [{t0:.2}, {t1:.2}] s: rms {:.4} vs {:.4} mm, max |Δe| {:.2e} mm",
        rms_live * 1e3,
        rms_sim * 1e3,
        worst * 1e3
    );
    assert!(count > 300);
    // The wire format rounds t to 1 µs and the position to 1 nm.
    assert!((rms_live - rms_sim).abs() < 1e-6, "{rms_live} vs {rms_sim}");
    assert!(worst < 1e-5, "{worst}");
}

/// `[drive] compensate` in `pursuit live`: the command sent is the program through the inverse
/// servo model (`q + 2ζT·q̇ + T²·q̈`), and the simulated robot follows the program exactly,
/// where without compensation it trails it.
#[test]
fn live_sends_the_compensated_command_and_the_robot_follows_the_program() {
    use pursuit_sim::live::{LiveConfig, LiveCore};
    use pursuit_sim::measurement::{MeasurementParams, MeasurementStream};
    use pursuit_sim::scenario::TargetSource;

    let mut gaps = Vec::new();
    for dc in ["", "compensate = true\n"] {
        let text =
            paper_measured("", CAMERA, 3.0).replace("zeta = 0.55\n", &format!("zeta = 0.55\n{dc}"));
        let sc = load(&text);
        let TargetSource::Law(law) = &sc.target;
        let mut stream = MeasurementStream::new(MeasurementParams {
            rate: 30.0,
            latency: 0.05,
            noise_pos: 0.001,
            seed: 1,
            ..MeasurementParams::default()
        })
        .unwrap();
        let mut cfg = LiveConfig::from_scenario(&sc);
        cfg.robot_sim = true;
        cfg.duration = Some(3.0);
        assert_eq!(cfg.compensation.is_some(), !dc.is_empty());
        let mut core = LiveCore::new(&cfg).unwrap();
        let (mut gap, mut prev) = (0.0f64, None::<[f64; pursuit_core::MAX_DOF]>);
        for _ in 0..500 {
            let t = core.next_t();
            while let Some(m) = stream.poll(t, &|t| law.sample(t)) {
                core.measurement(&m);
            }
            let tick = core.tick();
            let (q, qd, qdd) = (tick.out.q_program, tick.out.qd_program, tick.out.qdd);
            for i in 0..3 {
                let expected = if dc.is_empty() {
                    q[i]
                } else {
                    q[i] + 2.0 * 0.55 * 0.018 * qd[i] + 0.018 * 0.018 * qdd[i]
                };
                assert!((tick.command.0[i] - expected).abs() < 1e-12, "{dc}");
            }
            if let (Some(p), true) = (prev, tick.t > 1.0) {
                for (m, p) in tick.measured_q.iter().zip(&p).take(3) {
                    gap = gap.max((m - p).abs());
                }
            }
            prev = Some(q);
        }
        gaps.push(gap);
    }
    eprintln!(
        "actual − program, max after 1 s [rad]: {:.2e} uncompensated, {:.2e} compensated",
        gaps[0], gaps[1]
    );
    assert!(gaps[0] > 1e-4, "{gaps:?}");
    assert!(gaps[1] < 1e-9, "{gaps:?}");
}

/// `feedback = "program"` in `pursuit live` (and the RSI server, which takes its tracking from
/// the same place): the estimate's lead is the drives' `2ζT` as in the offline simulation, 0
/// with `[drive] compensate`.
#[test]
fn live_takes_the_program_feedback_lead_from_the_drives() {
    use pursuit_core::control::tracking::PursuitFeedback;
    use pursuit_sim::live::LiveConfig;
    for (dc, lead) in [("", 2.0 * 0.55 * 0.018), ("compensate = true\n", 0.0)] {
        let text = paper_measured("feedback = \"program\"", CAMERA, 2.0)
            .replace("zeta = 0.55\n", &format!("zeta = 0.55\n{dc}"));
        let cfg = LiveConfig::from_scenario(&load(&text));
        match cfg.tracking.feedback {
            PursuitFeedback::Program { lead: Some(l) } => {
                assert!((l - lead).abs() < 1e-15, "{dc}: {l} vs {lead}")
            }
            other => panic!("{dc}: {other:?}"),
        }
    }
    let cfg = LiveConfig::from_scenario(&load(&paper_measured("", CAMERA, 2.0)));
    assert_eq!(cfg.tracking.feedback, PursuitFeedback::Measured);
}

/// The binaries: `pursuit live` against `pursuit live-send`, stopped by Ctrl-C (SIGINT).
#[cfg(unix)]
#[test]
fn live_cli_runs_counts_malformed_lines_and_stops_on_ctrl_c() {
    use std::process::{Command, Stdio};
    let dir = std::env::temp_dir().join(format!("pursuit-live-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let stats = dir.join("stats.json");
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = format!("127.0.0.1:{port}");
    let mut live = Command::new(crate::common::bin())
        .args([
            "live",
            "--robot",
            "kr30-3-transport",
            "--listen",
            &addr,
            "--robot-sim",
        ])
        .args(["--stats-json", stats.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Send once it listens (its first line says so), not after a guessed delay.
    let mut live_err = std::io::BufReader::new(live.stderr.take().unwrap());
    let mut first = String::new();
    std::io::BufRead::read_line(&mut live_err, &mut first).unwrap();
    assert!(first.contains("live: listening on"), "{first}");
    let rest = std::thread::spawn(move || {
        let mut s = first;
        let _ = std::io::Read::read_to_string(&mut live_err, &mut s);
        s
    });
    let send = crate::cli::pursuit(&[
        "live-send",
        "--to",
        &addr,
        "--duration",
        "1.0",
        "--garbage-every",
        "10",
    ]);
    assert!(
        send.status.success(),
        "{}",
        String::from_utf8_lossy(&send.stderr)
    );
    let killed = Command::new("kill")
        .args(["-INT", &live.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let out = live.wait_with_output().unwrap();
    let err = rest.join().unwrap();
    assert!(out.status.success(), "{err}");
    assert!(err.contains("malformed line #1"), "{err}");
    let s: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    // Every line the sender sent arrived (loopback); the counts add up.
    let sent_err = String::from_utf8_lossy(&send.stderr);
    let sent: u64 = sent_err
        .split("live-send: ")
        .nth(1)
        .and_then(|r| r.split(" lines").next())
        .and_then(|x| x.trim().parse().ok())
        .unwrap_or_else(|| panic!("no line count in {sent_err:?}"));
    let u = |k: &str| s[k].as_u64().unwrap_or_else(|| panic!("{k} in {s}"));
    let lines_in = u("lines");
    assert_eq!(lines_in, sent, "{s}");
    assert_eq!(u("malformed"), lines_in / 10, "{s}");
    assert_eq!(u("queue_overflow"), 0, "{s}");
    let well_formed = lines_in - u("malformed");
    let used = u("measurements_used");
    assert!(used > 0, "{s}");
    assert!(
        used + u("rejected_measurements") + u("stale_measurements") <= well_formed,
        "{s}"
    );
    assert_eq!(s["stop_reason"], "requested");
    assert_eq!(s["ended_at_rest"], true);
    for key in ["missed_ticks", "period_jitter", "compute", "lateness"] {
        assert!(s["timing"].get(key).is_some(), "{key}: {s}");
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(lines.len() > 200);
    assert_eq!(lines[0]["q"].as_array().unwrap().len(), 3);
    assert!(lines.iter().any(|l| l["phase"] == "tracking"));
    assert_eq!(lines.last().unwrap()["phase"], "stopped");
    let qd = lines.last().unwrap()["qd"].as_array().unwrap();
    assert!(qd.iter().all(|v| v.as_f64().unwrap() == 0.0));
    assert_bad_input(
        &["live", "--listen", "127.0.0.1:0"],
        "give --robot or --scenario",
    );
    assert_bad_input(
        &["live", "--robot", "kr30-3", "--listen", "nowhere"],
        "--listen 'nowhere': not an address",
    );
    // A nanosecond period missed every tick and, the duration counted in ticks, never ended.
    for (period, shown) in [("1e-9", "1e-9"), ("5", "5")] {
        assert_bad_input(
            &[
                "live",
                "--robot",
                "kr30-3",
                "--listen",
                "127.0.0.1:0",
                "--period",
                period,
                "--duration",
                "0.1",
            ],
            &format!("--period: {shown} s is outside [0.0001, 1] s"),
        );
    }
}
