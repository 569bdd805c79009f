//! Cache store benchmark: a 400 MB f32 matrix written and read back through the store (atomic,
//! hashed, fsynced write; mmap read, every element summed so every page is touched) against plain
//! `std::fs::write` / `std::fs::read` of the same bytes; and the latency of an action-cache hit.
//!
//! Run: `cargo bench -p cycomatch-cache --bench cache_store` (scratch files go under the target
//! directory, on the same disk as the repository, never /tmp).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use cycomatch_cache::{Digest, KeyDescription, ParamValue, Store, StoreOptions};

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn sum_f32(xs: &[f32]) -> f64 {
    // Eight partial sums so the loop is bound by memory, not by one add chain.
    let mut acc = [0f32; 8];
    let chunks = xs.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            acc[i] += c[i];
        }
    }
    acc.iter().map(|&a| a as f64).sum::<f64>() + rest.iter().map(|&x| x as f64).sum::<f64>()
}

fn sum_le_bytes(bytes: &[u8]) -> f64 {
    let mut acc = [0f32; 8];
    let chunks = bytes.chunks_exact(32);
    for c in chunks {
        for i in 0..8 {
            acc[i] += f32::from_le_bytes([c[4 * i], c[4 * i + 1], c[4 * i + 2], c[4 * i + 3]]);
        }
    }
    acc.iter().map(|&a| a as f64).sum()
}

