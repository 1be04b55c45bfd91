//! The server loop in-process (no sockets): faults, smooth stop, allocation-free cycle.

use std::path::PathBuf;

use pursuit_core::control::drive::DriveParams;
use pursuit_core::rsi::{DatagramBuf, ReplyOutcome, RobotControllerSim, SimConfig, SimStatus};
use pursuit_core::{forward_kinematics, Data};
use pursuit_sim::rsi_server::{RsiServer, ServerOptions, ServerStats, StopReason};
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

/// `[drive] compensate` is refused by the RSI server (the robot controller interpolates the
/// corrections itself), with a message that names the key.
#[test]
fn rsi_server_refuses_drive_compensation() {
    let s = scenario_with(|t| t.replace("zeta = 0.55\n", "zeta = 0.55\ncompensate = true\n"));
    assert!(s.drive_compensation.is_some());
    let e = RsiServer::new(&s, &ServerOptions::default())
        .err()
        .expect("refused")
        .to_string();
    assert!(e.contains("[drive] compensate"), "{e}");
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
        let (rms_live, rms_off, max_diff, n) = compare(&tool_errors(&scenario, &trace), &off, 1.0);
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
pub fn ur5_scenario_text(q0: &[f64; 6], target: [f64; 3], controller: &str, dur: f64) -> String {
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

mod cycle;
