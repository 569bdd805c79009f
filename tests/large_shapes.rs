//! Large shapes through sampled geodesics (`[geodesics] samples = N`, docs/algorithm.md §2b),
//! on real pairs of ../shared/data (each test says so and returns when it is missing):
//! the sampled match is invariant to vertex order, and close to the full computation.

use cycomatch::data::shared_data_or_skip;
use cycomatch::engine::ShapeInput;
use cycomatch::io;
use cycomatch::run::pair::{self, PairInit, PairOptions, PairRefiner, PairRequest, PairTruth};
use cycomatch::stages::synth::SplitMix64;
use cycomatch::stages::Mesh;

/// `a → b` by SHOT and Algorithm 1 at `k`, with the given settings and identity ground truth
/// (`truth` in the meshes' numbering), each call in a store of its own.
fn matched(a: Mesh, b: Mesh, truth: Vec<(u32, u32)>, k: usize, extra: &[&str]) -> pair::PairResult {
    let mut set = vec![format!("eigenbasis.k={k}"), format!("refine.k={k}")];
    set.extend(extra.iter().map(|s| s.to_string()));
    let config = pair::settings(&set).unwrap();
    let store = tempfile::tempdir().unwrap();
    let request = PairRequest {
        source: ShapeInput::new("a", a),
        target: ShapeInput::new("b", b),
        init: PairInit::Shot,
        refiner: PairRefiner::Algorithm1,
        config,
        truth: Some(PairTruth {
            pairs: truth,
            symmetric: None,
        }),
    };
    let options = PairOptions {
        store: Some(store.path().to_path_buf()),
        ..Default::default()
    };
    pair::match_pair(request, &options).unwrap()
}

fn identity(n: usize) -> Vec<(u32, u32)> {
    (0..n as u32).map(|v| (v, v)).collect()
}

/// Shuffling both FAUST_orig meshes gives the same sampled match, shuffled: the samples are
/// chosen by geometry (and every stage sees the canonical numbering anyway).
#[test]
fn sampled_match_is_invariant_to_vertex_order() {
    let Some(data) = shared_data_or_skip("sampled_match_is_invariant_to_vertex_order") else {
        return;
    };
    let dir = data.join("FAUST_orig/off");
    let a = io::read_mesh(dir.join("tr_reg_000.off")).unwrap();
    let b = io::read_mesh(dir.join("tr_reg_001.off")).unwrap();
    let n = a.n_vertices();
    let mut rng = SplitMix64::new(7);
    let (pa, pb) = (rng.permutation(n), rng.permutation(b.n_vertices()));
    let sampled = ["geodesics.samples=400"];
    let plain = matched(a.clone(), b.clone(), identity(n), 60, &sampled);
    let shuffled_truth = (0..n).map(|v| (pa[v], pb[v])).collect();
    let shuffled = matched(
        a.permuted(&pa),
        b.permuted(&pb),
        shuffled_truth,
        60,
        &sampled,
    );
    let (e, es) = (
        plain.errors.as_ref().unwrap().mean_error_diameter,
        shuffled.errors.as_ref().unwrap().mean_error_diameter,
    );
    let agree = (0..n)
        .filter(|&x| shuffled.map[pa[x] as usize] == pb[plain.map[x] as usize])
        .count();
    eprintln!("sampled error {e:.6} vs shuffled {es:.6}; {agree} of {n} identical");
    assert_eq!(agree, n, "shuffling permutes the sampled map exactly");
    assert_eq!(e, es);
    assert!(e < 0.05, "the pair is matched well: {e}");
}

/// On SCAPE_orig mesh000 → mesh002 (12.5k vertices) the sampled match's error (exact, at the
/// source's samples) is close to the full computation's (on every vertex).
#[test]
fn sampled_match_is_close_to_the_full_one_on_scape() {
    let Some(data) = shared_data_or_skip("sampled_match_is_close_to_the_full_one_on_scape") else {
        return;
    };
    let dir = data.join("SCAPE_orig/off");
    let a = io::read_mesh(dir.join("mesh000.off")).unwrap();
    let b = io::read_mesh(dir.join("mesh002.off")).unwrap();
    let n = a.n_vertices();
    let k = 60;
    let full = matched(a.clone(), b.clone(), identity(n), k, &[]);
    let sampled = matched(a, b, identity(n), k, &["geodesics.samples=600"]);
    let (ef, es) = (
        full.errors.as_ref().unwrap().mean_error_diameter,
        sampled.errors.as_ref().unwrap().mean_error_diameter,
    );
    eprintln!("SCAPE_orig mesh000 → mesh002 at k = {k}: full {ef:.5}, sampled {es:.5}");
    assert!(ef < 0.05, "the full match works: {ef}");
    assert!(
        es < ef + 0.01 && es < 1.5 * ef + 0.002,
        "sampled {es} vs full {ef}"
    );
    assert_eq!(sampled.map.len(), n, "a map on every vertex");
}
