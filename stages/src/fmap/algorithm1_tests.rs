//! Algorithm 1 on a synthetic pair: the answer does not depend on the number of threads.

use super::*;
use crate::eigen::{eigenbasis, EigenParams};
use crate::geodesic::distance_matrix;
use crate::synth::{synth_collection, SplitMix64, SynthParams};

fn in_pool<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool")
        .install(f)
}

/// The pipeline runs each edge on one thread and `cycomatch match` runs an edge on every
/// core; both store under the same cache key, so they must agree bit for bit. faer's SVD and
/// QR split their work by the thread count and round differently (a 2-core run moved 29 of
/// 4999 FAUST_r vertices before `dense.rs`); the sizes here (a 300 × 300 SVD, a 2562 × 300
/// basis) are large enough for faer to split them.
#[test]
fn same_map_on_one_thread_and_on_four() {
    let shapes = synth_collection(&SynthParams {
        shapes: 2,
        seed: 4,
        ..Default::default()
    });
    let k = 300;
    let eigen = EigenParams {
        k,
        ..Default::default()
    };
    let bases: Vec<_> = shapes
        .iter()
        .map(|s| eigenbasis(&s.mesh, &eigen).unwrap())
        .collect();
    let distances: Vec<_> = shapes
        .iter()
        .map(|s| distance_matrix(&s.mesh).unwrap())
        .collect();
    let n = shapes[0].mesh.n_vertices();
    // The true map with every fifth vertex sent somewhere random: a poor initial map.
    let mut truth = vec![0u32; n];
    for (point, &v) in shapes[0].template.iter().enumerate() {
        truth[v as usize] = shapes[1].template[point];
    }
    let mut rng = SplitMix64::new(9);
    let initial: Vec<u32> = truth
        .iter()
        .enumerate()
        .map(|(v, &t)| {
            if v % 5 == 0 {
                (rng.uniform() * n as f64) as u32 % n as u32
            } else {
                t
            }
        })
        .collect();
    fn spectrum(b: &crate::eigen::Eigenbasis) -> Spectrum<'_> {
        Spectrum {
            values: &b.values,
            vectors: b.vectors.as_ref(),
            mass: &b.mass,
        }
    }
    let params = Algorithm1Params {
        k,
        ..Default::default()
    };
    let run = |threads| {
        in_pool(threads, || {
            refine(
                &spectrum(&bases[0]),
                &spectrum(&bases[1]),
                DistanceMatrix::new(n, &distances[0]).unwrap(),
                DistanceMatrix::new(n, &distances[1]).unwrap(),
                &initial,
                &params,
            )
            .unwrap()
        })
    };
    let (one, four) = (run(1), run(4));
    let moved = one
        .map
        .iter()
        .zip(&four.map)
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(moved, 0, "{moved} of {n} vertices map differently");
    let differing = (0..k)
        .flat_map(|j| (0..k).map(move |i| (i, j)))
        .filter(|&(i, j)| one.fmap[(i, j)].to_bits() != four.fmap[(i, j)].to_bits())
        .count();
    assert_eq!(
        differing,
        0,
        "{differing} of {} functional-map entries differ",
        k * k
    );
    // And the refinement did its job: most vertices end where the ground truth says.
    let right = one.map.iter().zip(&truth).filter(|(a, b)| a == b).count();
    assert!(right > n / 2, "{right} of {n} vertices on their true image");
}
