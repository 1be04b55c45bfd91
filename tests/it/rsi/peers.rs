//! Issue 15: robots shaped like the public RSI configurations, and a safe start far from the
//! target.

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
