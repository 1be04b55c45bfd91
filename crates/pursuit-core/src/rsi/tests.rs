//! Unit and property tests of the RSI layer.

use super::write::fixed_to_string;
use super::*;
use proptest::prelude::*;

const ROB: &str = r#"<Rob TYPE="KUKA"><RIst X="445.5" Y="0.0" Z="890.0" A="180.0" B="0.0" C="180.0"/><RSol X="445.5" Y="0.0" Z="890.0" A="180.0" B="0.0" C="180.0"/><AIPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/><ASPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/><Delay D="0"/><IPOC>4208163</IPOC></Rob>"#;

fn tags() -> TagNames {
    TagNames::default()
}

fn parse(s: &[u8]) -> Result<RobFrame, RsiError> {
    let mut f = RobFrame::default();
    parse_rob(s, &tags(), &mut f).map(|()| f)
}

fn sen(s: &[u8], t: &TagNames) -> Result<SenFrame, RsiError> {
    let mut f = SenFrame::default();
    parse_sen(s, t, &mut f).map(|()| f)
}

fn rob_with(aipos: [f64; 6], aspos: [f64; 6], ipoc: u64) -> Vec<u8> {
    let f = RobFrame {
        aipos: Values6::full(aipos),
        aspos: Values6::full(aspos),
        delay: Some(0),
        ipoc: Some(ipoc),
        ..RobFrame::default()
    };
    let mut buf = [0u8; 1024];
    let n = write_rob(&f, &tags(), 6, &mut buf).unwrap();
    buf[..n].to_vec()
}

#[test]
fn parses_the_kuka_rsi_hw_interface_datagram() {
    let f = parse(ROB.as_bytes()).unwrap();
    assert_eq!(f.ipoc, Some(4208163));
    assert_eq!(f.delay, Some(0));
    assert!(f.rist.is_complete() && f.rsol.is_complete());
    assert_eq!(f.rist.v, [445.5, 0.0, 890.0, 180.0, 0.0, 180.0]);
    assert_eq!(f.aipos.v, [0.0, -90.0, 90.0, 0.0, 90.0, 0.0]);
    assert_eq!(f.aspos.v, f.aipos.v);
}

#[test]
fn tolerates_order_whitespace_quotes_unknowns_and_declaration() {
    let s = "\u{feff}<?xml version=\"1.0\" encoding=\"utf-8\"?>\r\n<!-- robot -->\n\
        <!DOCTYPE Rob>\n<Rob TYPE='KUKA' extra=\"x > y\">\n\t<Unknown a=\"1\"><Deep><AIPos A1=\"99\"/></Deep>text</Unknown>\n\
        <AIPos\n A6 = \"6.5\"\tA5='5' A4=\"4\" A3=\"3\" A2=\"2\" A1=\"-1e1\" E1=\"7\" ></AIPos>\n\
        <ASPos A3=\"30\" A1=\"10\" A2=\"20\" A4=\"40\" A6=\"60\" A5=\"50\" />\n\
        <IPOC>\n  77 \n</IPOC>\n<Delay D=\"3\"></Delay><Tech C11=\"0\"/>\n</Rob>\n\0\0";
    let f = parse(s.as_bytes()).unwrap();
    assert_eq!(f.aipos.v, [-10.0, 2.0, 3.0, 4.0, 5.0, 6.5]);
    assert_eq!(f.aspos.v, [10.0, 20.0, 30.0, 40.0, 50.0, 60.0]);
    assert_eq!(f.ipoc, Some(77));
    assert_eq!(f.delay, Some(3));
    assert!(!f.rist.present && !f.rsol.present);
}

#[test]
fn missing_optional_elements_and_first_occurrence_wins() {
    let f = parse(b"<Rob><IPOC>1</IPOC><IPOC>2</IPOC><AIPos A1=\"1\" A1=\"2\"/></Rob>").unwrap();
    assert_eq!(f.ipoc, Some(1));
    assert_eq!(f.aipos.mask, 1);
    assert_eq!(f.aipos.v[0], 1.0);
    assert_eq!(f.delay, None);
    assert_eq!(
        f.aipos.require(Element::AIPos, &AXIS_ATTRS),
        Err(RsiError::MissingAttribute {
            element: Element::AIPos,
            attribute: "A2"
        })
    );
}

