//! Round trips for every format, one test per malformed-input case (the message must name the
//! problem, the file, and the line or byte), and a fuzz-style test: random bytes and mutated
//! real files fed to every parser never panic.

use cycomatch::io::{self, MeshFormat};
use cycomatch::stages::{primitives, Mesh};
use std::path::Path;

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn sample_mesh() -> Mesh {
    // Irrational coordinates exercise full-precision round trips.
    primitives::icosphere(2)
        .map_vertices(|p| [p[0] * 1.7 + 0.1, p[1] / 3.0, p[2] - 2.5])
        .unwrap()
}

#[test]
fn round_trip_every_format() {
    let dir = tmp();
    let mesh = sample_mesh();
    for ext in ["off", "obj", "ply"] {
        let path = dir.path().join(format!("m.{ext}"));
        io::write_mesh(&path, &mesh).unwrap();
        assert_eq!(io::read_mesh(&path).unwrap(), mesh, "{ext}");
    }
    let ascii = dir.path().join("a.ply");
    std::fs::write(&ascii, io::ply::write_ascii(&mesh)).unwrap();
    assert_eq!(io::read_mesh(&ascii).unwrap(), mesh);
    let coloured = dir.path().join("c.ply");
    let colours: Vec<[u8; 3]> = (0..mesh.n_vertices()).map(|i| [i as u8, 7, 200]).collect();
    io::write_coloured_ply(&coloured, &mesh, &colours).unwrap();
    assert_eq!(
        io::read_mesh(&coloured).unwrap(),
        mesh,
        "colour properties are skipped"
    );
    let map: Vec<u32> = (0..100).rev().collect();
    let mp = dir.path().join(io::groundtruth::map_file_name("a", "b"));
    io::write_map(&mp, &map, "a", "b").unwrap();
    assert!(mp.to_string_lossy().ends_with("a-to-b.map.txt"));
    assert_eq!(
        io::read_map(&mp, io::IndexBase::Zero, Some(100), Some(100)).unwrap(),
        map
    );
}

fn error_of(name: &str, bytes: &[u8]) -> String {
    let dir = tmp();
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    let e = io::read_mesh(&path)
        .expect_err("malformed input must be rejected")
        .to_string();
    assert!(e.contains(name), "the error names the file: {e}");
    e
}

fn assert_mentions(e: &str, parts: &[&str]) {
    for p in parts {
        assert!(e.contains(p), "expected {p:?} in the error: {e}");
    }
}

const TRI_OFF: &str = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";

#[test]
fn off_truncated() {
    let e = error_of("t.off", &TRI_OFF.as_bytes()[..TRI_OFF.len() - 8]);
    assert_mentions(&e, &["truncated", "1 faces"]);
    let e = error_of("t2.off", b"OFF\n3 1 0\n0 0 0\n");
    assert_mentions(&e, &["truncated", "3 vertices"]);
}

#[test]
fn off_bad_index() {
    let e = error_of("i.off", TRI_OFF.replace("3 0 1 2", "3 0 1 7").as_bytes());
    assert_mentions(&e, &["line 6", "index 7", "out of range"]);
    let e = error_of("neg.off", TRI_OFF.replace("3 0 1 2", "3 0 -1 2").as_bytes());
    assert_mentions(&e, &["line 6", "\"-1\""]);
}

#[test]
fn off_nan() {
    let e = error_of("n.off", TRI_OFF.replace("1 0 0", "1 nan 0").as_bytes());
    assert_mentions(&e, &["line 4", "not finite"]);
    let e = error_of("x.off", TRI_OFF.replace("1 0 0", "1 zero 0").as_bytes());
    assert_mentions(&e, &["line 4", "\"zero\""]);
}

#[test]
fn off_wrong_header() {
    let e = error_of("h.off", TRI_OFF.replace("OFF", "PLY").as_bytes());
    assert_mentions(&e, &["line 1", "\"OFF\""]);
    let e = error_of("c.off", b"OFF\nthree 1 0\n");
    assert_mentions(&e, &["line 2", "vertex count"]);
}

#[test]
fn empty_files() {
    assert_mentions(&error_of("e.off", b""), &["empty"]);
    assert_mentions(&error_of("e.ply", b""), &["empty"]);
    assert_mentions(&error_of("e.obj", b""), &["no vertices"]);
    assert_mentions(&error_of("z.off", b"OFF\n0 0 0\n"), &["no vertices"]);
}

#[test]
fn binary_garbage() {
    let garbage: Vec<u8> = (0..200u32).map(|i| (i * 37 + 11) as u8 | 0x80).collect();
    assert_mentions(
        &error_of("g.off", &garbage),
        &["not a text OFF file", "byte 0"],
    );
    assert_mentions(&error_of("g.obj", &garbage), &["not a text OBJ file"]);
    assert_mentions(&error_of("g.ply", &garbage), &["line 1"]);
}

