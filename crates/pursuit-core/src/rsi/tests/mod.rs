//! Unit and property tests of the RSI layer, by facet.

mod datagram;
mod props;
mod session;
mod sim;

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
