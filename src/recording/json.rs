//! Parsing one line into a `serde_json::Value`, remembering where a number was out of range
//! (serde_json refuses `1e999` before any visitor sees it, so the key path is tracked while the
//! error unwinds) and the record's `type` if it was read before the failure.

use serde::de::{self, DeserializeSeed, MapAccess, SeqAccess, Visitor};
use serde_json::{Map, Number, Value};
use std::cell::RefCell;
use std::fmt;

/// Why a line did not parse.
#[derive(Debug)]
pub(crate) struct ParseFailure {
    /// serde_json's reason, without its `at line 1 column N` suffix.
    pub message: String,
    /// 1-based byte column where serde_json stopped.
    pub column: usize,
    /// Set when a number does not fit an f64: the key path to it (`kg[2]`, `joints.head[0]`).
    pub out_of_range_at: Option<String>,
    /// The top-level `type`, when it was read before the failure.
    pub record_type: Option<String>,
    /// A bare `NaN` / `Infinity` token found outside strings.
    pub non_finite_token: Option<String>,
}

enum Seg {
    Key(String),
    Index(usize),
}

#[derive(Default)]
struct Trace {
    /// Path segments, innermost first (pushed while the error unwinds).
    path: Vec<Seg>,
    record_type: Option<String>,
}

struct ValueSeed<'a> {
    trace: &'a RefCell<Trace>,
    top: bool,
}

impl<'de> DeserializeSeed<'de> for ValueSeed<'_> {
    type Value = Value;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Value, D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for ValueSeed<'_> {
    type Value = Value;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(Value::Number(v.into()))
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<Value, E> {
        Number::from_f64(v)
            .map(Value::Number)
            .ok_or_else(|| E::custom("number out of range"))
    }
    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_string()))
    }
    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut out = Vec::new();
        loop {
            let seed = ValueSeed {
                trace: self.trace,
                top: false,
            };
            match seq.next_element_seed(seed) {
                Ok(Some(v)) => out.push(v),
                Ok(None) => return Ok(Value::Array(out)),
                Err(e) => {
                    self.trace.borrow_mut().path.push(Seg::Index(out.len()));
                    return Err(e);
                }
            }
        }
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut out = Map::new();
        while let Some(key) = map.next_key::<String>()? {
            let seed = ValueSeed {
                trace: self.trace,
                top: false,
            };
            match map.next_value_seed(seed) {
                Ok(v) => {
                    if self.top && key == "type" {
                        if let Value::String(s) = &v {
                            self.trace.borrow_mut().record_type = Some(s.clone());
                        }
                    }
                    out.insert(key, v);
                }
                Err(e) => {
                    self.trace.borrow_mut().path.push(Seg::Key(key));
                    return Err(e);
                }
            }
        }
        Ok(Value::Object(out))
    }
}

/// Parses one line (without its `\n`) as a single JSON value.
pub(crate) fn parse_line(text: &str) -> Result<Value, ParseFailure> {
    let trace = RefCell::new(Trace::default());
    let mut de = serde_json::Deserializer::from_str(text);
    let result = ValueSeed {
        trace: &trace,
        top: true,
    }
    .deserialize(&mut de)
    .and_then(|v| de.end().map(|()| v));
    let e = match result {
        Ok(v) => return Ok(v),
        Err(e) => e,
    };
    let full = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    let message = full.strip_suffix(&suffix).unwrap_or(&full).to_string();
    let trace = trace.into_inner();
    let out_of_range_at = if message.starts_with("number out of range") {
        let mut path = String::new();
        for seg in trace.path.iter().rev() {
            match seg {
                Seg::Key(k) => {
                    if !path.is_empty() {
                        path.push('.');
                    }
                    path.push_str(k);
                }
                Seg::Index(i) => path.push_str(&format!("[{i}]")),
            }
        }
        Some(path)
    } else {
        None
    };
    Err(ParseFailure {
        message,
        column: e.column(),
        out_of_range_at,
        record_type: trace.record_type,
        non_finite_token: bare_non_finite_token(text),
    })
}

/// A `NaN`, `Infinity` or `inf` word outside JSON strings, as some writers emit for non-finite
/// floats.
fn bare_non_finite_token(text: &str) -> Option<String> {
    let bytes = text.as_bytes();
    let mut in_string = false;
    let mut escaped = false;
    let mut i = 0;
    while i < bytes.len() {
        let b = bytes[i];
        if in_string {
            if escaped {
                escaped = false;
            } else if b == b'\\' {
                escaped = true;
            } else if b == b'"' {
                in_string = false;
            }
            i += 1;
        } else if b == b'"' {
            in_string = true;
            i += 1;
        } else if b.is_ascii_alphabetic() {
            let start = i;
            while i < bytes.len() && bytes[i].is_ascii_alphabetic() {
                i += 1;
            }
            let word = &text[start..i];
            let lower = word.to_ascii_lowercase();
            if lower == "nan" || lower == "infinity" || lower == "inf" {
                let signed = start > 0 && bytes[start - 1] == b'-';
                return Some(if signed {
                    format!("-{word}")
                } else {
                    word.to_string()
                });
            }
        } else {
            i += 1;
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_names_the_path() {
        let f = parse_line(r#"{"type":"board","t":1,"kg":[1,2,1e999,4]}"#).unwrap_err();
        assert_eq!(f.out_of_range_at.as_deref(), Some("kg[2]"));
        assert_eq!(f.record_type.as_deref(), Some("board"));
        let f = parse_line(r#"{"type":"skeleton","joints":{"head":[0,-1e400,0]}}"#).unwrap_err();
        assert_eq!(f.out_of_range_at.as_deref(), Some("joints.head[1]"));
    }

    #[test]
    fn finds_bare_nan_outside_strings_only() {
        assert_eq!(
            bare_non_finite_token(r#"{"a":NaN}"#).as_deref(),
            Some("NaN")
        );
        assert_eq!(
            bare_non_finite_token(r#"{"a":[-Infinity]}"#).as_deref(),
            Some("-Infinity")
        );
        assert_eq!(bare_non_finite_token(r#"{"NaN":"x \" NaN"}"#), None);
        assert_eq!(bare_non_finite_token(r#"{"a":true}"#), None);
    }

    #[test]
    fn trailing_garbage_fails() {
        assert!(parse_line(r#"{"a":1} x"#).is_err());
        assert!(parse_line(r#"{"a":1}  "#).is_ok());
    }
}
