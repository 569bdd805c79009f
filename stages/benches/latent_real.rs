//! The latent-basis solver on a real collection's functional maps (issue 18): how many LOBPCG
//! iterations and seconds each tolerance costs, and how much the point maps it gives move.
//!
//! `cargo bench -p cycomatch-stages --bench latent_real -- --fmaps DIR [--eigenbases DIR]
//! [--k K] [--guard G] [--max-iterations N] [--compare E] [--dense] [--trace-every T]
//! [--objective O]… tolerance…` (every tolerance with every objective tolerance `O`; default the
//! solver's).
//!
//! * `--fmaps DIR`: the `*.fmap.npy` files `cycomatch export --what fmaps --format npy --method
//!   refined` writes (`{source}-to-{target}.fmap.npy`); shapes are numbered in name order and the
//!   edges taken in name order.
//! * `--eigenbases DIR`: the `{shape}.evecs.npy` files of `cycomatch export --what eigenbases`.
//!   With it, the point maps of the first `--compare` edges (default 40) are computed from each
//!   tolerance's latent bases and compared with those of the tightest tolerance (and of the dense
//!   solver with `--dense`): the fraction of vertices whose image differs.
//!
//! `--time-pointmaps`: also times every edge's point map from the first solve's bases, one search
//! per edge against `cycles::latent_pointmaps` (an edge and its reverse from one two-way search),
//! and checks that the two give the same maps.
//!
//! Every tolerance is solved from the same start, loosest first; the residual history of each is
//! printed every 10 iterations, and with `--trace-every T` every T-th iteration's residual,
//! objective and last Ritz values go to stderr as it runs.

use cycomatch_stages::cycles::latent_lobpcg::{
    block_size, lobpcg_observed, start_block, LatentOperator, Preconditioner, Progress,
};
use cycomatch_stages::cycles::{
    latent_bases_with, latent_pointmaps, IterativeParams, LatentBases, LatentSolver, ShapeGraph,
};
use cycomatch_stages::knn;
use faer::{Mat, MatRef};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn read_npy(path: &Path) -> (Vec<usize>, Vec<f64>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().iter().map(|&s| s as usize).collect();
    (shape, npy.into_vec().unwrap())
}

/// The leading `k × k` block of a row-major `rows × cols` matrix.
fn leading(shape: &[usize], data: &[f64], k: usize) -> Mat<f64> {
    let cols = shape[1];
    Mat::from_fn(k, k, |r, c| data[r * cols + c])
}

/// The collection behind `dir`: shape names, graph, maps (leading `k × k` blocks).
fn load_fmaps(dir: &Path, k: usize) -> (Vec<String>, ShapeGraph, Vec<Mat<f64>>) {
    let mut files: Vec<(String, String, PathBuf)> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|entry| {
            let path = entry.ok()?.path();
            let stem = path.file_name()?.to_str()?.strip_suffix(".fmap.npy")?;
            let (s, t) = stem.split_once("-to-")?;
            Some((s.to_string(), t.to_string(), path.clone()))
        })
        .collect();
    files.sort();
    let mut names: BTreeMap<String, usize> = BTreeMap::new();
    for (s, t, _) in &files {
        names.insert(s.clone(), 0);
        names.insert(t.clone(), 0);
    }
    for (i, v) in names.values_mut().enumerate() {
        *v = i;
    }
    let edges = files.iter().map(|(s, t, _)| (names[s], names[t])).collect();
    let maps = files
        .iter()
        .map(|(_, _, p)| {
            let (shape, data) = read_npy(p);
            leading(&shape, &data, k)
        })
        .collect();
    let graph = ShapeGraph::new(names.len(), edges).unwrap();
    (names.into_keys().collect(), graph, maps)
}

/// Each shape's first `k` eigenvectors (row-major `n × K` in the file).
fn load_bases(dir: &Path, names: &[String], k: usize) -> Vec<Mat<f64>> {
    names
        .iter()
        .map(|s| {
            let (shape, data) = read_npy(&dir.join(format!("{s}.evecs.npy")));
            let cols = shape[1];
            Mat::from_fn(shape[0], k, |r, c| data[r * cols + c])
        })
        .collect()
}

