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
    // Files are in the input numbering, not the canonical one the stages compute on: the colour
    // mesh is the source as given, and the map sends template points near their true images.
    let shapes =
        cycomatch::stages::synth::synth_collection(&cycomatch::stages::synth::SynthParams {
            shapes: 3,
            subdivisions: 3,
            ..Default::default()
        });
    let (a, b) = (&shapes[0], &shapes[1]);
    assert_eq!(src.vertices(), a.mesh.vertices());
    assert_eq!(src.faces(), a.mesh.faces());
    let map = cycomatch::io::read_map(
        x.join("maps/pairwise/synth_00-to-synth_01.map.txt"),
        cycomatch::io::groundtruth::IndexBase::Zero,
        Some(642),
        Some(642),
    )
    .unwrap();
    let (lo, hi) = b.mesh.bounding_box();
    let diagonal = cycomatch::stages::mesh::norm(cycomatch::stages::mesh::sub(hi, lo));
    let mut distance: Vec<f64> = (0..a.template.len())
        .map(|k| {
            let got = b.mesh.vertices()[map[a.template[k] as usize] as usize];
            let truth = b.mesh.vertices()[b.template[k] as usize];
            cycomatch::stages::mesh::norm(cycomatch::stages::mesh::sub(got, truth)) / diagonal
        })
        .collect();
    distance.sort_by(f64::total_cmp);
    let median = distance[distance.len() / 2];
    assert!(
        median < 0.05,
        "median distance to the true image {median} of the diagonal"
    );
    let o = cycomatch(d, &["export", "p.toml", "--quiet", "--method", "nope"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("pairwise"));
}
