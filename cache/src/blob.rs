//! Typed array blobs, used in place from a read-only memory map.
//!
//! Layout (all integers little-endian), 64 bytes of header then the data:
//!
//! | offset | size | field                                              |
//! |--------|------|----------------------------------------------------|
//! | 0      | 8    | magic `CYCOARR\0`                                  |
//! | 8      | 4    | format version (1)                                 |
//! | 12     | 1    | element type: 1 f32, 2 f64, 3 u32, 4 i64           |
//! | 13     | 1    | byte order: `<` (little-endian; the only one written) |
//! | 14     | 1    | rank, 0..=4                                        |
//! | 15     | 1    | reserved, 0                                        |
//! | 16     | 32   | shape, 4 × u64 (unused dimensions 0)               |
//! | 48     | 8    | data offset (64)                                   |
//! | 56     | 8    | data length in bytes                               |
//!
//! A map starts on a page boundary, so data at offset 64 is 64-byte aligned and can be viewed as
//! `&[T]` through bytemuck with no copy and no parse. Safety contract of the map: blobs are only ever
//! written to a temporary file and renamed into place read-only; nothing writes to a committed blob,
//! and quarantine/gc rename or unlink it (which leaves an existing mapping intact).

use std::marker::PhantomData;

use memmap2::Mmap;
use serde::{Deserialize, Serialize};

use crate::digest::Digest;
use crate::error::{CacheError, Result};

pub const ARRAY_MAGIC: &[u8; 8] = b"CYCOARR\0";
pub const ARRAY_FORMAT: u32 = 1;
pub const HEADER_LEN: usize = 64;
pub const MAX_RANK: usize = 4;

/// Element type of an array blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    F32,
    F64,
    U32,
    I64,
}

impl DType {
    fn code(self) -> u8 {
        match self {
            DType::F32 => 1,
            DType::F64 => 2,
            DType::U32 => 3,
            DType::I64 => 4,
        }
    }
    fn from_code(c: u8) -> Option<DType> {
        Some(match c {
            1 => DType::F32,
            2 => DType::F64,
            3 => DType::U32,
            4 => DType::I64,
            _ => return None,
        })
    }
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F32 | DType::U32 => 4,
            DType::F64 | DType::I64 => 8,
        }
    }
    /// `f32`, `f64`, `u32`, `i64`.
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "f32",
            DType::F64 => "f64",
            DType::U32 => "u32",
            DType::I64 => "i64",
        }
    }
}

/// Element types an array blob can hold.
pub trait Element: bytemuck::Pod {
    const DTYPE: DType;
}
impl Element for f32 {
    const DTYPE: DType = DType::F32;
}
impl Element for f64 {
    const DTYPE: DType = DType::F64;
}
impl Element for u32 {
    const DTYPE: DType = DType::U32;
}
impl Element for i64 {
    const DTYPE: DType = DType::I64;
}

/// What a blob holds, recorded with each output in a manifest.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BlobKind {
    /// Opaque bytes (for example a small bincode-encoded struct).
    Bytes,
    /// A typed array.
    Array { dtype: DType, shape: Vec<u64> },
}

/// A committed blob: its digest, total size in bytes, and kind.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlobRef {
    pub digest: Digest,
    pub size: u64,
    pub kind: BlobKind,
}

/// The decoded header of an array blob.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ArrayHeader {
    pub dtype: DType,
    pub shape: Vec<u64>,
    pub data_len: u64,
}

fn element_count(shape: &[u64]) -> Option<u64> {
    shape.iter().try_fold(1u64, |acc, &d| acc.checked_mul(d))
}

/// Encode the header for an array of `dtype` and `shape` holding `len` elements.
pub fn encode_header(dtype: DType, shape: &[usize], len: usize) -> Result<[u8; HEADER_LEN]> {
    let invalid = |detail: &str| CacheError::InvalidShape {
        shape: shape.to_vec(),
        len,
        detail: detail.to_string(),
    };
    if shape.len() > MAX_RANK {
        return Err(invalid("rank above 4"));
    }
    let shape64: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    if element_count(&shape64) != Some(len as u64) {
        return Err(invalid(
            "the product of the shape is not the number of elements",
        ));
    }
    let mut h = [0u8; HEADER_LEN];
    h[0..8].copy_from_slice(ARRAY_MAGIC);
    h[8..12].copy_from_slice(&ARRAY_FORMAT.to_le_bytes());
    h[12] = dtype.code();
    h[13] = b'<';
    h[14] = shape.len() as u8;
    for (i, d) in shape64.iter().enumerate() {
        h[16 + 8 * i..24 + 8 * i].copy_from_slice(&d.to_le_bytes());
    }
    h[48..56].copy_from_slice(&(HEADER_LEN as u64).to_le_bytes());
    h[56..64].copy_from_slice(&((len * dtype.size()) as u64).to_le_bytes());
    Ok(h)
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut x = [0u8; 8];
    x.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(x)
}

