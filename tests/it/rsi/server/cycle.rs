//! The server cycle by cycle: allocation-free, the IPOC step, late replies, a second RSI run,
//! target loss, datagrams out of range, the window, scenarios RSI cannot run.

#[allow(unused_imports)]
use super::*;

#[test]
fn server_cycle_allocates_nothing() {
    let scenario = scenario_with(|t| t);
    let mut server = RsiServer::new(&scenario, &ServerOptions::default()).unwrap();
    let mut sim = robot(start_deg(&scenario), 90.0);
    // Warm up (latch, first cycles), then count.
    run(&mut server, &mut sim, 10, |_, _| {});
    let mut rob = DatagramBuf::<2048>::new();
    let count = allocations_in(|| {
        for k in 0..500 {
            let bytes = rob.fill(|b| sim.write_datagram(b)).unwrap();
            if let Some(reply) = server.on_datagram(bytes) {
                sim.on_reply(reply);
            }
            server.record_latency(20_000 + k);
            sim.end_cycle();
            // Malformed datagrams (HOLDON, no reply) and the stop ramp too.
            server.on_datagram(b"<Rob><AIPos A1=\"x\"/><IPOC>1</IPOC></Rob>");
            server.on_datagram(b"garbage");
            if k == 250 {
                server.request_stop();
            }
        }
    });
    assert_eq!(count, 0, "{count} allocations");
    assert_eq!(server.stop_cause(), Some(StopReason::Requested));
    assert_eq!(server.stats().malformed, 1000);
}

/// The IPOC step is detected: a robot whose IPOC counts cycles (1 per cycle: KR C2, the
/// public simulators) is served exactly as one whose IPOC counts ms; a robot on a 12 ms
/// cycle with a 4 ms scenario is flagged, not counted as two missed cycles per datagram.
#[test]
fn the_ipoc_step_is_detected_and_times_the_law() {
    let scenario = scenario_with(|t| t);
    let serve = |cycle_ms: u64, ipoc_step: u64, cycles: usize| {
        let opts = ServerOptions {
            window_deg: [120.0; 6],
            ..ServerOptions::default()
        };
        let mut server = RsiServer::new(&scenario, &opts).unwrap();
        let mut sim = RobotControllerSim::new(SimConfig {
            start_deg: start_deg(&scenario),
            drive: DriveParams::servo2_uniform(0.018, 0.55).unwrap(),
            window_lower_deg: [-120.0; 6],
            window_upper_deg: [120.0; 6],
            pipeline_delay: 1,
            drive_substeps: 20,
            cycle_ms,
            ipoc_step,
            ..SimConfig::default()
        })
        .unwrap();
        let trace = run(&mut server, &mut sim, cycles, |_, _| {});
        (trace, server.stats())
    };
    let (ms, st_ms) = serve(4, 0, 1500);
    let (counter, st_counter) = serve(4, 1, 1500);
    assert_eq!(st_ms.ipoc_units_per_cycle, 4, "{st_ms:?}");
    assert_eq!(st_counter.ipoc_units_per_cycle, 1, "{st_counter:?}");
    assert_eq!(ms, counter, "the same law timing whatever the IPOC counts");
    for st in [&st_ms, &st_counter] {
        assert_eq!((st.ipoc_jumps, st.missed_cycles), (0, 0), "{st:?}");
        assert!(!st.ipoc_step_mismatch);
    }
    let (_, st12) = serve(12, 0, 300);
    assert!(st12.ipoc_step_mismatch, "{st12:?}");
    assert_eq!(st12.ipoc_units_per_cycle, 12);
    assert_eq!((st12.ipoc_jumps, st12.missed_cycles), (0, 0), "{st12:?}");
}

/// Replies the test delays on purpose are counted late, on both sides: the server's
/// statistics from the latencies it is given (an injected clock: no real waiting), the
/// robot's from a reply that arrives after its cycle ended; the counts add up.
#[test]
fn replies_delayed_on_purpose_are_counted_late() {
    let scenario = scenario_with(|t| t);
    let mut server = RsiServer::new(&scenario, &ServerOptions::default()).unwrap();
    let mut sim = robot(start_deg(&scenario), 90.0);
    let mut rob = DatagramBuf::<2048>::new();
    let delays_us = [5_000, 12_000, 40_000];
    let mut late_robot = 0;
    for k in 0..100usize {
        let bytes = rob.fill(|b| sim.write_datagram(b)).unwrap();
        let reply = server.on_datagram(bytes).unwrap().to_vec();
        // Every 25th reply (from the 10th) is held back past the cycle's end.
        let delayed = k >= 10 && k % 25 == 10;
        if delayed {
            server.record_latency(delays_us[late_robot % 3] * 1000);
            assert_eq!(sim.end_cycle(), SimStatus::Running);
            assert!(
                matches!(sim.on_reply(&reply), ReplyOutcome::Stale { .. }),
                "a reply after its cycle is stale"
            );
            late_robot += 1;
        } else {
            server.record_latency(50_000);
            assert_eq!(sim.on_reply(&reply), ReplyOutcome::Accepted);
            assert_eq!(sim.end_cycle(), SimStatus::Running);
        }
    }
    let st = server.stats();
    assert_eq!(late_robot, 4);
    assert_eq!(st.replies, 100);
    assert_eq!(st.late_replies, 4, "{st:?}");
    assert!(st.reply_latency_max_us >= 40_000.0, "{st:?}");
    assert!(st.reply_latency_p50_us <= 51.0, "{st:?}");
    let r = sim.stats();
    assert_eq!(r.accepted, 96, "{r:?}");
    assert_eq!(r.late_total, 4, "{r:?}");
    assert_eq!(r.stale, 4, "{r:?}");
    assert_eq!(r.accepted + r.late_total, 100);
}

