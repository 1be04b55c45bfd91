//! The datagram parser and the reply writer: the public datagrams, tolerance, specific errors, truncation, fixed-point formatting, round trips.

#[allow(unused_imports)]
use super::*;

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
