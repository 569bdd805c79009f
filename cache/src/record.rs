//! Metadata records: action manifests, labels, runs, pins.
//!
//! Each record is bincode (standard config, through serde) sealed in a small frame:
//! magic `CYCOREC1`, the blake3 of the payload, then the payload. A truncated or bit-flipped record
//! fails the checksum before bincode sees it, so a corrupt manifest is a clear miss, never a panic
//! and never a wrong hit. Records are small, so they are fully checked on every read.

use std::collections::BTreeMap;

use serde::{de::DeserializeOwned, Deserialize, Serialize};

use crate::blob::BlobRef;
use crate::digest::ActionKey;
use crate::key::KeyDescription;

/// Version 2 added `Manifest::compute_seconds`; a version-1 record reads as a clear miss.
const RECORD_MAGIC: &[u8; 8] = b"CYCOREC2";

/// What an action entry records: its decoded key and its named outputs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub key: ActionKey,
    pub description: KeyDescription,
    /// The label it was first recorded under.
    pub label: String,
    pub outputs: BTreeMap<String, BlobRef>,
    /// Seconds since the Unix epoch.
    pub created: u64,
    /// How long the computation that produced the outputs took (wall seconds), when the writer
    /// said: lets reports show what each stage cost after the fact, when every entry is a hit.
    pub compute_seconds: Option<f64>,
}

impl Manifest {
    /// Bytes of all outputs (a blob shared by two outputs counts twice).
    pub fn total_size(&self) -> u64 {
        self.outputs.values().map(|b| b.size).sum()
    }
}

/// label → the latest key computed for it, with its description so `why` works even after gc.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LabelRecord {
    pub label: String,
    pub key: ActionKey,
    pub description: KeyDescription,
    pub recorded: u64,
}

/// The last successful run of a pipeline: a gc root.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub pipeline_id: String,
    pub keys: Vec<ActionKey>,
    pub recorded: u64,
}

/// A named set of pinned keys: a gc root that `max_age`/`max_size` never evict.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PinRecord {
    pub name: String,
    pub keys: Vec<ActionKey>,
    pub recorded: u64,
}

/// Encode and seal a record.
pub fn seal<T: Serialize>(value: &T) -> Result<Vec<u8>, String> {
    let payload = bincode::serde::encode_to_vec(value, bincode::config::standard())
        .map_err(|e| e.to_string())?;
    let mut out = Vec::with_capacity(payload.len() + 40);
    out.extend_from_slice(RECORD_MAGIC);
    out.extend_from_slice(blake3::hash(&payload).as_bytes());
    out.extend_from_slice(&payload);
    Ok(out)
}

/// Check and decode a sealed record. The error says what was wrong.
pub fn unseal<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    if bytes.len() < 40 {
        return Err(format!(
            "{} bytes is too short for a record (truncated?)",
            bytes.len()
        ));
    }
    if &bytes[..8] != RECORD_MAGIC {
        return Err(if bytes.starts_with(b"CYCOREC") {
            "a record of another cycomatch cache format version (recomputed on use)".into()
        } else {
            "not a cycomatch record (bad magic)".into()
        });
    }
    let payload = &bytes[40..];
    if blake3::hash(payload).as_bytes() != &bytes[8..40] {
        return Err("checksum mismatch (truncated or modified)".into());
    }
    let (value, used) =
        bincode::serde::decode_from_slice::<T, _>(payload, bincode::config::standard())
            .map_err(|e| format!("checksum ok but cannot decode: {e}"))?;
    if used != payload.len() {
        return Err(format!(
            "{} trailing bytes after the record",
            payload.len() - used
        ));
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::blob::{BlobKind, DType};
    use crate::digest::Digest;
    use crate::params::{ParamValue, Params};

    fn manifest() -> Manifest {
        let p: Params = [("a".to_string(), ParamValue::Float(f64::NAN))].into();
        let d = KeyDescription::new("s", 1, p).input("x", Digest::of_bytes(b"x"));
        Manifest {
            key: d.key(),
            description: d,
            label: "s/x".into(),
            outputs: [(
                "out".to_string(),
                BlobRef {
                    digest: Digest::of_bytes(b"o"),
                    size: 100,
                    kind: BlobKind::Array {
                        dtype: DType::F32,
                        shape: vec![3, 3],
                    },
                },
            )]
            .into(),
            created: 5,
            compute_seconds: Some(1.5),
        }
    }

    #[test]
    fn round_trip_and_every_truncation_and_flip_is_rejected() {
        let m = manifest();
        let bytes = seal(&m).unwrap();
        let back: Manifest = unseal(&bytes).unwrap();
        assert_eq!(back.key, m.key);
        assert_eq!(
            back.description.key(),
            m.key,
            "NaN survives, key re-derives"
        );
        for n in 0..bytes.len() {
            assert!(unseal::<Manifest>(&bytes[..n]).is_err(), "truncated to {n}");
        }
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x10;
            assert!(unseal::<Manifest>(&b).is_err(), "flip at {i}");
        }
    }
}
