//! Where a URDF error is: the line of a joint's element or attribute, a number that does not
//! parse, the first tag that breaks the nesting, content after `</robot>` (the XML parser's
//! messages carry no position).

#[allow(unused_imports)]
use super::*;

pub(super) fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Byte range of the `<joint ... name="NAME" ...>` element (to its `</joint>`), if found.
pub(super) fn joint_range(xml: &str, name: &str) -> Option<std::ops::Range<usize>> {
    named_range(xml, "joint", name)
}

/// 1-based line of the `nth` (from 0) `<TAG name="NAME">` (1: a name given twice), 0 if not
/// found.
pub(super) fn named_line(xml: &str, tag: &str, name: &str, nth: usize) -> usize {
    let mut from = 0;
    for _ in 0..nth {
        match named_range(&xml[from..], tag, name) {
            Some(r) => from += r.end,
            None => return 0,
        }
    }
    named_range(&xml[from..], tag, name).map_or(0, |r| crate::line_of(xml, from + r.start))
}

/// Byte range of the `<TAG ... name="NAME" ...>` element (to its `</TAG>`), if found.
fn named_range(xml: &str, tag_name: &str, name: &str) -> Option<std::ops::Range<usize>> {
    let open = format!("<{tag_name}");
    let close = format!("</{tag_name}>");
    let mut from = 0;
    while let Some(rel) = xml[from..].find(&open) {
        let start = from + rel;
        from = start + open.len();
        let after = xml[from..].chars().next();
        if !after.is_some_and(|c| c.is_whitespace()) {
            continue;
        }
        let tag_end = xml[start..].find('>').map_or(xml.len(), |e| start + e + 1);
        let tag = &xml[start..tag_end];
        let named = |q: char| {
            tag.split("name").skip(1).any(|rest| {
                let rest = rest.trim_start();
                rest.strip_prefix('=')
                    .map(str::trim_start)
                    .and_then(|r| r.strip_prefix(q))
                    .is_some_and(|r| r.starts_with(name) && r[name.len()..].starts_with(q))
            })
        };
        if named('"') || named('\'') {
            let end = if tag.ends_with("/>") {
                tag_end
            } else {
                xml[tag_end..]
                    .find(&close)
                    .map_or(xml.len(), |e| tag_end + e + close.len())
            };
            return Some(start..end);
        }
    }
    None
}

/// Byte offset of `attr=` on the joint's `<element>` (`""`: the element itself; both `""`:
/// the joint).
pub(super) fn attr_offset(xml: &str, joint: &str, element: &str, attr: &str) -> Option<usize> {
    let r = joint_range(xml, joint)?;
    if element.is_empty() {
        return Some(r.start);
    }
    let body = &xml[r.clone()];
    let el = body.find(&format!("<{element}")).map(|e| r.start + e);
    let Some(el) = el else {
        return Some(r.start);
    };
    if attr.is_empty() {
        return Some(el);
    }
    let tag_end = xml[el..].find('>').map_or(xml.len(), |e| el + e);
    let tag = &xml[el..tag_end];
    let mut from = 0;
    while let Some(p) = tag[from..].find(attr) {
        let at = from + p;
        from = at + attr.len();
        let before_ok = tag[..at].ends_with(|c: char| c.is_whitespace());
        let after_ok = tag[from..].trim_start().starts_with('=');
        if before_ok && after_ok {
            return Some(el + at);
        }
    }
    Some(el)
}

/// 1-based line of `attr` on the joint's `<element>` (see [`attr_offset`]), 0 if not found.
pub(super) fn attr_line(xml: &str, joint: &str, element: &str, attr: &str) -> usize {
    attr_offset(xml, joint, element, attr).map_or(0, |o| crate::line_of(xml, o))
}

/// The joint's `<element>` carries `attr`.
pub(super) fn has_attr(xml: &str, joint: &str, element: &str, attr: &str) -> bool {
    let Some(o) = attr_offset(xml, joint, element, attr) else {
        return false;
    };
    xml[o..].starts_with(attr)
}

/// A joint's `<limit>` without an attribute the parser requires there (`velocity`): its
/// line and what to add, naming the joint (the parser only says "missing field").
pub(super) fn missing_limit_attr(xml: &str) -> Option<(usize, String)> {
    let mut from = 0;
    while let Some(k) = xml[from..].find("<joint") {
        let start = from + k;
        let end = xml[start..]
            .find("</joint>")
            .map_or(xml.len(), |e| start + e);
        from = start + "<joint".len();
        let body = &xml[start..end];
        let tag_end = body.find('>').unwrap_or(body.len());
        let name = tag_attr(&body[..tag_end], "name").unwrap_or("?");
        let Some(l) = body.find("<limit") else {
            continue;
        };
        let limit_end = body[l..].find('>').map_or(body.len(), |e| l + e);
        let tag = &body[l..limit_end];
        // (`effort` is required by the URDF spec too, but the parser takes 0 without it.)
        for (attr, what) in [("velocity", "the joint's maximum speed, rad/s or m/s")] {
            if tag_attr(tag, attr).is_none() {
                return Some((
                    crate::line_of(xml, start + l),
                    format!(
                        "joint '{name}': <limit> has no {attr}=\"...\" (URDF requires it: {what})"
                    ),
                ));
            }
        }
    }
    None
}

