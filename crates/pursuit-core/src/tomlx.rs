//! TOML input helpers shared by the scenario loader and the DH reader: arrays of an exact
//! length (a longer array is an error, not silently truncated), the line of any key, and the
//! refusal of non-finite numbers (`nan`, `inf`) wherever they occur.

use std::collections::HashMap;
use std::ops::Range;

use serde::{Deserialize, Deserializer};
use toml::de::{DeTable, DeValue};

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
