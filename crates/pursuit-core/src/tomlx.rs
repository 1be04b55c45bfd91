//! TOML input helpers shared by the scenario loader and the DH reader: arrays of an exact
//! length (a longer array is an error, not silently truncated), the line of any key, and the
//! refusal of non-finite numbers (`nan`, `inf`) wherever they occur.

use std::collections::HashMap;
use std::ops::Range;

use serde::{Deserialize, Deserializer};
use toml::de::{DeTable, DeValue};
use toml_parser::decoder::Encoding;
use toml_parser::parser::EventReceiver;
use toml_parser::{ErrorSink, Source, Span};

/// An array of exactly `N` values: `[T; N]` from a TOML array, refusing any other length with
/// "invalid length L, expected exactly N values" (serde's `[T; N]` ignores extra elements).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exact<T, const N: usize>(pub [T; N]);

impl<T: Default, const N: usize> Default for Exact<T, N> {
    fn default() -> Self {
        Exact(std::array::from_fn(|_| T::default()))
    }
}

struct ExpectN(usize);

impl serde::de::Expected for ExpectN {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "exactly {} values", self.0)
    }
}

impl<'de, T: Deserialize<'de>, const N: usize> Deserialize<'de> for Exact<T, N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<T>::deserialize(d)?;
        let len = v.len();
        <[T; N]>::try_from(v)
            .map(Exact)
            .map_err(|_| serde::de::Error::invalid_length(len, &ExpectN(N)))
    }
}

/// Where every key of a TOML document is (dotted paths, array elements as `key[i]`, arrays of
/// tables as `joint[i].name`), and its non-finite numbers.
#[derive(Debug, Clone, Default)]
pub struct TomlIndex {
    spans: HashMap<String, Range<usize>>,
    non_finite: Vec<(String, Range<usize>, String)>,
}

impl TomlIndex {
    /// Index `text`; `None` if it is not TOML (the serde parse reports that).
    pub fn parse(text: &str) -> Option<TomlIndex> {
        let doc = DeTable::parse(text).ok()?;
        let mut ix = TomlIndex::default();
        ix.table("", doc.get_ref());
        Some(ix)
    }

    fn table(&mut self, prefix: &str, t: &DeTable<'_>) {
        for (k, v) in t.iter() {
            let path = if prefix.is_empty() {
                k.get_ref().to_string()
            } else {
                format!("{prefix}.{}", k.get_ref())
            };
            self.spans.insert(path.clone(), k.span());
            self.value(&path, v.get_ref(), v.span());
        }
    }

    fn value(&mut self, path: &str, v: &DeValue<'_>, span: Range<usize>) {
        match v {
            DeValue::Float(f) => {
                let raw = f.as_str();
                if !raw
                    .replace('_', "")
                    .parse::<f64>()
                    .is_ok_and(f64::is_finite)
                {
                    self.non_finite
                        .push((path.to_string(), span, raw.to_string()));
                }
            }
            DeValue::Table(t) => self.table(path, t),
            DeValue::Array(a) => {
                for (i, e) in a.iter().enumerate() {
                    let p = format!("{path}[{i}]");
                    self.spans.entry(p.clone()).or_insert(e.span());
                    self.value(&p, e.get_ref(), e.span());
                }
            }
            _ => {}
        }
    }

    /// Byte span of the key at `path` (of the element, for `key[i]`).
    pub fn span(&self, path: &str) -> Option<Range<usize>> {
        self.spans.get(path).cloned()
    }

    /// 1-based line of the key at `path` in `text`, 0 if it is not in the document.
    pub fn line(&self, text: &str, path: &str) -> usize {
        self.span(path).map_or(0, |s| crate::line_of(text, s.start))
    }

    /// The first non-finite number in document order: `(line, path, as written)`.
    pub fn first_non_finite(&self, text: &str) -> Option<(usize, String, String)> {
        self.non_finite
            .iter()
            .min_by_key(|(_, s, _)| s.start)
            .map(|(p, s, raw)| (crate::line_of(text, s.start), p.clone(), raw.clone()))
    }
}

