//! KUKA RSI (Robot Sensor Interface): the XML-over-UDP protocol an external computer uses to
//! steer a KUKA robot controller in real time, as ROS-Industrial's `kuka_rsi_hw_interface` uses it.
//!
//! Every interpolation cycle (4 ms on a KR C4, 12 ms on a KR C2) the robot controller sends
//!
//! ```text
//! <Rob TYPE="KUKA"><RIst X=".." Y=".." Z=".." A=".." B=".." C=".."/><RSol .../>
//!   <AIPos A1=".." ... A6=".."/><ASPos A1=".." ... A6=".."/><Delay D=".."/><IPOC>123</IPOC></Rob>
//! ```
//!
//! (angles in degrees, lengths in mm; `AIPos` the actual axis positions, `ASPos` the axis setpoint
//! at RSI start, `Delay` the number of late replies, `IPOC` a time stamp in ms) and expects within
//! the same cycle
//!
//! ```text
//! <Sen Type="ImFree"><AK A1=".." ... A6=".."/><IPOC>123</IPOC></Sen>
//! ```
//!
//! with `AK` the absolute axis correction in degrees relative to the start position (the
//! `ASPos` latched at the first datagram) and the same `IPOC`.
//!
//! The pieces, all allocation-free per datagram and panic-free on any input:
//! - [`parse_rob`] / [`parse_sen`]: a small hand-written XML tokenizer over `&[u8]` that fills a
//!   fixed [`RobFrame`] / [`SenFrame`];
//! - [`write_reply`] / [`write_rob`]: writers into a caller-provided `&mut [u8]` (or a
//!   [`DatagramBuf`]) with fixed-point numbers;
//! - [`RsiSession`]: the external (server) side without sockets: latches the start pose, tracks
//!   IPOC, applies the HOLDON rule to malformed datagrams, clamps corrections to the correction
//!   window and the joint limits;
//! - [`RobotControllerSim`]: the robot controller side for tests and demos: servo drives, `<Rob>`
//!   datagrams, late-reply counting and the stop after too many late replies.
//!
//! Tag names are configurable through [`TagNames`] because in RSI 3/4 the names of the received
//! elements are whatever the ETHERNET object's configuration XML declares (`AK.A1` → `<AK A1=..>`,
//! `AKorr.A1` → `<AKorr A1=..>`). See `docs/rsi.md` for the protocol, the faults and the KRL side.

mod lex;
mod parse;
mod session;
mod sim;
mod write;

#[cfg(test)]
mod tests;

pub use parse::{parse_rob, parse_sen, RobFrame, SenFrame, Values6, AXIS_ATTRS, POSE_ATTRS};
pub use session::{Clamped, Incoming, RsiSession, SessionConfig, SessionStats, StartSource};
pub use sim::{
    LateCounting, ReplyOutcome, RobotControllerSim, SimConfig, SimStats, SimStatus, SimStopReason,
    MAX_PIPELINE_DELAY,
};
pub use write::{write_reply, write_rob, DatagramBuf, Reply};

/// Longest datagram the parsers accept `[bytes]` (longer input is [`RsiError::TooLong`]).
/// Real `<Rob>` datagrams are a few hundred bytes; RSI has at most 64 channels per direction.
pub const MAX_DATAGRAM_LEN: usize = 8192;

/// Deepest element nesting the parsers accept (the RSI documents have depth 2).
pub const MAX_DEPTH: usize = 16;

/// Capacity of a [`Name`] `[bytes]`.
pub const NAME_CAP: usize = 32;

/// Default number of decimals of the numbers the writers print (KUKA's ETHERNET object prints
/// 4 by default, `Precision`; 6 keeps 1e-6 deg, far below any axis resolution).
pub const DEFAULT_DECIMALS: u8 = 6;

/// The protocol elements, for error messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Element {
    /// `<Rob>`: the robot's datagram (root).
    Rob,
    /// `<Sen>`: the server's reply (root).
    Sen,
    /// `<RIst>`: actual Cartesian pose.
    RIst,
    /// `<RSol>`: Cartesian setpoint.
    RSol,
    /// `<AIPos>`: actual axis positions.
    AIPos,
    /// `<ASPos>`: axis setpoint (at RSI start).
    ASPos,
    /// `<Delay>`: late replies counted by the robot.
    Delay,
    /// `<IPOC>`: time stamp.
    Ipoc,
    /// `<AK>` / `<AKorr>`: axis correction.
    AxisCorr,
    /// `<RK>` / `<RKorr>`: Cartesian correction.
    CartCorr,
}

impl Element {
    /// The element's default tag name.
    pub fn as_str(self) -> &'static str {
        match self {
            Element::Rob => "Rob",
            Element::Sen => "Sen",
            Element::RIst => "RIst",
            Element::RSol => "RSol",
            Element::AIPos => "AIPos",
            Element::ASPos => "ASPos",
            Element::Delay => "Delay",
            Element::Ipoc => "IPOC",
            Element::AxisCorr => "AK",
            Element::CartCorr => "RKorr",
        }
    }
}

