//! A minimal, allocation-free XML tokenizer over bytes, and a walker that reports the children of
//! the root element (depth 1) and their direct text (depth 2) to a [`Sink`].
//!
//! Supported: elements with attributes (`"` or `'` quoted, any order and whitespace), self-closing
//! tags, text, the XML declaration and processing instructions, comments, `<!DOCTYPE ..>` without
//! an internal subset, a UTF-8 BOM, trailing NULs/whitespace after the root. Not supported (an
//! error): CDATA sections, DTD internal subsets. Entities are not expanded (RSI numbers never
//! contain any; a value with `&` simply fails to parse as a number).
//!
//! Hand-written on purpose: it runs inside the 4 ms RSI cycle, so it may not allocate, and the
//! well-kept XML crates (quick-xml, roxmltree, xml-rs) either allocate per event or build a
//! tree; this one walks the datagram's bytes in place, depth-limited, and never panics.

use super::{RsiError, MAX_DATAGRAM_LEN, MAX_DEPTH};

#[inline]
fn is_name_start(b: u8) -> bool {
    b.is_ascii_alphabetic() || b == b'_' || b == b':' || b >= 0x80
}

#[inline]
fn is_name_char(b: u8) -> bool {
    is_name_start(b) || b.is_ascii_digit() || b == b'-' || b == b'.'
}

#[inline]
pub(crate) fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\r' | b'\n')
}

/// One token.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Token<'a> {
    /// `<name attrs>` or `<name attrs/>`; `attrs` is the raw, validated attribute region.
    Start {
        name: &'a [u8],
        attrs: &'a [u8],
        self_closing: bool,
        offset: usize,
    },
    /// `</name>`.
    End { name: &'a [u8], offset: usize },
    /// Character data up to the next `<` or the end.
    Text { text: &'a [u8], offset: usize },
    /// Declaration, processing instruction, comment or doctype (skipped).
    Other,
}

/// The tokenizer.
pub(crate) struct Lexer<'a> {
    s: &'a [u8],
    pos: usize,
}

fn find(s: &[u8], from: usize, pat: &[u8]) -> Option<usize> {
    s.get(from..)?
        .windows(pat.len())
        .position(|w| w == pat)
        .map(|i| i + from)
}

impl<'a> Lexer<'a> {
    pub(crate) fn new(s: &'a [u8]) -> Lexer<'a> {
        Lexer { s, pos: 0 }
    }

    fn truncated(&self) -> RsiError {
        RsiError::Truncated {
            offset: self.s.len(),
        }
    }

    /// End of a name starting at `i` (index of the first non-name byte).
    fn name_end(&self, mut i: usize) -> usize {
        while i < self.s.len() && is_name_char(self.s[i]) {
            i += 1;
        }
        i
    }

    fn skip_ws(&self, mut i: usize) -> usize {
        while i < self.s.len() && is_ws(self.s[i]) {
            i += 1;
        }
        i
    }

    /// The next token, `Ok(None)` at the end of the input.
    pub(crate) fn next_token(&mut self) -> Result<Option<Token<'a>>, RsiError> {
        let s = self.s;
        let start = self.pos;
        let Some(&b) = s.get(start) else {
            return Ok(None);
        };
        if b != b'<' {
            let end = s[start..]
                .iter()
                .position(|&c| c == b'<')
                .map_or(s.len(), |i| start + i);
            self.pos = end;
            return Ok(Some(Token::Text {
                text: &s[start..end],
                offset: start,
            }));
        }
        let Some(&b1) = s.get(start + 1) else {
            return Err(self.truncated());
        };
        match b1 {
            b'?' => {
                let end = find(s, start + 2, b"?>").ok_or(self.truncated())?;
                self.pos = end + 2;
                Ok(Some(Token::Other))
            }
            b'!' => self.bang(start),
            b'/' => {
                let name_start = start + 2;
                match s.get(name_start) {
                    None => return Err(self.truncated()),
                    Some(&c) if is_name_start(c) => {}
                    Some(_) => return Err(RsiError::Syntax { offset: name_start }),
                }
                let name_end = self.name_end(name_start);
                let i = self.skip_ws(name_end);
                match s.get(i) {
                    None => Err(self.truncated()),
                    Some(b'>') => {
                        self.pos = i + 1;
                        Ok(Some(Token::End {
                            name: &s[name_start..name_end],
                            offset: start,
                        }))
                    }
                    Some(_) => Err(RsiError::Syntax { offset: i }),
                }
            }
            c if is_name_start(c) => self.start_tag(start),
            _ => Err(RsiError::Syntax { offset: start + 1 }),
        }
    }

