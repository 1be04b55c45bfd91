//! The session: the start-pose latch (ASPos, else the first AIPos), new runs, the correction window and limits, HOLDON on malformed datagrams.

#[allow(unused_imports)]
use super::*;

#[test]
fn session_latches_aspos_and_turns_targets_into_corrections() {
    let mut s = RsiSession::new(SessionConfig::default()).unwrap();
    let start = [10.0, -90.0, 90.0, 0.0, 45.0, 0.0];
    assert_eq!(s.set_target_rad(&[0.0; 6]), Err(RsiError::NotLatched));
    let d = rob_with(start, start, 1000);
    assert_eq!(s.on_datagram(&d), Incoming::Frame { first: true });
    assert_eq!(s.start_deg(), Some(start));
    let mut q = start.map(f64::to_radians);
    q[0] += 5f64.to_radians();
    q[4] -= 1f64.to_radians();
    assert!(s.set_target_rad(&q).unwrap().is_none());
    let c = s.correction_deg();
    assert!((c[0] - 5.0).abs() < 1e-12 && (c[4] + 1.0).abs() < 1e-12 && c[1].abs() < 1e-12);
    let mut out = [0u8; 512];
    let n = s.write_reply(&mut out).unwrap();
    let r = sen(&out[..n], &tags()).unwrap();
    assert_eq!(r.ipoc, Some(1000));
    assert!((r.axis_corr.v[0] - 5.0).abs() < 1e-6);
    // Later ASPos values do not move the latched start.
    let other = [0.0; 6];
    assert_eq!(
        s.on_datagram(&rob_with(start, other, 1004)),
        Incoming::Frame { first: false }
    );
    assert_eq!(s.start_deg(), Some(start));
    // IPOC jump of 3 cycles: 2 missed.
    s.on_datagram(&rob_with(start, start, 1016));
    assert_eq!(s.stats().ipoc_jumps, 1);
    assert_eq!(s.stats().missed_cycles, 2);
    s.on_datagram(&rob_with(start, start, 1016));
    assert_eq!(s.stats().ipoc_not_increasing, 1);
    // Absurd jumps do not overflow (with new-run detection off: they would start new runs).
    let mut s = RsiSession::new(SessionConfig {
        new_run_gap_ms: 0,
        ..SessionConfig::default()
    })
    .unwrap();
    s.on_datagram(&rob_with(start, start, 1000));
    s.on_datagram(&rob_with(start, start, u64::MAX));
    s.on_datagram(&rob_with(start, start, 0));
    assert_eq!(s.stats().ipoc_jumps, 1);
    assert_eq!(s.stats().ipoc_not_increasing, 1);
    assert_eq!(s.stats().runs, 1);
}

/// Public ETHERNET configurations that send no `ASPos` (kroshu's: `RIst`, `AIPos`, `EIPos`,
/// `Delay`): the start pose is latched from the first `AIPos`, and the session says so.
#[test]
fn without_aspos_the_start_pose_is_the_first_aipos() {
    let mut s = RsiSession::new(SessionConfig::default()).unwrap();
    let a = [5.0, -80.0, 95.0, 1.0, 40.0, -3.0];
    let d = format!(
        "<Rob Type=\"KUKA\"><RIst X=\"1\" Y=\"2\" Z=\"3\" A=\"0\" B=\"0\" C=\"0\"/>\
         <AIPos A1=\"{}\" A2=\"{}\" A3=\"{}\" A4=\"{}\" A5=\"{}\" A6=\"{}\"/>\
         <EIPos E1=\"0\" E2=\"0\" E3=\"0\" E4=\"0\" E5=\"0\" E6=\"0\"/><Delay D=\"0\"/>\
         <IPOC>123456</IPOC></Rob>",
        a[0], a[1], a[2], a[3], a[4], a[5]
    );
    assert_eq!(s.on_datagram(d.as_bytes()), Incoming::Frame { first: true });
    assert_eq!(s.start_deg(), Some(a));
    assert_eq!(s.start_source(), Some(StartSource::AIPos));
    // With ASPos, the commanded pose is the reference.
    let mut s = RsiSession::new(SessionConfig::default()).unwrap();
    let cmd = [5.0, -79.5, 95.5, 1.0, 40.0, -3.0];
    assert_eq!(
        s.on_datagram(&rob_with(a, cmd, 1000)),
        Incoming::Frame { first: true }
    );
    assert_eq!(s.start_deg(), Some(cmd));
    assert_eq!(s.start_source(), Some(StartSource::ASPos));
}

