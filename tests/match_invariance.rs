//! The matcher never reads the answer off vertex indices: shuffling the vertices of both
//! FAUST_orig shapes (whose vertex order *is* the ground truth) gives the same map, shuffled,
//! and the same error. The reference code's LMD fails this test; ours must not.
//!
//! Since every stage computes on the canonical numbering (`Mesh::canonical_order`, taken by
//! `ShapeInput`), the shuffled run is the same computation bit for bit: the tests demand the
//! exactly permuted map and the identical error, at k = 60 through the engine and at the
//! default k = 500 through `cycomatch match` with its default settings, each run computing
//! everything in a store of its own.

use cycomatch::data::shared_data_or_skip;
use cycomatch::engine::edge_stages::EdgeName;
use cycomatch::engine::{Engine, ShapeInput};
use cycomatch::io;
use cycomatch::stages::eval;
use cycomatch::stages::fmap::Algorithm1Params;
use cycomatch::stages::synth::SplitMix64;
use cycomatch::stages::Mesh;
use std::path::Path;
use std::process::Command;

struct Matched {
    /// In the input numbering of the two meshes.
    map: Vec<u32>,
    error: f64,
}

/// Matches `a` → `b` with Algorithm 1 from the SHOT map at `k`; `truth` and the returned map are
/// in the meshes' input numbering.
fn match_pair(
    engine: &Engine,
    a: ShapeInput,
    b: ShapeInput,
    truth: &[(u32, u32)],
    k: usize,
) -> Matched {
    let eigen = cycomatch::stages::eigen::EigenParams {
        k,
        ..Default::default()
    };
    let refine = Algorithm1Params {
        k,
        ..Default::default()
    };
    let (ea, eb) = (
        engine.eigenbasis(&a, &eigen).unwrap(),
        engine.eigenbasis(&b, &eigen).unwrap(),
    );
    let (ga, gb) = (
        engine.geodesics(&a, &Default::default()).unwrap(),
        engine.geodesics(&b, &Default::default()).unwrap(),
    );
    let (ha, hb) = (
        engine.shot(&a, &Default::default()).unwrap(),
        engine.shot(&b, &Default::default()).unwrap(),
    );
    let edge = EdgeName {
        source: a.name.clone(),
        target: b.name.clone(),
    };
    let init = engine.initial_map_shot(&edge, &ha, &hb).unwrap();
    let refined = engine
        .algorithm1(&edge, &init, None, &ea, &eb, &ga, &gb, &refine)
        .unwrap();
    let err = eval::geodesic_error(
        refined.map(),
        &a.pairs_from_input(&b, truth),
        a.mesh.n_vertices(),
        gb.matrix(),
        gb.diameter,
        b.mesh.total_area(),
    )
    .unwrap();
    Matched {
        map: a.map_to_input(&b, refined.map()),
        error: err.mean_error_diameter,
    }
}