/// The value of `attr="..."` (or `'...'`) in the text of one tag.
pub(super) fn tag_attr<'a>(tag: &'a str, attr: &str) -> Option<&'a str> {
    let mut from = 0;
    while let Some(k) = tag[from..].find(attr) {
        let at = from + k;
        from = at + attr.len();
        let before_ok = at == 0 || tag.as_bytes()[at - 1].is_ascii_whitespace();
        let rest = tag[from..].trim_start();
        if !before_ok || !rest.starts_with('=') {
            continue;
        }
        let rest = rest[1..].trim_start();
        let quote = rest.chars().next()?;
        if quote != '"' && quote != '\'' {
            return None;
        }
        let inner = &rest[1..];
        return inner.find(quote).map(|e| &inner[..e]);
    }
    None
}

/// Anything but whitespace and comments after the closing `</robot>`: its line and the
/// first characters.
pub(super) fn trailing_content(xml: &str) -> Option<(usize, String)> {
    let end = xml.rfind("</robot>")? + "</robot>".len();
    let mut rest = &xml[end..];
    loop {
        let trimmed = rest.trim_start();
        if let Some(c) = trimmed.strip_prefix("<!--") {
            match c.find("-->") {
                Some(e) => rest = &c[e + 3..],
                None => break,
            }
        } else {
            rest = trimmed;
            break;
        }
    }
    if rest.is_empty() {
        return None;
    }
    let offset = xml.len() - rest.len();
    Some((
        crate::line_of(xml, offset),
        rest.chars().take(20).collect::<String>().replace('\n', " "),
    ))
}

/// The value of `attr` on the joint's `<element>`, if written there.
pub(super) fn attr_value(xml: &str, joint: &str, element: &str, attr: &str) -> Option<String> {
    let o = attr_offset(xml, joint, element, attr)?;
    let rest = xml[o..]
        .strip_prefix(attr)?
        .trim_start()
        .strip_prefix('=')?;
    let rest = rest.trim_start();
    let q = rest.chars().next().filter(|c| *c == '"' || *c == '\'')?;
    let body = &rest[1..];
    body.find(q).map(|e| body[..e].to_string())
}

/// Numeric attributes of URDF elements and how many numbers each holds.
pub(super) const NUMERIC_ATTRS: [(&str, usize); 14] = [
    ("xyz", 3),
    ("rpy", 3),
    ("lower", 1),
    ("upper", 1),
    ("velocity", 1),
    ("effort", 1),
    ("acceleration", 1),
    ("damping", 1),
    ("friction", 1),
    ("radius", 1),
    ("length", 1),
    ("size", 3),
    ("scale", 3),
    ("multiplier", 1),
];

/// The first numeric attribute (see [`NUMERIC_ATTRS`]) whose value is not that many numbers:
/// its line and what is wrong.
pub(super) fn bad_number(xml: &str) -> Option<(usize, String)> {
    for (name, count) in NUMERIC_ATTRS {
        let mut from = 0;
        while let Some(p) = xml[from..].find(name) {
            let at = from + p;
            from = at + name.len();
            if !xml[..at].ends_with(|c: char| c.is_whitespace()) {
                continue;
            }
            let Some(rest) = xml[from..].trim_start().strip_prefix('=') else {
                continue;
            };
            let rest = rest.trim_start();
            let Some(q) = rest.chars().next().filter(|c| *c == '"' || *c == '\'') else {
                continue;
            };
            let Some(end) = rest[1..].find(q) else {
                continue;
            };
            let value = &rest[1..1 + end];
            let parts: Vec<&str> = value.split_whitespace().collect();
            let ok = parts.len() == count && parts.iter().all(|v| v.parse::<f64>().is_ok());
            if !ok {
                return Some((
                    crate::line_of(xml, at),
                    format!("{name}=\"{value}\": expected {count} number(s)"),
                ));
            }
        }
    }
    None
}

/// The first tag that breaks the element nesting (a closing tag that does not match, or an
/// element never closed): its line and what is wrong.
pub(super) fn bad_nesting(xml: &str) -> Option<(usize, String)> {
    let mut stack: Vec<(&str, usize)> = Vec::new();
    let mut i = 0;
    while let Some(p) = xml[i..].find('<') {
        let start = i + p;
        let rest = &xml[start..];
        if rest.starts_with("<!--") {
            i = rest.find("-->").map_or(xml.len(), |e| start + e + 3);
            continue;
        }
        let end = rest.find('>').map_or(xml.len(), |e| start + e + 1);
        let tag = &xml[start..end];
        i = end;
        if tag.starts_with("<?") || tag.starts_with("<!") {
            continue;
        }
        if !tag.ends_with('>') {
            return Some((crate::line_of(xml, start), "tag not closed".into()));
        }
        let name_of = |t: &'_ str| -> String {
            t.split(|c: char| c.is_whitespace() || c == '>' || c == '/')
                .find(|w| !w.is_empty())
                .unwrap_or("")
                .to_string()
        };
        if let Some(close) = tag.strip_prefix("</") {
            let name = name_of(close);
            match stack.pop() {
                Some((open, _)) if open == name => {}
                Some((open, _)) => {
                    return Some((
                        crate::line_of(xml, start),
                        format!("</{name}> closes <{open}>"),
                    ))
                }
                None => {
                    return Some((
                        crate::line_of(xml, start),
                        format!("</{name}> without an open element"),
                    ))
                }
            }
        } else if !tag.ends_with("/>") {
            let name = &tag[1..];
            let len = name
                .find(|c: char| c.is_whitespace() || c == '>' || c == '/')
                .unwrap_or(name.len());
            stack.push((&name[..len], start));
        }
    }
    stack.last().map(|(name, at)| {
        (
            crate::line_of(xml, *at),
            format!("<{name}> is never closed"),
        )
    })
}
