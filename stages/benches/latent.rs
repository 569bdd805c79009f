//! Time and peak memory of the latent-basis step alone (`cycles::latent_bases_with`), dense vs
//! iterative, on synthetic collections with kNN-like graphs (issue 18).
//!
//! `cargo bench -p cycomatch-stages --bench latent -- [--dense-max N] [--k K] [--noise S]
//! [--guard G] [--jacobi] [--trace] n…` (`--jacobi`: the block-Jacobi preconditioner; `--trace`:
//! the LOBPCG residual history of each size instead of the table).
//!
//! Each shape is a random point in the unit cube joined to its 5 nearest others and back (about
//! 6–7 neighbours each, like the shape-DNA kNN graph of FAUST_r); the maps are `C_ij = R_i R_jᵀ`
//! plus Gaussian noise, `m = k` (the default `latent_ratio = 1`). Peak memory is the growth of the
//! process's peak resident set during the call (Linux: `/proc/self/clear_refs`, `VmHWM`). The
//! dense solver runs only for `n ≤ --dense-max` (default 40).

use cycomatch_stages::cycles::latent_lobpcg::{
    block_size, lobpcg, start_block, LatentOperator, Preconditioner,
};
use cycomatch_stages::cycles::PreconditionerKind;
use cycomatch_stages::cycles::{latent_bases_with, IterativeParams, LatentSolver, ShapeGraph};
use cycomatch_stages::synth::SplitMix64;
use faer::{Mat, MatRef};
use std::time::Instant;

fn normal(rng: &mut SplitMix64) -> f64 {
    let u1 = rng.uniform().max(1e-300);
    let u2 = rng.uniform();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn status_kib(field: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Reset the peak RSS to the current RSS; returns the current RSS (KiB).
fn reset_peak() -> Option<u64> {
    std::fs::write("/proc/self/clear_refs", "5").ok()?;
    status_kib("VmRSS:")
}

fn collection(n: usize, k: usize, noise: f64, seed: u64) -> (ShapeGraph, Vec<Mat<f64>>) {
    let mut rng = SplitMix64::new(seed);
    let p: Vec<[f64; 3]> = (0..n)
        .map(|_| [rng.uniform(), rng.uniform(), rng.uniform()])
        .collect();
    let d: Vec<f64> = (0..n * n)
        .map(|x| {
            let (a, b) = (p[x / n], p[x % n]);
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .collect();
    let graph = ShapeGraph::k_nearest(&d, n, 5).unwrap();
    let r: Vec<Mat<f64>> = (0..n)
        .map(|_| Mat::from_fn(k, k, |_, _| normal(&mut rng)).qr().compute_Q())
        .collect();
    let maps = graph
        .edges()
        .iter()
        .map(|&(i, j)| {
            let mut c = Mat::from_fn(k, k, |_, _| noise * normal(&mut rng));
            faer::linalg::matmul::matmul(
                &mut c,
                faer::Accum::Add,
                &r[i],
                r[j].transpose(),
                1.0,
                faer::Par::Seq,
            );
            c
        })
        .collect();
    (graph, maps)
}

fn main() {
    let mut args = std::env::args().skip(1).peekable();
    let (mut dense_max, mut k, mut noise) = (40usize, 200usize, 0.01f64);
    let mut iterative = IterativeParams::default();
    let mut trace = false;
    let mut sizes = Vec::new();
    while let Some(a) = args.next() {
        match a.as_str() {
            "--dense-max" => dense_max = args.next().unwrap().parse().unwrap(),
            "--k" => k = args.next().unwrap().parse().unwrap(),
            "--noise" => noise = args.next().unwrap().parse().unwrap(),
            "--guard" => iterative.guard = args.next().unwrap().parse().unwrap(),
            "--trace" => trace = true,
            "--jacobi" => iterative.preconditioner = PreconditionerKind::BlockJacobi,
            "--bench" => {}
            _ => sizes.push(a.parse::<usize>().expect("shape counts")),
        }
    }
    if sizes.is_empty() {
        sizes = vec![10, 20];
    }
    println!(
        "k = m = {k}, noise {noise}, {} rayon threads",
        rayon::current_num_threads()
    );
    println!("| n | directed edges | nk | solver | time | iterations | peak memory | λ_1 … λ_m |");
    println!("|---|---|---|---|---|---|---|---|");
    for &n in &sizes {
        let (graph, maps) = collection(n, k, noise, 42 + n as u64);
        let refs: Vec<MatRef<'_, f64>> = maps.iter().map(|c| c.as_ref()).collect();
        let mut solvers = vec![("iterative", LatentSolver::Iterative(iterative))];
        if n <= dense_max {
            solvers.insert(0, ("dense", LatentSolver::Dense));
        }
        if trace {
            let op = LatentOperator::new(&graph, &refs, k, None);
            let start = start_block(&graph, &refs, k, block_size(k, iterative.guard));
            let pre =
                Preconditioner::new(iterative.preconditioner, &op, &graph, &refs, None).unwrap();
            let t = Instant::now();
            let eig = lobpcg(&op, &pre, start, k, &iterative).unwrap();
            println!(
                "n = {n}: {} iterations, {:.1} s",
                eig.iterations,
                t.elapsed().as_secs_f64()
            );
            let h: Vec<String> = eig
                .history
                .iter()
                .step_by(5)
                .map(|r| format!("{r:.1e}"))
                .collect();
            println!("n = {n}: residual every 5 iterations: {}", h.join(" "));
            continue;
        }
        let mut first: Option<Vec<f64>> = None;
        for (name, solver) in solvers {
            let before = reset_peak();
            let t = Instant::now();
            let l = latent_bases_with(&graph, &refs, k, k, None, solver).unwrap();
            let secs = t.elapsed().as_secs_f64();
            let peak = status_kib("VmHWM:");
            let mem = match (before, peak) {
                (Some(b), Some(p)) => format!("{:.0} MiB", p.saturating_sub(b) as f64 / 1024.0),
                _ => "n/a".to_string(),
            };
            let ev = &l.eigenvalues;
            let agree = match &first {
                Some(d) => {
                    let diff = d
                        .iter()
                        .zip(ev)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                    format!(" (max |Δλ| vs dense {diff:.1e})")
                }
                None => String::new(),
            };
            println!(
                "| {n} | {} | {} | {name} | {secs:.2} s | {} | {mem} | {:.4e} … {:.4e}{agree} |",
                graph.edges().len(),
                n * k,
                l.iterations,
                ev[0],
                ev[ev.len() - 1],
            );
            if first.is_none() && name == "dense" {
                first = Some(ev.clone());
            }
        }
    }
}
