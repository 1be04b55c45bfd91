//! The simulated robot controller against the session: the closed loop, late replies, the pipeline delay, out-of-range datagrams.

#[allow(unused_imports)]
use super::*;

#[test]
fn sim_and_session_close_the_loop() {
    let drive = crate::control::drive::DriveParams::servo2_uniform(0.018, 0.55).unwrap();
    let cfg = SimConfig {
        drive,
        ..SimConfig::default()
    };
    let mut sim = RobotControllerSim::new(cfg).unwrap();
    let mut s = RsiSession::new(SessionConfig::default()).unwrap();
    let (mut rob, mut sen_buf) = ([0u8; 1024], [0u8; 512]);
    let start = cfg.start_deg;
    let mut target = start.map(f64::to_radians);
    target[0] += 10f64.to_radians();
    target[2] -= 5f64.to_radians();
    for k in 0..250 {
        let n = sim.write_datagram(&mut rob).unwrap();
        let inc = s.on_datagram(&rob[..n]);
        assert_eq!(inc, Incoming::Frame { first: k == 0 });
        s.set_target_rad(&target).unwrap();
        let m = s.write_reply(&mut sen_buf).unwrap();
        assert_eq!(sim.on_reply(&sen_buf[..m]), ReplyOutcome::Accepted);
        assert_eq!(sim.end_cycle(), SimStatus::Running);
    }
    let a = sim.actual_deg();
    assert!((a[0] - (start[0] + 10.0)).abs() < 1e-3, "{a:?}");
    assert!((a[2] - (start[2] - 5.0)).abs() < 1e-3, "{a:?}");
    assert_eq!(sim.stats().late_total, 0);
    assert_eq!(sim.ipoc(), cfg.ipoc_start + 250 * 4);
    assert_eq!(s.stats().missed_cycles, 0);
    // The datagram reports the late count in Delay.
    sim.end_cycle();
    let n = sim.write_datagram(&mut rob).unwrap();
    let mut f = RobFrame::default();
    parse_rob(&rob[..n], &tags(), &mut f).unwrap();
    assert_eq!(f.delay, Some(1));
}

#[test]
fn sim_stops_after_max_late_replies() {
    let mut sim = RobotControllerSim::new(SimConfig::default()).unwrap();
    let mut s = RsiSession::new(SessionConfig::default()).unwrap();
    let (mut rob, mut out) = ([0u8; 1024], [0u8; 512]);
    // 99 late cycles, then an on-time reply resets the consecutive count.
    for _ in 0..99 {
        let n = sim.write_datagram(&mut rob).unwrap();
        s.on_datagram(&rob[..n]);
        assert_eq!(sim.end_cycle(), SimStatus::Running);
        // The reply arrives after the cycle ended: stale.
        let m = s.write_reply(&mut out).unwrap();
        assert!(matches!(
            sim.on_reply(&out[..m]),
            ReplyOutcome::Stale { .. }
        ));
    }
    let n = sim.write_datagram(&mut rob).unwrap();
    s.on_datagram(&rob[..n]);
    let m = s.write_reply(&mut out).unwrap();
    assert_eq!(sim.on_reply(&out[..m]), ReplyOutcome::Accepted);
    assert_eq!(sim.on_reply(&out[..m]), ReplyOutcome::Duplicate);
    assert_eq!(sim.end_cycle(), SimStatus::Running);
    for k in 1..=100 {
        let st = sim.end_cycle();
        if k < 100 {
            assert_eq!(st, SimStatus::Running);
        } else {
            assert_eq!(
                st,
                SimStatus::Stopped(SimStopReason::LateReplies { count: 100 })
            );
        }
    }
    assert_eq!(sim.write_datagram(&mut rob), Err(RsiError::Stopped));
    assert_eq!(sim.stats().late_total, 199);
    // Total counting stops at the 100th late reply overall.
    let cfg = SimConfig {
        late_counting: LateCounting::Total,
        max_late: 3,
        ..SimConfig::default()
    };
    let mut sim = RobotControllerSim::new(cfg).unwrap();
    sim.end_cycle();
    sim.end_cycle();
    assert_eq!(
        sim.end_cycle(),
        SimStatus::Stopped(SimStopReason::LateReplies { count: 3 })
    );
    // Malformed reply is ignored.
    let mut sim = RobotControllerSim::new(SimConfig::default()).unwrap();
    assert!(matches!(
        sim.on_reply(b"<Sen Type=\"ImFree\"><IPOC>1000000</IPOC></Sen>"),
        ReplyOutcome::Malformed(RsiError::MissingElement {
            element: Element::AxisCorr
        })
    ));
}