/// The table headers and top-level key-value pairs of a TOML document as the parser's events
/// give them (the parser recovers from syntax errors, so a broken pair is there too).
#[derive(Debug, Default)]
struct Layout<'a> {
    text: &'a str,
    /// `[a.b]` / `[[a.b]]`: (span, name as written, `a.b`).
    headers: Vec<(Range<usize>, String)>,
    /// `key = value` outside inline tables and arrays: (key start .. its newline, dotted key).
    pairs: Vec<(Range<usize>, String)>,
    /// Depth in inline tables and arrays.
    depth: usize,
    /// The header being read: its start and keys.
    header: Option<(usize, Vec<String>)>,
    /// The pair being read: its start, keys, and whether its `=` has come.
    pair: Option<(usize, Vec<String>, bool)>,
}

impl Layout<'_> {
    fn close_pair(&mut self, end: usize) {
        if let Some((start, keys, _)) = self.pair.take() {
            self.pairs.push((start..end, keys.join(".")));
        }
    }

    fn open_header(&mut self, span: Span) {
        self.close_pair(span.start());
        self.close_header(span.start());
        self.header = Some((span.start(), Vec::new()));
    }

    fn close_header(&mut self, end: usize) {
        if let Some((start, keys)) = self.header.take() {
            self.headers.push((start..end, keys.join(".")));
        }
    }
}

impl EventReceiver for Layout<'_> {
    fn std_table_open(&mut self, span: Span, _: &mut dyn ErrorSink) {
        self.open_header(span);
    }
    fn std_table_close(&mut self, span: Span, _: &mut dyn ErrorSink) {
        self.close_header(span.end());
    }
    fn array_table_open(&mut self, span: Span, _: &mut dyn ErrorSink) {
        self.open_header(span);
    }
    fn array_table_close(&mut self, span: Span, _: &mut dyn ErrorSink) {
        self.close_header(span.end());
    }
    fn inline_table_open(&mut self, _: Span, _: &mut dyn ErrorSink) -> bool {
        self.depth += 1;
        true
    }
    fn inline_table_close(&mut self, _: Span, _: &mut dyn ErrorSink) {
        self.depth = self.depth.saturating_sub(1);
    }
    fn array_open(&mut self, _: Span, _: &mut dyn ErrorSink) -> bool {
        self.depth += 1;
        true
    }
    fn array_close(&mut self, _: Span, _: &mut dyn ErrorSink) {
        self.depth = self.depth.saturating_sub(1);
    }
    fn simple_key(&mut self, span: Span, encoding: Option<Encoding>, _: &mut dyn ErrorSink) {
        let raw = self.text.get(span.start()..span.end()).unwrap_or("");
        // A quoted key without its quotes.
        let key = match encoding {
            Some(_) if raw.len() >= 2 => &raw[1..raw.len() - 1],
            _ => raw,
        }
        .to_string();
        if let Some((_, keys)) = &mut self.header {
            keys.push(key);
            return;
        }
        if self.depth > 0 {
            return;
        }
        match &mut self.pair {
            Some((_, keys, false)) => keys.push(key),
            _ => {
                self.close_pair(span.start());
                self.pair = Some((span.start(), vec![key], false));
            }
        }
    }
    fn key_val_sep(&mut self, _: Span, _: &mut dyn ErrorSink) {
        if self.depth == 0 {
            if let Some(p) = &mut self.pair {
                p.2 = true;
            }
        }
    }
    fn newline(&mut self, span: Span, _: &mut dyn ErrorSink) {
        self.close_header(span.start());
        if self.depth == 0 {
            // With its newline: a missing value is reported there.
            self.close_pair(span.end());
        }
    }
}

