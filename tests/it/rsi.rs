//! RSI protocol layer: the per-cycle path (parse, session, reply; and the simulator's side)
//! allocates nothing, and how long it takes.

use std::hint::black_box;
use std::time::Instant;

use pursuit_core::control::drive::DriveParams;
use pursuit_core::rsi::{
    parse_rob, DatagramBuf, Incoming, ReplyOutcome, RobFrame, RobotControllerSim, RsiSession,
    SessionConfig, SimConfig, SimStatus, TagNames,
};

use crate::alloc_count::allocations_in;

const ROB: &[u8] = br#"<Rob TYPE="KUKA"><RIst X="445.5" Y="0.0" Z="890.0" A="180.0" B="0.0" C="180.0"/><RSol X="445.5" Y="0.0" Z="890.0" A="180.0" B="0.0" C="180.0"/><AIPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/><ASPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/><Delay D="0"/><IPOC>4208163</IPOC></Rob>"#;

#[test]
fn parse_session_and_reply_allocate_nothing() {
    let model = pursuit_core::Model::preset("kr30-3").unwrap();
    let cfg = SessionConfig::default().with_model_limits(&model);
    let mut session = RsiSession::new(cfg).unwrap();
    let mut reply = DatagramBuf::<1024>::new();
    let mut frame = RobFrame::default();
    let tags = TagNames::default();
    let bad: &[u8] = b"<Rob><AIPos A1=\"x\"/><IPOC>5</IPOC></Rob>";
    let count = allocations_in(|| {
        for k in 0..2000 {
            parse_rob(black_box(ROB), &tags, &mut frame).unwrap();
            match session.on_datagram(black_box(ROB)) {
                Incoming::Frame { .. } => {
                    let mut q = session.actual_rad().unwrap();
                    q[0] += 1e-4 * k as f64;
                    session.set_target_rad(&q).unwrap();
                }
                other => panic!("{other:?}"),
            }
            reply.fill(|b| session.write_reply(b)).unwrap();
            // HOLDON path and garbage.
            assert!(matches!(session.on_datagram(bad), Incoming::HoldOn { .. }));
            reply.fill(|b| session.write_reply(b)).unwrap();
            black_box(session.on_datagram(b"\xff\x00<Rob"));
        }
    });
    assert_eq!(count, 0, "{count} allocations");
    assert_eq!(session.stats().frames, 2000);
}

#[test]
fn simulator_cycle_allocates_nothing() {
    let cfg = SimConfig {
        drive: DriveParams::servo2_uniform(0.018, 0.55).unwrap(),
        ..SimConfig::default()
    };
    let mut sim = RobotControllerSim::new(cfg).unwrap();
    let mut session = RsiSession::new(SessionConfig::default()).unwrap();
    let (mut rob, mut sen) = (DatagramBuf::<1024>::new(), DatagramBuf::<1024>::new());
    let count = allocations_in(|| {
        for _ in 0..2000 {
            let bytes = rob.fill(|b| sim.write_datagram(b)).unwrap();
            session.on_datagram(bytes);
            let mut q = session.start_rad().unwrap();
            q[0] += 0.1;
            session.set_target_rad(&q).unwrap();
            let bytes = sen.fill(|b| session.write_reply(b)).unwrap();
            assert_eq!(sim.on_reply(bytes), ReplyOutcome::Accepted);
            assert_eq!(sim.end_cycle(), SimStatus::Running);
        }
    });
    assert_eq!(count, 0, "{count} allocations");
    let a = sim.actual_rad();
    assert!((a[0] - 0.1).abs() < 1e-6, "{a:?}");
}

#[test]
fn time_per_parse_and_reply() {
    let _cpu = crate::common::heavy();
    let mut session = RsiSession::new(SessionConfig::default()).unwrap();
    let mut reply = DatagramBuf::<1024>::new();
    let n = 20_000u32;
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t0 = Instant::now();
        for k in 0..n {
            session.on_datagram(black_box(ROB));
            let mut q = session.actual_rad().unwrap();
            q[1] += 1e-5 * f64::from(k);
            session.set_target_rad(&q).unwrap();
            black_box(reply.fill(|b| session.write_reply(b)).unwrap());
        }
        best = best.min(t0.elapsed().as_nanos() as f64 / f64::from(n));
    }
    println!(
        "rsi: parse + session + reply of a {}-byte datagram: {best:.0} ns (best of 5 x {n})",
        ROB.len()
    );
    // A 4 ms cycle leaves room for the controller: even a debug build stays far below 1 ms.
    assert!(best < 200_000.0, "{best} ns");
}

// ---------------------------------------------------------------------------------------------
// The server loop in-process (no sockets): faults, smooth stop, allocation-free cycle.

mod server {
    use std::path::PathBuf;

    use pursuit_core::control::drive::DriveParams;
    use pursuit_core::rsi::{DatagramBuf, RobotControllerSim, SimConfig, SimStatus};
    use pursuit_core::{forward_kinematics, Data};
    use pursuit_sim::rsi_server::{RsiServer, ServerOptions, ServerStats, StopCause};
    use pursuit_sim::scenario::{LoadOptions, Scenario, TargetSource};
    use pursuit_sim::sim::{self, Sample, Summary, TraceSink};

    use crate::alloc_count::allocations_in;

