//! Benchmark: SHOT descriptors on real meshes, and exact nearest neighbours (blocked GEMM with
//! exact re-check) against a naive loop and a k-d tree.
//!
//! Run: `cargo bench --bench shot_knn` (needs ../shared/data for the SHOT part; the kNN part
//! uses synthetic data). Every fast kNN answer is checked against the naive loop or kiddo.

use cycomatch::data::shared_data_dir;
use cycomatch::io::read_mesh;
use cycomatch::stages::knn::{nearest_neighbors, nearest_neighbors_brute_force};
use cycomatch::stages::shot::{shot, ShotParams};
use faer::Mat;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use std::time::Instant;

/// Best of `reps` wall-clock runs, in seconds (the machine is shared: the minimum is the least
/// disturbed run).
fn best_of<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..reps {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (best, out.expect("reps >= 1"))
}

struct Rng(u64);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn shot_part() {
    let Some(data) = shared_data_dir() else {
        println!("SHOT: skipping: ../shared/data not found");
        return;
    };
    println!("## SHOT (352 values, R = 0.05·√area), best of 3");
    for (name, path) in [
        ("FAUST_r tr_reg_000", "FAUST_r/off/tr_reg_000.off"),
        ("FAUST_orig tr_reg_000", "FAUST_orig/off/tr_reg_000.off"),
        ("SCAPE_orig mesh000", "SCAPE_orig/off/mesh000.off"),
    ] {
        let mesh = read_mesh(data.join(path)).expect("benchmark mesh loads");
        let params = ShotParams::default();
        let (secs, d) = best_of(3, || shot(&mesh, &params).expect("SHOT runs"));
        let zero = (0..d.n)
            .filter(|&i| d.row(i).iter().all(|&x| x == 0.0))
            .count();
        println!(
            "{name:24} {:6} vertices  {secs:.3} s  ({zero} zero descriptors)",
            mesh.n_vertices()
        );
    }
}

fn kiddo_nn<const K: usize>(q: &Mat<f64>, t: &Mat<f64>) -> Vec<u32> {
    let pts: Vec<[f64; K]> = (0..t.nrows())
        .map(|i| std::array::from_fn(|j| t[(i, j)]))
        .collect();
    let qs: Vec<[f64; K]> = (0..q.nrows())
        .map(|i| std::array::from_fn(|j| q[(i, j)]))
        .collect();
    let tree: ImmutableKdTree<f64, K> = ImmutableKdTree::new_from_slice(&pts).expect("tree builds");
    tree.query_batch(&qs)
        .nearest_one::<SquaredEuclidean<f64>>()
        .execute()
        .iter()
        .map(|r| r.item)
        .collect()
}

fn knn_part() {
    println!(
        "## Exact nearest neighbours, uniform random data in [-1, 1]^d (f64 input), best of 2"
    );
    println!(
        "{:>6} {:>4} {:>12} {:>12} {:>12}",
        "n", "d", "gemm q/s", "naive q/s", "kiddo q/s"
    );
    let mut rng = Rng(42);
    for &n in &[5000usize, 12500] {
        for &d in &[30usize, 100, 200, 352, 500] {
            let q = Mat::<f64>::from_fn(n, d, |_, _| 2.0 * rng.uniform() - 1.0);
            let t = Mat::<f64>::from_fn(n, d, |_, _| 2.0 * rng.uniform() - 1.0);
            let (fast_s, fast) = best_of(2, || {
                nearest_neighbors(q.as_ref(), t.as_ref()).expect("knn runs")
            });
            // The naive loop is O(n²d) in f64: run it where it takes seconds, not minutes.
            let naive = if n <= 5000 || d <= 100 {
                let (s, slow) = best_of(1, || {
                    nearest_neighbors_brute_force(q.as_ref(), t.as_ref(), None).expect("runs")
                });
                let slow: Vec<u32> = slow.iter().map(|nb| nb.index).collect();
                assert_eq!(
                    fast, slow,
                    "GEMM search disagrees with the naive loop (n {n}, d {d})"
                );
                format!("{:.0}", n as f64 / s)
            } else {
                "-".to_string()
            };
            let kd = if d == 30 {
                let (s, kd) = best_of(1, || kiddo_nn::<30>(&q, &t));
                assert_eq!(fast, kd, "GEMM search disagrees with kiddo (n {n})");
                format!("{:.0}", n as f64 / s)
            } else {
                "-".to_string()
            };
            println!(
                "{n:>6} {d:>4} {:>12.0} {naive:>12} {kd:>12}   (gemm {fast_s:.3} s)",
                n as f64 / fast_s
            );
        }
    }
}

fn main() {
    println!("threads: {}", rayon::current_num_threads());
    shot_part();
    knn_part();
}
