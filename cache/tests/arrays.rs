//! Array and opaque blobs: round trips of every element type and several shapes, zero-copy views.

mod common;

use cycomatch_cache::{Backend, BlobKind, CacheError, DType, Element, Store, HEADER_LEN};

fn round_trip<T: Element + PartialEq + std::fmt::Debug>(
    store: &Store,
    data: &[T],
    shape: &[usize],
) {
    let r = store.put_array(data, shape).unwrap();
    assert_eq!(r.size as usize, HEADER_LEN + std::mem::size_of_val(data));
    assert_eq!(
        r.kind,
        BlobKind::Array {
            dtype: T::DTYPE,
            shape: shape.iter().map(|&d| d as u64).collect()
        }
    );
    let view = store.open_array::<T>(&r).unwrap();
    assert_eq!(view.shape(), shape);
    assert_eq!(&view[..], data);
    // Zero copy: the slice lives inside the map of the blob file, 64-byte aligned.
    let ptr = view.as_ptr() as usize;
    assert_eq!(ptr % 64, 0, "data not 64-byte aligned");
    assert_eq!(ptr % std::mem::align_of::<T>(), 0);
    let mapped = view.mapped_bytes();
    assert_eq!(
        ptr,
        mapped.as_ptr() as usize + HEADER_LEN,
        "view is not inside the blob's map"
    );
    assert_eq!(
        mapped.as_ptr() as usize % 4096,
        0,
        "a file map starts on a page"
    );
    // The digest names the bytes on disk.
    let on_disk = std::fs::read(store.backend().blob_location(&r.digest)).unwrap();
    assert_eq!(cycomatch_cache::Digest::of_bytes(&on_disk), r.digest);
    assert_eq!(&on_disk[HEADER_LEN..], bytemuck::cast_slice::<T, u8>(data));
}

#[test]
fn every_dtype_and_several_shapes_round_trip_zero_copy() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let f32s: Vec<f32> = (0..24).map(|i| i as f32 * 0.25 - 3.0).collect();
    let f64s: Vec<f64> = (0..24).map(|i| (i as f64).sin()).collect();
    let u32s: Vec<u32> = (0..24).map(|i| i * 1_000_003).collect();
    let i64s: Vec<i64> = (0..24).map(|i| (i - 12) * 1_000_000_000_007).collect();
    for shape in [&[24][..], &[4, 6], &[2, 3, 4], &[1, 2, 3, 4]] {
        round_trip(&store, &f32s, shape);
        round_trip(&store, &f64s, shape);
        round_trip(&store, &u32s, shape);
        round_trip(&store, &i64s, shape);
    }
    round_trip(&store, &[7.5f64], &[]); // rank 0: one scalar
    round_trip::<u32>(&store, &[], &[0, 3]); // empty array
    let big: Vec<f32> = (0..300_000).map(|i| i as f32).collect();
    round_trip(&store, &big, &[1000, 300]);
}

#[test]
fn wrong_dtype_or_shape_is_an_error() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    let r = store.put_array(&[1.0f64, 2.0], &[2]).unwrap();
    match store.open_array::<f32>(&r) {
        Err(CacheError::DtypeMismatch {
            found, requested, ..
        }) => {
            assert_eq!((found, requested), ("f64", "f32"))
        }
        other => panic!("expected a dtype mismatch, got {:?}", other.err()),
    }
    assert!(matches!(
        store.put_array(&[1u32, 2, 3], &[2, 2]),
        Err(CacheError::InvalidShape { .. })
    ));
    assert!(matches!(
        store.put_array(&[1i64], &[1, 1, 1, 1, 1]),
        Err(CacheError::InvalidShape { .. })
    ));
    assert_eq!(DType::I64.size(), 8);
}

#[test]
fn bytes_and_values_round_trip_and_identical_content_is_one_blob() {
    let dir = common::scratch();
    let store = Store::open(dir.path()).unwrap();
    #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
    struct Small {
        name: String,
        ids: Vec<u32>,
        w: f64,
    }
    let v = Small {
        name: "tr_reg_000".into(),
        ids: vec![3, 1, 2],
        w: 0.125,
    };
    let r = store.put_value(&v).unwrap();
    assert_eq!(store.get_value::<Small>(&r).unwrap(), v);
    let a = store.put_bytes(b"hello").unwrap();
    let b = store.put_bytes(b"hello").unwrap();
    assert_eq!(a, b);
    assert_eq!(store.open_bytes(&a).unwrap().bytes(), b"hello");
    let e = store.put_bytes(b"").unwrap();
    assert_eq!(store.open_bytes(&e).unwrap().bytes(), b"");
    assert_eq!(store.list_blobs_for_test(), 3);
}

trait CountBlobs {
    fn list_blobs_for_test(&self) -> usize;
}
impl CountBlobs for Store {
    fn list_blobs_for_test(&self) -> usize {
        use cycomatch_cache::Backend;
        self.backend().list_blobs().unwrap().len()
    }
}
