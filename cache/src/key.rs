//! What enters an action key, and nothing else.
//!
//! | enters the key                         | never enters the key                          |
//! |----------------------------------------|-----------------------------------------------|
//! | stage name (`eigenbasis`)              | file paths, the store's location              |
//! | stage version (bump it when outputs may change) | host name, user, time, thread count  |
//! | canonical parameters (sorted, dotted names)     | the caller's label (`eigenbasis/tr_reg_000`) |
//! | each named input's blob digest         | the order in which fields or inputs were given |
//!
//! Keys derive from input *digests*, never from upstream keys: when a stage recomputes and its output
//! has the same bytes as before, every downstream key is unchanged and nothing downstream reruns.
//!
//! The encoding is blake3 in key-derivation mode with context `KEY_CONTEXT`, fed with fixed-width
//! little-endian integers and length-prefixed strings. Change `KEY_CONTEXT` when this list or the
//! encoding changes (every key in every store then misses, which is the point).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::digest::{ActionKey, Digest};
use crate::params::{encode_canonical, params_from, put_str, put_u64, Params, ParamsError};

/// The blake3 key-derivation context: the key format's version.
pub const KEY_CONTEXT: &str = "cycomatch action key v1";

/// Everything that identifies one computation, kept decoded in its manifest so `why` and `show`
/// can explain it later.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct KeyDescription {
    pub stage: String,
    pub version: u32,
    pub params: Params,
    /// Input name (`mesh`, `basis_a`) → digest of the blob or file it reads.
    pub inputs: BTreeMap<String, Digest>,
}

impl KeyDescription {
    /// A description without inputs; add them with `input`.
    pub fn new(stage: &str, version: u32, params: Params) -> KeyDescription {
        KeyDescription {
            stage: stage.to_string(),
            version,
            params,
            inputs: BTreeMap::new(),
        }
    }

    /// A description from typed serde parameters.
    pub fn from_serialize<P: Serialize + ?Sized>(
        stage: &str,
        version: u32,
        params: &P,
    ) -> Result<KeyDescription, ParamsError> {
        Ok(KeyDescription::new(stage, version, params_from(params)?))
    }

    /// Builder: add a named input.
    pub fn input(mut self, name: &str, digest: Digest) -> KeyDescription {
        self.inputs.insert(name.to_string(), digest);
        self
    }

    /// The bytes hashed into the key (see the module table).
    pub fn canonical_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(128);
        put_str(&mut out, &self.stage);
        put_u64(&mut out, self.version as u64);
        encode_canonical(&mut out, &self.params);
        put_u64(&mut out, self.inputs.len() as u64);
        for (name, digest) in &self.inputs {
            put_str(&mut out, name);
            out.extend_from_slice(&digest.0);
        }
        out
    }

    /// The action key: blake3 (derive-key mode, `KEY_CONTEXT`) of `canonical_bytes`.
    pub fn key(&self) -> ActionKey {
        let mut h = blake3::Hasher::new_derive_key(KEY_CONTEXT);
        h.update(&self.canonical_bytes());
        ActionKey(*h.finalize().as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ParamValue;

    fn sample() -> KeyDescription {
        let params: Params = [
            ("refine.alpha".to_string(), ParamValue::Float(0.3)),
            ("k".to_string(), ParamValue::Int(30)),
            ("mode".to_string(), ParamValue::Str("shot".into())),
        ]
        .into();
        KeyDescription::new("eigenbasis", 2, params)
            .input("mesh", Digest::of_bytes(b"mesh bytes"))
            .input("mask", Digest::of_bytes(b"mask bytes"))
    }

    /// Golden value: computed once from this fixed description. If this test fails, the key
    /// encoding changed and every existing store misses; bump KEY_CONTEXT deliberately then.
    #[test]
    fn golden_key() {
        assert_eq!(
            sample().key().to_hex(),
            "43bdeea9de110da5a11a8ff0304e19170f1715f86aa4dcc576d484b919761c62"
        );
    }

    /// The documented encoding, written out byte by byte.
    #[test]
    fn canonical_bytes_follow_the_documented_layout() {
        let p: Params = [("a".to_string(), ParamValue::Int(2))].into();
        let d = KeyDescription::new("s", 1, p).input("m", Digest::of_bytes(b""));
        let mut want = Vec::new();
        want.extend_from_slice(&1u64.to_le_bytes());
        want.push(b's');
        want.extend_from_slice(&1u64.to_le_bytes()); // version
        want.extend_from_slice(&1u64.to_le_bytes()); // one parameter
        want.extend_from_slice(&1u64.to_le_bytes());
        want.push(b'a');
        want.push(2); // Int tag
        want.extend_from_slice(&2i64.to_le_bytes());
        want.extend_from_slice(&1u64.to_le_bytes()); // one input
        want.extend_from_slice(&1u64.to_le_bytes());
        want.push(b'm');
        want.extend_from_slice(blake3::hash(b"").as_bytes());
        assert_eq!(d.canonical_bytes(), want);
        assert_eq!(d.key().0, blake3::derive_key(KEY_CONTEXT, &want));
    }

    #[test]
    fn key_changes_with_every_ingredient() {
        let base = sample();
        let k0 = base.key();
        let mut d = base.clone();
        d.version = 3;
        assert_ne!(d.key(), k0, "version");
        let mut d = base.clone();
        d.stage = "eigenbasis2".into();
        assert_ne!(d.key(), k0, "stage");
        for name in base.params.keys() {
            let mut d = base.clone();
            d.params.insert(name.clone(), ParamValue::Int(-1));
            assert_ne!(d.key(), k0, "param {name}");
        }
        let mut d = base.clone();
        d.params.insert("extra".into(), ParamValue::Bool(false));
        assert_ne!(d.key(), k0, "added param");
        let mut d = base.clone();
        d.params.remove("k");
        assert_ne!(d.key(), k0, "removed param");
        let mut d = base.clone();
        d.params.insert(
            "refine.alpha".into(),
            ParamValue::Float(0.30000000000000004),
        );
        assert_ne!(d.key(), k0, "one ulp");
        for name in base.inputs.keys() {
            let mut d = base.clone();
            d.inputs.insert(name.clone(), Digest::of_bytes(b"other"));
            assert_ne!(d.key(), k0, "input {name}");
        }
        // Renaming an input (same digest) is a different computation too.
        let mut d = base.clone();
        let m = d.inputs.remove("mesh").unwrap();
        d.inputs.insert("mesh2".into(), m);
        assert_ne!(d.key(), k0, "input name");
    }

    #[test]
    fn order_of_parameters_and_inputs_does_not_matter() {
        let a = sample();
        let mut params = Params::new();
        for (k, v) in a.params.iter().rev() {
            params.insert(k.clone(), v.clone());
        }
        let b = KeyDescription::new("eigenbasis", 2, params)
            .input("mask", Digest::of_bytes(b"mask bytes"))
            .input("mesh", Digest::of_bytes(b"mesh bytes"));
        assert_eq!(a.key(), b.key());

        #[derive(Serialize)]
        struct P1 {
            a: f64,
            b: u32,
        }
        #[derive(Serialize)]
        struct P2 {
            b: u32,
            a: f64,
        }
        let k1 = KeyDescription::from_serialize("s", 1, &P1 { a: 0.5, b: 3 })
            .unwrap()
            .key();
        let k2 = KeyDescription::from_serialize("s", 1, &P2 { b: 3, a: 0.5 })
            .unwrap()
            .key();
        assert_eq!(k1, k2);
    }
}