#[test]
fn a_far_ipoc_starts_a_new_run_with_its_own_start_pose() {
    let mut s = RsiSession::new(SessionConfig::default()).unwrap();
    let a = [10.0, -90.0, 90.0, 0.0, 45.0, 0.0];
    assert_eq!(
        s.on_datagram(&rob_with(a, a, 1000)),
        Incoming::Frame { first: true }
    );
    let mut q = a.map(f64::to_radians);
    q[0] += 20f64.to_radians();
    s.set_target_rad(&q).unwrap();
    assert!((s.correction_deg()[0] - 20.0).abs() < 1e-9);
    // Within the gap: the same run (a pause of 400 ms, e.g. lost datagrams).
    assert_eq!(
        s.on_datagram(&rob_with(a, a, 1400)),
        Incoming::Frame { first: false }
    );
    assert_eq!(s.stats().runs, 1);
    // 2 s later, the robot at a new pose: a new run, the new ASPos latched, correction zero.
    let b = [30.0, -80.0, 85.0, 0.0, 40.0, 5.0];
    assert_eq!(
        s.on_datagram(&rob_with(b, b, 3400)),
        Incoming::Frame { first: true }
    );
    assert_eq!(s.start_deg(), Some(b));
    assert_eq!(s.correction_deg(), [0.0; 6]);
    let mut out = [0u8; 512];
    let n = s.write_reply(&mut out).unwrap();
    let r = sen(&out[..n], &tags()).unwrap();
    assert_eq!(r.ipoc, Some(3400));
    assert!(
        r.axis_corr.v.iter().all(|c| *c == 0.0),
        "{:?}",
        r.axis_corr.v
    );
    // A small step back is a reordered datagram; a large one (a restarted controller) a new run.
    assert_eq!(
        s.on_datagram(&rob_with(b, b, 3396)),
        Incoming::Frame { first: false }
    );
    assert_eq!(s.stats().ipoc_not_increasing, 1);
    assert_eq!(
        s.on_datagram(&rob_with(a, a, 100)),
        Incoming::Frame { first: true }
    );
    assert_eq!(s.start_deg(), Some(a));
    assert_eq!(s.stats().runs, 3);
    // A new run whose first datagram lacks ASPos latches its AIPos (zero correction).
    let no_aspos = "<Rob TYPE=\"KUKA\"><AIPos A1=\"1\" A2=\"2\" A3=\"3\" A4=\"4\" A5=\"5\" \
                    A6=\"6\"/><IPOC>90000</IPOC></Rob>";
    assert_eq!(
        s.on_datagram(no_aspos.as_bytes()),
        Incoming::Frame { first: true }
    );
    assert_eq!(s.start_deg(), Some([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
    assert_eq!(s.start_source(), Some(StartSource::AIPos));
    let n = s.write_reply(&mut out).unwrap();
    let r = sen(&out[..n], &tags()).unwrap();
    assert!(r.axis_corr.v.iter().all(|c| *c == 0.0));
}

#[test]
fn session_clamps_to_window_and_joint_limits() {
    let cfg = SessionConfig {
        joint_lower_rad: [-1.0; 6],
        joint_upper_rad: [1.0; 6],
        ..SessionConfig::default().with_window_deg(10.0)
    };
    let mut s = RsiSession::new(cfg).unwrap();
    let start = [0.0, 50.0, -55.0, 0.0, 0.0, 0.0];
    s.on_datagram(&rob_with(start, start, 8));
    // Axis 1: 20° wanted, window 10°. Axis 2: 60° wanted, joint limit 1 rad = 57.3°, window
    // from 50° → 60°: limit wins (57.3). Axis 3: -1.2 rad clamped to the limit -1 rad.
    let q = [20f64.to_radians(), 60f64.to_radians(), -1.2, 0.0, 0.0, 0.0];
    let c = s.set_target_rad(&q).unwrap();
    assert_eq!(c.window, 0b001);
    assert_eq!(c.limits, 0b110);
    let corr = s.correction_deg();
    assert!((corr[0] - 10.0).abs() < 1e-12);
    assert!((corr[1] - (1f64.to_degrees() - 50.0)).abs() < 1e-12);
    assert!(
        (corr[2] - (55.0 - 1f64.to_degrees())).abs() < 1e-12,
        "{corr:?}"
    );
    assert_eq!(s.stats().window_clamped, 1);
    assert_eq!(s.stats().limit_clamped, 1);
    // Non-finite command keeps the last correction.
    assert_eq!(s.set_target_rad(&[f64::NAN; 6]), Err(RsiError::NonFinite));
    assert_eq!(s.correction_deg(), corr);
    assert_eq!(s.set_correction_deg(&[-20.0; 6]).unwrap().window, 0x3f);
    assert_eq!(s.correction_deg(), [-10.0; 6]);
    assert!(RsiSession::new(SessionConfig::default().with_window_deg(-1.0)).is_err());
    let model = crate::Model::preset("kr30-3").unwrap();
    let cfg = SessionConfig::default().with_model_limits(&model);
    assert!(cfg.joint_lower_rad.iter().all(|l| l.is_finite()));
}

#[test]
fn session_holdon_answers_malformed_datagrams_with_the_last_correction() {
    let mut s = RsiSession::new(SessionConfig::default()).unwrap();
    let start = [0.0; 6];
    let mut out = [0u8; 512];
    // Malformed before latching, IPOC readable: zero correction echoed.
    match s.on_datagram(b"<Rob><AIPos A1=\"1\"/><IPOC>4</IPOC></Rob>") {
        Incoming::HoldOn { ipoc: 4, error } => {
            assert!(matches!(error, RsiError::MissingAttribute { .. }))
        }
        other => panic!("{other:?}"),
    }
    let n = s.write_reply(&mut out).unwrap();
    assert_eq!(sen(&out[..n], &tags()).unwrap().axis_corr.v, [0.0; 6]);
    assert_eq!(s.start_deg(), None);
    s.on_datagram(&rob_with(start, start, 8));
    s.set_correction_deg(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
        .unwrap();
    // Bad number, IPOC readable: last correction, that IPOC.
    let bad =
        b"<Rob><AIPos A1=\"x\" A2=\"0\" A3=\"0\" A4=\"0\" A5=\"0\" A6=\"0\"/><IPOC>12</IPOC></Rob>";
    assert!(matches!(
        s.on_datagram(bad),
        Incoming::HoldOn { ipoc: 12, .. }
    ));
    let n = s.write_reply(&mut out).unwrap();
    let r = sen(&out[..n], &tags()).unwrap();
    assert_eq!(r.ipoc, Some(12));
    assert_eq!(r.axis_corr.v, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    // The last good frame is still the one before.
    assert_eq!(s.frame().unwrap().ipoc, Some(8));
    // Garbage: no reply.
    assert!(matches!(
        s.on_datagram(b"\x00\xff<<"),
        Incoming::NoReply { .. }
    ));
    assert_eq!(s.write_reply(&mut out), Err(RsiError::NoIpoc));
    let st = s.stats();
    assert_eq!(
        (st.malformed, st.held, st.unanswered, st.frames),
        (3, 2, 1, 1)
    );
}