    pub fn scenario_path() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/scenarios/rsi_kr30.toml")
    }

    /// The camera example: the paper's target seen at 30 Hz with 50 ms latency.
    pub fn camera_scenario_path() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/scenarios/rsi_kr30_camera.toml")
    }

    /// The example scenario with its text edited.
    pub fn scenario_with(edit: impl Fn(String) -> String) -> Scenario {
        let text = std::fs::read_to_string(scenario_path()).unwrap();
        let opts = LoadOptions {
            base_dir: PathBuf::from("."),
        };
        Scenario::from_str(&edit(text), "rsi_kr30.toml", "rsi_kr30", &opts).unwrap()
    }

    pub fn start_deg(s: &Scenario) -> [f64; 6] {
        let mut d = [0.0; 6];
        for (o, q) in d.iter_mut().zip(&s.q0) {
            *o = q.to_degrees();
        }
        d
    }

    /// The simulated controller as `pursuit rsi-sim` configures it (servo T = 0.018 s,
    /// ζ = 0.55, one cycle of pipeline delay, 0.2 ms drive steps).
    pub fn robot(start: [f64; 6], window: f64) -> RobotControllerSim {
        RobotControllerSim::new(SimConfig {
            start_deg: start,
            drive: DriveParams::servo2_uniform(0.018, 0.55).unwrap(),
            window_lower_deg: [-window; 6],
            window_upper_deg: [window; 6],
            pipeline_delay: 1,
            drive_substeps: 20,
            ..SimConfig::default()
        })
        .unwrap()
    }

    /// Run `cycles` cycles; `on_cycle(k, server)` before each; returns AIPos per cycle [deg].
    pub fn run(
        server: &mut RsiServer,
        sim: &mut RobotControllerSim,
        cycles: usize,
        mut on_cycle: impl FnMut(usize, &mut RsiServer),
    ) -> Vec<[f64; 6]> {
        let mut rob = DatagramBuf::<2048>::new();
        let mut out = Vec::with_capacity(cycles);
        for k in 0..cycles {
            on_cycle(k, server);
            out.push(sim.actual_deg());
            let bytes = rob.fill(|b| sim.write_datagram(b)).unwrap();
            if let Some(reply) = server.on_datagram(bytes) {
                sim.on_reply(reply);
            }
            assert_eq!(sim.end_cycle(), SimStatus::Running);
        }
        out
    }

    /// Largest joint speed and acceleration of a trace at 4 ms [deg/s, deg/s²] over `range`.
    // Finite differences over three rows, per axis: indices read like the formula.
    #[allow(clippy::needless_range_loop)]
    fn speed_accel(trace: &[[f64; 6]], range: std::ops::Range<usize>) -> (f64, f64) {
        let h = 0.004;
        let (mut v_max, mut a_max) = (0.0f64, 0.0f64);
        for w in trace[range.start.max(1) - 1..range.end.min(trace.len() - 1) + 1].windows(3) {
            for i in 0..6 {
                let v = (w[2][i] - w[1][i]) / h;
                let a = (w[2][i] - 2.0 * w[1][i] + w[0][i]) / (h * h);
                v_max = v_max.max(v.abs());
                a_max = a_max.max(a.abs());
            }
        }
        (v_max, a_max)
    }

    /// |e| of the tool against the scenario's target for a trace of AIPos [deg] at 4 ms.
    pub fn tool_errors(s: &Scenario, trace: &[(f64, [f64; 6])]) -> Vec<(f64, f64)> {
        let TargetSource::Law(law) = &s.target;
        let mut data = Data::new(&s.model);
        trace
            .iter()
            .map(|(t, a)| {
                let q = a.map(f64::to_radians);
                forward_kinematics(&s.model, &mut data, &q).unwrap();
                let tool = data.world_from_tool().translation.vector;
                (*t, (law.sample(*t).position - tool).norm())
            })
            .collect()
    }

    /// The offline simulation's |e| at every controller tick.
    pub fn offline_errors(s: &Scenario) -> (Vec<(f64, f64)>, Summary) {
        struct Collect(Vec<(f64, f64)>);
        impl TraceSink for Collect {
            fn sample(&mut self, x: &Sample) -> std::io::Result<()> {
                self.0.push((x.t, x.e_norm));
                Ok(())
            }
        }
        let mut c = Collect(Vec::new());
        let summary = sim::run(s, &mut c).unwrap();
        assert!(!summary.diverged, "{summary:?}");
        (c.0, summary)
    }

    /// Compare two |e| series at equal times (ms) from `from` s on: (rms_a, rms_b, max |a − b|).
    pub fn compare(a: &[(f64, f64)], b: &[(f64, f64)], from: f64) -> (f64, f64, f64, usize) {
        let ms = |t: f64| (t * 1000.0).round() as i64;
        let b: std::collections::HashMap<i64, f64> = b.iter().map(|(t, e)| (ms(*t), *e)).collect();
        let (mut sa, mut sb, mut d, mut n) = (0.0, 0.0, 0.0f64, 0usize);
        for (t, ea) in a.iter().filter(|(t, _)| *t >= from) {
            if let Some(eb) = b.get(&ms(*t)) {
                sa += ea * ea;
                sb += eb * eb;
                d = d.max((ea - eb).abs());
                n += 1;
            }
        }
        ((sa / n as f64).sqrt(), (sb / n as f64).sqrt(), d, n)
    }

    /// Serve `scenario` in-process to the simulated robot (window ±120°) for `cycles` cycles:
    /// the tool's |e| against the law at each cycle, and the server's statistics.
    fn serve_in_process(s: &Scenario, cycles: usize) -> (Vec<(f64, f64)>, ServerStats) {
        let opts = ServerOptions {
            window_deg: [120.0; 6],
            ..ServerOptions::default()
        };
        let mut server = RsiServer::new(s, &opts).unwrap();
        let mut sim = robot(start_deg(s), 120.0);
        let trace = run(&mut server, &mut sim, cycles, |_, _| {});
        let timed: Vec<(f64, [f64; 6])> = trace
            .iter()
            .enumerate()
            .map(|(k, a)| (k as f64 * 0.004, *a))
            .collect();
        (tool_errors(s, &timed), server.stats())
    }

    #[test]
    fn server_loop_equals_the_offline_simulation() {
        let _cpu = crate::common::heavy();
        let scenario = scenario_with(|t| t);
        let (live, st) = serve_in_process(&scenario, 2500);
        let (off, summary) = offline_errors(&scenario);
        let (rms_live, rms_off, max_diff, n) = compare(&live, &off, 1.0);
        println!(
            "rsi in-process vs offline, t >= 1 s ({n} ticks): rms |e| {rms_live:.6e} vs \
             {rms_off:.6e} m, max difference {max_diff:.3e} m; offline final {:.6e} m",
            summary.final_error_m
        );
        assert!(n > 2000);
        assert!(max_diff < 1e-4, "{max_diff}");
        assert_eq!(st.cycles, 2500);
        assert!(st.window_clamped == 0 && st.limit_clamped == 0, "{st:?}");
        // The server sees AIPos printed with 6 decimals (1e-6 deg).
        assert!(
            (st.error_final_m - live.last().unwrap().1).abs() < 1e-7,
            "{} vs {:?}",
            st.error_final_m,
            live.last()
        );
    }

    /// A measured-target scenario (camera stream, Kalman estimator) served over RSI in-process
    /// against its offline simulation: the same measurements, the same estimate, the same |e|.
    #[test]
    fn measured_target_over_rsi_equals_the_offline_simulation() {
        let _cpu = crate::common::heavy();
        let scenario = camera_scenario();
        assert!(scenario.measured.is_some());
        let (live, st) = serve_in_process(&scenario, 2500);
        let (off, summary) = offline_errors(&scenario);
        let (rms_live, rms_off, max_diff, n) = compare(&live, &off, 1.0);
        println!(
            "rsi camera in-process vs offline, t >= 1 s ({n} ticks): rms |e| {rms_live:.6e} vs \
             {rms_off:.6e} m, max difference {max_diff:.3e} m; measurements {:?} vs {}",
            st.measurements_used, summary.measurements_used
        );
        assert!(n > 2000);
        assert!(max_diff < 1e-4, "{max_diff}");
        // The estimator took every measurement the offline run took (up to the last cycle).
        let used = st.measurements_used.unwrap();
        assert!(
            used + 1 >= summary.measurements_used && used <= summary.measurements_used,
            "{used}"
        );
        assert_eq!(st.measurements_rejected, Some(0));
        assert_eq!(st.stop_cause, None, "{st:?}");
        // Through the 0.5 s camera dropout the estimate carried the pursuit: still mm-level.
        assert!(st.error_max_after_settle_m.unwrap() < 0.01, "{st:?}");
    }

    /// The RSI example with its target on a belt (encoder + one camera trigger), 6 s.
    fn conveyor_scenario() -> Scenario {
        scenario_with(|t| {
            t.replace(
                "position = [\"0.25*sin(0.5*t) + 1.25\", \"-0.3*t + 1.5\", \"0.3\"]",
                "position = [\"1.25\", \"-0.5\", \"0.3\"]\n\n[conveyor]\ndirection = [0.0, \
                 1.0, 0.0]\nspeed = { mean = 0.25, amplitude = 0.05, frequency = 0.5 }\n\
                 encoder_resolution = 1e-5\nencoder_rate = 1000.0\nencoder_latency = 0.002\n\
                 trigger_time = 0.2\ncamera_latency = 0.05\nnoise_pos = 0.001\nseed = 7",
            )
            .replace("duration = 10.0", "duration = 6.0")
        })
    }

    /// The camera example (`rsi_kr30_camera.toml`).
    fn camera_scenario() -> Scenario {
        Scenario::from_file(&camera_scenario_path()).unwrap()
    }

    /// A conveyor scenario (belt encoder + one camera trigger) over RSI: the tracked |e| equals
    /// the offline simulation's.
    #[test]
    fn conveyor_over_rsi_equals_the_offline_simulation() {
        let _cpu = crate::common::heavy();
        let scenario = conveyor_scenario();
        assert!(scenario.measured.as_ref().unwrap().conveyor.is_some());
        let opts = ServerOptions {
            window_deg: [120.0; 6],
            ..ServerOptions::default()
        };
        let mut server = RsiServer::new(&scenario, &opts).unwrap();
        let mut sim = robot(start_deg(&scenario), 120.0);
        run(&mut server, &mut sim, 1500, |_, _| {});
        let st = server.stats();
        let (off, summary) = offline_errors(&scenario);
        let last = st.last_t_s + 1e-9;
        let tail: Vec<f64> = off
            .iter()
            .filter(|(t, _)| *t <= last)
            .map(|x| x.1)
            .collect();
        let rms_off = (tail.iter().map(|e| e * e).sum::<f64>() / tail.len() as f64).sqrt();
        println!(
            "rsi conveyor in-process vs offline: rms |e| {:.6e} vs {rms_off:.6e} m over {} vs {} \
             cycles; final {:.6e} vs {:.6e} m",
            st.error_rms_m,
            st.tracked_cycles,
            tail.len(),
            st.error_final_m,
            summary.final_error_m
        );
        assert_eq!(st.tracked_cycles as usize, tail.len());
        assert!((st.error_rms_m - rms_off).abs() < 1e-5, "{st:?}");
        assert!(st.error_final_m < 0.005, "{st:?}");
        assert!(st.measurements_used.unwrap() > 1000, "{st:?}");
    }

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
        assert_eq!(server.stop_cause(), Some(StopCause::Requested));
        assert_eq!(server.stats().malformed, 1000);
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
        assert_eq!(st.stop_cause, Some(StopCause::TargetLost), "{st:?}");
        let stop_at = st.stop_at_s.unwrap();
        assert!((stop_at - 1.496).abs() < 0.0051, "{stop_at}");
        let stopped_at = st.stopped_at_s.unwrap();
        assert!(stopped_at > stop_at && stopped_at < stop_at + 1.0, "{st:?}");
        assert!(server.is_holding());
        // Before the loss: pursuit. After it: the program decelerates at 100 deg/s² (the
        // default for joints without an acceleration limit); the underdamped servo (ζ = 0.55)
        // overshoots that step in acceleration by up to exp(−ζπ/√(1−ζ²)) = 12.6 %; then rest.
        let k_stop = (stop_at / 0.004) as usize;
        let (v_before, _) = speed_accel(&trace, k_stop - 50..k_stop);
        assert!(v_before > 5.0, "was moving: {v_before} deg/s");
        let (_, a_after) = speed_accel(&trace, k_stop + 5..trace.len());
        assert!(a_after < 100.0 * 1.14, "stop deceleration {a_after} deg/s²");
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
        let _cpu = crate::common::heavy();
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
}