/// The measured-target servers allocate nothing per cycle either: the scenario's camera
/// stream with its estimator, and live measurements handed in between datagrams.
#[test]
fn measured_server_cycles_allocate_nothing() {
    let scenario = camera_scenario();
    let TargetSource::Law(law) = &scenario.target;
    for live in [false, true] {
        let opts = ServerOptions::default();
        let mut server = if live {
            RsiServer::with_live_measurements(&scenario, &opts).unwrap()
        } else {
            RsiServer::new(&scenario, &opts).unwrap()
        };
        let mut sim = robot(start_deg(&scenario), 90.0);
        let mut rob = DatagramBuf::<2048>::new();
        let mut cycle = |k: u64, server: &mut RsiServer, sim: &mut RobotControllerSim| {
            let t = k as f64 * 0.004;
            if k.is_multiple_of(8) {
                let p = law.sample(t - 0.05);
                server.on_measurement(&pursuit_core::estimator::Measurement {
                    t_measured: t - 0.05,
                    t_arrival: t,
                    position: p.position,
                    orientation: None,
                });
            }
            let bytes = rob.fill(|b| sim.write_datagram(b)).unwrap();
            if let Some(reply) = server.on_datagram_at(bytes, t) {
                sim.on_reply(reply);
            }
            sim.end_cycle();
        };
        for k in 0..50 {
            cycle(k, &mut server, &mut sim);
        }
        let count = allocations_in(|| {
            for k in 50..1050 {
                cycle(k, &mut server, &mut sim);
            }
        });
        assert_eq!(count, 0, "live {live}: {count} allocations");
        let st = server.stats();
        assert!(st.measurements_used.unwrap() > 100, "live {live}: {st:?}");
        assert_eq!(st.stop_cause, None, "live {live}: {st:?}");
    }
}

/// A second RSI run 2 s after the first (the robot moved back to the start pose, IPOC
/// moved on): the server latches the new start, answers it with zero correction first, and
/// pursues from the start again, exactly as in the first run.
#[test]
fn a_second_rsi_run_starts_over_from_its_own_start_pose() {
    let scenario = scenario_with(|t| t);
    let opts = ServerOptions {
        window_deg: [120.0; 6],
        ..ServerOptions::default()
    };
    let mut server = RsiServer::new(&scenario, &opts).unwrap();
    let mut first = robot(start_deg(&scenario), 120.0);
    let run1 = run(&mut server, &mut first, 500, |_, _| {});
    let moved = (0..6)
        .map(|i| (run1[499][i] - run1[0][i]).abs())
        .fold(0.0, f64::max);
    assert!(moved > 5.0, "the first run moved the robot: {moved} deg");
    let mut second = RobotControllerSim::new(SimConfig {
        ipoc_start: first.ipoc() + 2000,
        ..*first.config()
    })
    .unwrap();
    let run2 = run(&mut server, &mut second, 500, |_, _| {});
    let st = server.stats();
    assert_eq!(st.rsi_runs, 2, "{st:?}");
    let latched = st.start_deg.unwrap();
    assert!((0..6).all(|i| (latched[i] - start_deg(&scenario)[i]).abs() < 1e-6));
    // No jump at the start of the second run: the robot follows the same path again.
    for k in 0..500 {
        for i in 0..6 {
            assert!(
                (run2[k][i] - run1[k][i]).abs() < 1e-6,
                "cycle {k}, A{}",
                i + 1
            );
        }
    }
    assert_eq!(st.stop_cause, None, "{st:?}");
}