#[test]
fn ply_malformed() {
    let header = "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
    let mut body = header.as_bytes().to_vec();
    for v in [[0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]] {
        for c in v {
            body.extend_from_slice(&c.to_le_bytes());
        }
    }
    let mut good = body.clone();
    good.push(3);
    for i in [0i32, 1, 2] {
        good.extend_from_slice(&i.to_le_bytes());
    }
    let dir = tmp();
    let p = dir.path().join("ok.ply");
    std::fs::write(&p, &good).unwrap();
    assert_eq!(io::read_mesh(&p).unwrap().n_faces(), 1);

    let e = error_of("trunc.ply", &good[..good.len() - 3]);
    assert_mentions(
        &e,
        &["truncated", &format!("byte {}", header.len() + 36 + 1 + 8)],
    );
    let mut bad = good.clone();
    let last = bad.len() - 4;
    bad[last..].copy_from_slice(&9i32.to_le_bytes());
    assert_mentions(&error_of("idx.ply", &bad), &["index 9", "out of range"]);
    let mut nan = good.clone();
    nan[header.len() + 4..header.len() + 8].copy_from_slice(&f32::NAN.to_le_bytes());
    assert_mentions(
        &error_of("nan.ply", &nan),
        &[&format!("byte {}", header.len() + 4), "not finite"],
    );
    assert_mentions(
        &error_of(
            "fmt.ply",
            header
                .replace("binary_little_endian", "binary_middle")
                .as_bytes(),
        ),
        &["line 2", "unknown format"],
    );
    assert_mentions(
        &error_of(
            "type.ply",
            header
                .replace("property float y", "property quad y")
                .as_bytes(),
        ),
        &["line 5", "unknown property type"],
    );
    assert_mentions(
        &error_of("noend.ply", b"ply\nformat ascii 1.0\nelement vertex 3\n"),
        &["end_header"],
    );
    let ascii = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1\n3 0 1 2\n";
    assert_mentions(
        &error_of("ascii.ply", ascii.as_bytes()),
        &["line 12", "vertex 2"],
    );
}

#[test]
fn obj_malformed() {
    let obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";
    assert_mentions(
        &error_of("i.obj", obj.replace("f 1 2 3", "f 1 2 4").as_bytes()),
        &["line 4", "index 4", "out of range"],
    );
    assert_mentions(
        &error_of("v.obj", obj.replace("v 1 0 0", "v 1 x 0").as_bytes()),
        &["line 2", "3 numbers"],
    );
    assert_mentions(
        &error_of("n.obj", obj.replace("v 1 0 0", "v 1 nan 0").as_bytes()),
        &["line 2", "non-finite"],
    );
}

#[test]
fn missing_file_and_unknown_extension() {
    let e = io::read_mesh("/nonexistent/dir/shape.off")
        .unwrap_err()
        .to_string();
    assert_mentions(&e, &["/nonexistent/dir/shape.off", "No such file"]);
    let e = io::read_mesh("shape.stl").unwrap_err().to_string();
    assert_mentions(&e, &["shape.stl", "unsupported", ".off"]);
}

/// A small deterministic generator (no dependency needed for a fuzz-style test).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
}

fn parse_all(bytes: &[u8]) {
    for format in [MeshFormat::Off, MeshFormat::Obj, MeshFormat::Ply] {
        let _ = io::parse_mesh(bytes, format, Path::new("fuzz"));
    }
    let _ = io::groundtruth::parse_vts(bytes, Some(100));
    let _ = io::groundtruth::parse_map(bytes, io::IndexBase::One, None, Some(10));
}

#[test]
fn fuzz_parsers_never_panic() {
    let mut rng = Lcg(0x5eed);
    for len in [0usize, 1, 2, 5, 17, 100, 1000, 5000] {
        for _ in 0..20 {
            let bytes: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
            parse_all(&bytes);
        }
    }
    // Mutations of well-formed files in every format: flips, deletions, duplications, truncations.
    let mesh = primitives::icosphere(1);
    let mut seeds: Vec<Vec<u8>> = vec![
        io::off::write(&mesh).into_bytes(),
        io::obj::write(&mesh).into_bytes(),
        io::ply::write(&mesh, None),
        io::ply::write_ascii(&mesh).into_bytes(),
    ];
    if let Some(data) = cycomatch::data::shared_data_dir() {
        let real = std::fs::read(data.join("FAUST_r/off/tr_reg_000.off")).unwrap();
        seeds.push(real[..real.len().min(20_000)].to_vec());
    }
    let tokens: [&[u8]; 8] = [
        b"-1",
        b"nan",
        b"4294967296",
        b"\n",
        b" ",
        b"99999999999999999999",
        b"3",
        b"#",
    ];
    for seed in &seeds {
        for _ in 0..300 {
            let mut b = seed.clone();
            for _ in 0..1 + rng.next() % 4 {
                if b.is_empty() {
                    break;
                }
                let at = rng.next() as usize % b.len();
                match rng.next() % 5 {
                    0 => b[at] = rng.next() as u8,
                    1 => {
                        b.remove(at);
                    }
                    2 => {
                        let t = tokens[rng.next() as usize % tokens.len()];
                        b.splice(at..at, t.iter().copied());
                    }
                    3 => b.truncate(at),
                    _ => {
                        let end = (at + 1 + rng.next() as usize % 64).min(b.len());
                        let chunk = b[at..end].to_vec();
                        b.splice(at..at, chunk);
                    }
                }
            }
            parse_all(&b);
        }
    }
}

/// A write into a folder removes the hidden temporary files that killed writers left there
/// (their process is gone), and keeps those of a live process; on Linux, where `/proc` tells.
#[test]
fn writing_removes_what_killed_writers_left() {
    if !std::path::Path::new("/proc/self").exists() {
        eprintln!("skipped: no /proc to tell live processes from dead ones");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    // No process has this id (Linux's pid_max is at most 2^22).
    let dead = d.join(".a.map.txt.tmp.4000000000");
    // Process 1 always exists.
    let live = d.join(".b.map.txt.tmp.1");
    let other = d.join(".hidden.txt");
    for p in [&dead, &live, &other] {
        std::fs::write(p, b"half").unwrap();
    }
    cycomatch::io::write_atomically(&d.join("c.txt"), b"complete").unwrap();
    assert!(!dead.exists(), "a dead writer's temporary file is removed");
    assert!(live.exists(), "a live writer's temporary file is kept");
    assert!(other.exists(), "other hidden files are kept");
    assert_eq!(std::fs::read(d.join("c.txt")).unwrap(), b"complete");
}