impl core::fmt::Display for Element {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Everything that can go wrong in the RSI layer. `Copy`, so it can be stored and counted in the
/// real-time loop without allocating.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RsiError {
    /// No root element at all (empty or whitespace-only datagram).
    #[error("empty datagram")]
    Empty,
    /// Longer than [`MAX_DATAGRAM_LEN`].
    #[error("datagram of {len} bytes is longer than {max}")]
    TooLong {
        /// Length of the datagram.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// The datagram ends inside a tag or before the root element is closed.
    #[error("datagram truncated at byte {offset}")]
    Truncated {
        /// Where the input ended.
        offset: usize,
    },
    /// Not well-formed XML at this byte.
    #[error("XML syntax error at byte {offset}")]
    Syntax {
        /// Byte offset.
        offset: usize,
    },
    /// XML this parser deliberately does not support (CDATA, DTD internal subsets).
    #[error("unsupported XML construct at byte {offset}")]
    Unsupported {
        /// Byte offset.
        offset: usize,
    },
    /// A closing tag does not match the open element.
    #[error("mismatched closing tag at byte {offset}")]
    MismatchedTag {
        /// Byte offset.
        offset: usize,
    },
    /// Nesting deeper than [`MAX_DEPTH`].
    #[error("elements nested deeper than {MAX_DEPTH} at byte {offset}")]
    TooDeep {
        /// Byte offset.
        offset: usize,
    },
    /// The root element is not the robot's `<Rob>` (as configured).
    #[error("root element is not <Rob>")]
    NotRob,
    /// The root element is not the server's `<Sen>` (as configured).
    #[error("root element is not <Sen>")]
    NotSen,
    /// No `<IPOC>` element.
    #[error("no <IPOC> element")]
    MissingIpoc,
    /// `<IPOC>` content is not one unsigned decimal integer.
    #[error("<IPOC> is not an unsigned integer")]
    BadIpoc,
    /// An attribute value is not a finite decimal number.
    #[error("<{element} {attribute}=..> is not a finite number")]
    BadNumber {
        /// The element.
        element: Element,
        /// The attribute.
        attribute: &'static str,
    },
    /// An axis value is outside the joint's range (with [`SessionConfig::range_margin_deg`]) or
    /// beyond any physical axis (|x| > [`MAX_AXIS_VALUE`]): the datagram is rejected.
    ///
    /// [`SessionConfig::range_margin_deg`]: crate::rsi::SessionConfig::range_margin_deg
    #[error("<{element} {attribute}=..> is outside the joint's range")]
    OutOfRange {
        /// The element.
        element: Element,
        /// The attribute.
        attribute: &'static str,
    },
    /// A required element is missing.
    #[error("no <{element}> element")]
    MissingElement {
        /// The element.
        element: Element,
    },
    /// A required attribute is missing.
    #[error("<{element}> has no attribute {attribute}")]
    MissingAttribute {
        /// The element.
        element: Element,
        /// The attribute.
        attribute: &'static str,
    },
    /// The output buffer is too small for the datagram.
    #[error("output buffer of {capacity} bytes is too small")]
    BufferTooSmall {
        /// Capacity of the buffer.
        capacity: usize,
    },
    /// A value to print is not finite or too large (|x| ≥ 1e9).
    #[error("value not finite or out of the printable range (|x| < 1e9)")]
    ValueOutOfRange,
    /// A tag name or the Sen type string is not valid (see [`Name::tag`], [`Name::value`]).
    #[error("invalid tag name or attribute value")]
    InvalidName,
    /// A configuration value is invalid.
    #[error("invalid RSI configuration: {what}")]
    BadConfig {
        /// What is wrong.
        what: &'static str,
    },
    /// A correction was requested before the start pose was latched.
    #[error("no start pose latched yet (no well-formed datagram received)")]
    NotLatched,
    /// A reply was requested but no IPOC is known for the current datagram.
    #[error("no IPOC to answer")]
    NoIpoc,
    /// A commanded position is not finite.
    #[error("commanded position is not finite")]
    NonFinite,
    /// The simulated controller has stopped RSI.
    #[error("RSI stopped")]
    Stopped,
}

/// Largest magnitude of an axis value a datagram may carry (degrees, or mm for linear axes):
/// 10⁶ (a thousand metres of linear axis; far beyond any rotary axis).
pub const MAX_AXIS_VALUE: f64 = 1e6;

/// A short name (tag name or attribute value) stored inline: `Copy`, no heap.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Name {
    len: u8,
    buf: [u8; NAME_CAP],
}

impl Name {
    /// Build from a literal known to be valid (used for the presets; truncates at capacity).
    const fn lit(s: &str) -> Name {
        let b = s.as_bytes();
        let mut buf = [0u8; NAME_CAP];
        let mut i = 0;
        while i < b.len() && i < NAME_CAP {
            buf[i] = b[i];
            i += 1;
        }
        Name { len: i as u8, buf }
    }