// ---------------------------------------------------------------------------------------------
// `pursuit rsi` against `pursuit rsi-sim` over UDP on 127.0.0.1.

mod live {
    use std::io::{BufRead, BufReader, Read};
    use std::path::{Path, PathBuf};
    use std::process::{Child, Command, Stdio};
    use std::thread::JoinHandle;
    use std::time::{Duration, Instant};

    use pursuit_sim::scenario::Scenario;
    use serde_json::Value;

    use super::server::{
        camera_scenario_path, compare, offline_errors, scenario_path, start_deg, tool_errors,
    };
    use crate::cli::assert_bad_input;
    use crate::common::bin;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pursuit-rsi-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// Start `pursuit rsi` on a free port; returns the child, its address and a thread
    /// collecting the rest of its stderr.
    fn spawn_server(args: &[&str]) -> (Child, String, JoinHandle<String>) {
        let (child, first, rest) = spawn_server_line(args);
        (child, address_after(&first, "listening on udp "), rest)
    }

    /// Start `pursuit rsi` on a free port; returns the child, the first line it printed
    /// (its addresses) and a thread collecting all of its stderr.
    fn spawn_server_line(args: &[&str]) -> (Child, String, JoinHandle<String>) {
        let mut child = Command::new(bin())
            .args(["rsi", "--listen", "127.0.0.1:0"])
            .args(args)
            .stdin(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("runs pursuit rsi");
        let mut err = BufReader::new(child.stderr.take().unwrap());
        let mut first = String::new();
        err.read_line(&mut first).unwrap();
        let line = first.clone();
        let rest = std::thread::spawn(move || {
            let mut s = first;
            let _ = err.read_to_string(&mut s);
            s
        });
        (child, line, rest)
    }

    /// The address printed after `key` in `line`.
    fn address_after(line: &str, key: &str) -> String {
        line.split(key)
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .unwrap_or_else(|| panic!("no {key:?} in {line:?}"))
            .to_string()
    }

    /// Run `attempt` up to three times until the server reports no late reply and a maximum
    /// reply latency under one cycle; returns the last attempt's (server, robot) statistics.
    fn loop_attempts(mut attempt: impl FnMut() -> (Value, Value)) -> (Value, Value) {
        let mut last = attempt();
        for k in 2..=3 {
            let late = last.0["late_replies"].as_f64().unwrap_or(f64::INFINITY);
            let max = last.0["reply_latency_max_us"]
                .as_f64()
                .unwrap_or(f64::INFINITY);
            if late == 0.0 && max < 4000.0 {
                break;
            }
            eprintln!(
                "attempt {}: {late} late replies, max latency {max} µs; retrying (attempt {k})",
                k - 1
            );
            last = attempt();
        }
        last
    }

    fn start_arg(s: &Scenario) -> String {
        let d = start_deg(s);
        format!(
            "--start-deg={}",
            d.iter()
                .map(|x| format!("{x:.9}"))
                .collect::<Vec<_>>()
                .join(",")
        )
    }

    fn json(path: &Path) -> Value {
        let text =
            std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        serde_json::from_str(&text).unwrap()
    }

    /// Wait for a child with a deadline (kill it and fail past it).
    fn wait(child: &mut Child, what: &str, limit: Duration) -> std::process::ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Some(s) = child.try_wait().unwrap() {
                return s;
            }
            if t0.elapsed() > limit {
                let _ = child.kill();
                panic!("{what} did not finish within {limit:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn read_trace(path: &Path) -> Vec<(f64, [f64; 6])> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
                let mut a = [0.0; 6];
                a.copy_from_slice(&v[1..7]);
                (v[0], a)
            })
            .collect()
    }

