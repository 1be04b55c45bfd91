//! Property tests: arbitrary well-formed datagrams parse to their values; arbitrary bytes never panic.

#[allow(unused_imports)]
use super::*;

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
            let got = super::super::parse::parse_f64(text.as_bytes());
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