/// A second RSI run of a measured-target scenario (camera stream, belt) replays the first:
/// the simulated stream or belt starts again from t = 0 with the estimator, nothing is
/// allocated for it, and the robot follows the first run's path.
#[test]
fn a_second_run_of_a_measured_scenario_repeats_the_first() {
    for (name, scenario) in [
        ("camera", camera_scenario()),
        ("conveyor", conveyor_scenario()),
    ] {
        let opts = ServerOptions {
            window_deg: [120.0; 6],
            ..ServerOptions::default()
        };
        let mut server = RsiServer::new(&scenario, &opts).unwrap();
        let mut first = robot(start_deg(&scenario), 120.0);
        let run1 = run(&mut server, &mut first, 750, |_, _| {});
        let used1 = server.stats().measurements_used.unwrap();
        let mut second = RobotControllerSim::new(SimConfig {
            ipoc_start: first.ipoc() + 2000,
            ..*first.config()
        })
        .unwrap();
        let mut rob = DatagramBuf::<2048>::new();
        let mut run2 = Vec::with_capacity(750);
        let count = allocations_in(|| {
            for _ in 0..750 {
                run2.push(second.actual_deg());
                let bytes = rob.fill(|b| second.write_datagram(b)).unwrap();
                if let Some(reply) = server.on_datagram(bytes) {
                    second.on_reply(reply);
                }
                second.end_cycle();
            }
        });
        assert_eq!(count, 0, "{name}: {count} allocations");
        let st = server.stats();
        assert_eq!(st.rsi_runs, 2, "{name}: {st:?}");
        assert_eq!(st.stop_cause, None, "{name}: {st:?}");
        assert!(used1 > 50, "{name}: {used1}");
        for k in 0..750 {
            for i in 0..6 {
                let d = (run2[k][i] - run1[k][i]).abs();
                assert!(d < 1e-6, "{name}: cycle {k}, A{}: {d} deg", i + 1);
            }
        }
    }
}

#[test]
fn target_loss_ramps_the_robot_to_rest_within_its_limits() {
    // The law turns NaN at t = 1.5 s (sqrt of a negative number).
    let scenario = scenario_with(|t| {
        t.replace(
            "\"0.25*sin(0.5*t) + 1.25\"",
            "\"0.25*sin(0.5*t) + 1.25 + 0*sqrt(1.5 - t)\"",
        )
    });
    let opts = ServerOptions {
        window_deg: [120.0; 6],
        ..ServerOptions::default()
    };
    let mut server = RsiServer::new(&scenario, &opts).unwrap();
    let mut sim = robot(start_deg(&scenario), 120.0);
    let trace = run(&mut server, &mut sim, 750, |_, _| {});
    let st = server.stats();
    assert_eq!(st.stop_cause, Some(StopReason::TargetLost), "{st:?}");
    let stop_at = st.stop_at_s.unwrap();
    assert!((stop_at - 1.496).abs() < 0.0051, "{stop_at}");
    let stopped_at = st.stopped_at_s.unwrap();
    assert!(stopped_at > stop_at && stopped_at < stop_at + 1.0, "{st:?}");
    assert!(server.is_holding());
    // Before the loss: pursuit. After it: each joint decelerates at most at its model
    // acceleration limit (kr30-3: v_max/0.4 s; 100 deg/s² for a joint without one); the
    // underdamped servo (ζ = 0.55) overshoots that step in acceleration by up to
    // exp(−ζπ/√(1−ζ²)) = 12.6 %; then rest.
    let k_stop = (stop_at / 0.004) as usize;
    let (v_before, _) = speed_accel(&trace, k_stop - 50..k_stop);
    assert!(v_before > 5.0, "was moving: {v_before} deg/s");
    let a_after = joint_accels(&trace, k_stop + 5..trace.len());
    let limits = stop_decels_deg(&scenario, 100.0);
    for i in 0..6 {
        assert!(
            a_after[i] < limits[i] * 1.14,
            "A{}: stop deceleration {} deg/s² (limit {})",
            i + 1,
            a_after[i],
            limits[i]
        );
    }
    let (v_end, _) = speed_accel(&trace, trace.len() - 50..trace.len());
    assert!(v_end < 0.05, "not at rest: {v_end} deg/s");
}

/// Replace the value of attribute `attr` of element `<element` in a datagram.
fn with_attr(bytes: &[u8], element: &str, attr: &str, value: &str) -> Vec<u8> {
    let text = std::str::from_utf8(bytes).unwrap();
    let el = text.find(&format!("<{element}")).unwrap();
    let at = el + text[el..].find(&format!(" {attr}=\"")).unwrap() + attr.len() + 3;
    let end = at + text[at..].find('"').unwrap();
    format!("{}{value}{}", &text[..at], &text[end..]).into_bytes()
}