#[test]
fn errors_are_specific() {
    use RsiError::*;
    let cases: &[(&str, RsiError)] = &[
        ("", Empty),
        ("   ", Empty),
        ("<Sen><IPOC>1</IPOC></Sen>", NotRob),
        ("<Rob><AIPos A1=\"1\"/></Rob>", MissingIpoc),
        ("<Rob><IPOC>12a</IPOC></Rob>", BadIpoc),
        ("<Rob><IPOC>-1</IPOC></Rob>", BadIpoc),
        ("<Rob><IPOC></IPOC></Rob>", BadIpoc),
        ("<Rob><IPOC/></Rob>", BadIpoc),
        ("<Rob><IPOC>99999999999999999999999</IPOC></Rob>", BadIpoc),
        (
            "<Rob><AIPos A3=\"nan\"/><IPOC>1</IPOC></Rob>",
            BadNumber {
                element: Element::AIPos,
                attribute: "A3",
            },
        ),
        (
            "<Rob><RIst X=\"1e999\"/><IPOC>1</IPOC></Rob>",
            BadNumber {
                element: Element::RIst,
                attribute: "X",
            },
        ),
        (
            "<Rob><Delay D=\"x\"/><IPOC>1</IPOC></Rob>",
            BadNumber {
                element: Element::Delay,
                attribute: "D",
            },
        ),
        ("<Rob><IPOC>1</IPOC></Bob>", MismatchedTag { offset: 19 }),
        ("<Rob><IPOC>1</IPOC></Rob>junk", Syntax { offset: 25 }),
        ("<Rob><IPOC>1</IPOC></Rob><Rob/>", Syntax { offset: 25 }),
        ("<Rob><IPOC>1</IPOC>", Truncated { offset: 19 }),
        (
            "<Rob><A B=\"1\"C=\"2\"/><IPOC>1</IPOC></Rob>",
            Syntax { offset: 13 },
        ),
        ("<Rob><A B=1/><IPOC>1</IPOC></Rob>", Syntax { offset: 10 }),
        (
            "<Rob><![CDATA[x]]><IPOC>1</IPOC></Rob>",
            Unsupported { offset: 5 },
        ),
        ("< Rob/>", Syntax { offset: 1 }),
    ];
    for (input, want) in cases {
        assert_eq!(parse(input.as_bytes()), Err(*want), "{input}");
    }
    let deep = format!("<Rob>{}<IPOC>1</IPOC></Rob>", "<a>".repeat(20));
    assert!(matches!(parse(deep.as_bytes()), Err(TooDeep { .. })));
    let long = format!("<Rob>{}<IPOC>1</IPOC></Rob>", " ".repeat(MAX_DATAGRAM_LEN));
    assert!(matches!(parse(long.as_bytes()), Err(TooLong { .. })));
}

#[test]
fn partial_frame_keeps_the_ipoc_after_a_semantic_error() {
    let mut f = RobFrame::default();
    let r = parse_rob(
        b"<Rob><AIPos A1=\"x\"/><IPOC>5</IPOC></Rob>",
        &tags(),
        &mut f,
    );
    assert!(matches!(r, Err(RsiError::BadNumber { .. })));
    assert_eq!(f.ipoc, Some(5));
    // Truncated inside the IPOC text: no IPOC.
    let r = parse_rob(b"<Rob><IPOC>12", &tags(), &mut f);
    assert!(matches!(r, Err(RsiError::Truncated { .. })));
    assert_eq!(f.ipoc, None);
}

#[test]
fn truncation_at_every_offset_is_an_error_and_never_yields_a_wrong_ipoc() {
    let datagrams = [
        ROB.as_bytes().to_vec(),
        rob_with([1.5; 6], [-2.25; 6], u64::MAX),
    ];
    for d in &datagrams {
        let full = parse(d).unwrap();
        for cut in 0..d.len() {
            let mut f = RobFrame::default();
            let r = parse_rob(&d[..cut], &tags(), &mut f);
            assert!(r.is_err(), "prefix of {cut} bytes parsed");
            assert!(f.ipoc.is_none() || f.ipoc == full.ipoc, "cut {cut}");
            let mut s = RsiSession::new(SessionConfig::default()).unwrap();
            let mut out = [0u8; 512];
            match s.on_datagram(&d[..cut]) {
                Incoming::HoldOn { ipoc, .. } => {
                    assert_eq!(Some(ipoc), full.ipoc);
                    let n = s.write_reply(&mut out).unwrap();
                    assert_eq!(sen(&out[..n], &tags()).unwrap().ipoc, full.ipoc);
                }
                Incoming::NoReply { .. } => {
                    assert_eq!(s.write_reply(&mut out), Err(RsiError::NoIpoc))
                }
                Incoming::Frame { .. } => panic!("truncated datagram accepted"),
            }
        }
    }
}