/// The point maps of the first `count` edges read off `latent`'s embeddings.
fn point_maps(
    graph: &ShapeGraph,
    phi: &[Mat<f64>],
    latent: &LatentBases,
    count: usize,
) -> Vec<Vec<u32>> {
    let embed: Vec<Mat<f64>> = phi.iter().zip(&latent.bases).map(|(p, y)| p * y).collect();
    graph
        .edges()
        .iter()
        .take(count)
        .map(|&(i, j)| knn::nearest_neighbors(embed[i].as_ref(), embed[j].as_ref()).unwrap())
        .collect()
}

fn differing(a: &[Vec<u32>], b: &[Vec<u32>]) -> f64 {
    let (mut diff, mut total) = (0usize, 0usize);
    for (x, y) in a.iter().zip(b) {
        diff += x.iter().zip(y).filter(|(p, q)| p != q).count();
        total += x.len();
    }
    diff as f64 / total.max(1) as f64
}

fn main() {
    let mut args = std::env::args().skip(1);
    let (mut fmaps, mut eigen) = (None, None);
    let (mut k, mut compare, mut dense) = (200usize, 40usize, false);
    let mut trace_every = 0usize;
    let mut time_pointmaps = false;
    let mut objectives: Vec<f64> = Vec::new();
    let mut params = IterativeParams::default();
    let mut tolerances = Vec::new();
    while let Some(a) = args.next() {
        match a.as_str() {
            "--fmaps" => fmaps = args.next().map(PathBuf::from),
            "--eigenbases" => eigen = args.next().map(PathBuf::from),
            "--k" => k = args.next().unwrap().parse().unwrap(),
            "--guard" => params.guard = args.next().unwrap().parse().unwrap(),
            "--max-iterations" => params.max_iterations = args.next().unwrap().parse().unwrap(),
            "--objective" => objectives.push(args.next().unwrap().parse::<f64>().unwrap()),
            "--compare" => compare = args.next().unwrap().parse().unwrap(),
            "--dense" => dense = true,
            "--time-pointmaps" => time_pointmaps = true,
            "--trace-every" => trace_every = args.next().unwrap().parse().unwrap(),
            "--bench" => {}
            _ => tolerances.push(a.parse::<f64>().expect("tolerances")),
        }
    }
    let Some(fmaps) = fmaps else {
        eprintln!("latent_real: --fmaps DIR is required (see the file's documentation)");
        return;
    };
    if tolerances.is_empty() {
        tolerances = vec![1e-6, 1e-9];
    }
    tolerances.sort_by(|a, b| b.partial_cmp(a).unwrap());
    let t = Instant::now();
    let (names, graph, maps) = load_fmaps(&fmaps, k);
    let phi = eigen.map(|d| load_bases(&d, &names, k));
    let refs: Vec<MatRef<'_, f64>> = maps.iter().map(|c| c.as_ref()).collect();
    println!(
        "{} shapes, {} directed edges, k = m = {k}, guard {}, {} rayon threads (loaded in {:.1} s)",
        graph.n(),
        graph.edges().len(),
        params.guard,
        rayon::current_num_threads(),
        t.elapsed().as_secs_f64()
    );
    let op = LatentOperator::new(&graph, &refs, k, None);
    let pre = Preconditioner::new(params.preconditioner, &op, &graph, &refs, None).unwrap();
    let b = block_size(k, params.guard);
    let mut results = Vec::new();
    if objectives.is_empty() {
        objectives.push(params.objective_tolerance);
    }
    objectives.sort_by(|a, b| b.partial_cmp(a).unwrap());
    let settings: Vec<(f64, f64)> = tolerances
        .iter()
        .flat_map(|&t| objectives.iter().map(move |&o| (t, o)))
        .collect();
    println!("| tolerance | objective tolerance | iterations | stalled | residual | seconds | s / iteration | λ_1 | λ_m | Σλ |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for &(tol, obj) in &settings {
        let p = IterativeParams {
            tolerance: tol,
            objective_tolerance: obj,
            ..params
        };
        let t = Instant::now();
        let start = start_block(&graph, &refs, k, b);
        let every = trace_every;
        let mut observe = |q: &Progress| {
            if every > 0 && q.iteration.is_multiple_of(every) {
                eprintln!(
                    "  it {:4}  residual {:.2e}  Σθ {:.12e}  θ_m {:.6e}  θ_b {:.6e}  active {}",
                    q.iteration, q.residual, q.objective, q.last_wanted, q.last_guard, q.active
                );
            }
        };
        match lobpcg_observed(&op, &pre, start, k, &p, &mut observe) {
            Ok(eig) => {
                let secs = t.elapsed().as_secs_f64();
                println!(
                    "| {tol:.0e} | {obj:.0e} | {} | {} | {:.1e} | {secs:.1} | {:.2} | {:.6e} | {:.6e} | {:.9e} |",
                    eig.iterations,
                    eig.stalled,
                    eig.residual,
                    secs / eig.iterations.max(1) as f64,
                    eig.values[0],
                    eig.values[k - 1],
                    eig.values.iter().sum::<f64>()
                );
                let h: Vec<String> = eig
                    .history
                    .iter()
                    .step_by(10)
                    .map(|r| format!("{r:.1e}"))
                    .collect();
                println!("  residual every 10 iterations: {}", h.join(" "));
                let scale = (graph.n() as f64).sqrt();
                results.push((
                    (tol, obj),
                    LatentBases {
                        bases: eig.vectors.iter().map(|v| v * faer::Scale(scale)).collect(),
                        eigenvalues: eig.values,
                        iterations: eig.iterations,
                    },
                ));
            }
            Err(e) => println!(
                "| {tol:.0e} | {obj:.0e} | failed after {:.1} s: {e} | | | | | | | |",
                t.elapsed().as_secs_f64()
            ),
        }
    }
    let Some(phi) = phi else { return };
    let mut reference = results
        .last()
        .map(|(_, l)| point_maps(&graph, &phi, l, compare));
    if dense {
        let t = Instant::now();
        let l = latent_bases_with(&graph, &refs, k, k, None, LatentSolver::Dense).unwrap();
        println!(
            "dense: {:.1} s, λ_m {:.6e}, Σλ {:.9e}",
            t.elapsed().as_secs_f64(),
            l.eigenvalues[k - 1],
            l.eigenvalues.iter().sum::<f64>()
        );
        reference = Some(point_maps(&graph, &phi, &l, compare));
    }
    if let (true, Some((_, l))) = (time_pointmaps, results.first()) {
        time_all_pointmaps(&graph, &phi, l);
    }
    let reference = reference.expect("at least one solve");
    for ((tol, obj), l) in &results {
        let maps = point_maps(&graph, &phi, l, compare);
        println!(
            "tolerance {tol:.0e}, objective tolerance {obj:.0e}: {:.4} % of the vertices of the first {compare} edges map elsewhere than with the reference",
            100.0 * differing(&maps, &reference)
        );
    }
}

/// Every edge's point map from `latent`'s embeddings, one search per edge and then two-way
/// (`latent_pointmaps`): seconds of each, and a check that they agree.
fn time_all_pointmaps(graph: &ShapeGraph, phi: &[Mat<f64>], latent: &LatentBases) {
    let embed: Vec<Mat<f64>> = phi.iter().zip(&latent.bases).map(|(p, y)| p * y).collect();
    let t = Instant::now();
    let one_way: Vec<Vec<u32>> = graph
        .edges()
        .iter()
        .map(|&(i, j)| knn::nearest_neighbors(embed[i].as_ref(), embed[j].as_ref()).unwrap())
        .collect();
    let one_way_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let two_way = latent_pointmaps(graph, &embed).unwrap();
    let two_way_s = t.elapsed().as_secs_f64();
    assert_eq!(
        one_way, two_way,
        "the two-way search must give the one-way maps"
    );
    println!(
        "point maps of all {} edges ({} dimensions): one search per edge {one_way_s:.1} s, \
         two-way (latent_pointmaps) {two_way_s:.1} s, ratio {:.2}; identical maps",
        graph.edges().len(),
        embed[0].ncols(),
        two_way_s / one_way_s
    );
}
