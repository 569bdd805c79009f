//! The searches against the naive loop: random data in 0–500 dimensions, near-ties f32 cannot
//! resolve, duplicates, masks, coordinates out of the bf16 filter's range, and the errors.

use faer::{Mat, MatRef};

use super::*;

/// SplitMix64: a tiny deterministic generator, so the tests need no `rand`.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn random(rng: &mut Rng, rows: usize, cols: usize) -> Mat<f64> {
    Mat::from_fn(rows, cols, |_, _| rng.uniform() * 2.0 - 1.0)
}

/// The fast search with either filter (the bf16 one where the machine has AMX) equals
/// the brute force.
fn check<T: KnnScalar>(q: MatRef<'_, T>, t: MatRef<'_, T>) {
    let fast = nearest_neighbors_with_distances(q, t).unwrap();
    let slow = nearest_neighbors_brute_force(q, t, None).unwrap();
    assert_eq!(fast, slow);
    assert_eq!(search_with(q, t, None, FilterKind::F32).unwrap(), slow);
    assert_eq!(
        nearest_neighbors(q, t).unwrap(),
        slow.iter().map(|nb| nb.index).collect::<Vec<_>>()
    );
    check_both_ways(q, t, &slow);
}

/// The two-way search (one GEMM for both directions, forced even where AMX would take two bf16
/// searches, and the public one) equals the brute force each way, distances included.
fn check_both_ways<T: KnnScalar>(q: MatRef<'_, T>, t: MatRef<'_, T>, slow: &[Neighbor]) {
    if q.nrows() == 0 {
        return;
    }
    let back = nearest_neighbors_brute_force(t, q, None).unwrap();
    let (forward, reverse) = search_both_ways(q, t, FilterKind::F32).unwrap();
    assert_eq!(forward, slow, "query → target");
    assert_eq!(reverse, back, "target → query");
    let index = |nbs: &[Neighbor]| nbs.iter().map(|nb| nb.index).collect::<Vec<_>>();
    assert_eq!(
        nearest_neighbors_both_ways(q, t).unwrap(),
        (index(slow), index(&back))
    );
}

#[test]
fn equals_brute_force_on_random_data() {
    let mut rng = Rng(1);
    for &(m, n, d) in &[
        (4, 6, 0),
        (1, 1, 3),
        (7, 300, 50),
        (300, 7, 50),
        (257, 513, 100),
        (130, 400, 352),
        (200, 300, 500),
    ] {
        let q = random(&mut rng, m, d);
        let t = random(&mut rng, n, d);
        check(q.as_ref(), t.as_ref());
        let q32 = Mat::<f32>::from_fn(m, d, |i, j| q[(i, j)] as f32);
        let t32 = Mat::<f32>::from_fn(n, d, |i, j| t[(i, j)] as f32);
        check(q32.as_ref(), t32.as_ref());
    }
}

/// Near-ties that f32 cannot resolve: targets that differ from each other by 1e-9, queries
/// that are targets plus 1e-9 noise, duplicated targets (the smallest index must win), and
/// large common offsets (cancellation in ‖q‖² − 2q·t + ‖t‖²).
#[test]
fn resolves_near_ties_and_duplicates_exactly() {
    let mut rng = Rng(2);
    let (n, d) = (400, 64);
    let base = random(&mut rng, 40, d);
    let t = Mat::<f64>::from_fn(n, d, |i, j| {
        100.0 + base[(i % 40, j)] + 1e-9 * (i / 40) as f64 * (j % 3) as f64
    });
    let q = Mat::<f64>::from_fn(300, d, |i, j| {
        t[((i * 7) % n, j)] + 1e-9 * (rng.uniform() - 0.5)
    });
    check(q.as_ref(), t.as_ref());
    // The test is only meaningful if f32 alone gets some of these wrong: check it does.
    let exact = nearest_neighbors(q.as_ref(), t.as_ref()).unwrap();
    let f32_argmin = |i: usize| {
        let d2 = |k: usize| {
            (0..d)
                .map(|j| (q[(i, j)] as f32 - t[(k, j)] as f32).powi(2))
                .sum::<f32>()
        };
        (0..n).min_by(|&a, &b| d2(a).total_cmp(&d2(b))).unwrap() as u32
    };
    let wrong = (0..q.nrows())
        .filter(|&i| f32_argmin(i) != exact[i])
        .count();
    assert!(
        wrong > 0,
        "f32 arithmetic alone resolved every near-tie: the test is too easy"
    );
    // Exact duplicates: every target appears 3 times; the first copy must be returned.
    let t = Mat::<f64>::from_fn(90, d, |i, j| base[(i % 30, j)]);
    let q = Mat::<f64>::from_fn(30, d, |i, j| base[(i, j)]);
    let nn = nearest_neighbors(q.as_ref(), t.as_ref()).unwrap();
    assert_eq!(nn, (0..30).collect::<Vec<u32>>());
    check(q.as_ref(), t.as_ref());
    // Duplicated queries in different blocks of the two-way search (600 queries are at least
    // three blocks): each target's nearest query must be the first copy.
    let many = random(&mut rng, 200, d);
    let q = Mat::<f64>::from_fn(600, d, |i, j| many[(i % 200, j)]);
    let t = Mat::<f64>::from_fn(150, d, |i, j| many[(i, j)] + 1e-3 * (rng.uniform() - 0.5));
    let (_, reverse) = nearest_neighbors_both_ways(q.as_ref(), t.as_ref()).unwrap();
    assert_eq!(reverse, (0..150).collect::<Vec<u32>>());
    check(q.as_ref(), t.as_ref());
}

