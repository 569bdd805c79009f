//! Every mesh under ../shared/data loads, with the counts its header gives; the known defects
//! are reported; the FAUST_r ground truth loads and is in range.

use cycomatch::data::shared_data_or_skip;
use cycomatch::io;
use cycomatch::stages::topology;
use std::path::{Path, PathBuf};

fn off_header_counts(path: &Path) -> (usize, usize) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'));
    assert_eq!(
        lines.next().map(str::trim),
        Some("OFF"),
        "{}",
        path.display()
    );
    let counts: Vec<usize> = lines
        .next()
        .unwrap()
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    (counts[0], counts[1])
}

fn meshes_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            out.extend(meshes_under(&p));
        } else if io::is_mesh_file(&p) {
            out.push(p);
        }
    }
    out.sort();
    out
}

#[test]
fn every_shared_mesh_loads_with_header_counts() {
    let Some(data) = shared_data_or_skip("every_shared_mesh_loads_with_header_counts") else {
        return;
    };
    let files = meshes_under(&data);
    assert!(
        files.len() >= 150,
        "expected the whole benchmark set, found {} meshes",
        files.len()
    );
    for f in &files {
        let mesh = io::read_mesh(f).unwrap_or_else(|e| panic!("{e}"));
        let (nv, nf) = off_header_counts(f);
        assert_eq!(mesh.n_vertices(), nv, "{}", f.display());
        assert_eq!(
            mesh.n_faces(),
            nf,
            "{} (all faces are triangles)",
            f.display()
        );
    }
}

#[test]
fn known_defects_are_reported() {
    let Some(data) = shared_data_or_skip("known_defects_are_reported") else {
        return;
    };
    let scape = io::read_mesh(data.join("SCAPE_orig/mesh000.off")).or_else(|_| {
        let first = meshes_under(&data.join("SCAPE_orig"))
            .into_iter()
            .next()
            .unwrap();
        io::read_mesh(first)
    });
    let r = topology::report(&scape.unwrap());
    assert_eq!(r.duplicate_faces, 1, "SCAPE has one duplicated face");
    assert_eq!(r.non_manifold_edges, 2, "which gives 2 non-manifold edges");

    let cat = meshes_under(&data.join("TOSCA_orig"))
        .into_iter()
        .find(|p| p.to_string_lossy().contains("cat"))
        .unwrap();
    let r = topology::report(&io::read_mesh(&cat).unwrap());
    assert_eq!(
        r.boundary_edges,
        76,
        "TOSCA cats have an open boundary of 76 edges: {}",
        cat.display()
    );

    let faust = io::read_mesh(data.join("FAUST_r/off/tr_reg_000.off")).unwrap();
    let r = topology::report(&faust);
    assert!(
        r.defects().is_empty(),
        "FAUST_r is clean: {:?}",
        r.defects()
    );
    assert_eq!(r.euler_characteristic, 2);

    let camel = meshes_under(&data.join("camel_gallop"));
    let defective = camel
        .iter()
        .filter(|p| {
            let r = topology::report(&io::read_mesh(p).unwrap());
            r.duplicate_faces + r.non_manifold_edges > 0 || !r.defects().is_empty()
        })
        .count();
    assert!(
        defective >= 8,
        "8 of 10 camel frames are non-manifold, found {defective}"
    );
}

#[test]
fn faust_r_ground_truth_loads_in_range() {
    let Some(data) = shared_data_or_skip("faust_r_ground_truth_loads_in_range") else {
        return;
    };
    let corres = data.join("FAUST_r/corres");
    let mut lengths = std::collections::BTreeSet::new();
    for s in 0..80 {
        let name = format!("tr_reg_{s:03}");
        let mesh = io::read_mesh(data.join(format!("FAUST_r/off/{name}.off"))).unwrap();
        for suffix in ["vts", "sym.vts"] {
            let vts = io::read_vts(
                corres.join(format!("{name}.{suffix}")),
                Some(mesh.n_vertices()),
            )
            .unwrap();
            assert!(vts.iter().all(|&i| (i as usize) < mesh.n_vertices()));
            lengths.insert(vts.len());
        }
    }
    assert_eq!(
        lengths.len(),
        1,
        "all FAUST_r .vts files list the same template points: {lengths:?}"
    );
    let sample = io::read_vts(corres.join("sampleID.vts"), Some(6890)).unwrap();
    assert_eq!(Some(&sample.len()), lengths.iter().next());
}
