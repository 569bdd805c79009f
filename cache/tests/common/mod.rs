//! Shared workload for the store tests: deterministic entries whose content follows from their
//! parameters, so any served entry can be checked against what it must hold.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use cycomatch_cache::{KeyDescription, Manifest, ParamValue, Params, Store};

/// Array content of entry (`i`, `round`): its length varies so writes take varied times.
pub fn expected(i: i64, round: i64, max_len: i64) -> Vec<f32> {
    let n = 1000 + (i * 7919 + round * 104_729).rem_euclid(max_len);
    (0..n)
        .map(|j| ((i * 31 + round * 17 + j) % 1000) as f32 * 0.5)
        .collect()
}

pub fn desc(i: i64, round: i64, who: &str) -> KeyDescription {
    let p: Params = [
        ("i".to_string(), ParamValue::Int(i)),
        ("round".to_string(), ParamValue::Int(round)),
        ("who".to_string(), ParamValue::Str(who.to_string())),
    ]
    .into();
    KeyDescription::new("writer", 1, p)
}

pub fn int_param(m: &Manifest, name: &str) -> i64 {
    match m.description.params.get(name) {
        Some(ParamValue::Int(i)) => *i,
        other => panic!("entry {} has no int parameter {name}: {other:?}", m.key),
    }
}

/// Compute and store entry (`i`, `round`) unless it is already a hit. Returns the manifest.
pub fn ensure_entry(store: &Store, i: i64, round: i64, who: &str, max_len: i64) -> Manifest {
    let d = desc(i, round, who);
    if let Some(m) = store.lookup(&d.key()).unwrap().hit() {
        return m;
    }
    let data = expected(i, round, max_len);
    let arr = store.put_array(&data, &[data.len()]).unwrap();
    let meta = store.put_value(&(i, round)).unwrap();
    let outputs: BTreeMap<_, _> = [("data".to_string(), arr), ("meta".to_string(), meta)].into();
    store
        .put_action(&d, &format!("writer/{who}/{i}"), outputs)
        .unwrap()
}

/// Open every output of `m` and compare with what its parameters say it must hold.
pub fn check_entry(store: &Store, m: &Manifest, max_len: i64) {
    let (i, round) = (int_param(m, "i"), int_param(m, "round"));
    let arr = store.open_array::<f32>(&m.outputs["data"]).unwrap();
    assert_eq!(
        &arr[..],
        &expected(i, round, max_len)[..],
        "entry {i}/{round} served wrong data"
    );
    let meta: (i64, i64) = store.get_value(&m.outputs["meta"]).unwrap();
    assert_eq!(meta, (i, round));
}

/// Modify a committed (read-only) file in place, as a disk fault or a stray process would.
pub fn tamper(path: &Path, f: impl FnOnce(&mut Vec<u8>)) {
    let mut bytes = std::fs::read(path).unwrap();
    f(&mut bytes);
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o644)).unwrap();
    std::fs::write(path, &bytes).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o444)).unwrap();
}

/// A scratch directory on the same disk as the repository (not a tmpfs).
pub fn scratch() -> tempfile::TempDir {
    let base = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    tempfile::tempdir_in(base).unwrap()
}

/// The current host's name as this crate writes it into lease files.
pub fn lease_host(store_dir: &Path) -> String {
    for e in std::fs::read_dir(store_dir.join("leases")).unwrap() {
        let text = std::fs::read_to_string(e.unwrap().path()).unwrap();
        let head = text.lines().next().unwrap();
        for f in head.split_whitespace() {
            if let Some(h) = f.strip_prefix("host=") {
                return h.to_string();
            }
        }
    }
    panic!("no lease file to read the host name from");
}

/// The pid of a process that has exited.
pub fn dead_pid() -> u32 {
    let mut c = std::process::Command::new("true").spawn().unwrap();
    let pid = c.id();
    c.wait().unwrap();
    pid
}