#[test]
fn shuffled_vertices_give_the_shuffled_map() {
    let Some(data) = shared_data_or_skip("shuffled_vertices_give_the_shuffled_map") else {
        return;
    };
    let dir = data.join("FAUST_orig/off");
    let a = io::read_mesh(dir.join("tr_reg_000.off")).unwrap();
    let b = io::read_mesh(dir.join("tr_reg_001.off")).unwrap();
    let n = a.n_vertices();
    let mut rng = SplitMix64::new(42);
    let (pa, pb) = (rng.permutation(n), rng.permutation(b.n_vertices()));
    // One store per run: the shuffled meshes have the plain ones' canonical digests, so in one
    // store the second run would only read the first one's entries back.
    let (tmp, tmp_shuffled) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let engine = Engine::new(cycomatch_cache::Store::open(tmp.path()).unwrap());
    let engine_shuffled = Engine::new(cycomatch_cache::Store::open(tmp_shuffled.path()).unwrap());
    let k = 60;
    let (sa, sa_shuffled) = (
        ShapeInput::new("a", a.clone()),
        ShapeInput::new("a_shuffled", a.permuted(&pa)),
    );
    assert_eq!(sa.digest, sa_shuffled.digest, "one canonical mesh");

    let identity: Vec<(u32, u32)> = (0..n as u32).map(|v| (v, v)).collect();
    let plain = match_pair(&engine, sa, ShapeInput::new("b", b.clone()), &identity, k);
    // In the shuffled meshes, vertex pa[v] of A corresponds to vertex pb[v] of B.
    let shuffled_truth: Vec<(u32, u32)> = (0..n).map(|v| (pa[v], pb[v])).collect();
    let shuffled = match_pair(
        &engine_shuffled,
        sa_shuffled,
        ShapeInput::new("b_shuffled", b.permuted(&pb)),
        &shuffled_truth,
        k,
    );

    let agree = (0..n)
        .filter(|&x| shuffled.map[pa[x] as usize] == pb[plain.map[x] as usize])
        .count();
    eprintln!(
        "error {:.6} vs shuffled {:.6}; {agree} of {n} correspondences identical",
        plain.error, shuffled.error
    );
    assert!(
        plain.error < 0.05,
        "the pair is matched well: {}",
        plain.error
    );
    assert_eq!(agree, n, "shuffling permutes the map exactly");
    assert_eq!(plain.error, shuffled.error, "the same error, to the bit");
}

/// `mesh` renumbered by `perm` (`new_index[old]`), its faces in another order and each face's
/// corners rotated (orientation kept), as another tool might write the same surface.
fn scrambled(mesh: &Mesh, perm: &[u32], rng: &mut SplitMix64) -> Mesh {
    let p = mesh.permuted(perm);
    let order = rng.permutation(p.n_faces());
    let faces = order
        .iter()
        .map(|&f| {
            let [a, b, c] = p.faces()[f as usize];
            match rng.next_u64() % 3 {
                0 => [a, b, c],
                1 => [b, c, a],
                _ => [c, a, b],
            }
        })
        .collect();
    Mesh::new(p.vertices().to_vec(), faces).unwrap()
}

/// `cycomatch match A B --gt-vts … --out … --json` with default settings and its own cache;
/// the written map (input numbering) and the reported mean error.
fn cli_match(dir: &Path, tag: &str) -> (Vec<u32>, f64) {
    let f = |name: &str| dir.join(format!("{tag}_{name}"));
    let out = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .arg("match")
        .arg(f("a.off"))
        .arg(f("b.off"))
        .arg("--gt-vts")
        .arg(f("a.vts"))
        .arg(f("b.vts"))
        .arg("--out")
        .arg(f("map.txt"))
        .arg("--cache")
        .arg(f("cache"))
        .arg("--json")
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "match failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let map = io::read_map(f("map.txt"), io::groundtruth::IndexBase::Zero, None, None).unwrap();
    let error = v["mean_error_diameter"].as_f64().unwrap();
    (map, error)
}