/// Parse and check a header against the blob's total size. The cheap check done on every read.
pub fn parse_header(bytes: &[u8], file_size: u64) -> std::result::Result<ArrayHeader, String> {
    if bytes.len() < HEADER_LEN {
        return Err(format!(
            "{} bytes is too short for an array header",
            bytes.len()
        ));
    }
    if &bytes[0..8] != ARRAY_MAGIC {
        return Err("bad array magic".into());
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version != ARRAY_FORMAT {
        return Err(format!("array format {version}, expected {ARRAY_FORMAT}"));
    }
    let dtype =
        DType::from_code(bytes[12]).ok_or_else(|| format!("unknown dtype code {}", bytes[12]))?;
    if bytes[13] != b'<' {
        return Err(format!("unknown byte order {:#x}", bytes[13]));
    }
    let rank = bytes[14] as usize;
    if rank > MAX_RANK || bytes[15] != 0 {
        return Err(format!("bad rank {rank} or reserved byte"));
    }
    let dims: Vec<u64> = (0..MAX_RANK).map(|i| u64_at(bytes, 16 + 8 * i)).collect();
    if dims[rank..].iter().any(|&d| d != 0) {
        return Err("non-zero unused dimension".into());
    }
    let shape = dims[..rank].to_vec();
    let offset = u64_at(bytes, 48);
    let data_len = u64_at(bytes, 56);
    if offset != HEADER_LEN as u64 {
        return Err(format!("data offset {offset}, expected {HEADER_LEN}"));
    }
    let expect = element_count(&shape).and_then(|n| n.checked_mul(dtype.size() as u64));
    if expect != Some(data_len) {
        return Err(format!(
            "shape {shape:?} of {} does not give {data_len} bytes",
            dtype.name()
        ));
    }
    if file_size != HEADER_LEN as u64 + data_len {
        return Err(format!(
            "file is {file_size} bytes, header says {}",
            HEADER_LEN as u64 + data_len
        ));
    }
    Ok(ArrayHeader {
        dtype,
        shape,
        data_len,
    })
}

/// A typed array viewed in place in a read-only map of its blob.
pub struct ArrayBlob<T: Element> {
    map: Mmap,
    shape: Vec<usize>,
    digest: Digest,
    _t: PhantomData<T>,
}

impl<T: Element> ArrayBlob<T> {
    /// Check the header of `map` and wrap it. `digest` is only used in error messages.
    pub(crate) fn new(map: Mmap, digest: Digest, path: &std::path::Path) -> Result<ArrayBlob<T>> {
        if cfg!(target_endian = "big") {
            return Err(CacheError::BigEndianHost);
        }
        let corrupt = |detail: String| CacheError::CorruptBlob {
            digest,
            path: path.to_path_buf(),
            detail,
        };
        let header = parse_header(&map, map.len() as u64).map_err(corrupt)?;
        if header.dtype != T::DTYPE {
            return Err(CacheError::DtypeMismatch {
                digest,
                found: header.dtype.name(),
                requested: T::DTYPE.name(),
            });
        }
        bytemuck::try_cast_slice::<u8, T>(&map[HEADER_LEN..])
            .map_err(|e| corrupt(format!("data cannot be viewed as {}: {e}", T::DTYPE.name())))?;
        Ok(ArrayBlob {
            shape: header.shape.iter().map(|&d| d as usize).collect(),
            map,
            digest,
            _t: PhantomData,
        })
    }

    /// The elements, in place in the map (row-major, as written).
    pub fn as_slice(&self) -> &[T] {
        // Checked in `new`; the map is immutable, so the cast cannot start failing.
        bytemuck::cast_slice(&self.map[HEADER_LEN..])
    }

    /// The shape as written (rank 0 = one scalar).
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    pub fn digest(&self) -> Digest {
        self.digest
    }

    /// The whole mapped blob file, header included (the slice of `as_slice` lies inside it).
    pub fn mapped_bytes(&self) -> &[u8] {
        &self.map
    }
}

impl<T: Element> std::ops::Deref for ArrayBlob<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        self.as_slice()
    }
}

/// An opaque blob's bytes, in place in a read-only map.
pub struct BytesBlob {
    pub(crate) map: Option<Mmap>,
    pub(crate) digest: Digest,
}

impl BytesBlob {
    pub fn bytes(&self) -> &[u8] {
        match &self.map {
            Some(m) => m,
            None => &[], // empty files cannot be mapped
        }
    }
    pub fn digest(&self) -> Digest {
        self.digest
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_round_trip_and_rejections() {
        let h = encode_header(DType::F64, &[2, 3, 4], 24).unwrap();
        let parsed = parse_header(&h, 64 + 24 * 8).unwrap();
        assert_eq!(parsed.dtype, DType::F64);
        assert_eq!(parsed.shape, vec![2, 3, 4]);
        assert!(parse_header(&h, 64 + 24 * 8 - 1).is_err(), "truncated");
        let mut bad = h;
        bad[12] = 9;
        assert!(parse_header(&bad, 64 + 24 * 8).is_err(), "dtype");
        let mut bad = h;
        bad[16] = 3;
        assert!(parse_header(&bad, 64 + 24 * 8).is_err(), "shape");
        let mut bad = h;
        bad[0] ^= 1;
        assert!(parse_header(&bad, 64 + 24 * 8).is_err(), "magic");
        assert!(encode_header(DType::F32, &[2, 2], 5).is_err());
        assert!(encode_header(DType::F32, &[1, 1, 1, 1, 1], 1).is_err());
        // rank 0 is one scalar
        assert!(encode_header(DType::U32, &[], 1).is_ok());
    }
}