    /// `<!--..-->`, `<![CDATA[` (unsupported) or `<!DOCTYPE ..>`.
    fn bang(&mut self, start: usize) -> Result<Option<Token<'a>>, RsiError> {
        let s = self.s;
        let rest = &s[start..];
        if rest.starts_with(b"<!--") {
            let end = find(s, start + 4, b"-->").ok_or(self.truncated())?;
            self.pos = end + 3;
            return Ok(Some(Token::Other));
        }
        if b"<!--".starts_with(rest) {
            return Err(self.truncated());
        }
        if rest.starts_with(b"<![") || b"<![".starts_with(rest) {
            return Err(if rest.len() < 3 {
                self.truncated()
            } else {
                RsiError::Unsupported { offset: start }
            });
        }
        let mut i = start + 2;
        while let Some(&c) = s.get(i) {
            match c {
                b'>' => {
                    self.pos = i + 1;
                    return Ok(Some(Token::Other));
                }
                b'[' | b'<' => return Err(RsiError::Unsupported { offset: i }),
                _ => i += 1,
            }
        }
        Err(self.truncated())
    }

    /// `<name attr="v" ...>` or `.../>`: validates the attribute syntax.
    fn start_tag(&mut self, start: usize) -> Result<Option<Token<'a>>, RsiError> {
        let s = self.s;
        let name_start = start + 1;
        let name_end = self.name_end(name_start);
        let mut i = name_end;
        loop {
            let before_ws = i;
            i = self.skip_ws(i);
            match s.get(i) {
                None => return Err(self.truncated()),
                Some(b'>') => {
                    self.pos = i + 1;
                    return Ok(Some(Token::Start {
                        name: &s[name_start..name_end],
                        attrs: &s[name_end..i],
                        self_closing: false,
                        offset: start,
                    }));
                }
                Some(b'/') => {
                    return match s.get(i + 1) {
                        None => Err(self.truncated()),
                        Some(b'>') => {
                            self.pos = i + 2;
                            Ok(Some(Token::Start {
                                name: &s[name_start..name_end],
                                attrs: &s[name_end..i],
                                self_closing: true,
                                offset: start,
                            }))
                        }
                        Some(_) => Err(RsiError::Syntax { offset: i + 1 }),
                    };
                }
                Some(&c) if is_name_start(c) && i > before_ws => {
                    i = self.name_end(i);
                    i = self.skip_ws(i);
                    match s.get(i) {
                        None => return Err(self.truncated()),
                        Some(b'=') => {}
                        Some(_) => return Err(RsiError::Syntax { offset: i }),
                    }
                    i = self.skip_ws(i + 1);
                    let quote = match s.get(i) {
                        None => return Err(self.truncated()),
                        Some(&q @ (b'"' | b'\'')) => q,
                        Some(_) => return Err(RsiError::Syntax { offset: i }),
                    };
                    i += 1;
                    loop {
                        match s.get(i) {
                            None => return Err(self.truncated()),
                            Some(&c) if c == quote => break,
                            Some(b'<') => return Err(RsiError::Syntax { offset: i }),
                            Some(_) => i += 1,
                        }
                    }
                    i += 1;
                }
                Some(_) => return Err(RsiError::Syntax { offset: i }),
            }
        }
    }
}

/// Iterator over `(name, value)` of an attribute region validated by the [`Lexer`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Attrs<'a> {
    s: &'a [u8],
    pos: usize,
}

impl<'a> Attrs<'a> {
    pub(crate) fn new(s: &'a [u8]) -> Attrs<'a> {
        Attrs { s, pos: 0 }
    }

    /// Value of the first attribute called `name`.
    pub(crate) fn get(self, name: &[u8]) -> Option<&'a [u8]> {
        self.into_iter().find(|(n, _)| *n == name).map(|(_, v)| v)
    }
}

impl<'a> Iterator for Attrs<'a> {
    type Item = (&'a [u8], &'a [u8]);