#[test]
fn sim_pipeline_delay_applies_a_correction_cycles_later() {
    for delay in [0u32, 1, 3] {
        let cfg = SimConfig {
            pipeline_delay: delay,
            drive_substeps: 4,
            ..SimConfig::default()
        };
        let mut sim = RobotControllerSim::new(cfg).unwrap();
        let mut s = RsiSession::new(SessionConfig::default()).unwrap();
        let (mut rob, mut out) = ([0u8; 1024], [0u8; 512]);
        let mut applied = Vec::new();
        for k in 0..6 {
            let n = sim.write_datagram(&mut rob).unwrap();
            s.on_datagram(&rob[..n]);
            // Correction k + 1 degrees on A1 in cycle k.
            let mut c = [0.0; 6];
            c[0] = (k + 1) as f64;
            s.set_correction_deg(&c).unwrap();
            let m = s.write_reply(&mut out).unwrap();
            assert_eq!(sim.on_reply(&out[..m]), ReplyOutcome::Accepted);
            sim.end_cycle();
            applied.push(sim.applied_deg()[0]);
            assert_eq!(sim.correction_deg()[0], (k + 1) as f64);
        }
        let d = delay as usize;
        for (k, a) in applied.iter().enumerate() {
            let want = if k < d { 0.0 } else { (k + 1 - d) as f64 };
            assert_eq!(*a, want, "delay {delay}, cycle {k}: {applied:?}");
        }
        // Ideal drives follow the applied setpoint exactly.
        let want = cfg.start_deg[0] + applied[5];
        assert!((sim.actual_deg()[0] - want).abs() < 1e-9);
    }
    let bad = SimConfig {
        pipeline_delay: 8,
        ..SimConfig::default()
    };
    assert!(RobotControllerSim::new(bad).is_err());
    let bad = SimConfig {
        drive_substeps: 0,
        ..SimConfig::default()
    };
    assert!(RobotControllerSim::new(bad).is_err());
}

#[test]
fn a_datagram_outside_the_joint_range_is_rejected_and_answered_with_the_last_correction() {
    let mut s = RsiSession::new(SessionConfig {
        joint_lower_rad: [-3.0; 6],
        joint_upper_rad: [3.0; 6],
        ..SessionConfig::default()
    })
    .unwrap();
    let start = [0.0, -90.0, 90.0, 0.0, 45.0, 0.0];
    assert!(matches!(
        s.on_datagram(&rob_with(start, start, 4)),
        Incoming::Frame { first: true }
    ));
    let mut q = start.map(f64::to_radians);
    q[0] = 0.1;
    s.set_target_rad(&q).unwrap();
    let corr = s.correction_deg();
    // 1e308 deg parses (a finite decimal) but is no joint position; 171.9° + 1° margin is
    // the edge of the ±3 rad range.
    for (k, (axis, v)) in [(2, 1e308), (4, 300.0), (0, -173.0)]
        .into_iter()
        .enumerate()
    {
        let ipoc = 8 + 4 * k as u64;
        // Written as text: the datagram writer refuses |x| ≥ 1e9 itself.
        let good = String::from_utf8(rob_with(start, start, ipoc)).unwrap();
        let el = good.find("<AIPos").unwrap();
        let attr = format!(" {}=\"", AXIS_ATTRS[axis]);
        let at = el + good[el..].find(&attr).unwrap() + attr.len();
        let end = at + good[at..].find('"').unwrap();
        let bad = format!("{}{v:e}{}", &good[..at], &good[end..]);
        match s.on_datagram(bad.as_bytes()) {
            Incoming::HoldOn {
                error: RsiError::OutOfRange { element, attribute },
                ipoc: i,
            } => {
                assert_eq!(
                    (element, attribute, i),
                    (Element::AIPos, AXIS_ATTRS[axis], ipoc)
                );
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(s.stats().rejected_datagrams, k as u64 + 1);
        // The last good frame stays the measurement; the reply carries the last correction.
        assert_eq!(s.frame().unwrap().aipos.v, start);
        assert_eq!(s.correction_deg(), corr);
        let mut out = [0u8; 512];
        let n = s.write_reply(&mut out).unwrap();
        let reply = sen(&out[..n], &tags()).unwrap();
        assert_eq!(reply.ipoc, Some(ipoc));
        assert!((reply.axis_corr.v[0] - corr[0]).abs() < 1e-6, "{reply:?}");
    }
    assert_eq!(s.stats().malformed, 0);
    // A good datagram after them is a frame again.
    let mut near = start;
    near[0] = 171.0;
    assert!(matches!(
        s.on_datagram(&rob_with(near, start, 40)),
        Incoming::Frame { first: false }
    ));
}
