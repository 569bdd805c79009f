//! The matcher never reads the answer off vertex indices: shuffling the vertices of both
//! FAUST_orig shapes (whose vertex order *is* the ground truth) gives the same map, shuffled,
//! and the same error. The reference code's LMD fails this test; ours must not.

use cycomatch::data::shared_data_or_skip;
use cycomatch::engine::edge_stages::EdgeName;
use cycomatch::engine::{Engine, ShapeInput};
use cycomatch::io;
use cycomatch::stages::eval;
use cycomatch::stages::fmap::Algorithm1Params;
use cycomatch::stages::synth::SplitMix64;

struct Matched {
    map: Vec<u32>,
    error: f64,
}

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
        truth,
        a.mesh.n_vertices(),
        gb.matrix(),
        gb.diameter,
        b.mesh.total_area(),
    )
    .unwrap();
    Matched {
        map: refined.map().to_vec(),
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
    let tmp = tempfile::tempdir().unwrap();
    let engine = Engine::new(cycomatch_cache::Store::open(tmp.path()).unwrap());
    let k = 60;

    let identity: Vec<(u32, u32)> = (0..n as u32).map(|v| (v, v)).collect();
    let plain = match_pair(
        &engine,
        ShapeInput::new("a", a.clone()),
        ShapeInput::new("b", b.clone()),
        &identity,
        k,
    );
    // In the shuffled meshes, vertex pa[v] of A corresponds to vertex pb[v] of B.
    let shuffled_truth: Vec<(u32, u32)> = (0..n).map(|v| (pa[v], pb[v])).collect();
    let shuffled = match_pair(
        &engine,
        ShapeInput::new("a_shuffled", a.permuted(&pa)),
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
    assert!((plain.error - shuffled.error).abs() < 1e-9);
}
