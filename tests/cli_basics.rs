//! The binary's first commands: `synth` is deterministic and its ground truth exact;
//! `inspect` reports defects and fails, naming the file, on bad input.

use std::path::Path;
use std::process::Command;

fn cycomatch() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cycomatch"))
}

fn files_under(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in ["off", "corres"] {
        let mut names: Vec<_> = std::fs::read_dir(dir.join(sub))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        names.sort();
        for p in names {
            out.push((
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            ));
        }
    }
    out
}

#[test]
fn synth_is_deterministic_with_exact_ground_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    for (dir, seed) in [(&a, "7"), (&b, "7"), (&c, "8")] {
        let st = cycomatch()
            .args(["synth", "--shapes", "3", "--seed", seed, "--out"])
            .arg(dir)
            .status()
            .unwrap();
        assert!(st.success());
    }
    let (fa, fb, fc) = (files_under(&a), files_under(&b), files_under(&c));
    assert_eq!(fa.len(), 6);
    assert_eq!(fa, fb, "same seed, same bytes");
    assert_ne!(fa, fc, "another seed, another collection");

    // Exact ground truth: the .vts files carry one shape's triangles onto the other's.
    let m0 = cycomatch::io::read_mesh(a.join("off/synth_00.off")).unwrap();
    let m1 = cycomatch::io::read_mesh(a.join("off/synth_01.off")).unwrap();
    let v0 = cycomatch::io::read_vts(a.join("corres/synth_00.vts"), Some(m0.n_vertices())).unwrap();
    let v1 = cycomatch::io::read_vts(a.join("corres/synth_01.vts"), Some(m1.n_vertices())).unwrap();
    let mut t01 = vec![u32::MAX; m0.n_vertices()];
    for (&x, &y) in v0.iter().zip(&v1) {
        t01[x as usize] = y;
    }
    assert!(
        t01.iter().all(|&y| y != u32::MAX),
        "the ground truth covers every vertex"
    );
    let mut mapped: Vec<[u32; 3]> = m0
        .faces()
        .iter()
        .map(|f| f.map(|v| t01[v as usize]))
        .collect();
    let mut faces1 = m1.faces().to_vec();
    mapped.sort();
    faces1.sort();
    assert_eq!(mapped, faces1);
    assert_ne!(v0, v1, "vertex orders are shuffled per shape");
}

#[test]
fn inspect_reports_and_fails_on_bad_files() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("g.off");
    std::fs::write(
        &good,
        "OFF\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n3 0 1 2\n3 2 1 3\n",
    )
    .unwrap();
    let bad = tmp.path().join("broken.off");
    std::fs::write(&bad, "OFF\n3 1 0\n0 0 0\n1 0 0\n").unwrap();
    let out = cycomatch()
        .arg("inspect")
        .arg("--json")
        .arg(&good)
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v[0]["n_vertices"], 4);
    assert_eq!(v[0]["boundary_edges"], 4);
    assert_eq!(v[0]["defects"][0], "4 boundary edges");

    let out = cycomatch()
        .arg("inspect")
        .arg(&good)
        .arg(&bad)
        .output()
        .unwrap();
    assert!(
        !out.status.success(),
        "a file that cannot be loaded fails the command"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("broken.off") && err.contains("truncated"),
        "{err}"
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("g.off"),
        "the good file is still reported"
    );
}

/// `match` accepts a mesh of two components but says so, once per shape, on stderr and in
/// `--json` (`warnings`), naming the shape; a clean mesh gets no warning.
#[test]
fn match_warns_about_a_disconnected_mesh() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let status = cycomatch()
        .current_dir(d)
        .args([
            "synth",
            "--shapes",
            "2",
            "--seed",
            "5",
            "--subdivisions",
            "1",
            "--out",
            "c",
        ])
        .status()
        .unwrap();
    assert!(status.success());
    let one = cycomatch::io::read_mesh(d.join("c/off/synth_00.off")).unwrap();
    let n = one.n_vertices() as u32;
    let mut v = one.vertices().to_vec();
    v.extend(one.vertices().iter().map(|&[x, y, z]| [x + 5.0, y, z]));
    let mut f = one.faces().to_vec();
    f.extend(one.faces().iter().map(|&[a, b, c]| [a + n, b + n, c + n]));
    let two = cycomatch::stages::Mesh::new(v, f).unwrap();
    cycomatch::io::write_mesh(d.join("twins.off"), &two).unwrap();
    let out = cycomatch()
        .current_dir(d)
        .args([
            "match",
            "twins.off",
            "c/off/synth_01.off",
            "--init",
            "shot",
            "--cache",
            "store",
            "--json",
            "--set",
            "eigenbasis.k=20",
            "--set",
            "refine.k=20",
        ])
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let warning = "shape \"twins\": 2 connected components";
    assert_eq!(stderr.matches(warning).count(), 1, "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let listed = v["warnings"].as_array().unwrap();
    assert_eq!(listed.len(), 1, "{v}");
    assert!(listed[0].as_str().unwrap().contains(warning), "{v}");
}

/// A bad `--set` of `match` names the argument (among good ones), not a line of the TOML text
/// made from the arguments.
#[test]
fn match_set_errors_name_the_argument() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let synth = cycomatch()
        .current_dir(d)
        .args([
            "synth",
            "--shapes",
            "2",
            "--subdivisions",
            "1",
            "--out",
            "demo",
        ])
        .output()
        .unwrap();
    assert!(synth.status.success());
    for (set, arg, why) in [
        (
            ["eigenbasis.k=40", "refine.alpha=abc"],
            "refine.alpha=abc",
            "expected f64",
        ),
        (
            ["refine.nosuch=1", "eigenbasis.k=40"],
            "refine.nosuch=1",
            "unknown field `nosuch`",
        ),
    ] {
        let o = cycomatch()
            .current_dir(d)
            .args(["match", "demo/off/synth_00.off", "demo/off/synth_01.off"])
            .args(set.iter().flat_map(|s| ["--set", s]))
            .output()
            .unwrap();
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(&format!("--set {arg:?}")), "{err}");
        assert!(err.contains(why), "{err}");
        assert!(!err.contains("line "), "{err}");
    }
}