    fn next(&mut self) -> Option<Self::Item> {
        let s = self.s;
        let mut i = self.pos;
        while i < s.len() && is_ws(s[i]) {
            i += 1;
        }
        let name_start = i;
        while i < s.len() && is_name_char(s[i]) {
            i += 1;
        }
        let name_end = i;
        if name_end == name_start {
            self.pos = s.len();
            return None;
        }
        while i < s.len() && is_ws(s[i]) {
            i += 1;
        }
        if s.get(i) != Some(&b'=') {
            self.pos = s.len();
            return None;
        }
        i += 1;
        while i < s.len() && is_ws(s[i]) {
            i += 1;
        }
        let quote = *s.get(i)?;
        let value_start = i + 1;
        let len = s.get(value_start..)?.iter().position(|&c| c == quote)?;
        self.pos = value_start + len + 1;
        Some((&s[name_start..name_end], &s[value_start..value_start + len]))
    }
}

/// Receiver of the parts of a document the RSI parsers care about.
pub(crate) trait Sink<'a> {
    /// A child of the root opens (`<name attrs>` or `<name attrs/>`).
    fn child(&mut self, name: &'a [u8], attrs: Attrs<'a>);
    /// Text directly inside the open child `child`.
    fn text(&mut self, child: &'a [u8], text: &'a [u8]);
    /// The child `name` closes (also right after [`Sink::child`] for a self-closing tag).
    fn child_end(&mut self, name: &'a [u8]);
}

/// Walk a whole document whose root must be `root` (else `wrong_root`); returns the root's
/// attributes. Structural errors abort; the sink sees everything before the error.
pub(crate) fn walk<'a, S: Sink<'a>>(
    input: &'a [u8],
    root: &[u8],
    wrong_root: RsiError,
    sink: &mut S,
) -> Result<Attrs<'a>, RsiError> {
    if input.len() > MAX_DATAGRAM_LEN {
        return Err(RsiError::TooLong {
            len: input.len(),
            max: MAX_DATAGRAM_LEN,
        });
    }
    let s = input.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(input);
    let base = input.len() - s.len();
    let mut lx = Lexer::new(s);
    let mut stack: [&'a [u8]; MAX_DEPTH] = [&[]; MAX_DEPTH];
    let mut depth = 0usize;
    let mut root_attrs: Option<Attrs<'a>> = None;
    let mut root_done = false;
    let shift = |e: RsiError| match e {
        RsiError::Truncated { offset } => RsiError::Truncated {
            offset: offset + base,
        },
        RsiError::Syntax { offset } => RsiError::Syntax {
            offset: offset + base,
        },
        RsiError::Unsupported { offset } => RsiError::Unsupported {
            offset: offset + base,
        },
        other => other,
    };
    while let Some(tok) = lx.next_token().map_err(shift)? {
        match tok {
            Token::Other => {}
            Token::Text { text, offset } => {
                if depth == 0 {
                    if !text.iter().all(|&b| is_ws(b) || b == 0) {
                        return Err(RsiError::Syntax {
                            offset: offset + base,
                        });
                    }
                } else if depth == 2 {
                    sink.text(stack[1], text);
                }
            }
            Token::Start {
                name,
                attrs,
                self_closing,
                offset,
            } => {
                if depth == 0 {
                    if root_done {
                        return Err(RsiError::Syntax {
                            offset: offset + base,
                        });
                    }
                    if name != root {
                        return Err(wrong_root);
                    }
                    root_attrs = Some(Attrs::new(attrs));
                } else if depth == 1 {
                    sink.child(name, Attrs::new(attrs));
                }
                if self_closing {
                    if depth == 0 {
                        root_done = true;
                    } else if depth == 1 {
                        sink.child_end(name);
                    }
                } else {
                    if depth >= MAX_DEPTH {
                        return Err(RsiError::TooDeep {
                            offset: offset + base,
                        });
                    }
                    stack[depth] = name;
                    depth += 1;
                }
            }
            Token::End { name, offset } => {
                if depth == 0 {
                    return Err(RsiError::Syntax {
                        offset: offset + base,
                    });
                }
                if stack[depth - 1] != name {
                    return Err(RsiError::MismatchedTag {
                        offset: offset + base,
                    });
                }
                depth -= 1;
                if depth == 0 {
                    root_done = true;
                } else if depth == 1 {
                    sink.child_end(name);
                }
            }
        }
    }
    match root_attrs {
        Some(attrs) if root_done => Ok(attrs),
        Some(_) => Err(RsiError::Truncated {
            offset: input.len(),
        }),
        None => Err(RsiError::Empty),
    }
}