    #[test]
    fn rsi_over_udp_for_10_s_tracks_like_the_offline_simulation() {
        let _cpu = crate::common::realtime();
        let dir = temp_dir("udp");
        let path = scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let (srv_json, sim_json, trace) = (
            dir.join("server.json"),
            dir.join("sim.json"),
            dir.join("trace.csv"),
        );
        // A loaded 2-core VM now and then holds a runnable SCHED_FIFO process for several
        // milliseconds (measured: docs/rsi.md §7), which no code can prevent: up to three
        // attempts, of which one must run the 10 s without a late reply.
        let f = |v: &Value, k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
        let (s, r) = loop_attempts(|| {
            let (mut server, addr, server_err) = spawn_server(&[
                "--robot",
                "kr30-3",
                "--scenario",
                path.to_str().unwrap(),
                // A1 turns 105° over the 10 s: AXISCORR configured to ±120° (docs/rsi.md).
                "--window-deg",
                "120",
                "--rt-priority",
                "10",
                "--stats-json",
                srv_json.to_str().unwrap(),
            ]);
            let sim = Command::new(bin())
                .args(["rsi-sim", "--connect", &addr, &start_arg(&scenario)])
                .args(["--T", "0.018", "--zeta", "0.55", "--cycle-ms", "4"])
                .args([
                    "--window-deg",
                    "120",
                    "--duration",
                    "10",
                    "--rt-priority",
                    "10",
                ])
                .args(["--stats-json", sim_json.to_str().unwrap()])
                .args(["--trace", trace.to_str().unwrap()])
                .output()
                .expect("runs pursuit rsi-sim");
            let sim_err = String::from_utf8_lossy(&sim.stderr).to_string();
            let status = wait(&mut server, "pursuit rsi", Duration::from_secs(10));
            let server_err = server_err.join().unwrap();
            println!("{sim_err}{server_err}");
            assert!(sim.status.success(), "{sim_err}");
            assert!(status.success(), "{server_err}");
            (json(&srv_json), json(&sim_json))
        });

        assert_eq!(f(&s, "cycles"), 2500.0, "{s}");
        assert_eq!(f(&s, "malformed"), 0.0, "{s}");
        assert_eq!(f(&s, "late_replies"), 0.0, "{s}");
        assert_eq!(f(&r, "cycles"), 2500.0, "{r}");
        // What the robot saw includes the time the server's process waited to be scheduled
        // after the datagram arrived (`arrival_to_send_*`), which this VM's hypervisor can
        // stretch past a cycle now and then (docs/rsi.md §7, `pursuit rt-check`); the
        // robot keeps the last correction (HOLDON) for such a cycle. Allow 1 %.
        assert!(f(&r, "missing_replies") <= 25.0, "robot side: {r}");
        assert!(f(&s, "reply_latency_p99_us") < 1000.0, "{s}");
        assert!(f(&s, "reply_latency_max_us") < 4000.0, "{s}");
        assert_eq!(s["exit_reason"], "the robot stopped sending");

        // Tracking: the tool error of the robot's trace vs the offline simulation.
        let live = tool_errors(&scenario, &read_trace(&trace));
        let (off, summary) = offline_errors(&scenario);
        let (rms_live, rms_off, max_diff, n) = compare(&live, &off, 1.0);
        println!(
            "rsi over UDP vs offline, t >= 1 s ({n} cycles): rms |e| {rms_live:.6e} vs \
             {rms_off:.6e} m, max difference {max_diff:.3e} m; server: rms after settling \
             {} m, max after settling {} m (offline {:?}), final {} m (offline {:.6e})",
            s["error_rms_after_settle_m"],
            s["error_max_after_settle_m"],
            summary.max_error_after_settle_m,
            s["error_final_m"],
            summary.final_error_m
        );
        assert!(n >= 2240, "{n}");
        assert!((rms_live - rms_off).abs() < 1e-3 && max_diff < 1e-3);
        let off_max = summary.max_error_after_settle_m.unwrap();
        assert!((f(&s, "error_max_after_settle_m") - off_max).abs() < 1e-3);
        assert!((f(&s, "error_final_m") - summary.final_error_m).abs() < 1e-3);
    }

