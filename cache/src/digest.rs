//! Identities: a blob's `Digest` (blake3 of its bytes) and an entry's `ActionKey` (blake3 of its
//! canonical key description). Both are 32 bytes, printed as 64 lowercase hex digits, and serialise
//! as hex in human-readable formats (JSON) and as raw bytes in bincode.

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{io_err, CacheError, Result};

/// blake3 of a blob's bytes: the blob's name in the store.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Digest(pub [u8; 32]);

/// blake3 of an action's canonical key description: the name of its manifest.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ActionKey(pub [u8; 32]);

impl Digest {
    /// Digest of bytes in memory (parallel for large buffers).
    pub fn of_bytes(bytes: &[u8]) -> Digest {
        let mut h = blake3::Hasher::new();
        if bytes.len() >= 1 << 20 {
            h.update_rayon(bytes);
        } else {
            h.update(bytes);
        }
        Digest(*h.finalize().as_bytes())
    }

    /// Digest of a file's bytes (memory-mapped, parallel): for inputs that live outside the store,
    /// such as the mesh files a pipeline starts from.
    pub fn of_file(path: &Path) -> Result<Digest> {
        let mut h = blake3::Hasher::new();
        h.update_mmap_rayon(path).map_err(io_err(path))?;
        Ok(Digest(*h.finalize().as_bytes()))
    }

    /// Parse 64 hex digits.
    pub fn from_hex(text: &str) -> Result<Digest> {
        parse_hex(text).map(Digest)
    }

    /// 64 lowercase hex digits.
    pub fn to_hex(&self) -> String {
        to_hex(&self.0)
    }
}

impl ActionKey {
    /// Parse 64 hex digits.
    pub fn from_hex(text: &str) -> Result<ActionKey> {
        parse_hex(text).map(ActionKey)
    }

    /// 64 lowercase hex digits.
    pub fn to_hex(&self) -> String {
        to_hex(&self.0)
    }
}

pub(crate) fn to_hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(DIGITS[(b >> 4) as usize] as char);
        s.push(DIGITS[(b & 15) as usize] as char);
    }
    s
}

fn parse_hex(text: &str) -> Result<[u8; 32]> {
    let bad = |detail: &str| CacheError::BadHex {
        text: text.to_string(),
        detail: detail.to_string(),
    };
    if text.len() != 64 {
        return Err(bad("expected exactly 64 hex digits"));
    }
    let mut out = [0u8; 32];
    for (i, pair) in text.as_bytes().chunks_exact(2).enumerate() {
        let hi = (pair[0] as char)
            .to_digit(16)
            .ok_or_else(|| bad("non-hex character"))?;
        let lo = (pair[1] as char)
            .to_digit(16)
            .ok_or_else(|| bad("non-hex character"))?;
        out[i] = (hi * 16 + lo) as u8;
    }
    Ok(out)
}

macro_rules! hex_identity {
    ($t:ty, $label:literal) => {
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.to_hex())
            }
        }
        impl fmt::Debug for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, concat!($label, "({})"), &self.to_hex()[..16])
            }
        }
        impl Serialize for $t {
            fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
                if s.is_human_readable() {
                    s.serialize_str(&self.to_hex())
                } else {
                    self.0.serialize(s)
                }
            }
        }
        impl<'de> Deserialize<'de> for $t {
            fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
                if d.is_human_readable() {
                    let s = String::deserialize(d)?;
                    parse_hex(&s).map(Self).map_err(serde::de::Error::custom)
                } else {
                    <[u8; 32]>::deserialize(d).map(Self)
                }
            }
        }
    };
}

hex_identity!(Digest, "Digest");
hex_identity!(ActionKey, "ActionKey");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_round_trip_and_known_value() {
        // blake3("") is a published test vector.
        let d = Digest::of_bytes(b"");
        assert_eq!(
            d.to_hex(),
            "af1349b9f5f9a1a6a0404dea36dcc9499bcb25c9adc112b7cc9a93cae41f3262"
        );
        assert_eq!(Digest::from_hex(&d.to_hex()).unwrap(), d);
        assert!(Digest::from_hex("zz").is_err());
        assert!(Digest::from_hex(&"g".repeat(64)).is_err());
    }

    #[test]
    fn large_buffers_hash_like_small_ones() {
        let v: Vec<u8> = (0..3_000_000u32).map(|i| (i * 7 + 3) as u8).collect();
        let mut h = blake3::Hasher::new();
        h.update(&v);
        assert_eq!(Digest::of_bytes(&v).0, *h.finalize().as_bytes());
    }
}
