//! Criterion benchmark of the RSI per-cycle path on the server: parse a `<Rob>` datagram,
//! update the session, write the `<Sen>` reply (the controller's tick is `kinematics`'s
//! `tick` group). `cargo bench --bench rsi`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use pursuit_core::rsi::{DatagramBuf, RsiSession, SessionConfig};

const ROB: &[u8] = br#"<Rob TYPE="KUKA"><RIst X="445.5" Y="0.0" Z="890.0" A="180.0" B="0.0" C="180.0"/><RSol X="445.5" Y="0.0" Z="890.0" A="180.0" B="0.0" C="180.0"/><AIPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/><ASPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="90.0" A6="0.0"/><Delay D="0"/><IPOC>4208163</IPOC></Rob>"#;

fn bench_rsi(c: &mut Criterion) {
    let mut session = RsiSession::new(SessionConfig::default()).expect("default session");
    let mut reply = DatagramBuf::<1024>::new();
    let mut k = 0u64;
    c.bench_function("rsi/parse_session_reply", |b| {
        b.iter(|| {
            session.on_datagram(black_box(ROB));
            let mut q = session.actual_rad().expect("a frame");
            k += 1;
            q[1] += 1e-9 * k as f64;
            session.set_target_rad(&q).expect("inside the window");
            black_box(reply.fill(|b| session.write_reply(b)).expect("fits")).len()
        })
    });
}

criterion_group!(benches, bench_rsi);
criterion_main!(benches);