/// What a parser error at the byte span `span` of `text` is about: the table whose header
/// precedes it (as written: `measurement.dropouts` for `[[measurement.dropouts]]`; `None`
/// before any header) and the key of the key-value pair that holds it, as written in that
/// table (`lambda` for an error inside `lambda = { .. }`, `lambda.value` for a dotted key;
/// `None` for an error in a header). A zero-width span at the start is the document itself.
pub fn locate(text: &str, span: Range<usize>) -> (Option<String>, Option<String>) {
    if span.is_empty() && span.start == 0 {
        return (None, None);
    }
    let source = Source::new(text);
    let tokens: Vec<_> = source.lex().collect();
    let mut layout = Layout {
        text,
        ..Layout::default()
    };
    toml_parser::parser::parse_document(&tokens, &mut layout, &mut ());
    layout.close_header(text.len());
    layout.close_pair(text.len());
    let o = span.start;
    let header = layout.headers.iter().rev().find(|h| h.0.start <= o);
    let in_header = header.is_some_and(|h| o < h.0.end);
    let key = layout
        .pairs
        .iter()
        .find(|(r, _)| r.start <= o && o < r.end.max(r.start + 1))
        .filter(|_| !in_header)
        .map(|(_, k)| k.clone());
    (header.map(|h| h.1.clone()), key)
}

/// A number as messages print it: plain between 1e-4 and 1e6, otherwise in exponent form
/// (`1e308`, not 309 digits).
pub fn num(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() || (1e-4..1e6).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// A dotted key path as the messages name it: `controller.lambda.value` → `[controller]
/// lambda.value`; a top-level key stays as it is.
pub fn describe_path(path: &str) -> String {
    match path.split_once('.') {
        Some((table, rest)) => format!("[{table}] {rest}"),
        None => path.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Deserialize, Debug)]
    struct T {
        a: Exact<f64, 3>,
    }

    #[test]
    fn exact_refuses_other_lengths() {
        assert_eq!(
            toml::from_str::<T>("a = [1, 2, 3]").unwrap().a.0,
            [1.0, 2.0, 3.0]
        );
        for bad in ["a = [1, 2, 3, 4]", "a = [1, 2]"] {
            let e = toml::from_str::<T>(bad).unwrap_err();
            assert!(e.message().contains("exactly 3 values"), "{e}");
            assert!(e.span().is_some());
        }
    }

    #[test]
    fn locate_names_the_table_and_key_of_a_span() {
        let text = "top = 1\n[controller]\nlambda = { mode = \"x\" }\nlambda2.value = 3\n\
                    q = [\n1,\n\"a\"]\n[[measurement.dropouts]]\nstart = \nx = 1\n";
        let at = |needle: &str| {
            let o = text.find(needle).unwrap();
            locate(text, o..o + needle.len())
        };
        let named = |t: &str, k: &str| (Some(t.to_string()), Some(k.to_string()));
        assert_eq!(at("1\n["), (None, Some("top".into())));
        assert_eq!(at("\"x\""), named("controller", "lambda"));
        assert_eq!(at("3"), named("controller", "lambda2.value"));
        // A multi-line array, and a pair without its value (a syntax error).
        assert_eq!(at("\"a\""), named("controller", "q"));
        let o = text.find("start = ").unwrap() + "start = ".len();
        assert_eq!(locate(text, o..o), named("measurement.dropouts", "start"));
        // A header, and the document itself.
        assert_eq!(
            at("[[measurement"),
            (Some("measurement.dropouts".into()), None)
        );
        assert_eq!(locate(text, 0..0), (None, None));
    }

    #[test]
    fn index_finds_keys_and_non_finite_values() {
        let text = "x = 1\n[robot]\ntool = { xyz = [0, 0, inf] }\n[[joint]]\nname = \"a\"\n[[joint]]\nlimits = [1.0, nan]\n";
        let ix = TomlIndex::parse(text).unwrap();
        assert_eq!(ix.line(text, "robot.tool.xyz"), 3);
        assert_eq!(ix.line(text, "joint[1].limits"), 7);
        assert_eq!(ix.line(text, "nope"), 0);
        let (line, path, raw) = ix.first_non_finite(text).unwrap();
        assert_eq!(
            (line, path.as_str(), raw.as_str()),
            (3, "robot.tool.xyz[2]", "inf")
        );
        assert_eq!(describe_path("robot.tool.xyz[2]"), "[robot] tool.xyz[2]");
    }
}
