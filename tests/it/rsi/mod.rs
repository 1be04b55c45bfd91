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

mod live;
mod peers;
mod rt_check;
mod server;
