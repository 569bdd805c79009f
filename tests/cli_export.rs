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

/// Reads an `.npy` file with npyz: (shape, values).
fn read_npy<T: npyz::Deserialize>(path: &Path) -> (Vec<u64>, Vec<T>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec().unwrap())
}

#[test]
fn export_npy_beside_the_text_files() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::write(d.join("p.toml"), "[collection]\nsynthetic = { shapes = 3, subdivisions = 3 }\n[eigenbasis]\nk = 30\n[refine]\nk = 30\n[descriptor_fit]\ndescriptor_k = 30\n").unwrap();
    let o = cycomatch(
        d,
        &[
            "export",
            "p.toml",
            "--quiet",
            "--out",
            "x",
            "--format",
            "text,npy",
            "--what",
            "maps,fmaps,eigenbases",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let x = d.join("x");
    let stem = "synth_00-to-synth_01";
    let text = cycomatch::io::read_map(
        x.join(format!("maps/pairwise/{stem}.map.txt")),
        cycomatch::io::groundtruth::IndexBase::Zero,
        Some(642),
        Some(642),
    )
    .unwrap();
    let (shape, map) = read_npy::<i64>(&x.join(format!("maps/pairwise/{stem}.map.npy")));
    assert_eq!(shape, [642]);
    assert!(map.iter().zip(&text).all(|(&a, &b)| a == b as i64));
    let fmap_text =
        std::fs::read_to_string(x.join(format!("fmaps/pairwise/{stem}.fmap.txt"))).unwrap();
    let from_text: Vec<f64> = fmap_text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .flat_map(|l| l.split_whitespace().map(|v| v.parse::<f64>().unwrap()))
        .collect();
    let (shape, fmap) = read_npy::<f64>(&x.join(format!("fmaps/pairwise/{stem}.fmap.npy")));
    assert_eq!(shape, [30, 30]);
    assert_eq!(
        fmap, from_text,
        "the text's `{{:e}}` is the shortest exact form"
    );
    let (shape, evecs) = read_npy::<f64>(&x.join("eigenbases/synth_00.evecs.npy"));
    assert_eq!(shape, [642, 30]);
    let (_, mass) = read_npy::<f64>(&x.join("eigenbases/synth_00.mass.npy"));
    let (shape, values) = read_npy::<f64>(&x.join("eigenbases/synth_00.evals.npy"));
    assert_eq!(shape, [30]);
    assert!(values.windows(2).all(|w| w[0] <= w[1]));
    // Mass-orthonormal columns, whatever the row order: the rows are the file's vertices.
    for (i, j) in [(0, 0), (1, 1), (1, 2), (29, 29)] {
        let dot: f64 = (0..642)
            .map(|v| evecs[v * 30 + i] * evecs[v * 30 + j] * mass[v])
            .sum();
        assert!(
            (dot - f64::from(u8::from(i == j))).abs() < 1e-9,
            "({i}, {j}): {dot}"
        );
    }
    // Without `npy`, no .npy map; without `text`, no text map.
    let o = cycomatch(
        d,
        &[
            "export", "p.toml", "--quiet", "--out", "y", "--format", "npy", "--what", "maps",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(d.join(format!("y/maps/pairwise/{stem}.map.npy")).is_file());
    assert!(!d.join(format!("y/maps/pairwise/{stem}.map.txt")).exists());
}