#[test]
fn a_datagram_out_of_the_joint_range_is_rejected_counted_and_the_pursuit_goes_on() {
    let scenario = scenario_with(|t| t.replace("duration = 10.0", "duration = 4.0"));
    let opts = ServerOptions {
        window_deg: [120.0; 6],
        ..ServerOptions::default()
    };
    // The same run without and with bad datagrams in the middle: A3 = 1e308 (a finite
    // number the parser accepts), then A5 = 300° (outside ±119°).
    let serve = |bad: &[(usize, &str, &str)]| {
        let mut server = RsiServer::new(&scenario, &opts).unwrap();
        let mut sim = robot(start_deg(&scenario), 120.0);
        let mut rob = DatagramBuf::<2048>::new();
        let mut trace = Vec::new();
        let mut held = Vec::new();
        for k in 0..1000 {
            trace.push((k as f64 * 0.004, sim.actual_deg()));
            let good = rob.fill(|b| sim.write_datagram(b)).unwrap().to_vec();
            let bytes = match bad.iter().find(|(at, _, _)| *at == k) {
                Some((_, attr, v)) => with_attr(&good, "AIPos", attr, v),
                None => good,
            };
            let before = server.session().correction_deg();
            let reply = server.on_datagram_at(&bytes, k as f64 * 0.004);
            let reply = reply.expect("every datagram is answered").to_vec();
            if bad.iter().any(|(at, _, _)| *at == k) {
                // Answered with the last correction and this cycle's IPOC.
                held.push((before, server.session().correction_deg()));
                let ipoc = format!("<IPOC>{}</IPOC>", sim.ipoc());
                assert!(String::from_utf8_lossy(&reply).contains(&ipoc));
            }
            sim.on_reply(&reply);
            assert_eq!(sim.end_cycle(), SimStatus::Running);
        }
        (tool_errors(&scenario, &trace), server.stats(), held)
    };
    let (clean, clean_stats, _) = serve(&[]);
    let (errors, st, held) = serve(&[
        (400, "A3", "1e308"),
        (401, "A3", "1e308"),
        (600, "A5", "300.0"),
    ]);
    assert_eq!(st.rejected_datagrams, 3, "{st:?}");
    assert_eq!(clean_stats.rejected_datagrams, 0);
    assert_eq!((st.controller_faults, st.stop_cause), (0, None), "{st:?}");
    assert_eq!(st.malformed, 0);
    for (before, after) in &held {
        assert_eq!(
            before, after,
            "the correction changed on a rejected datagram"
        );
    }
    // The pursuit went on: the tool tracks the target as in the clean run.
    let (rms_clean, rms, max_diff, n) = compare(&clean, &errors, 3.0);
    assert!(n > 200, "{n}");
    assert!(
        rms < 2e-3 && (rms - rms_clean).abs() < 1e-3,
        "{rms} vs {rms_clean}"
    );
    assert!(
        max_diff < 1e-3,
        "|e| differs by {max_diff} m after the bad datagrams"
    );
    assert!(st.tracked_cycles > 900, "{st:?}");
}

#[test]
fn window_clamp_holds_the_robot_inside_the_window() {
    let scenario = scenario_with(|t| t);
    let opts = ServerOptions {
        window_deg: [5.0; 6],
        ..ServerOptions::default()
    };
    let mut server = RsiServer::new(&scenario, &opts).unwrap();
    let start = start_deg(&scenario);
    let mut sim = robot(start, 90.0);
    let trace = run(&mut server, &mut sim, 1000, |_, _| {});
    let st = server.stats();
    assert!(st.window_clamped > 100, "{st:?}");
    for a in &trace {
        for i in 0..6 {
            // The servo overshoots its setpoint by at most ~13 % of a step (ζ = 0.55).
            assert!((a[i] - start[i]).abs() < 5.5, "axis {} at {}", i + 1, a[i]);
        }
    }
    // No wind-up: the correction sits at the window, the program does not run away.
    let c = server.session().correction_deg();
    assert!((c[0].abs() - 5.0).abs() < 1e-9, "{c:?}");
    // The tool falls behind the target: tracking error grows, no fault.
    assert!(
        st.error_final_m > 0.1 && st.controller_faults == 0,
        "{st:?}"
    );
}

#[test]
fn scenarios_rsi_cannot_run_are_rejected() {
    let opts = ServerOptions::default();
    let cont = scenario_with(|t| {
        t.replace("period = 0.004", "period = 0.0")
            .replace("delay = 1\n", "")
            .replace("velocity = \"difference\"\n", "")
    });
    let e = RsiServer::new(&cont, &opts).err().unwrap().to_string();
    assert!(e.contains("hold = \"position\""), "{e}");
    let measured = scenario_with(|t| t.replace("velocity = \"difference\"", ""));
    let e = RsiServer::new(&measured, &opts).err().unwrap().to_string();
    assert!(e.contains("velocity"), "{e}");
    let odd = scenario_with(|t| t.replace("period = 0.004", "period = 0.0045"));
    let e = RsiServer::new(&odd, &opts).err().unwrap().to_string();
    assert!(e.contains("whole number of ms"), "{e}");
}
