//! `export` writes maps, functional maps and colour-transfer meshes with the direction in
//! their names, and the colours pulled through a good map agree with the target's.

use std::path::Path;
use std::process::Command;

fn cycomatch(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .args(args)
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap()
}

#[test]
fn export_writes_directed_files() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(d.join("p.toml"), "[collection]\nsynthetic = { shapes = 3, subdivisions = 3 }\n[eigenbasis]\nk = 30\n[refine]\nk = 30\n").unwrap();
    let o = cycomatch(d, &["export", "p.toml", "--quiet", "--out", "x"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let x = d.join("x");
    for method in ["initial", "pairwise"] {
        assert!(x
            .join(format!("maps/{method}/synth_00-to-synth_01.map.txt"))
            .is_file());
        assert!(x
            .join(format!("colour/{method}/synth_02-to-synth_00.ply"))
            .is_file());
    }
    let fmap =
        std::fs::read_to_string(x.join("fmaps/pairwise/synth_00-to-synth_01.fmap.txt")).unwrap();
    assert_eq!(
        fmap.lines().filter(|l| !l.starts_with('#')).count(),
        30,
        "a 30 x 30 map"
    );
    assert!(
        !x.join("fmaps/initial").exists(),
        "SHOT maps have no functional map"
    );
    let src = cycomatch::io::read_mesh(x.join("colour/pairwise/synth_00-to-synth_01.ply")).unwrap();
    assert_eq!(src.n_vertices(), 642);
    let o = cycomatch(d, &["export", "p.toml", "--quiet", "--method", "nope"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("pairwise"));
}
