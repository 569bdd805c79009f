//! Canonical, diffable parameters.
//!
//! The caller's typed serde parameters are flattened into `Params`, a `BTreeMap` from dotted names
//! (`refine.alpha`, `init.Shot.k`, `weights.0.scale`) to `ParamValue`s. Sorting by name makes the
//! representation independent of struct field order and of `HashMap` iteration order; `why` diffs two
//! of them name by name.
//!
//! Floats are compared and hashed by a canonical bit pattern: every NaN is one NaN and `-0.0` is `0.0`
//! (no stage parameter distinguishes the sign of zero, and a NaN that compares unequal to itself would
//! make a key that never hits). `f32` is widened to `f64` exactly.
//!
//! The byte encoding fed to the key hash (`encode_canonical`) is tagged and length-prefixed with
//! fixed-width little-endian integers, so it is the same on every machine and no two different
//! `Params` encode alike. It is part of the key format: change `KEY_FORMAT` in key.rs if it changes.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

/// Flattened parameters: dotted name → value.
pub type Params = BTreeMap<String, ParamValue>;

/// One parameter value.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub enum ParamValue {
    /// `None`, `()` or a unit struct.
    Null,
    Bool(bool),
    /// Every integer type that fits in `i64`.
    Int(i64),
    /// `f32` or `f64`; compared by canonical bit pattern.
    Float(f64),
    /// Strings, chars, and unit enum variants (by variant name).
    Str(String),
    /// A sequence of values that contains no struct or map (those are flattened with an index).
    List(Vec<ParamValue>),
}

/// Why a value could not become a `ParamValue`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParamsError {
    #[error("integer parameter value {value} does not fit in i64")]
    IntOutOfRange { value: String },
    #[error("parameter `{name}` appears twice after flattening to dotted names")]
    Duplicate { name: String },
    #[error("parameter map key must be a string, integer, bool or unit variant, not {found}")]
    BadMapKey { found: &'static str },
    #[error("{0}")]
    Custom(String),
}

/// The canonical bit pattern of a float: one NaN, no negative zero.
pub fn canonical_f64_bits(x: f64) -> u64 {
    if x.is_nan() {
        0x7ff8_0000_0000_0000
    } else if x == 0.0 {
        0
    } else {
        x.to_bits()
    }
}

impl PartialEq for ParamValue {
    fn eq(&self, other: &Self) -> bool {
        use ParamValue::*;
        match (self, other) {
            (Null, Null) => true,
            (Bool(a), Bool(b)) => a == b,
            (Int(a), Int(b)) => a == b,
            (Float(a), Float(b)) => canonical_f64_bits(*a) == canonical_f64_bits(*b),
            (Str(a), Str(b)) => a == b,
            (List(a), List(b)) => a == b,
            _ => false,
        }
    }
}
impl Eq for ParamValue {}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Null => f.write_str("null"),
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Int(i) => write!(f, "{i}"),
            // `{:?}` prints the shortest representation that round-trips, and keeps `1.0` a float.
            ParamValue::Float(x) => write!(f, "{x:?}"),
            ParamValue::Str(s) => write!(f, "{s:?}"),
            ParamValue::List(items) => {
                f.write_str("[")?;
                for (i, v) in items.iter().enumerate() {
                    if i > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "{v}")?;
                }
                f.write_str("]")
            }
        }
    }
}

/// Build canonical `Params` from any serialisable parameter struct.
pub fn params_from<T: Serialize + ?Sized>(value: &T) -> Result<Params, ParamsError> {
    crate::params_ser::flatten(value)
}

pub(crate) fn put_u64(out: &mut Vec<u8>, x: u64) {
    out.extend_from_slice(&x.to_le_bytes());
}

pub(crate) fn put_str(out: &mut Vec<u8>, s: &str) {
    put_u64(out, s.len() as u64);
    out.extend_from_slice(s.as_bytes());
}

fn encode_value(out: &mut Vec<u8>, v: &ParamValue) {
    match v {
        ParamValue::Null => out.push(0),
        ParamValue::Bool(b) => {
            out.push(1);
            out.push(*b as u8);
        }
        ParamValue::Int(i) => {
            out.push(2);
            out.extend_from_slice(&i.to_le_bytes());
        }
        ParamValue::Float(x) => {
            out.push(3);
            put_u64(out, canonical_f64_bits(*x));
        }
        ParamValue::Str(s) => {
            out.push(4);
            put_str(out, s);
        }
        ParamValue::List(items) => {
            out.push(5);
            put_u64(out, items.len() as u64);
            for item in items {
                encode_value(out, item);
            }
        }
    }
}

/// Append the canonical encoding of `params` (count, then sorted name/value pairs).
pub fn encode_canonical(out: &mut Vec<u8>, params: &Params) {
    put_u64(out, params.len() as u64);
    for (name, value) in params {
        put_str(out, name);
        encode_value(out, value);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enc(p: &Params) -> Vec<u8> {
        let mut v = Vec::new();
        encode_canonical(&mut v, p);
        v
    }

    #[test]
    fn floats_are_canonical() {
        assert_eq!(ParamValue::Float(f64::NAN), ParamValue::Float(-f64::NAN));
        assert_eq!(ParamValue::Float(0.0), ParamValue::Float(-0.0));
        assert_ne!(
            ParamValue::Float(0.3),
            ParamValue::Float(0.30000000000000004)
        );
        assert_ne!(ParamValue::Float(1.0), ParamValue::Int(1));
        let a: Params = [("x".to_string(), ParamValue::Float(f64::NAN))].into();
        let b: Params = [(
            "x".to_string(),
            ParamValue::Float(f64::from_bits(0x7ff0_0000_0000_0001)),
        )]
        .into();
        assert_eq!(enc(&a), enc(&b));
    }

    #[test]
    fn encoding_is_prefix_free() {
        // "ab"+"c" must not encode like "a"+"bc", nor a list like two values.
        let a: Params = [("ab".into(), ParamValue::Str("c".into()))].into();
        let b: Params = [("a".into(), ParamValue::Str("bc".into()))].into();
        assert_ne!(enc(&a), enc(&b));
        let c: Params = [(
            "l".into(),
            ParamValue::List(vec![ParamValue::Int(1), ParamValue::Int(2)]),
        )]
        .into();
        let d: Params = [(
            "l".into(),
            ParamValue::List(vec![
                ParamValue::List(vec![ParamValue::Int(1)]),
                ParamValue::Int(2),
            ]),
        )]
        .into();
        assert_ne!(enc(&c), enc(&d));
    }

    #[test]
    fn display_is_readable() {
        assert_eq!(ParamValue::Float(0.3).to_string(), "0.3");
        assert_eq!(ParamValue::Float(1.0).to_string(), "1.0");
        assert_eq!(
            ParamValue::List(vec![ParamValue::Int(1), ParamValue::Str("a".into())]).to_string(),
            "[1, \"a\"]"
        );
    }
}