fn main() {
    let base = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    std::fs::create_dir_all(&base).unwrap();
    let dir = tempfile::tempdir_in(&base).unwrap();
    println!("scratch directory: {}", dir.path().display());
    let (rows, cols) = (10_000usize, 10_000usize);
    let data: Vec<f32> = (0..rows * cols)
        .map(|i| (i % 1021) as f32 * 0.001)
        .collect();
    let bytes: &[u8] = bytemuck::cast_slice(&data);
    let want = sum_f32(&data);
    println!(
        "matrix: {rows} x {cols} f32 = {} MB",
        bytes.len() / 1_000_000
    );

    let store = Store::open(&dir.path().join("store")).unwrap();
    // A blob is hashed once per `Store` (per process): each verified read gets a fresh one.
    let strict = || {
        Store::open_with(
            &dir.path().join("store"),
            StoreOptions {
                verify_on_read: true,
            },
        )
        .unwrap()
    };
    let plain = dir.path().join("plain.bin");
    let reps = 4;
    let (mut w_store, mut w_plain, mut w_plain_sync) = (vec![], vec![], vec![]);
    let (mut r_store, mut r_strict, mut r_plain) = (vec![], vec![], vec![]);
    let mut r_again = vec![];
    let mut blob = None;
    for rep in 0..reps {
        // The same bytes again would only rename over an identical blob; vary one element so each
        // repetition is a genuinely new blob.
        let mut data = data.clone();
        data[rep] += 1.0;
        // Alternate the order so neither side always meets the other's dirty pages being written back.
        let store_write = |w: &mut Vec<f64>| {
            let t = Instant::now();
            let r = store.put_array(&data, &[rows, cols]).unwrap();
            w.push(secs(t.elapsed()));
            r
        };
        let plain_write = |w: &mut Vec<f64>, w_sync: &mut Vec<f64>| {
            let t = Instant::now();
            std::fs::write(&plain, bytemuck::cast_slice::<f32, u8>(&data)).unwrap();
            w.push(secs(t.elapsed()));
            let t = Instant::now();
            std::fs::write(&plain, bytemuck::cast_slice::<f32, u8>(&data)).unwrap();
            std::fs::File::open(&plain).unwrap().sync_all().unwrap();
            w_sync.push(secs(t.elapsed()));
        };
        let r = if rep % 2 == 0 {
            let r = store_write(&mut w_store);
            plain_write(&mut w_plain, &mut w_plain_sync);
            r
        } else {
            plain_write(&mut w_plain, &mut w_plain_sync);
            store_write(&mut w_store)
        };
        if rep == 0 {
            blob = Some(r);
        }
    }
    let blob = blob.unwrap();
    let mut h = vec![];
    for _ in 0..reps {
        let t = Instant::now();
        std::hint::black_box(Digest::of_bytes(bytes));
        h.push(secs(t.elapsed()));
    }
    std::fs::write(&plain, bytes).unwrap();
    for _ in 0..reps {
        let t = Instant::now();
        let view = store.open_array::<f32>(&blob).unwrap();
        let s = sum_f32(&view);
        r_store.push(secs(t.elapsed()));
        assert!((s - want).abs() <= 1e-3 * want.abs() + 1.0, "{s} vs {want}");
        let verifying = strict();
        let t = Instant::now();
        let view = verifying.open_array::<f32>(&blob).unwrap();
        let s2 = sum_f32(&view);
        r_strict.push(secs(t.elapsed()));
        assert_eq!(s, s2);
        drop(view);
        let t = Instant::now();
        let view = verifying.open_array::<f32>(&blob).unwrap();
        std::hint::black_box(sum_f32(&view));
        r_again.push(secs(t.elapsed()));
        assert_eq!(verifying.read_verification().blobs, 1);
        let t = Instant::now();
        let b = std::fs::read(&plain).unwrap();
        let s3 = sum_le_bytes(&b);
        r_plain.push(secs(t.elapsed()));
        assert!((s3 - want).abs() <= 1e-3 * want.abs() + 1.0);
    }
    let mb = bytes.len() as f64 / 1e6;
    let report = |name: &str, v: &mut Vec<f64>| {
        let m = median(v);
        println!(
            "{name:<52} median {:>7.3} s  ({:>6.0} MB/s)  [{} reps]",
            m,
            mb / m,
            v.len()
        );
        m
    };
    println!("-- write (page cache warm; disk is the shared VM disk)");
    let ws = report(
        "store.put_array (hash + write + fsync + rename)",
        &mut w_store,
    );
    let wp = report("std::fs::write (no fsync)", &mut w_plain);
    let wps = report("std::fs::write + fsync", &mut w_plain_sync);
    report("(blake3 of the bytes alone, update_rayon)", &mut h);
    println!("-- read + sum all elements (file in page cache)");
    let rs = report("store.open_array (mmap, cheap check) + sum", &mut r_store);
    let rv = report("store.open_array with verify_on_read + sum", &mut r_strict);
    report(
        "  the same blob again in that Store (remembered) + sum",
        &mut r_again,
    );
    let rp = report("std::fs::read + sum", &mut r_plain);
    println!(
        "ratios: write store/plain {:.2}, store/plain+fsync {:.2}; read store/plain {:.2}, verified/plain {:.2}",
        ws / wp,
        ws / wps,
        rs / rp,
        rv / rp
    );

    // Action-cache hit latency over many small entries.
    let n_entries = 1000;
    let mut keys = Vec::with_capacity(n_entries);
    for i in 0..n_entries {
        let d = KeyDescription::new(
            "bench",
            1,
            [
                ("i".to_string(), ParamValue::Int(i as i64)),
                ("alpha".to_string(), ParamValue::Float(0.3)),
            ]
            .into(),
        )
        .input("mesh", Digest::of_bytes(b"mesh"));
        let a = store.put_array(&[i as f64; 16], &[16]).unwrap();
        let b = store.put_value(&(i, "x")).unwrap();
        let outputs: BTreeMap<_, _> = [("a".to_string(), a), ("b".to_string(), b)].into();
        store
            .put_action(&d, &format!("bench/{i}"), outputs)
            .unwrap();
        keys.push(d.key());
    }
    let mut lat = Vec::with_capacity(20_000);
    let mut lat_open = Vec::with_capacity(20_000);
    for round in 0..10 {
        for j in 0..keys.len() {
            // 7919 is prime to 1000: every key once per round, in a scattered order.
            let k = keys[(j * 7919 + round * 31) % keys.len()];
            let t = Instant::now();
            let m = store.lookup(&k).unwrap().hit().unwrap();
            lat.push(secs(t.elapsed()) * 1e6);
            let t = Instant::now();
            let v = store.open_array::<f64>(&m.outputs["a"]).unwrap();
            std::hint::black_box(v[0]);
            lat_open.push(secs(t.elapsed()) * 1e6);
        }
    }
    let n = lat.len();
    let p90 = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() * 9 / 10]
    };
    let med = median(&mut lat);
    let med_open = median(&mut lat_open);
    println!(
        "-- action lookup hit (manifest read + checksum + 2 outputs' cheap check + last-use touch), {n} lookups over {n_entries} entries"
    );
    println!(
        "lookup hit latency: median {med:.1} µs, p90 {:.1} µs",
        p90(&mut lat)
    );
    println!(
        "then open_array of a 16-element output: median {med_open:.1} µs, p90 {:.1} µs",
        p90(&mut lat_open)
    );
}