#[test]
fn fixed_point_formatting() {
    let cases = [
        (0.0, 4, "0.0000"),
        (-0.0, 4, "0.0000"),
        (-0.00004, 4, "0.0000"),
        (-0.00005, 4, "-0.0001"),
        (1.23456789, 6, "1.234568"),
        (-12.5, 0, "-13"),
        (999_999_999.0, 2, "999999999.00"),
        (0.000001, 6, "0.000001"),
        (-45.000_000_4, 6, "-45.000000"),
    ];
    for (x, d, want) in cases {
        assert_eq!(fixed_to_string(x, d).unwrap(), want, "{x}");
    }
    assert_eq!(fixed_to_string(1e9, 2), Err(RsiError::ValueOutOfRange));
    assert_eq!(fixed_to_string(f64::NAN, 2), Err(RsiError::ValueOutOfRange));
}

#[test]
fn reply_format_and_round_trip_in_both_dialects() {
    let reply = Reply {
        ipoc: 123,
        axis_corr_deg: Some([0.1, -0.2, 0.0, 1.0, -90.0, 45.123_456]),
        cart_corr: None,
    };
    let mut buf = [0u8; 512];
    let n = write_reply(&reply, &tags(), 6, &mut buf).unwrap();
    assert_eq!(
        std::str::from_utf8(&buf[..n]).unwrap(),
        "<Sen Type=\"ImFree\"><AK A1=\"0.100000\" A2=\"-0.200000\" A3=\"0.000000\" \
         A4=\"1.000000\" A5=\"-90.000000\" A6=\"45.123456\"/><IPOC>123</IPOC></Sen>"
    );
    let t3 = TagNames::rsi3().with_sen_type("MySensor").unwrap();
    let reply = Reply {
        cart_corr: Some([1.0, 2.0, 3.0, 0.5, 0.25, -0.125]),
        ..reply
    };
    let n = write_reply(&reply, &t3, 6, &mut buf).unwrap();
    let text = std::str::from_utf8(&buf[..n]).unwrap();
    assert!(
        text.starts_with("<Sen Type=\"MySensor\"><RKorr X=\"1.000000\""),
        "{text}"
    );
    assert!(text.contains("<AKorr A1=\"0.100000\""), "{text}");
    let f = sen(&buf[..n], &t3).unwrap();
    assert!(f.type_matches);
    assert_eq!(f.ipoc, Some(123));
    assert_eq!(f.axis_corr.v, reply.axis_corr_deg.unwrap());
    assert_eq!(f.cart_corr.v, reply.cart_corr.unwrap());
    // The default dialect does not see AKorr as an axis correction.
    let f = sen(&buf[..n], &tags()).unwrap();
    assert!(!f.axis_corr.present && !f.type_matches);
    // Too small a buffer.
    assert!(matches!(
        write_reply(&reply, &t3, 6, &mut buf[..20]),
        Err(RsiError::BufferTooSmall { capacity: 20 })
    ));
    assert_eq!(Name::tag("1bad"), Err(RsiError::InvalidName));
    assert_eq!(Name::tag(""), Err(RsiError::InvalidName));
    assert_eq!(Name::value("a\"b"), Err(RsiError::InvalidName));
    let mut db = DatagramBuf::<256>::new();
    let bytes = db.fill(|b| write_reply(&reply, &t3, 4, b)).unwrap();
    assert!(bytes.ends_with(b"</Sen>"));
}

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

fn arb_values() -> impl Strategy<Value = [f64; 6]> {
    prop::array::uniform6(-400.0..400.0f64)
}

fn ws() -> impl Strategy<Value = String> {
    prop::sample::select(vec!["", " ", "\n", "\t", "\r\n  "]).prop_map(String::from)
}

