//! NumPy `.npy` files (format 1.0, little-endian, C order), written atomically like every
//! output file (`write_atomically`). `numpy.load` reads them with the shape and dtype given.

use super::{write_atomically, IoError};
use npyz::WriterBuilder;
use std::path::Path;

/// The bytes of an `.npy` file holding `data` (row-major) with `shape`.
pub fn npy_bytes<T>(shape: &[usize], data: impl IntoIterator<Item = T>) -> std::io::Result<Vec<u8>>
where
    T: npyz::AutoSerialize,
{
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut out = Vec::new();
    let mut writer = npyz::WriteOptions::<T>::new()
        .default_dtype()
        .shape(&shape)
        .writer(&mut out)
        .begin_nd()?;
    writer.extend(data)?;
    writer.finish()?;
    Ok(out)
}

/// Writes `data` (row-major, `shape`) to `path` as an `.npy` file.
pub fn write_npy<T>(
    path: &Path,
    shape: &[usize],
    data: impl IntoIterator<Item = T>,
) -> Result<(), IoError>
where
    T: npyz::AutoSerialize,
{
    let bytes = npy_bytes(shape, data).map_err(|e| IoError::io(path, e))?;
    write_atomically(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_names_dtype_and_shape() {
        let b = npy_bytes(&[2, 3], [1i64, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(&b[..6], b"\x93NUMPY");
        let header_len = u16::from_le_bytes([b[8], b[9]]) as usize;
        let header = String::from_utf8_lossy(&b[10..10 + header_len]).to_string();
        assert!(header.contains("'descr': '<i8'"), "{header}");
        assert!(header.contains("'shape': (2, 3, )"), "{header}");
        assert!(header.contains("'fortran_order': False"), "{header}");
        assert_eq!(
            (10 + header_len) % 16,
            0,
            "the data starts aligned, as numpy writes it"
        );
        assert_eq!(&b[b.len() - 8..], &6i64.to_le_bytes());
    }
}