/// Issue 15 part 4: at the default k = 500 (fit-and-shot starts, Algorithm 1, start selection)
/// the shuffle used to change 697 of 6890 correspondences (error 0.0233 against 0.0200), through
/// summation order inside near-degenerate eigenvalue clusters and a rank-deficient landmark
/// problem. Both shapes' vertices shuffled and faces reordered, each run in its own cache so
/// that everything is computed twice: the written maps must be the same map, exactly.
#[test]
fn default_match_at_k500_is_invariant_to_vertex_order() {
    let Some(data) = shared_data_or_skip("default_match_at_k500_is_invariant_to_vertex_order")
    else {
        return;
    };
    let src = data.join("FAUST_orig/off");
    let a = io::read_mesh(src.join("tr_reg_000.off")).unwrap();
    let b = io::read_mesh(src.join("tr_reg_012.off")).unwrap();
    let n = a.n_vertices();
    assert_eq!(n, b.n_vertices());
    let mut rng = SplitMix64::new(2026);
    let (pa, pb) = (rng.permutation(n), rng.permutation(n));
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let vts = |perm: Option<&[u32]>| -> String {
        (0..n)
            .map(|v| format!("{}\n", perm.map_or(v as u32, |p| p[v]) + 1))
            .collect()
    };
    io::write_mesh(dir.join("plain_a.off"), &a).unwrap();
    io::write_mesh(dir.join("plain_b.off"), &b).unwrap();
    std::fs::write(dir.join("plain_a.vts"), vts(None)).unwrap();
    std::fs::write(dir.join("plain_b.vts"), vts(None)).unwrap();
    io::write_mesh(dir.join("shuffled_a.off"), &scrambled(&a, &pa, &mut rng)).unwrap();
    io::write_mesh(dir.join("shuffled_b.off"), &scrambled(&b, &pb, &mut rng)).unwrap();
    // Template point v is input vertex v of the plain meshes, pa[v] / pb[v] of the shuffled.
    std::fs::write(dir.join("shuffled_a.vts"), vts(Some(&pa))).unwrap();
    std::fs::write(dir.join("shuffled_b.vts"), vts(Some(&pb))).unwrap();

    let (plain, plain_error) = cli_match(dir, "plain");
    let (shuffled, shuffled_error) = cli_match(dir, "shuffled");
    let agree = (0..n)
        .filter(|&x| shuffled[pa[x] as usize] == pb[plain[x] as usize])
        .count();
    eprintln!(
        "k = 500: error {plain_error:.6} vs shuffled {shuffled_error:.6}; {agree} of {n} correspondences identical"
    );
    assert!(
        plain_error < 0.05,
        "the pair is matched well: {plain_error}"
    );
    // The issue asks for >= 99.9 % and errors within 1 %; the canonical numbering gives all.
    assert_eq!(agree, n, "shuffling permutes the map exactly");
    assert_eq!(plain_error, shuffled_error, "the same error, to the bit");
}

/// A uniformly scaled copy of the target is matched as the target itself: every stage works in
/// the unit-area frame (Procrustes and nearest-neighbour extraction scale-aware, the distortion
/// at the area scale), so scale, which datasets set per shape (FAUST_r: one height, areas 19 %
/// apart between poses), does not move the correspondences.
#[test]
fn a_scaled_target_gives_the_same_map() {
    let Some(data) = shared_data_or_skip("a_scaled_target_gives_the_same_map") else {
        return;
    };
    let dir = data.join("FAUST_orig/off");
    let a = io::read_mesh(dir.join("tr_reg_000.off")).unwrap();
    let b = io::read_mesh(dir.join("tr_reg_001.off")).unwrap();
    let n = a.n_vertices();
    let factor = 1.3;
    let scaled = b
        .map_vertices(|[x, y, z]| [x * factor, y * factor, z * factor])
        .unwrap();
    let (tmp, tmp_scaled) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let engine = Engine::new(cycomatch_cache::Store::open(tmp.path()).unwrap());
    let engine_scaled = Engine::new(cycomatch_cache::Store::open(tmp_scaled.path()).unwrap());
    let identity: Vec<(u32, u32)> = (0..n as u32).map(|v| (v, v)).collect();
    let k = 60;
    let plain = match_pair(
        &engine,
        ShapeInput::new("a", a.clone()),
        ShapeInput::new("b", b),
        &identity,
        k,
    );
    let big = match_pair(
        &engine_scaled,
        ShapeInput::new("a", a),
        ShapeInput::new("b_scaled", scaled),
        &identity,
        k,
    );
    let agree = (0..n).filter(|&x| plain.map[x] == big.map[x]).count();
    eprintln!(
        "error {:.6} vs scaled target {:.6}; {agree} of {n} correspondences identical",
        plain.error, big.error
    );
    assert!(
        plain.error < 0.05,
        "the pair is matched well: {}",
        plain.error
    );
    assert!(
        (big.error - plain.error).abs() <= 0.02 * plain.error,
        "errors within 2 %: {} vs {}",
        plain.error,
        big.error
    );
    assert!(
        agree * 100 >= 95 * n,
        "at least 95 % of the correspondences identical: {agree} of {n}"
    );
}