/// A hand-built well-formed datagram with shuffled attributes and random whitespace.
fn arb_datagram() -> impl Strategy<Value = (String, [f64; 6], [f64; 6], u64)> {
    (
        arb_values(),
        arb_values(),
        any::<u64>(),
        Just((0..6).collect::<Vec<usize>>()).prop_shuffle(),
        prop::collection::vec(ws(), 8),
        any::<bool>(),
    )
        .prop_map(|(ai, asp, ipoc, perm, w, self_close)| {
            let attrs = |v: &[f64; 6]| {
                perm.iter()
                    .map(|&i| format!(" {}A{}{}={}\"{}\"", w[0], i + 1, w[1], w[2], v[i]))
                    .collect::<String>()
            };
            let close = |name: &str| {
                if self_close {
                    format!("{}/>", w[3])
                } else {
                    format!("></{name}{}>", w[4])
                }
            };
            let s = format!(
                "<Rob TYPE=\"KUKA\">{}<AIPos{}{}{}<Junk z='1'/><ASPos{}{}<IPOC>{}{ipoc}{}</IPOC>{}</Rob>",
                w[5],
                attrs(&ai),
                close("AIPos"),
                w[6],
                attrs(&asp),
                close("ASPos"),
                w[7],
                w[0],
                w[1],
            );
            (s, ai, asp, ipoc)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600)) {
        let _ = parse(&bytes);
        let mut f = SenFrame::default();
        let _ = parse_sen(&bytes, &tags(), &mut f);
        let mut s = RsiSession::new(SessionConfig::default()).unwrap();
        let mut out = [0u8; 512];
        match s.on_datagram(&bytes) {
            Incoming::NoReply { .. } => prop_assert_eq!(s.write_reply(&mut out), Err(RsiError::NoIpoc)),
            _ => { s.write_reply(&mut out).unwrap(); }
        }
    }

    #[test]
    fn mutated_datagrams_never_panic_and_replies_echo_the_ipoc(
        edits in prop::collection::vec((0usize..400, any::<u8>(), 0u8..3), 1..6),
    ) {
        let mut d = ROB.as_bytes().to_vec();
        for (pos, byte, kind) in edits {
            let p = pos % (d.len() + 1);
            match kind {
                0 if p < d.len() => d[p] = byte,
                1 => d.insert(p, byte),
                _ if p < d.len() => { d.remove(p); }
                _ => {}
            }
        }
        let mut f = RobFrame::default();
        let parsed = parse_rob(&d, &tags(), &mut f);
        let mut s = RsiSession::new(SessionConfig::default()).unwrap();
        let mut out = [0u8; 512];
        let inc = s.on_datagram(&d);
        if let Ok(()) = parsed {
            let answered = !matches!(inc, Incoming::NoReply { .. });
            prop_assert!(answered);
            let digits = f.ipoc.unwrap().to_string();
            prop_assert!(d.windows(digits.len()).any(|w| w == digits.as_bytes()));
        }
        if !matches!(inc, Incoming::NoReply { .. }) {
            let n = s.write_reply(&mut out).unwrap();
            let r = sen(&out[..n], &tags()).unwrap();
            prop_assert_eq!(r.ipoc, f.ipoc);
        }
    }

    #[test]
    fn well_formed_datagrams_parse_exactly_and_the_reply_echoes_the_ipoc(
        (text, ai, asp, ipoc) in arb_datagram(),
        q in arb_values(),
    ) {
        let f = parse(text.as_bytes()).map_err(|e| TestCaseError::fail(format!("{e}: {text}")))?;
        prop_assert_eq!(f.aipos.v, ai);
        prop_assert_eq!(f.aspos.v, asp);
        prop_assert_eq!(f.ipoc, Some(ipoc));
        let mut s = RsiSession::new(SessionConfig::default()).unwrap();
        prop_assert_eq!(s.on_datagram(text.as_bytes()), Incoming::Frame { first: true });
        s.set_target_rad(&q.map(f64::to_radians)).unwrap();
        let mut out = [0u8; 512];
        let n = s.write_reply(&mut out).unwrap();
        let r = sen(&out[..n], &tags()).unwrap();
        prop_assert_eq!(r.ipoc, Some(ipoc));
        for i in 0..6 {
            let want = (q[i] - asp[i]).clamp(-90.0, 90.0);
            prop_assert!((r.axis_corr.v[i] - want).abs() < 1e-6);
        }
    }

    #[test]
    fn number_fast_path_agrees_with_std(x in -1e6..1e6f64, d in 0usize..12, bits in any::<u64>()) {
        for text in [format!("{x:.d$}"), format!("{x}"), format!("{:e}", f64::from_bits(bits))] {
            let want: Option<f64> = text.parse().ok().filter(|v: &f64| v.is_finite());
            let got = super::parse::parse_f64(text.as_bytes());
            prop_assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "{}", text);
        }
    }

    #[test]
    fn rob_writer_round_trips(ai in arb_values(), asp in arb_values(), rist in arb_values(),
                              ipoc in any::<u64>(), delay in any::<u32>()) {
        let f = RobFrame {
            rist: Values6::full(rist),
            aipos: Values6::full(ai),
            aspos: Values6::full(asp),
            delay: Some(u64::from(delay)),
            ipoc: Some(ipoc),
            ..RobFrame::default()
        };
        let mut buf = DatagramBuf::<1024>::new();
        let bytes = buf.fill(|b| write_rob(&f, &tags(), 6, b)).unwrap();
        let g = parse(bytes).unwrap();
        prop_assert_eq!(g.ipoc, f.ipoc);
        prop_assert_eq!(g.delay, f.delay);
        prop_assert!(!g.rsol.present);
        for i in 0..6 {
            prop_assert!((g.aipos.v[i] - ai[i]).abs() <= 5e-7);
            prop_assert!((g.aspos.v[i] - asp[i]).abs() <= 5e-7);
            prop_assert!((g.rist.v[i] - rist[i]).abs() <= 5e-7);
        }
    }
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