    /// A camera's measurements over UDP (`pursuit live-send`, the scenario's 30 Hz / 50 ms /
    /// 1 mm model) drive the robot through `pursuit rsi --measurements`: after the start the
    /// tool tracks the true law as closely as the offline simulation of the same camera does.
    #[test]
    fn rsi_with_live_camera_measurements_tracks_like_the_offline_simulation() {
        let _cpu = crate::common::realtime();
        let dir = temp_dir("camera");
        let path = camera_scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let (srv_json, trace) = (dir.join("server.json"), dir.join("trace.csv"));
        let (mut server, first, server_err) = spawn_server_line(&[
            "--measurements",
            "127.0.0.1:0",
            "--robot",
            "kr30-3",
            "--scenario",
            path.to_str().unwrap(),
            "--window-deg",
            "120",
            "--rt-priority",
            "10",
            "--stats-json",
            srv_json.to_str().unwrap(),
        ]);
        let rsi_addr = address_after(&first, "listening on udp ");
        let meas_addr = address_after(&first, "measurements on udp ");
        let sender = Command::new(bin())
            .args([
                "live-send",
                "--to",
                &meas_addr,
                "--scenario",
                path.to_str().unwrap(),
            ])
            .args(["--duration", "7"])
            .stderr(Stdio::piped())
            .spawn()
            .expect("runs pursuit live-send");
        let sim = Command::new(bin())
            .args(["rsi-sim", "--connect", &rsi_addr, &start_arg(&scenario)])
            .args(["--T", "0.018", "--zeta", "0.55", "--cycle-ms", "4"])
            .args([
                "--window-deg",
                "120",
                "--duration",
                "6",
                "--rt-priority",
                "10",
            ])
            .args(["--trace", trace.to_str().unwrap()])
            .output()
            .expect("runs pursuit rsi-sim");
        let sent = sender.wait_with_output().unwrap();
        let sent_err = String::from_utf8_lossy(&sent.stderr).to_string();
        let status = wait(&mut server, "pursuit rsi", Duration::from_secs(10));
        let server_err = server_err.join().unwrap();
        println!(
            "{}{server_err}{sent_err}",
            String::from_utf8_lossy(&sim.stderr)
        );
        assert!(sim.status.success() && sent.status.success() && status.success());
        let s = json(&srv_json);
        assert_eq!(s["malformed_measurement_lines"].as_u64(), Some(0), "{s}");
        assert_eq!(s["measurement_queue_overflow"].as_u64(), Some(0), "{s}");
        assert!(s["measurements_used"].as_u64().unwrap() > 150, "{s}");
        assert_eq!(s["stop_cause"], Value::Null, "{s}");

        // The law's time zero is the sender's; the trace's last column is the UNIX time of
        // each robot cycle.
        let epoch: f64 = sent_err
            .split("time zero of the law at UNIX ")
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .and_then(|x| x.parse().ok())
            .unwrap_or_else(|| panic!("no epoch in {sent_err:?}"));
        let rows: Vec<(f64, [f64; 6])> = std::fs::read_to_string(&trace)
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
                let mut a = [0.0; 6];
                a.copy_from_slice(&v[1..7]);
                (v[7] - epoch, a)
            })
            .collect();
        let live = tool_errors(&scenario, &rows);
        let (off, _) = offline_errors(&scenario);
        let rms = |v: &[(f64, f64)], from: f64, to: f64| {
            let w: Vec<f64> = v
                .iter()
                .filter(|(t, _)| *t >= from && *t < to)
                .map(|x| x.1)
                .collect();
            (
                (w.iter().map(|e| e * e).sum::<f64>() / w.len() as f64).sqrt(),
                w.len(),
            )
        };
        let end = rows.last().unwrap().0;
        let ((rms_live, n), (rms_off, _)) = (rms(&live, 2.0, end), rms(&off, 2.0, end));
        println!(
            "rsi with live camera measurements, 2 s to {end:.2} s ({n} cycles): rms |e| \
             {rms_live:.6e} m vs {rms_off:.6e} m offline"
        );
        assert!(n > 800, "{n}");
        assert!((rms_live - rms_off).abs() < 1e-3, "{rms_live} vs {rms_off}");
    }

    /// The reply's names follow the options (dialect, SENTYPE, correction element); a robot
    /// configured for other names accepts no reply and stops RSI after 100 cycles, as a real
    /// controller with `Timeout = 100` would.
    #[test]
    fn reply_names_follow_the_options_and_a_mismatch_stops_rsi() {
        let _cpu = crate::common::realtime();
        let dir = temp_dir("tags");
        let path = scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let sim_json = dir.join("sim.json");
        let run = |server_tags: &[&str], robot_tags: &[&str]| -> (Option<i32>, Value) {
            let mut args = vec!["--robot", "kr30-3", "--scenario", path.to_str().unwrap()];
            args.extend_from_slice(server_tags);
            let (mut server, addr, server_err) = spawn_server(&args);
            let sim = Command::new(bin())
                .args(["rsi-sim", "--connect", &addr, &start_arg(&scenario)])
                .args(["--duration", "1"])
                .args(robot_tags)
                .args(["--stats-json", sim_json.to_str().unwrap()])
                .output()
                .expect("runs pursuit rsi-sim");
            let status = wait(&mut server, "pursuit rsi", Duration::from_secs(10));
            let server_err = server_err.join().unwrap();
            assert!(status.success(), "{server_err}");
            (sim.status.code(), json(&sim_json))
        };
        let custom = ["--tags", "akorr", "--sen-type", "MySensor"];
        let (code, r) = run(&custom, &custom);
        assert_eq!(code, Some(0), "{r}");
        assert!(r["accepted"].as_u64().unwrap() >= 240, "{r}");
        assert_eq!(r["type_mismatch"].as_u64(), Some(0), "{r}");
        let (code, r) = run(&["--axis-tag", "AK"], &["--axis-tag", "AKorr"]);
        assert_eq!(code, Some(1), "{r}");
        assert_eq!(r["accepted"].as_u64(), Some(0), "{r}");
        assert!(r["stopped_after_late"].as_u64().is_some(), "{r}");
    }

    /// Ctrl-C (SIGINT) or a service manager's SIGTERM: a smooth stop, then hold.
    #[test]
    fn rsi_ctrl_c_or_sigterm_brings_the_robot_to_rest_smoothly() {
        for signal in ["INT", "TERM"] {
            ctrl_c_or_sigterm_stops_smoothly(signal);
        }
    }

    fn ctrl_c_or_sigterm_stops_smoothly(signal: &str) {
        let _cpu = crate::common::realtime();
        let dir = temp_dir(&format!("sig{signal}"));
        let path = scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let (srv_json, trace) = (dir.join("server.json"), dir.join("trace.csv"));
        let log = dir.join("server_log.csv");
        let (mut server, addr, server_err) = spawn_server(&[
            "--robot",
            "kr30-3",
            "--scenario",
            path.to_str().unwrap(),
            "--rt-priority",
            "10",
            "--stats-json",
            srv_json.to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
        ]);
        let mut sim = Command::new(bin())
            .args(["rsi-sim", "--connect", &addr, &start_arg(&scenario)])
            .args(["--duration", "3", "--rt-priority", "10"])
            .args(["--trace", trace.to_str().unwrap()])
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(1500));
        let kill = Command::new("kill")
            .args([&format!("-{signal}"), &server.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        assert!(wait(&mut sim, "pursuit rsi-sim", Duration::from_secs(10)).success());
        let status = wait(&mut server, "pursuit rsi", Duration::from_secs(10));
        let err = server_err.join().unwrap();
        assert!(status.success(), "{err}");
        assert!(err.contains("stop requested (Ctrl-C or SIGTERM)"), "{err}");
        let s = json(&srv_json);
        assert_eq!(s["stop_cause"], "requested", "{s}");
        assert_eq!(s["late_replies"], 0, "{s}");
        let stop_at = s["stop_at_s"].as_f64().unwrap();
        let stopped_at = s["stopped_at_s"].as_f64().unwrap();
        assert!(stop_at > 0.5 && stopped_at - stop_at < 1.0, "{s}");
        // The robot's trace: at rest at the end, the deceleration bounded (100 deg/s² program,
        // + 12.6 % servo overshoot), no jump.
        let tr = read_trace(&trace);
        let k0 = (stop_at / 0.004) as usize + 5;
        let h = 0.004;
        let (mut a_max, mut v_end) = (0.0f64, 0.0f64);
        for k in k0..tr.len() - 1 {
            for i in 0..6 {
                let a = (tr[k + 1].1[i] - 2.0 * tr[k].1[i] + tr[k - 1].1[i]) / (h * h);
                a_max = a_max.max(a.abs());
                if k + 50 >= tr.len() {
                    v_end = v_end.max(((tr[k + 1].1[i] - tr[k].1[i]) / h).abs());
                }
            }
        }
        assert!(a_max < 114.0, "deceleration {a_max} deg/s²");
        assert!(v_end < 0.05, "still moving at {v_end} deg/s");

        // The server's own per-cycle log: one row per reply, IPOC rising by 4 ms, the tracking
        // error while pursuing, then the stop ramp and the hold.
        let text = std::fs::read_to_string(&log).unwrap();
        let rows: Vec<Vec<&str>> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect())
            .collect();
        assert_eq!(rows.len() as u64, s["replies"].as_u64().unwrap(), "{s}");
        assert_eq!(s["log_records_dropped"], 0, "{s}");
        assert!(rows.iter().all(|r| r.len() == 17));
        let ipocs: Vec<u64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
        assert!(ipocs.windows(2).all(|w| w[1] > w[0]));
        let phases: Vec<&str> = rows.iter().map(|r| r[16]).collect();
        assert_eq!(phases[0], "tracking");
        assert_eq!(*phases.last().unwrap(), "holding");
        assert!(phases.contains(&"stopping"));
        let tracked = rows.iter().filter(|r| !r[15].is_empty()).count();
        assert_eq!(tracked as u64, s["tracked_cycles"].as_u64().unwrap(), "{s}");
        // AIPos in the log is the robot's trace (the same cycles).
        let last = rows.last().unwrap();
        let a1: f64 = last[3].parse().unwrap();
        assert!((a1 - tr.last().unwrap().1[0]).abs() < 0.01, "{a1}");
    }

    #[test]
    fn rsi_sim_stops_after_100_missing_replies() {
        let _cpu = crate::common::realtime();
        // A "server" that never answers.
        let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let addr = silent.local_addr().unwrap().to_string();
        let dir = temp_dir("timeout");
        let stats = dir.join("sim.json");
        let out = Command::new(bin())
            .args(["rsi-sim", "--connect", &addr, "--duration", "5"])
            .args(["--stats-json", stats.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(err.contains("RSI STOPPED after 100 late replies"), "{err}");
        let r = json(&stats);
        assert_eq!(r["missing_replies"], 100, "{r}");
        assert_eq!(r["stopped_after_late"], 100, "{r}");
        assert!(r["elapsed_s"].as_f64().unwrap() < 1.0, "{r}");
    }

    #[test]
    fn bad_rsi_arguments_give_one_line_and_exit_2() {
        let scen = scenario_path();
        let sc = scen.to_str().unwrap();
        let dir = temp_dir("bad");
        let cont = dir.join("continuous.toml");
        std::fs::write(
            &cont,
            std::fs::read_to_string(&scen)
                .unwrap()
                .replace("period = 0.004", "period = 0.0")
                .replace("delay = 1\n", "")
                .replace("velocity = \"difference\"\n", ""),
        )
        .unwrap();
        let base = ["rsi", "--listen", "127.0.0.1:0", "--robot", "kr30-3"];
        let with = |extra: &[&'static str]| -> Vec<&str> {
            let mut v: Vec<&str> = base.to_vec();
            v.extend_from_slice(extra);
            v
        };
        assert_bad_input(
            &[
                "rsi",
                "--listen",
                "nonsense",
                "--robot",
                "kr30-3",
                "--scenario",
                sc,
            ],
            "--listen nonsense: cannot bind",
        );
        assert_bad_input(
            &[
                "rsi",
                "--listen",
                "127.0.0.1:0",
                "--robot",
                "kr30-3-transport",
                "--scenario",
                sc,
            ],
            "is not the robot of",
        );
        assert_bad_input(
            &[
                "rsi",
                "--listen",
                "127.0.0.1:0",
                "--robot",
                "kr99",
                "--scenario",
                sc,
            ],
            "unknown robot 'kr99'",
        );
        assert_bad_input(
            &[
                "rsi",
                "--listen",
                "127.0.0.1:0",
                "--robot",
                "kr30-3",
                "--scenario",
                cont.to_str().unwrap(),
            ],
            "hold = \"position\"",
        );
        assert_bad_input(&with(&["--scenario", "/nonexistent.toml"]), "cannot read");
        let mut v = with(&["--window-deg", "10,20"]);
        v.extend_from_slice(&["--scenario", sc]);
        assert_bad_input(&v, "--window-deg: expected 1 or 6 values, got 2");
        let mut v = with(&["--idle-timeout", "0"]);
        v.extend_from_slice(&["--scenario", sc]);
        assert_bad_input(&v, "--idle-timeout: must be positive");
        assert_bad_input(
            &[
                "rsi-sim",
                "--connect",
                "127.0.0.1:1",
                "--start-deg",
                "1,2,3",
            ],
            "--start-deg: expected 6 values",
        );
        assert_bad_input(
            &[
                "rsi-sim",
                "--connect",
                "127.0.0.1:1",
                "--start-deg=0,-150,90,0,0,0",
            ],
            "a2 = -150 deg is outside its limits",
        );
        assert_bad_input(
            &["rsi-sim", "--connect", "127.0.0.1:1", "--cycle-ms", "0"],
            "--cycle-ms: must be in 1..=1000",
        );
        assert_bad_input(&["rsi-sim", "--connect", "nowhere"], "--connect nowhere");
        assert_bad_input(
            &["rsi-sim", "--connect", "127.0.0.1:1", "--axis-tag", "1AK"],
            "--axis-tag '1AK': not a valid XML element name",
        );
        assert_bad_input(
            &[base.as_slice(), &["--scenario", sc, "--sen-type", "a\"b"]].concat(),
            "--sen-type 'a\"b': not a valid attribute value",
        );
        assert_bad_input(
            &["rsi-sim", "--connect", "127.0.0.1:1", "--cpu", "4096"],
            "--cpu 4096: no such CPU",
        );
        assert_bad_input(
            &[base.as_slice(), &["--scenario", sc, "--cpu", "4096"]].concat(),
            "--cpu 4096: no such CPU",
        );
        assert_bad_input(
            &[
                base.as_slice(),
                &["--scenario", sc, "--measurements", "nonsense"],
            ]
            .concat(),
            "--measurements nonsense: cannot bind",
        );
        assert_bad_input(
            &["rsi-sim", "--connect", "127.0.0.1:1", "--T=-1"],
            "--T/--zeta",
        );
    }
}

/// `pursuit rt-check`: the host check runs, reports its figures as JSON, and refuses bad input.
mod rt_check {
    use crate::cli::{assert_bad_input, pursuit};

    #[test]
    fn short_check_writes_its_figures() {
        let _cpu = crate::common::realtime();
        let json =
            std::env::temp_dir().join(format!("pursuit-rtcheck-{}.json", std::process::id()));
        let out = pursuit(&[
            "rt-check",
            "--duration",
            "0.4",
            "--cpu",
            "0",
            "--json",
            json.to_str().unwrap(),
        ]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(stdout.contains("wake-up latency (50 wake-ups)"), "{stdout}");
        assert!(stdout.contains("verdict: "), "{stdout}");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        std::fs::remove_file(&json).ok();
        assert_eq!(v["cycle_ms"].as_f64(), Some(4.0));
        assert_eq!(v["wake"]["samples"].as_u64(), Some(50));
        assert_eq!(v["cpu"].as_u64(), Some(0));
        let spun = v["spin_seconds"].as_f64().unwrap();
        assert!((0.2..1.0).contains(&spun), "{spun}");
        for k in ["p50_us", "p99_us", "p999_us", "max_us"] {
            assert!(v["wake"][k].as_f64().unwrap() >= 0.0, "{k}");
        }
        let suitable = v["suitable"].as_bool().unwrap();
        let over =
            v["wake"]["over_cycle"].as_u64().unwrap() + v["stall"]["over_cycle"].as_u64().unwrap();
        assert_eq!(suitable, over == 0);
    }

    #[test]
    fn bad_arguments_are_one_line_errors() {
        assert_bad_input(
            &["rt-check", "--cycle-ms", "0"],
            "--cycle-ms: must be positive",
        );
        assert_bad_input(&["rt-check", "--duration=-1"], "--duration: must be in");
        assert_bad_input(&["rt-check", "--cpu", "9999"], "--cpu 9999: no such CPU");
        assert_bad_input(
            &["rt-check", "--json", "/nonexistent-dir/x.json"],
            "--json: directory /nonexistent-dir does not exist",
        );
        assert_bad_input(
            &["rt-check", "--rt-priority", "0"],
            "--rt-priority: must be in 1..=99",
        );
    }
}