    /// An XML element name: 1 to [`NAME_CAP`] ASCII bytes, a letter or `_` first, then letters,
    /// digits, `_`, `-`, `.`.
    pub fn tag(s: &str) -> Result<Name, RsiError> {
        let b = s.as_bytes();
        let ok = !b.is_empty()
            && b.len() <= NAME_CAP
            && (b[0].is_ascii_alphabetic() || b[0] == b'_')
            && b.iter()
                .all(|&c| c.is_ascii_alphanumeric() || matches!(c, b'_' | b'-' | b'.'));
        if ok {
            Ok(Name::lit(s))
        } else {
            Err(RsiError::InvalidName)
        }
    }

    /// An attribute value: 0 to [`NAME_CAP`] printable ASCII bytes without `"`, `<`, `&`.
    pub fn value(s: &str) -> Result<Name, RsiError> {
        let b = s.as_bytes();
        let ok = b.len() <= NAME_CAP
            && b.iter()
                .all(|&c| (0x20..0x7f).contains(&c) && !matches!(c, b'"' | b'<' | b'&'));
        if ok {
            Ok(Name::lit(s))
        } else {
            Err(RsiError::InvalidName)
        }
    }

    /// The bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..(self.len as usize).min(NAME_CAP)]
    }

    /// As text (always ASCII by construction).
    pub fn as_str(&self) -> &str {
        core::str::from_utf8(self.as_bytes()).unwrap_or("")
    }
}

impl core::fmt::Debug for Name {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl core::fmt::Display for Name {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The tag names of one RSI configuration ("dialect"): they must match the robot's ETHERNET
/// configuration XML (`<SEND>`/`<RECEIVE>` element tags and `SENTYPE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TagNames {
    /// Root of the robot's datagram (`Rob`).
    pub rob: Name,
    /// `TYPE` attribute value the robot writes in its root (`KUKA`; the simulator's writer only).
    pub rob_type: Name,
    /// Actual Cartesian pose (`RIst`, from `DEF_RIst`).
    pub rist: Name,
    /// Cartesian setpoint (`RSol`, from `DEF_RSol`).
    pub rsol: Name,
    /// Actual axis positions (`AIPos`, from `DEF_AIPos`).
    pub aipos: Name,
    /// Axis setpoint (`ASPos`, from `DEF_ASPos`).
    pub aspos: Name,
    /// Late-reply counter (`Delay`, from `DEF_Delay`; attribute `D`).
    pub delay: Name,
    /// Time stamp (`IPOC`).
    pub ipoc: Name,
    /// Root of the reply (`Sen`).
    pub sen: Name,
    /// Reply root's `Type` attribute value (`SENTYPE` of the ETHERNET config, `ImFree`).
    pub sen_type: Name,
    /// Axis correction element of the reply (`AK`, or `AKorr`).
    pub axis_corr: Name,
    /// Cartesian correction element of the reply (`RKorr`).
    pub cart_corr: Name,
}

impl TagNames {
    /// The names of ROS-Industrial's `kuka_rsi_hw_interface` (`ros_rsi_ethernet.xml`):
    /// `<Sen Type="ImFree"><AK A1.. A6/>`; the Cartesian correction (unused there) is `RKorr`
    /// as in KUKA's `RSI_EthernetConfig.xml` example.
    pub const fn kuka_rsi_hw_interface() -> TagNames {
        TagNames {
            rob: Name::lit("Rob"),
            rob_type: Name::lit("KUKA"),
            rist: Name::lit("RIst"),
            rsol: Name::lit("RSol"),
            aipos: Name::lit("AIPos"),
            aspos: Name::lit("ASPos"),
            delay: Name::lit("Delay"),
            ipoc: Name::lit("IPOC"),
            sen: Name::lit("Sen"),
            sen_type: Name::lit("ImFree"),
            axis_corr: Name::lit("AK"),
            cart_corr: Name::lit("RKorr"),
        }
    }

    /// The `…Korr` names of KUKA's RSI examples (`AKorr`, `RKorr`), for controllers whose
    /// ETHERNET config declares `AKorr.A1`… and `RKorr.X`… as receive tags.
    pub const fn rsi3() -> TagNames {
        let mut t = TagNames::kuka_rsi_hw_interface();
        t.axis_corr = Name::lit("AKorr");
        t.cart_corr = Name::lit("RKorr");
        t
    }

    /// Change the reply's `Type` (the ETHERNET config's `SENTYPE`).
    pub fn with_sen_type(mut self, sen_type: &str) -> Result<TagNames, RsiError> {
        self.sen_type = Name::value(sen_type)?;
        Ok(self)
    }

    /// Change the axis-correction element name.
    pub fn with_axis_corr(mut self, tag: &str) -> Result<TagNames, RsiError> {
        self.axis_corr = Name::tag(tag)?;
        Ok(self)
    }

    /// Change the Cartesian-correction element name.
    pub fn with_cart_corr(mut self, tag: &str) -> Result<TagNames, RsiError> {
        self.cart_corr = Name::tag(tag)?;
        Ok(self)
    }
}

impl Default for TagNames {
    fn default() -> Self {
        TagNames::kuka_rsi_hw_interface()
    }
}