#[test]
fn dimension_one_and_integer_ties() {
    // Points on a line at integers; the query 2.5 is equidistant from 2 and 3: 2 wins.
    let t = Mat::<f64>::from_fn(6, 1, |i, _| [5.0, 3.0, 2.0, 0.0, 4.0, 1.0][i]);
    let q = Mat::<f64>::from_fn(4, 1, |i, _| [2.5, -7.0, 4.4, 0.5][i]);
    let nn = nearest_neighbors(q.as_ref(), t.as_ref()).unwrap();
    assert_eq!(nn, vec![1, 3, 4, 3]); // 2.5 → 3.0 (row 1) ties with 2.0 (row 2): row 1 first
    check(q.as_ref(), t.as_ref());
}

/// Coordinates beyond the bf16 filter's range (queries, then targets) take the f32 one,
/// with the same exact answers.
#[test]
fn large_coordinates_take_the_f32_filter() {
    let mut rng = Rng(4);
    let (m, n, d) = (70, 90, 40);
    let t = random(&mut rng, n, d);
    let mut q = random(&mut rng, m, d);
    for j in 0..d {
        q[(m - 1, j)] *= 1e16;
    }
    check(q.as_ref(), t.as_ref());
    let t_far = Mat::<f64>::from_fn(n, d, |i, j| t[(i, j)] * if i == 3 { 1e16 } else { 1.0 });
    check(q.as_ref(), t_far.as_ref());
}

#[test]
fn masked_search_uses_only_allowed_targets() {
    let mut rng = Rng(3);
    let (m, n, d) = (150, 500, 30);
    let q = random(&mut rng, m, d);
    let t = random(&mut rng, n, d);
    let allowed: Vec<bool> = (0..n).map(|_| rng.uniform() < 0.3).collect();
    let fast = nearest_neighbors_masked(q.as_ref(), t.as_ref(), &allowed).unwrap();
    let slow = nearest_neighbors_brute_force(q.as_ref(), t.as_ref(), Some(&allowed)).unwrap();
    assert_eq!(fast, slow);
    assert!(fast.iter().all(|nb| allowed[nb.index as usize]));
    // A query equal to a forbidden target must not get it.
    let forbidden = allowed.iter().position(|&a| !a).unwrap();
    let q1 = Mat::<f64>::from_fn(1, d, |_, j| t[(forbidden, j)]);
    let nb = nearest_neighbors_masked(q1.as_ref(), t.as_ref(), &allowed).unwrap()[0];
    assert_ne!(nb.index as usize, forbidden);
    assert!(nb.squared_distance > 0.0);
}

#[test]
fn errors_name_the_problem() {
    let q = Mat::<f64>::zeros(3, 4);
    let t = Mat::<f64>::zeros(5, 4);
    let e = nearest_neighbors_masked(q.as_ref(), t.as_ref(), &[false; 5]).unwrap_err();
    assert_eq!(e, KnnError::EmptyMask { n_targets: 5 });
    assert!(e.to_string().contains("allowed"), "{e}");
    let e = nearest_neighbors_masked(q.as_ref(), t.as_ref(), &[true; 4]).unwrap_err();
    assert_eq!(
        e,
        KnnError::MaskLength {
            mask_len: 4,
            n_targets: 5
        }
    );
    let e = nearest_neighbors(q.as_ref(), Mat::<f64>::zeros(5, 3).as_ref()).unwrap_err();
    assert_eq!(
        e,
        KnnError::DimensionMismatch {
            query_dim: 4,
            target_dim: 3
        }
    );
    let e = nearest_neighbors(q.as_ref(), Mat::<f64>::zeros(0, 4).as_ref()).unwrap_err();
    assert_eq!(e, KnnError::NoTargets);
    let mut bad = Mat::<f64>::zeros(5, 4);
    bad[(2, 1)] = f64::NAN;
    let e = nearest_neighbors(q.as_ref(), bad.as_ref()).unwrap_err();
    assert_eq!(
        e,
        KnnError::NonFinite {
            which: "target",
            row: 2
        }
    );
    // Both ways, each set must be searchable: no queries is then an empty target set.
    let e = nearest_neighbors_both_ways(Mat::<f64>::zeros(0, 4).as_ref(), t.as_ref()).unwrap_err();
    assert_eq!(e, KnnError::NoTargets);
    let e = nearest_neighbors_both_ways(bad.as_ref(), t.as_ref()).unwrap_err();
    assert_eq!(
        e,
        KnnError::NonFinite {
            which: "query",
            row: 2
        }
    );
    // No queries is not an error: no answers.
    assert!(
        nearest_neighbors(Mat::<f64>::zeros(0, 4).as_ref(), t.as_ref())
            .unwrap()
            .is_empty()
    );
}
