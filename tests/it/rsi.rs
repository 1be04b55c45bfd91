//! RSI protocol layer: the per-cycle path (parse, session, reply; and the simulator's side)
//! allocates nothing (its cost: `cargo bench --bench rsi`).

use std::hint::black_box;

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

// ---------------------------------------------------------------------------------------------
// The server loop in-process (no sockets): faults, smooth stop, allocation-free cycle.

mod server {
    use std::path::PathBuf;

    use pursuit_core::control::drive::DriveParams;
    use pursuit_core::rsi::{DatagramBuf, ReplyOutcome, RobotControllerSim, SimConfig, SimStatus};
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

    /// Largest acceleration of each joint of a trace at 4 ms [deg/s²] over `range`.
    pub fn joint_accels(trace: &[[f64; 6]], range: std::ops::Range<usize>) -> [f64; 6] {
        let h = 0.004;
        let mut m = [0.0f64; 6];
        for w in trace[range.start.max(1) - 1..range.end.min(trace.len() - 1) + 1].windows(3) {
            for (i, m) in m.iter_mut().enumerate() {
                *m = m.max(((w[2][i] - 2.0 * w[1][i] + w[0][i]) / (h * h)).abs());
            }
        }
        m
    }

    /// The stop ramp's deceleration per joint [deg/s²]: the model's acceleration limit, else
    /// `default` (`--stop-decel`).
    pub fn stop_decels_deg(s: &Scenario, default: f64) -> [f64; 6] {
        let mut d = [default; 6];
        for (d, j) in d.iter_mut().zip(s.model.joints()) {
            if let Some(a) = j.max_acceleration {
                *d = a.to_degrees();
            }
        }
        d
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
    pub fn serve_in_process(s: &Scenario, cycles: usize) -> (Vec<(f64, f64)>, ServerStats) {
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

    /// `pursuit rsi --measurements` on a simulated clock: the scenario's camera stream written
    /// as `live-send` writes it, parsed and stamped as the receiver does, given to the server
    /// before each datagram, the datagram handled at its cycle's time. The tool's path is the
    /// offline simulation's: what the UDP test cannot assert under load.
    ///
    /// The offline simulation (and the server on a scenario's own stream) gives the estimator
    /// the measurements that arrive by the time the command takes effect, `delay` cycles after
    /// the datagram; a live receiver has only those that arrived by the datagram. With that
    /// look-ahead the two paths are the same computation (to the wire format's rounding);
    /// without it, one cycle less of information costs about 1 % of RMS.
    #[test]
    fn live_measurements_over_rsi_equal_the_offline_simulation() {
        use pursuit_sim::live::{parse_line, stamp_line, write_line, ClockMode};
        use pursuit_sim::measurement::MeasurementStream;

        let scenario = camera_scenario();
        let TargetSource::Law(law) = &scenario.target;
        let params = scenario
            .measured
            .as_ref()
            .unwrap()
            .measurement
            .clone()
            .unwrap();
        let (off, summary) = offline_errors(&scenario);
        let serve = |lookahead: f64| {
            let mut stream = MeasurementStream::new(params.clone()).unwrap();
            let opts = ServerOptions {
                window_deg: [120.0; 6],
                ..ServerOptions::default()
            };
            let mut server = RsiServer::with_live_measurements(&scenario, &opts).unwrap();
            let mut sim = robot(start_deg(&scenario), 120.0);
            let epoch_unix = 1.7e9;
            let mut buf = Vec::with_capacity(256);
            let mut rob = DatagramBuf::<2048>::new();
            let mut trace = Vec::new();
            for k in 0..2500 {
                let t = k as f64 * 0.004;
                let arrival = t + lookahead;
                while let Some(m) = stream.poll(arrival, &|t| law.sample(t)) {
                    buf.clear();
                    write_line(&mut buf, &m, Some(epoch_unix));
                    let m = parse_line(buf.trim_ascii())
                        .and_then(|l| stamp_line(l, arrival, epoch_unix, ClockMode::Unix, 0.05))
                        .unwrap();
                    server.on_measurement(&m);
                }
                trace.push((t, sim.actual_deg()));
                let bytes = rob.fill(|b| sim.write_datagram(b)).unwrap();
                if let Some(reply) = server.on_datagram_at(bytes, t) {
                    sim.on_reply(reply);
                }
                assert_eq!(sim.end_cycle(), SimStatus::Running);
            }
            let st = server.stats();
            assert_eq!(st.stop_cause, None, "{st:?}");
            let (rms_live, rms_off, max_diff, n) =
                compare(&tool_errors(&scenario, &trace), &off, 1.0);
            println!(
                "rsi live measurements on a simulated clock (look-ahead {lookahead} s) vs \
                 offline, t >= 1 s ({n} cycles): rms |e| {rms_live:.6e} vs {rms_off:.6e} m, max \
                 difference {max_diff:.3e} m; measurements {:?} vs {}",
                st.measurements_used, summary.measurements_used
            );
            assert!(n > 2000);
            (rms_live, rms_off, max_diff)
        };
        let (rms_live, rms_off, max_diff) = serve(0.004);
        assert!(max_diff < 1e-6, "{max_diff}");
        assert!((rms_live - rms_off).abs() < 1e-7, "{rms_live} vs {rms_off}");
        let (rms_live, rms_off, max_diff) = serve(0.0);
        assert!(max_diff < 5e-4, "{max_diff}");
        assert!(
            (rms_live / rms_off - 1.0).abs() < 0.03,
            "{rms_live} vs {rms_off}"
        );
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

    // -----------------------------------------------------------------------------------------
    // A real servo: commanded (ASPos + AK) vs actual (AIPos), and the posture of the spare joints.

    /// The UR5's start pose of these tests [rad]: elbow up, wrist 1 and 2 away from the middle
    /// of their ranges (0).
    pub const UR5_START: [f64; 6] = [0.3, -1.2, 1.6, -1.9, -1.57, 0.4];

    /// The UR5 (URDF, tip tool0).
    pub fn ur5() -> pursuit_core::Model {
        crate::common::urdf_robot("pinocchio/ur5_robot.urdf", "tool0")
    }

    /// Tool position of the UR5 at `q` [m].
    pub fn ur5_tool(q: &[f64; 6]) -> [f64; 3] {
        let m = ur5();
        let mut d = Data::new(&m);
        forward_kinematics(&m, &mut d, q).unwrap();
        let p = d.world_from_tool().translation.vector;
        [p.x, p.y, p.z]
    }

    /// The text of a UR5 position task over RSI (4 ms, delay 1, position hold, velocity by
    /// difference, λ = 12, servo T = 0.018 s, ζ = 0.55): the target stands still at `target`,
    /// the robot starts at `q0`; `controller` is added to `[controller]`.
    pub fn ur5_scenario_text(
        q0: &[f64; 6],
        target: [f64; 3],
        controller: &str,
        dur: f64,
    ) -> String {
        let urdf = crate::common::data("pinocchio/ur5_robot.urdf");
        let list = |v: &[f64]| {
            v.iter()
                .map(|x| format!("{x:.12}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "[robot]\nurdf = \"{}\"\ntip = \"tool0\"\n[target]\nposition = [\"{:.12}\", \
             \"{:.12}\", \"{:.12}\"]\n[initial]\nq = [{}]\n[controller]\nxi = 0.8\nperiod = \
             0.004\ndelay = 1\nhold = \"position\"\nvelocity = \"difference\"\nlambda = {{ mode \
             = \"fixed\", value = 12.0 }}\n{controller}\n[drive]\nmodel = \"servo2\"\nT = \
             0.018\nzeta = 0.55\n[sim]\nduration = {dur}\nstep = 0.0002\n",
            urdf.display(),
            target[0],
            target[1],
            target[2],
            list(q0)
        )
    }

    pub fn ur5_scenario(q0: &[f64; 6], target: [f64; 3], controller: &str, dur: f64) -> Scenario {
        let opts = LoadOptions {
            base_dir: PathBuf::from("."),
        };
        let text = ur5_scenario_text(q0, target, controller, dur);
        Scenario::from_str(&text, "ur5.toml", "ur5", &opts).unwrap()
    }

    /// A servo under gravity: AIPos sits a constant 0.59° / 0.90° below the commanded angle
    /// on joints 2 and 3 (what a physics-engine UR5 behind `pursuit rsi` showed), the target
    /// stands still where the *commanded* start pose puts the tool. The program starts at the
    /// commanded pose: the first correction is only the law's first step (not the sag), and the
    /// tracking error falls from the first cycle on — it never grows.
    #[test]
    fn a_sagging_servo_starts_from_the_commanded_pose_and_the_error_never_grows() {
        let start = UR5_START;
        let s = ur5_scenario(&start, ur5_tool(&start), "", 1.0);
        let sag = [0.0, -0.59, -0.90, 0.0, 0.0, 0.0];
        let mut server = RsiServer::new(&s, &ServerOptions::default()).unwrap();
        let mut sim = RobotControllerSim::new(SimConfig {
            start_deg: start.map(f64::to_degrees),
            drive: DriveParams::servo2_uniform(0.018, 0.55).unwrap(),
            pipeline_delay: 1,
            drive_substeps: 20,
            actual_offset_deg: sag,
            ..SimConfig::default()
        })
        .unwrap();
        let (mut rob, mut corrections) = (DatagramBuf::<2048>::new(), Vec::new());
        let mut trace = Vec::new();
        for k in 0..250 {
            trace.push((k as f64 * 0.004, sim.actual_deg()));
            let bytes = rob.fill(|b| sim.write_datagram(b)).unwrap();
            sim.on_reply(server.on_datagram(bytes).unwrap());
            corrections.push(server.session().correction_deg());
            assert_eq!(sim.end_cycle(), SimStatus::Running);
        }
        let e = tool_errors(&s, &trace);
        let first = corrections[0].iter().fold(0.0f64, |m, c| m.max(c.abs()));
        let e0 = e[0].1;
        let e_max_01 = e[..=25].iter().fold(0.0f64, |m, x| m.max(x.1));
        let worst_rise = e
            .windows(2)
            .take(25)
            .fold(0.0f64, |m, w| m.max(w[1].1 - w[0].1));
        println!(
            "sagging servo (A2 -0.59°, A3 -0.90°): first correction max |AK| = {first:.6}° \
             ({:?}); |e| at t = 0: {:.3} mm, at 0.1 s: {:.3} mm, max over the first 0.1 s: \
             {:.3} mm, largest rise between cycles {worst_rise:.3e} m; max over 1 s {:.3} mm, \
             final {:.3} mm",
            corrections[0],
            e0 * 1e3,
            e[25].1 * 1e3,
            e_max_01 * 1e3,
            e.iter().fold(0.0f64, |m, x| m.max(x.1)) * 1e3,
            e.last().unwrap().1 * 1e3
        );
        assert!(e0 > 0.005, "the sag moves the tool: {e0}");
        // The first correction is the law's first step from the commanded pose, ½q̈h², not the
        // sag (0.59° / 0.90° with a program started at AIPos).
        assert!(first < 0.01, "first correction {:?}", corrections[0]);
        // The error never grows at the start: non-increasing cycle by cycle over 0.1 s, and
        // never above its initial value over the whole run.
        assert!(
            worst_rise <= 1e-9,
            "|e| rose by {worst_rise} m within the first 0.1 s"
        );
        assert!(e.iter().all(|x| x.1 <= e0 + 1e-9), "|e| rose above {e0}");
        // And the loop removes the sag from the tool: the program ends offset by it.
        assert!(e.last().unwrap().1 < 0.1 * e0, "{:?}", e.last());
    }

    /// Joint positions of the offline simulation at each trace sample [rad].
    pub fn offline_joints(s: &Scenario) -> Vec<[f64; 6]> {
        struct Collect(Vec<[f64; 6]>);
        impl TraceSink for Collect {
            fn sample(&mut self, x: &Sample) -> std::io::Result<()> {
                let mut q = [0.0; 6];
                q.copy_from_slice(&x.q[..6]);
                self.0.push(q);
                Ok(())
            }
        }
        let mut c = Collect(Vec::new());
        let summary = sim::run(s, &mut c).unwrap();
        assert!(!summary.diverged, "{summary:?}");
        c.0
    }

    /// The UR5 position task with a static target 2.1 cm from the start tool, 2 s, over RSI
    /// in-process and offline, with `controller` keys: the joint traces (RSI's AIPos and the
    /// offline simulation's q) [rad] and the final |e| of each [m].
    fn ur5_static_target(controller: &str) -> (Vec<[f64; 6]>, Vec<[f64; 6]>, f64, f64) {
        let start = UR5_START;
        let p = ur5_tool(&start);
        let target = [p[0] + 0.01, p[1] - 0.01, p[2] + 0.015];
        let s = ur5_scenario(&start, target, controller, 2.0);
        let opts = ServerOptions {
            window_deg: [180.0; 6],
            ..ServerOptions::default()
        };
        let mut server = RsiServer::new(&s, &opts).unwrap();
        let mut sim = robot(start.map(f64::to_degrees), 180.0);
        let trace = run(&mut server, &mut sim, 500, |_, _| {});
        let rsi: Vec<[f64; 6]> = trace.iter().map(|a| a.map(f64::to_radians)).collect();
        let offline = offline_joints(&s);
        let (off_e, _) = offline_errors(&s);
        (
            rsi,
            offline,
            server.stats().error_final_m,
            off_e.last().unwrap().1,
        )
    }

    /// Largest motion of the wrist joints (4, 5, 6) from the first row over a trace [deg].
    fn wrist_motion_deg(trace: &[[f64; 6]]) -> [f64; 3] {
        let mut m = [0.0f64; 3];
        for q in trace {
            for (i, v) in m.iter_mut().enumerate() {
                *v = v.max((q[3 + i] - trace[0][3 + i]).abs().to_degrees());
            }
        }
        m
    }

    /// A position task on six joints leaves three spare: by default (`null_space = "hold"`) they
    /// hold the start posture — with a target held still the wrist moves less than 1°, over
    /// RSI and in the offline simulation alike; `null_space = "centre"` (asked for) still
    /// turns the wrist towards the middle of its ranges, and `"off"` leaves only the task.
    #[test]
    fn a_position_task_holds_the_wrist_still_unless_centring_is_asked_for() {
        let (rsi, off, e_rsi, e_off) = ur5_static_target("");
        let (w_rsi, w_off) = (wrist_motion_deg(&rsi), wrist_motion_deg(&off));
        let (rsi_c, off_c, e_rsi_c, e_off_c) = ur5_static_target("null_space = \"centre\"");
        let (wc_rsi, wc_off) = (wrist_motion_deg(&rsi_c), wrist_motion_deg(&off_c));
        let (rsi_o, _, e_rsi_o, _) = ur5_static_target("null_space = \"off\"");
        let wo_rsi = wrist_motion_deg(&rsi_o);
        println!(
            "UR5 position task, static target 2.1 cm away, 2 s: wrist motion (deg) hold: rsi \
             {w_rsi:.4?} offline {w_off:.4?}, final |e| {e_rsi:.2e} / {e_off:.2e} m; centre: \
             rsi {wc_rsi:.2?} offline {wc_off:.2?}, final |e| {e_rsi_c:.2e} / {e_off_c:.2e} m; \
             off: rsi {wo_rsi:.4?}, final |e| {e_rsi_o:.2e} m"
        );
        for w in w_rsi.iter().chain(&w_off) {
            assert!(*w < 1.0, "hold: wrist moved {w}°");
        }
        assert!(e_rsi < 1e-3 && e_off < 1e-3, "{e_rsi} {e_off}");
        // Centring: wrist 1 (−1.9 rad) and wrist 2 (−1.57 rad) turn towards 0, the middle of
        // their ±2π ranges, by far more than holding does, with the task still met.
        for (rsi, off) in [(&rsi_c, &off_c)] {
            for i in [3, 4] {
                for tr in [rsi, off] {
                    let (q0, q1) = (tr[0][i], tr.last().unwrap()[i]);
                    assert!(q1.abs() < q0.abs() - 0.1, "joint {}: {q0} -> {q1}", i + 1);
                }
            }
        }
        assert!(e_rsi_c < 5e-3 && e_off_c < 5e-3, "{e_rsi_c} {e_off_c}");
        assert!(e_rsi_o < 1e-3, "{e_rsi_o}");
        // Per-joint weights: centring only wrist 3 (weight 0 frees the other joints).
        let (rsi_w, _, _, _) = ur5_static_target(
            "null_space = \"centre\"\nnull_space_weights = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]",
        );
        let ww = wrist_motion_deg(&rsi_w);
        println!("centre, weights [0, 0, 0, 0, 0, 1]: rsi wrist motion {ww:.3?} deg");
        assert!(ww[0] < 1.0 && ww[1] < 1.0, "{ww:?}");
        let (q0, q1) = (rsi_w[0][5], rsi_w.last().unwrap()[5]);
        assert!(q1.abs() < q0.abs() - 0.1, "wrist 3: {q0} -> {q1}");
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
        assert_eq!(st.stop_cause, Some(StopCause::TargetLost), "{st:?}");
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
}

// ---------------------------------------------------------------------------------------------
// `pursuit rsi` against `pursuit rsi-sim` over UDP on 127.0.0.1.

mod live {
    use std::io::{BufRead, BufReader};
    use std::path::{Path, PathBuf};
    use std::process::{Child, Command, Stdio};
    use std::sync::mpsc::Receiver;
    use std::thread::JoinHandle;
    use std::time::{Duration, Instant};

    use pursuit_sim::scenario::Scenario;
    use serde_json::Value;

    use super::server::{
        camera_scenario_path, compare, offline_errors, scenario_path, serve_in_process, start_deg,
        tool_errors,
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
        let (child, first, rest, _) = spawn_server_line(args);
        (child, address_after(&first, "listening on udp "), rest)
    }

    /// Start `pursuit rsi` on a free port; returns the child, the first line it printed
    /// (its addresses), a thread collecting all of its stderr, and each further line of it as
    /// it comes (to wait for an event without guessing how long it takes).
    fn spawn_server_line(args: &[&str]) -> (Child, String, JoinHandle<String>, Receiver<String>) {
        let mut child = Command::new(bin())
            .args(["rsi", "--listen", "127.0.0.1:0"])
            .args(args)
            .stdin(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("runs pursuit rsi");
        let mut err = BufReader::new(child.stderr.take().unwrap());
        // Lines before the one naming the addresses (e.g. what the scenario was given) are
        // kept for the collected stderr.
        let mut first = String::new();
        let mut line = String::new();
        loop {
            let before = first.len();
            if err.read_line(&mut first).unwrap() == 0 {
                break;
            }
            line = first[before..].to_string();
            if line.contains("listening on udp") {
                break;
            }
        }
        let (tx, rx) = std::sync::mpsc::channel();
        let rest = std::thread::spawn(move || {
            let mut s = first;
            let mut l = String::new();
            while err.read_line(&mut l).is_ok_and(|n| n > 0) {
                let _ = tx.send(l.clone());
                s.push_str(&l);
                l.clear();
            }
            s
        });
        (child, line, rest, rx)
    }

    /// Wait for a line of the server's containing `what` (a guard against a hang, not a
    /// timing requirement: the limit is far beyond any load).
    fn wait_for_line(lines: &Receiver<String>, what: &str) {
        let guard = Instant::now() + HANG_GUARD;
        loop {
            let left = guard.saturating_duration_since(Instant::now());
            match lines.recv_timeout(left) {
                Ok(l) if l.contains(what) => return,
                Ok(_) => {}
                Err(e) => panic!("no line with {what:?} from pursuit rsi: {e}"),
            }
        }
    }

    /// How long a process of these tests may take before it is taken for hung and killed:
    /// far beyond any load, so that a test never fails for being slow.
    const HANG_GUARD: Duration = Duration::from_secs(120);

    /// `pursuit rsi-sim` against `addr` in lock-step (each cycle waits for its reply, so the
    /// exchange is the same whatever the load), from the scenario's start pose, with `args`.
    fn rsi_sim(addr: &str, s: &Scenario, args: &[&str]) -> Command {
        let mut c = Command::new(bin());
        c.args(["rsi-sim", "--connect", addr, &start_arg(s), "--lockstep"])
            .args(args);
        c
    }

    /// The address printed after `key` in `line`.
    fn address_after(line: &str, key: &str) -> String {
        line.split(key)
            .nth(1)
            .and_then(|r| r.split_whitespace().next())
            .unwrap_or_else(|| panic!("no {key:?} in {line:?}"))
            .to_string()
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

    /// Wait for a child (kill it and fail if it hangs: see [`HANG_GUARD`]).
    fn wait(child: &mut Child, what: &str) -> std::process::ExitStatus {
        let t0 = Instant::now();
        loop {
            if let Some(s) = child.try_wait().unwrap() {
                return s;
            }
            if t0.elapsed() > HANG_GUARD {
                let _ = child.kill();
                panic!("{what} hung: still running after {HANG_GUARD:?}");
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

    /// The server over real UDP against the simulated controller in lock-step for 10 s of
    /// robot time: every cycle answered with its own IPOC and accepted, the statistics add up,
    /// and the robot's path is the offline simulation's. Lock-step makes the exchange the same
    /// whatever the load on the machine; reply latencies are the soak's business
    /// (docs/rsi.md §7), never a pass/fail figure here.
    #[test]
    fn rsi_over_udp_for_10_s_tracks_like_the_offline_simulation() {
        let dir = temp_dir("udp");
        let path = scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let (srv_json, sim_json, trace) = (
            dir.join("server.json"),
            dir.join("sim.json"),
            dir.join("trace.csv"),
        );
        let f = |v: &Value, k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
        let (mut server, addr, server_err) = spawn_server(&[
            "--robot",
            "kr30-3",
            "--scenario",
            path.to_str().unwrap(),
            // A1 turns 105° over the 10 s: AXISCORR configured to ±120° (docs/rsi.md).
            "--window-deg",
            "120",
            "--stats-json",
            srv_json.to_str().unwrap(),
        ]);
        let sim = rsi_sim(&addr, &scenario, &["--no-pacing"])
            .args(["--T", "0.018", "--zeta", "0.55", "--cycle-ms", "4"])
            .args(["--window-deg", "120", "--duration", "10"])
            .args(["--stats-json", sim_json.to_str().unwrap()])
            .args(["--trace", trace.to_str().unwrap()])
            .output()
            .expect("runs pursuit rsi-sim");
        let sim_err = String::from_utf8_lossy(&sim.stderr).to_string();
        let status = wait(&mut server, "pursuit rsi");
        let server_err = server_err.join().unwrap();
        println!("{sim_err}{server_err}");
        assert!(sim.status.success(), "{sim_err}");
        assert!(status.success(), "{server_err}");
        let (s, r) = (json(&srv_json), json(&sim_json));

        // The robot's side: every cycle's reply parsed, echoed the cycle's IPOC (a reply with
        // another IPOC is counted late, not accepted) and was applied.
        assert_eq!(f(&r, "cycles"), 2500.0, "{r}");
        assert_eq!(f(&r, "accepted"), 2500.0, "{r}");
        for k in ["missing_replies", "late_replies", "malformed_replies"] {
            assert_eq!(f(&r, k), 0.0, "{k}: {r}");
        }
        assert_eq!(f(&r, "duplicate_replies"), 0.0, "{r}");
        // The server's side: one reply per datagram, the counts add up.
        assert_eq!(f(&s, "cycles"), 2500.0, "{s}");
        assert_eq!(f(&s, "replies"), 2500.0, "{s}");
        assert_eq!(f(&s, "malformed"), 0.0, "{s}");
        assert_eq!(f(&s, "missed_cycles"), 0.0, "{s}");
        assert!(f(&s, "late_replies") <= f(&s, "replies"), "{s}");
        let (p50, p99, max) = (
            f(&s, "reply_latency_p50_us"),
            f(&s, "reply_latency_p99_us"),
            f(&s, "reply_latency_max_us"),
        );
        assert!(0.0 < p50 && p50 <= p99 && p99 <= max, "{s}");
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
        assert!(max_diff < 1e-4, "{max_diff}");
        assert!((rms_live - rms_off).abs() < 1e-5);
        let off_max = summary.max_error_after_settle_m.unwrap();
        assert!((f(&s, "error_max_after_settle_m") - off_max).abs() < 1e-4);
        assert!((f(&s, "error_final_m") - summary.final_error_m).abs() < 1e-4);
        // Over UDP the exchange is the in-process one, cycle for cycle (the trace is printed to
        // 1e-6 deg, under 0.1 µm of tool motion).
        let (inproc, _) = serve_in_process(&scenario, 2500);
        assert_eq!(live.len(), inproc.len());
        let worst = live
            .iter()
            .zip(&inproc)
            .map(|(a, b)| (a.1 - b.1).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "UDP vs in-process: {worst} m");
    }

    /// A camera's measurements over UDP (`pursuit live-send`, the scenario's 30 Hz / 50 ms /
    /// 1 mm model) drive the robot through `pursuit rsi --measurements`: every line arrives and
    /// parses, the estimator uses them, every cycle is answered, and the tool converges on the
    /// true target. The path is timed by the wall clock (the measurements' UNIX times), so
    /// how closely it tracks under load is not asserted here: the same path on a simulated
    /// clock equals the offline simulation in
    /// `server::live_measurements_over_rsi_equal_the_offline_simulation`.
    #[test]
    fn rsi_with_live_camera_measurements_tracks_the_target() {
        let dir = temp_dir("camera");
        let path = camera_scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let (srv_json, sim_json, trace) = (
            dir.join("server.json"),
            dir.join("sim.json"),
            dir.join("trace.csv"),
        );
        let (mut server, first, server_err, _) = spawn_server_line(&[
            "--measurements",
            "127.0.0.1:0",
            "--robot",
            "kr30-3",
            "--scenario",
            path.to_str().unwrap(),
            "--window-deg",
            "120",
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
            // Measurements for longer than the robot's 6 s: the target is never lost during
            // the run (the estimator declares a loss 1 s after the last measurement; with the
            // kr30-3's acceleration limits the stop ramp then reaches rest within the run).
            .args(["--duration", "7"])
            .stderr(Stdio::piped())
            .spawn()
            .expect("runs pursuit live-send");
        let sim = rsi_sim(&rsi_addr, &scenario, &[])
            .args(["--T", "0.018", "--zeta", "0.55", "--cycle-ms", "4"])
            .args(["--window-deg", "120", "--duration", "6"])
            .args(["--stats-json", sim_json.to_str().unwrap()])
            .args(["--trace", trace.to_str().unwrap()])
            .output()
            .expect("runs pursuit rsi-sim");
        let sent = sender.wait_with_output().unwrap();
        let sent_err = String::from_utf8_lossy(&sent.stderr).to_string();
        let status = wait(&mut server, "pursuit rsi");
        let server_err = server_err.join().unwrap();
        println!(
            "{}{server_err}{sent_err}",
            String::from_utf8_lossy(&sim.stderr)
        );
        assert!(sim.status.success() && sent.status.success() && status.success());
        let (s, r) = (json(&srv_json), json(&sim_json));
        let u = |v: &Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"));
        // Every cycle answered and accepted (lock-step), one reply per datagram.
        assert_eq!(u(&r, "cycles"), 1500, "{r}");
        assert_eq!(u(&r, "accepted"), 1500, "{r}");
        assert_eq!(u(&s, "replies"), 1500, "{s}");
        // Every line the sender sent arrived and parsed (loopback), and the counts add up.
        let lines_sent: u64 = sent_err
            .split("live-send: ")
            .filter_map(|r| r.split(" lines").next()?.trim().parse().ok())
            .next()
            .unwrap_or_else(|| panic!("no line count in {sent_err:?}"));
        assert_eq!(u(&s, "measurement_lines"), lines_sent, "{s}");
        assert_eq!(u(&s, "malformed_measurement_lines"), 0, "{s}");
        assert_eq!(u(&s, "measurement_queue_overflow"), 0, "{s}");
        let (used, rejected) = (u(&s, "measurements_used"), u(&s, "measurements_rejected"));
        assert!(used > 0 && used + rejected <= lines_sent, "{s}");
        assert_eq!(s["stop_cause"], Value::Null, "{s}");

        // The tool closes on the true target (the law at the trace's UNIX time): the start
        // pose is 0.1 m off, the end far closer.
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
        let during: Vec<f64> = live
            .iter()
            .filter(|(t, _)| (2.0..4.5).contains(t))
            .map(|x| x.1)
            .collect();
        let rms = (during.iter().map(|e| e * e).sum::<f64>() / during.len().max(1) as f64).sqrt();
        println!("rsi with live camera measurements, 2 s to 4.5 s: rms |e| {rms:.6e} m");
        assert!(!during.is_empty());
        assert!(rms < 0.05, "{rms}");
    }

    /// `pursuit identify` reads a `pursuit rsi --log` directly: from the pursuit's own motion it
    /// recovers the simulated robot's servo (T, ζ) and the cycle between a reply and its use.
    #[test]
    fn identify_recovers_the_servo_from_an_rsi_log() {
        let dir = temp_dir("identify");
        let path = scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let log = dir.join("log.csv");
        let (mut server, addr, server_err) = spawn_server(&[
            "--robot",
            "kr30-3",
            "--scenario",
            path.to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
        ]);
        let sim = rsi_sim(
            &addr,
            &scenario,
            &[
                "--no-pacing",
                "--duration",
                "3",
                "--T",
                "0.03",
                "--zeta",
                "0.6",
            ],
        )
        .stderr(Stdio::null())
        .status()
        .expect("runs pursuit rsi-sim");
        assert!(sim.success());
        let status = wait(&mut server, "pursuit rsi");
        let err = server_err.join().unwrap();
        assert!(status.success(), "{err}");
        // The wrist (A4..A6) does not move in a position task that holds it (wrist first): the
        // first of them is refused by name, then they are left out.
        let out = Command::new(bin())
            .args(["identify", log.to_str().unwrap()])
            .output()
            .unwrap();
        let msg = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{msg}");
        assert!(
            msg.contains("joint 4 (columns 13 ak4, 7 a4): no excitation"),
            "{msg}"
        );
        let out = Command::new(bin())
            .args([
                "identify",
                log.to_str().unwrap(),
                "--joints",
                "1,2,3",
                "--json",
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        for j in v["joints"].as_array().unwrap() {
            let (t, z, d) = (
                j["T"].as_f64().unwrap(),
                j["zeta"].as_f64().unwrap(),
                j["delay_s"].as_f64().unwrap(),
            );
            assert!((t / 0.03 - 1.0).abs() < 0.05, "{v}");
            assert!((z / 0.6 - 1.0).abs() < 0.05, "{v}");
            assert!((d - 0.004).abs() < 1e-9, "one cycle: {v}");
        }
    }

    /// The reply's names follow the options (dialect, SENTYPE, correction element); a robot
    /// configured for other names accepts no reply and stops RSI after 100 cycles, as a real
    /// controller with `Timeout = 100` would.
    #[test]
    fn reply_names_follow_the_options_and_a_mismatch_stops_rsi() {
        let dir = temp_dir("tags");
        let path = scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let sim_json = dir.join("sim.json");
        let run = |server_tags: &[&str], robot_tags: &[&str]| -> (Option<i32>, Value) {
            let mut args = vec!["--robot", "kr30-3", "--scenario", path.to_str().unwrap()];
            args.extend_from_slice(server_tags);
            let (mut server, addr, server_err) = spawn_server(&args);
            let sim = rsi_sim(&addr, &scenario, &["--no-pacing", "--duration", "1"])
                .args(robot_tags)
                .args(["--stats-json", sim_json.to_str().unwrap()])
                .output()
                .expect("runs pursuit rsi-sim");
            let status = wait(&mut server, "pursuit rsi");
            let server_err = server_err.join().unwrap();
            assert!(status.success(), "{server_err}");
            (sim.status.code(), json(&sim_json))
        };
        let custom = ["--tags", "akorr", "--sen-type", "MySensor"];
        let (code, r) = run(&custom, &custom);
        assert_eq!(code, Some(0), "{r}");
        assert_eq!(r["accepted"].as_u64(), Some(250), "{r}");
        assert_eq!(r["type_mismatch"].as_u64(), Some(0), "{r}");
        let (code, r) = run(&["--axis-tag", "AK"], &["--axis-tag", "AKorr"]);
        assert_eq!(code, Some(1), "{r}");
        assert_eq!(r["accepted"].as_u64(), Some(0), "{r}");
        assert_eq!(r["malformed_replies"].as_u64(), Some(100), "{r}");
        assert_eq!(r["stopped_after_late"].as_u64(), Some(100), "{r}");
    }

    /// Ctrl-C (SIGINT) or a service manager's SIGTERM: a smooth stop, then hold.
    #[test]
    fn rsi_ctrl_c_or_sigterm_brings_the_robot_to_rest_smoothly() {
        for signal in ["INT", "TERM"] {
            ctrl_c_or_sigterm_stops_smoothly(signal);
        }
    }

    // Per-axis differences: indices read like the formulas.
    #[allow(clippy::needless_range_loop)]
    fn ctrl_c_or_sigterm_stops_smoothly(signal: &str) {
        let dir = temp_dir(&format!("sig{signal}"));
        let path = scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let (srv_json, trace) = (dir.join("server.json"), dir.join("trace.csv"));
        let log = dir.join("server_log.csv");
        let (mut server, first, server_err, lines) = spawn_server_line(&[
            "--robot",
            "kr30-3",
            "--scenario",
            path.to_str().unwrap(),
            "--stats-json",
            srv_json.to_str().unwrap(),
            "--log",
            log.to_str().unwrap(),
        ]);
        let addr = address_after(&first, "listening on udp ");
        // Lock-step on the real-time schedule: the signal comes while the robot moves,
        // whenever the machine lets it, and the run is long enough to come to rest after it.
        let mut sim = rsi_sim(&addr, &scenario, &["--duration", "8"])
            .args(["--trace", trace.to_str().unwrap()])
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        wait_for_line(&lines, "start pose latched");
        std::thread::sleep(Duration::from_millis(1000));
        let kill = Command::new("kill")
            .args([&format!("-{signal}"), &server.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        assert!(wait(&mut sim, "pursuit rsi-sim").success());
        let status = wait(&mut server, "pursuit rsi");
        let err = server_err.join().unwrap();
        assert!(status.success(), "{err}");
        assert!(err.contains("stop requested (Ctrl-C or SIGTERM)"), "{err}");
        let s = json(&srv_json);
        assert_eq!(s["stop_cause"], "requested", "{s}");
        let stop_at = s["stop_at_s"].as_f64().unwrap();
        let stopped_at = s["stopped_at_s"].as_f64().unwrap();
        // The stop ramp's length is the program's (robot time, from the IPOC), not the
        // machine's.
        assert!(stop_at > 0.0 && stopped_at - stop_at < 1.0, "{s}");
        assert!(
            stopped_at < 7.0,
            "the run ended before the robot came to rest: {s}"
        );
        // The robot's trace: at rest at the end, the deceleration bounded (the program's per
        // joint, + 12.6 % servo overshoot), no jump.
        let tr = read_trace(&trace);
        let k0 = (stop_at / 0.004) as usize + 5;
        let h = 0.004;
        let (mut a_max, mut v_end) = ([0.0f64; 6], 0.0f64);
        for k in k0..tr.len() - 1 {
            for i in 0..6 {
                let a = (tr[k + 1].1[i] - 2.0 * tr[k].1[i] + tr[k - 1].1[i]) / (h * h);
                a_max[i] = a_max[i].max(a.abs());
                if k + 50 >= tr.len() {
                    v_end = v_end.max(((tr[k + 1].1[i] - tr[k].1[i]) / h).abs());
                }
            }
        }
        // Each joint at most at its acceleration limit (kr30-3: v_max/0.4 s), + 12.6 %.
        let limits = super::server::stop_decels_deg(&scenario, 100.0);
        for i in 0..6 {
            assert!(
                a_max[i] < limits[i] * 1.14,
                "A{}: deceleration {} deg/s² (limit {})",
                i + 1,
                a_max[i],
                limits[i]
            );
        }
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
        assert_eq!(rows.len(), tr.len(), "one reply per robot cycle");
        assert_eq!(s["log_records_dropped"], 0, "{s}");
        assert!(rows.iter().all(|r| r.len() == 17));
        let ipocs: Vec<u64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
        assert!(ipocs.windows(2).all(|w| w[1] == w[0] + 4));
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

    /// `pursuit rsi` fills in what RSI implies where the scenario does not say it (period =
    /// the 4 ms cycle, position hold, differenced q̇), says so, and serves; an error later in
    /// such a file still names its own line.
    #[test]
    fn rsi_fills_in_what_rsi_implies() {
        let dir = temp_dir("implies");
        let text = std::fs::read_to_string(scenario_path()).unwrap();
        let bare: String = text
            .lines()
            .filter(|l| {
                let l = l.trim_start();
                !(l.starts_with("period") || l.starts_with("hold") || l.starts_with("velocity"))
            })
            .map(|l| format!("{l}\n"))
            .collect();
        let path = dir.join("bare.toml");
        std::fs::write(&path, &bare).unwrap();
        let scenario = Scenario::from_file(&scenario_path()).unwrap();
        let (mut server, addr, err) = spawn_server(&[
            "--robot",
            "kr30-3",
            "--scenario",
            path.to_str().unwrap(),
            "--window-deg",
            "120",
        ]);
        let sim = rsi_sim(&addr, &scenario, &["--no-pacing", "--duration", "0.4"])
            .args(["--window-deg", "120"])
            .output()
            .unwrap();
        let status = wait(&mut server, "pursuit rsi");
        let err = err.join().unwrap();
        assert!(sim.status.success() && status.success(), "{err}");
        assert!(
            err.contains("RSI implies [controller] period = 0.004, hold = \"position\", velocity = \"difference\""),
            "{err}"
        );
        // A bad key after [controller]: its line in the file as written.
        let bad = bare.replace("[drive]", "[drive]\nbogus = 1");
        let line = bad.lines().position(|l| l == "bogus = 1").unwrap() + 1;
        let bad_path = dir.join("bad.toml");
        std::fs::write(&bad_path, &bad).unwrap();
        assert_bad_input(
            &[
                "rsi",
                "--listen",
                "127.0.0.1:0",
                "--robot",
                "kr30-3",
                "--scenario",
                bad_path.to_str().unwrap(),
            ],
            &format!("bad.toml:{line}:"),
        );
    }

    /// A run that never starts is a failure with a clear line: no datagram at all within
    /// `--first-timeout`, or datagrams none of which is usable (a loud warning within the first
    /// cycles, not only at exit).
    #[test]
    fn a_run_that_never_starts_exits_non_zero_with_a_clear_line() {
        let path = scenario_path();
        let sc = path.to_str().unwrap();
        let (mut server, _addr, err) = spawn_server(&[
            "--robot",
            "kr30-3",
            "--scenario",
            sc,
            "--first-timeout",
            "0.3",
        ]);
        let status = wait(&mut server, "pursuit rsi");
        let err = err.join().unwrap();
        assert_eq!(status.code(), Some(1), "{err}");
        assert!(
            err.contains("no RSI run started (no datagram within --first-timeout"),
            "{err}"
        );

        // Datagrams with the wrong names (no AIPos the server knows): 40 of them.
        let (mut server, addr, err) = spawn_server(&[
            "--robot",
            "kr30-3",
            "--scenario",
            sc,
            "--idle-timeout",
            "0.5",
        ]);
        let robot = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        robot.connect(&addr).unwrap();
        for k in 0..40u64 {
            let d = format!(
                "<Rob Type=\"KUKA\"><Joints A1=\"0\" A2=\"-90\" A3=\"90\" A4=\"0\" A5=\"90\" \
                 A6=\"0\"/><IPOC>{}</IPOC></Rob>",
                1000 + 4 * k
            );
            robot.send(d.as_bytes()).unwrap();
        }
        let status = wait(&mut server, "pursuit rsi");
        let err = err.join().unwrap();
        assert_eq!(status.code(), Some(1), "{err}");
        assert!(err.contains("WARNING: 25 datagrams from"), "{err}");
        assert!(err.contains("none usable"), "{err}");
        assert!(
            err.contains("no RSI run started (the robot stopped sending; 40 datagrams"),
            "{err}"
        );
    }

    /// The simulated controller counts a cycle without a reply as late and stops RSI after
    /// `--max-late` of them, as a real one does (cycles are counted, not seconds).
    #[test]
    fn rsi_sim_stops_after_100_missing_replies() {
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
        assert_eq!(r["accepted"], 0, "{r}");
        // The datagrams really went out: 100 of them are waiting at the silent socket.
        silent.set_nonblocking(true).unwrap();
        let mut buf = [0u8; 4096];
        let mut got = 0;
        while silent.recv(&mut buf).is_ok() {
            got += 1;
        }
        assert_eq!(got, 100);
    }

    /// `pursuit rsi --robot URDF --tip LINK` against `pursuit rsi-sim` for 0.4 s with a
    /// sagging servo (AIPos 0.59° / 0.90° below the command on A2 / A3): it serves every cycle
    /// from the commanded start pose, and the error never rises above its start value; a tip
    /// other than the scenario's is a one-line error, exit code 2.
    /// Over UDP: `pursuit rsi-sim --no-aspos` (AIPos, Delay, IPOC only) with the IPOC as a
    /// cycle counter (`--ipoc-step 1`): the server latches the first AIPos, says so, detects the
    /// step and tracks the example scenario for 2 s.
    #[test]
    fn rsi_over_udp_without_aspos_and_a_cycle_counter_tracks() {
        let dir = temp_dir("noaspos");
        let path = scenario_path();
        let scenario = Scenario::from_file(&path).unwrap();
        let (srv_json, sim_json) = (dir.join("server.json"), dir.join("sim.json"));
        let (mut server, addr, server_err) = spawn_server(&[
            "--robot",
            "kr30-3",
            "--scenario",
            path.to_str().unwrap(),
            "--window-deg",
            "120",
            "--stats-json",
            srv_json.to_str().unwrap(),
        ]);
        let sim = rsi_sim(&addr, &scenario, &["--no-pacing", "--no-aspos"])
            .args(["--ipoc-step", "1", "--T", "0.018", "--zeta", "0.55"])
            .args(["--window-deg", "120", "--duration", "2"])
            .args(["--stats-json", sim_json.to_str().unwrap()])
            .output()
            .expect("runs pursuit rsi-sim");
        let sim_err = String::from_utf8_lossy(&sim.stderr).to_string();
        let status = wait(&mut server, "pursuit rsi");
        let server_err = server_err.join().unwrap();
        println!("{sim_err}{server_err}");
        assert!(sim.status.success(), "{sim_err}");
        assert!(status.success(), "{server_err}");
        assert!(server_err.contains("AIPos"), "{server_err}");
        let s = json(&srv_json);
        assert_eq!(s["malformed"].as_f64(), Some(0.0), "{s}");
        assert_eq!(s["ipoc_units_per_cycle"].as_f64(), Some(1.0), "{s}");
        assert_eq!(s["missed_cycles"].as_f64(), Some(0.0), "{s}");
        assert!(s["cycles"].as_f64().unwrap() >= 499.0, "{s}");
        // The example scenario's target starts 0.1 m from the tool: by 2 s it is tracked.
        let e = s["error_final_m"].as_f64().unwrap();
        assert!(e > 0.0 && e < 5e-3, "{s}");
    }

    #[test]
    fn rsi_takes_the_tip_and_refuses_a_mismatch() {
        use super::server::{ur5_scenario, ur5_scenario_text, ur5_tool, UR5_START};
        let dir = temp_dir("tip");
        let path = dir.join("ur5.toml");
        let start = UR5_START;
        std::fs::write(&path, ur5_scenario_text(&start, ur5_tool(&start), "", 5.0)).unwrap();
        let scenario = ur5_scenario(&start, ur5_tool(&start), "", 5.0);
        let urdf = crate::common::data("pinocchio/ur5_robot.urdf");
        let (urdf, sc) = (urdf.to_str().unwrap(), path.to_str().unwrap());
        let (srv_json, sim_json) = (dir.join("server.json"), dir.join("sim.json"));
        let (mut server, addr, server_err) = spawn_server(&[
            "--robot",
            urdf,
            "--tip",
            "tool0",
            "--scenario",
            sc,
            "--idle-timeout",
            "2",
            "--stats-json",
            srv_json.to_str().unwrap(),
        ]);
        // Lock-step: the exchange does not depend on the machine's load.
        let sim = Command::new(bin())
            .args(["rsi-sim", "--connect", &addr, "--robot", urdf])
            .args(["--lockstep", "--no-pacing"])
            .arg(start_arg(&scenario))
            .args([
                "--duration",
                "0.4",
                "--actual-offset-deg=0,-0.59,-0.9,0,0,0",
            ])
            .args(["--stats-json", sim_json.to_str().unwrap()])
            .output()
            .expect("runs pursuit rsi-sim");
        let sim_err = String::from_utf8_lossy(&sim.stderr).to_string();
        let status = wait(&mut server, "pursuit rsi");
        let server_err = server_err.join().unwrap();
        println!("{sim_err}{server_err}");
        assert!(sim.status.success(), "{sim_err}");
        assert!(status.success(), "{server_err}");
        let (s, r) = (json(&srv_json), json(&sim_json));
        assert_eq!(s["cycles"].as_f64(), Some(100.0), "{s}");
        assert_eq!(r["cycles"].as_f64(), Some(100.0), "{r}");
        let latched: Vec<f64> = s["start_deg"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        for (a, b) in latched.iter().zip(start) {
            assert!((a - b.to_degrees()).abs() < 1e-6, "{latched:?}");
        }
        // |e| at the start is the sag's (13.5 mm); the server's largest tracked |e| is no more.
        let sagged: Vec<(f64, [f64; 6])> = vec![(
            0.0,
            [0.0, -0.59, -0.9, 0.0, 0.0, 0.0]
                .iter()
                .zip(start)
                .map(|(o, q)| q.to_degrees() + o)
                .collect::<Vec<_>>()
                .try_into()
                .unwrap(),
        )];
        let e0 = tool_errors(&scenario, &sagged)[0].1;
        let e_max = s["error_max_m"].as_f64().unwrap();
        println!("rsi --tip tool0, sagging servo: |e| at start {e0:.6} m, max {e_max:.6} m");
        assert!(e0 > 0.005 && e_max <= e0 + 1e-6, "{e0} {e_max}");

        let base = ["rsi", "--listen", "127.0.0.1:0", "--robot", urdf];
        assert_bad_input(
            &[base.as_slice(), &["--tip", "ee_link", "--scenario", sc]].concat(),
            "--tip ee_link: ",
        );
        assert_bad_input(
            &[base.as_slice(), &["--tip", "ee_link", "--scenario", sc]].concat(),
            "ends the chain at 'tool0' ([robot] tip)",
        );
        assert_bad_input(
            &[base.as_slice(), &["--tip", "no_link", "--scenario", sc]].concat(),
            "unknown link 'no_link'",
        );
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
            &[
                "rsi-sim",
                "--connect",
                "127.0.0.1:1",
                "--actual-offset-deg=0,-0.6",
            ],
            "--actual-offset-deg: expected 1 or 6 values, got 2",
        );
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

    /// The check runs and reports consistent figures (counts and order of quantiles; the
    /// figures themselves are this machine's, never a pass/fail criterion).
    #[test]
    fn short_check_writes_its_figures() {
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
        assert!(spun > 0.0 && spun.is_finite(), "{spun}");
        let q: Vec<f64> = ["p50_us", "p99_us", "p999_us", "max_us"]
            .iter()
            .map(|k| v["wake"][k].as_f64().unwrap())
            .collect();
        assert!(q[0] >= 0.0 && q.windows(2).all(|w| w[0] <= w[1]), "{q:?}");
        assert!(v["wake"]["over_cycle"].as_u64().unwrap() <= 50);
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

// ---------------------------------------------------------------------------------------------
// Issue 15: robots shaped like the public RSI configurations, and a safe start far from the
// target.

mod peers {
    use std::path::PathBuf;

    use pursuit_core::control::drive::DriveParams;
    use pursuit_core::rsi::{DatagramBuf, RobotControllerSim, SimConfig, SimStatus};
    use pursuit_core::{forward_kinematics, Data, Model};
    use pursuit_sim::rsi_server::{RsiServer, ServerOptions, ServerStats};
    use pursuit_sim::scenario::{LoadOptions, Scenario};

    /// The ROS-Industrial home pose of a KUKA six-axis arm [deg].
    const HOME_DEG: [f64; 6] = [0.0, -90.0, 90.0, 0.0, 90.0, 0.0];

    fn scenario(text: &str) -> Scenario {
        let opts = LoadOptions {
            base_dir: PathBuf::from("."),
        };
        Scenario::from_str(text, "peers.toml", "peers", &opts).unwrap()
    }

    /// The KR 30-3 (preset, with its acceleration limits) from the home pose, a position task
    /// to a static target `distance` m away, RSI settings, `[controller]` lines `extra`.
    fn far_start(distance: f64, period: f64, extra: &str, duration: f64) -> Scenario {
        let model = Model::preset("kr30-3").unwrap();
        let mut d = Data::new(&model);
        let q0 = HOME_DEG.map(f64::to_radians);
        forward_kinematics(&model, &mut d, &q0).unwrap();
        let p0 = d.tool_position();
        // Down, to the side and back: A1 turns about 75°, inside a ±120° correction window.
        let u = nalgebra::Vector3::new(-0.5, 1.0, -0.6).normalize();
        let t = p0 + u * distance;
        scenario(&format!(
            "[robot]\npreset = \"kr30-3\"\n\
             [target]\nposition = [\"{}\", \"{}\", \"{}\"]\n\
             [initial]\nq = [{}]\n\
             [controller]\nxi = 0.8\nperiod = {period}\ndelay = 1\nhold = \"position\"\n\
             velocity = \"difference\"\nlambda = {{ mode = \"fixed\", value = 12.0 }}\n{extra}\n\
             [drive]\nmodel = \"servo2\"\nT = 0.018\nzeta = 0.55\n\
             [sim]\nduration = {duration}\nstep = 0.0002\n",
            t.x,
            t.y,
            t.z,
            q0.map(|v| format!("{v:.17}")).join(", ")
        ))
    }

    fn sim_config(s: &Scenario, cycle_ms: u64, ipoc_step: u64, aspos: bool) -> SimConfig {
        let mut start = [0.0; 6];
        for (o, q) in start.iter_mut().zip(&s.q0) {
            *o = q.to_degrees();
        }
        SimConfig {
            start_deg: start,
            drive: DriveParams::servo2_uniform(0.018, 0.55).unwrap(),
            window_lower_deg: [-120.0; 6],
            window_upper_deg: [120.0; 6],
            pipeline_delay: 1,
            drive_substeps: 20,
            cycle_ms,
            ipoc_step,
            send_aspos: aspos,
            ..SimConfig::default()
        }
    }

    /// A datagram shaped like the kroshu kuka_drivers configuration: `RIst`, `AIPos`, `EIPos`,
    /// `Delay`, `IPOC` — no `ASPos` (the simulator wrote none).
    fn kroshu_shaped(bytes: &[u8]) -> Vec<u8> {
        let text = std::str::from_utf8(bytes).unwrap();
        assert!(!text.contains("ASPos"), "{text}");
        let at = text.find("<AIPos").unwrap();
        let end = at + text[at..].find("/>").unwrap() + 2;
        format!(
            "{}<RIst X=\"1170.0\" Y=\"0.0\" Z=\"1640.0\" A=\"0.0\" B=\"90.0\" C=\"0.0\"/>{}\
             <EIPos E1=\"0.0\" E2=\"0.0\" E3=\"0.0\" E4=\"0.0\" E5=\"0.0\" E6=\"0.0\"/>{}",
            &text[..at],
            &text[at..end],
            &text[end..]
        )
        .into_bytes()
    }

    struct Served {
        /// AIPos per cycle [deg].
        actual: Vec<[f64; 6]>,
        /// The program's accelerations per cycle [rad/s²].
        qdd: Vec<[f64; 6]>,
        stats: ServerStats,
    }

    fn serve(s: &Scenario, cfg: SimConfig, cycles: usize, reshape: bool) -> Served {
        let opts = ServerOptions {
            window_deg: [120.0; 6],
            ..ServerOptions::default()
        };
        let mut server = RsiServer::new(s, &opts).unwrap();
        let mut sim = RobotControllerSim::new(cfg).unwrap();
        let mut rob = DatagramBuf::<2048>::new();
        let (mut actual, mut qdd) = (Vec::new(), Vec::new());
        for _ in 0..cycles {
            actual.push(sim.actual_deg());
            let bytes = rob.fill(|b| sim.write_datagram(b)).unwrap().to_vec();
            let bytes = if reshape {
                kroshu_shaped(&bytes)
            } else {
                bytes
            };
            if let Some(reply) = server.on_datagram(&bytes) {
                sim.on_reply(reply);
            }
            let a = server.program_accel();
            qdd.push([a[0], a[1], a[2], a[3], a[4], a[5]]);
            if sim.end_cycle() != SimStatus::Running {
                break;
            }
        }
        Served {
            actual,
            qdd,
            stats: server.stats(),
        }
    }

    /// From the ROS-I home pose 2 m from the target: over the first second the program's
    /// joint accelerations stay within the kr30-3 preset's limits (the limits block scales
    /// the demand), the approach ramp bounds the onset's jerk by 1.5·a_max/ramp, and the tool
    /// reaches the target with the wrist (A4..A6) held where it was.
    #[test]
    // Per-axis differences: indices read like the formulas.
    #[allow(clippy::needless_range_loop)]
    fn a_far_start_stays_within_the_acceleration_limits() {
        let model = Model::preset("kr30-3").unwrap();
        let a_max: Vec<f64> = model
            .joints()
            .iter()
            .map(|j| j.max_acceleration.expect("kr30-3 has acceleration limits"))
            .collect();
        let cycles = 1500; // 6 s
        let run = |extra: &str| {
            let s = far_start(2.0, 0.004, extra, 6.0);
            let cfg = sim_config(&s, 4, 0, true);
            serve(&s, cfg, cycles, false)
        };
        let ramped = run("ramp = 0.25");
        let stepped = run("");
        let first_s = 250; // 1 s at 4 ms
        let peak = |qdd: &[[f64; 6]]| {
            let mut m = [0.0f64; 6];
            for a in &qdd[..first_s] {
                for i in 0..6 {
                    m[i] = m[i].max(a[i].abs());
                }
            }
            m
        };
        // From rest: the program's acceleration before the first tick is zero.
        let jerk = |qdd: &[[f64; 6]], cycles: usize| {
            let mut m = 0.0f64;
            let from_rest: Vec<[f64; 6]> = std::iter::once([0.0; 6])
                .chain(qdd[..cycles].iter().copied())
                .collect();
            for w in from_rest.windows(2) {
                for i in 0..6 {
                    m = m.max((w[1][i] - w[0][i]).abs() / 0.004);
                }
            }
            m
        };
        let deg = |v: [f64; 6]| v.map(f64::to_degrees);
        let (pr, ps) = (peak(&ramped.qdd), peak(&stepped.qdd));
        // The actual joints (AIPos) by second differences over the first second [deg/s²].
        let actual_peak = |tr: &[[f64; 6]]| {
            let mut m = [0.0f64; 6];
            for w in tr[..first_s + 1].windows(3) {
                for i in 0..6 {
                    m[i] = m[i].max(((w[2][i] - 2.0 * w[1][i] + w[0][i]) / 1.6e-5).abs());
                }
            }
            m
        };
        let a5: Vec<f64> = ramped.actual.iter().map(|a| a[4]).collect();
        let (a5_lo, a5_hi) = a5
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
        let wrist_range = |i: usize| {
            let v = ramped.actual.iter().map(|a| a[i]);
            v.clone().fold(f64::MIN, f64::max) - v.fold(f64::MAX, f64::min)
        };
        println!(
            "far start (2 m, ROS-I home): limits {:.1?} deg/s²; program peak over the first \
             second, ramp 0.25 s: {:.1?} deg/s², max jerk over the first 0.25 / 1 s {:.0} / {:.0} \
             deg/s³; without the ramp: {:.1?} deg/s², max jerk {:.0} / {:.0} deg/s³; actual (AIPos) peak with the ramp {:.1?} \
             deg/s²; A5 range {a5_lo:.2}..{a5_hi:.2} deg, A4 range {:.2} deg, A6 range {:.2} \
             deg; final |e| {:.2e} m (ramp) / {:.2e} m (no ramp)",
            deg([a_max[0], a_max[1], a_max[2], a_max[3], a_max[4], a_max[5]]),
            deg(pr),
            jerk(&ramped.qdd, 62).to_degrees(),
            jerk(&ramped.qdd, first_s).to_degrees(),
            deg(ps),
            jerk(&stepped.qdd, 62).to_degrees(),
            jerk(&stepped.qdd, first_s).to_degrees(),
            actual_peak(&ramped.actual),
            wrist_range(3),
            wrist_range(5),
            ramped.stats.error_final_m,
            stepped.stats.error_final_m,
        );
        for i in 0..6 {
            for p in [pr[i], ps[i]] {
                assert!(
                    p <= a_max[i] * (1.0 + 1e-9),
                    "A{}: {p} > {}",
                    i + 1,
                    a_max[i]
                );
            }
        }
        // The ramp spreads the onset of the acceleration (without it, the first tick steps
        // to the limit); later switches of the limits block are not jerk-limited.
        let bound = (0..6).map(|i| 1.5 * a_max[i] / 0.25).fold(0.0, f64::max);
        assert!(
            jerk(&ramped.qdd, 62) <= 1.05 * bound,
            "onset jerk over {bound}"
        );
        assert!(jerk(&ramped.qdd, 62) < 0.2 * jerk(&stepped.qdd, 62));
        // The wrist (A4..A6) stays where it was: the position task holds it first
        // (`Nullspace::wrist_first`); with the plain null-space posture term A5 swung from 97°
        // to 15° and A4 through 110°.
        assert!(
            a5_lo.is_finite() && a5_hi - a5_lo < 1.0,
            "A5 {a5_lo}..{a5_hi}"
        );
        assert!(wrist_range(3) < 1.0 && wrist_range(5) < 1.0);
        for st in [&ramped.stats, &stepped.stats] {
            assert_eq!(st.controller_faults, 0, "{st:?}");
            assert!(st.error_final_m < 5e-3, "{st:?}");
        }
    }

    /// Datagrams shaped like the public configurations without `ASPos` (kroshu's: `RIst`,
    /// `AIPos`, `EIPos`, `Delay`), with the IPOC stepping 1 per cycle or by the cycle in ms
    /// (4 ms and 12 ms): the first `AIPos` is the start pose, the step is detected, and the
    /// target is tracked exactly as with `ASPos` (the robot starts at rest: AIPos = ASPos).
    #[test]
    fn datagrams_without_aspos_at_every_ipoc_step_track_the_target() {
        for (cycle_ms, steps) in [(4u64, [0u64, 1]), (12, [0, 1])] {
            let period = cycle_ms as f64 / 1000.0;
            let s = far_start(0.3, period, "ramp = 0.25", 3.0);
            let cycles = (3000 / cycle_ms) as usize;
            let reference = serve(&s, sim_config(&s, cycle_ms, 0, true), cycles, false);
            for step in steps {
                let kroshu = serve(&s, sim_config(&s, cycle_ms, step, false), cycles, true);
                let st = &kroshu.stats;
                println!(
                    "no ASPos, {cycle_ms} ms, IPOC step {}: final |e| {:.2e} m, rms {:.3e} m \
                     (with ASPos: {:.2e} m), units/cycle {}",
                    if step == 0 { cycle_ms } else { step },
                    st.error_final_m,
                    st.error_rms_m,
                    reference.stats.error_final_m,
                    st.ipoc_units_per_cycle
                );
                assert_eq!(st.malformed, 0, "{st:?}");
                assert_eq!(st.start_deg, Some(HOME_DEG), "{st:?}");
                let units = if step == 0 { cycle_ms } else { 1 };
                assert_eq!(st.ipoc_units_per_cycle, units, "{st:?}");
                assert!(!st.ipoc_step_mismatch, "{st:?}");
                assert_eq!((st.ipoc_jumps, st.missed_cycles), (0, 0), "{st:?}");
                assert!(st.error_final_m < 2e-3, "{st:?}");
                assert_eq!(
                    kroshu.actual, reference.actual,
                    "the same run as with ASPos"
                );
            }
        }
    }
}
