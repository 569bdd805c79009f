//! Benchmark of the `geodesics` stage on real meshes: the full symmetrised fast-marching
//! matrix, its peak memory against the matrix size, and the edge-Dijkstra baseline.
//!
//! Run: `cargo bench --bench geodesic` (2 threads by default), or
//! `cargo bench --bench geodesic -- --threads 2 FAUST_r/off/tr_reg_000.off ...` with paths
//! relative to `../shared/data`. `--dijkstra` also times the edge-graph baseline's matrix.
//!
//! Peak memory: before each mesh the process's peak resident set is reset (writing 5 to
//! /proc/self/clear_refs, Linux), and VmHWM is read after the matrix is done; the figure
//! printed is that peak minus the resident set before the matrix was allocated.

use cycomatch::io::read_mesh;
use cycomatch_stages::geodesic::{diameter, EdgeGraph, GeodesicSolver, Workspace};
use std::path::{Path, PathBuf};
use std::time::Instant;

const DEFAULT_SHAPES: [&str; 3] = [
    "FAUST_r/off/tr_reg_000.off",
    "FAUST_orig/off/tr_reg_000.off",
    "SCAPE_orig/off/mesh000.off",
];

fn status_kib(field: &str) -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// CPU seconds this process has used (user + system), from /proc/self/stat.
fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    // Fields 14 and 15 of stat (utime, stime, in ticks of 1/100 s) are the 12th and 13th
    // after the command name.
    let tick = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

/// Single-threaded per-source timing of `sources` evenly spaced sources: (wall, cpu) ms per source.
fn per_source(mut march: impl FnMut(u32), n: usize, sources: usize) -> (f64, f64) {
    let (t, c) = (Instant::now(), cpu_seconds());
    for k in 0..sources {
        march((k * n / sources) as u32);
    }
    let k = sources as f64;
    (
        1e3 * t.elapsed().as_secs_f64() / k,
        1e3 * (cpu_seconds() - c) / k,
    )
}

fn reset_peak() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn main() {
    let mut threads = 2usize;
    let mut dijkstra = false;
    let mut sources = 0usize;
    let mut shapes: Vec<String> = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--threads" => {
                threads = args
                    .next()
                    .and_then(|t| t.parse().ok())
                    .expect("--threads N")
            }
            "--dijkstra" => dijkstra = true,
            "--sources" => {
                sources = args
                    .next()
                    .and_then(|t| t.parse().ok())
                    .expect("--sources K")
            }
            "--bench" => {}
            s => shapes.push(s.to_string()),
        }
    }
    if shapes.is_empty() {
        shapes = DEFAULT_SHAPES.iter().map(|s| s.to_string()).collect();
    }
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if !data.is_dir() {
        println!("skipping: ../shared/data not found");
        return;
    }
    if sources > 0 {
        println!("single thread, {sources} sources per mesh: ms per source, wall / cpu");
        for shape in &shapes {
            let mesh = read_mesh(data.join(shape)).expect("mesh");
            let n = mesh.n_vertices();
            let solver = GeodesicSolver::new(&mesh);
            let graph = EdgeGraph::new(&mesh);
            let mut ws = Workspace::new(n);
            let mut out = vec![0.0; n];
            let fmm = per_source(
                |s| {
                    solver
                        .distances_from_into(&[s], &mut ws, &mut out)
                        .expect("march")
                },
                n,
                sources,
            );
            let dij = per_source(
                |s| drop(graph.distances_from(&[s]).expect("march")),
                n,
                sources,
            );
            let d0 = solver.distances_from(&[0]).expect("march");
            let mean0 = d0.iter().sum::<f64>() / n as f64;
            println!(
                "{shape} (n = {n}): fast marching {:.3} / {:.3}, edge dijkstra {:.3} / {:.3}; mean distance from vertex 0 {mean0:.5}",
                fmm.0, fmm.1, dij.0, dij.1
            );
        }
        return;
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    println!("threads: {threads}");
    println!("| shape | n | prepare (s) | matrix wall (s) | matrix cpu (s) | cpu per source (ms) | peak over base (MiB) | matrix (MiB) | diameter | dijkstra matrix wall (s) |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for shape in shapes {
        let path: PathBuf = data.join(&shape);
        let mesh = match read_mesh(&path) {
            Ok(m) => m,
            Err(e) => {
                println!("{shape}: {e}");
                continue;
            }
        };
        let n = mesh.n_vertices();
        reset_peak();
        let base = status_kib("VmRSS:").unwrap_or(0);
        let t = Instant::now();
        let solver = GeodesicSolver::new(&mesh);
        let prepare = t.elapsed().as_secs_f64();
        let mut matrix = vec![0.0f32; n * n];
        let (t, c) = (Instant::now(), cpu_seconds());
        pool.install(|| solver.distance_matrix_into(&mut matrix))
            .expect("matrix");
        let full = t.elapsed().as_secs_f64();
        let full_cpu = cpu_seconds() - c;
        let peak = status_kib("VmHWM:").unwrap_or(0);
        let diam = diameter(&matrix);
        drop(matrix);
        let dij = if dijkstra {
            let graph = EdgeGraph::new(&mesh);
            let mut m = vec![0.0f32; n * n];
            let t = Instant::now();
            pool.install(|| graph.distance_matrix_into(&mut m))
                .expect("matrix");
            format!("{:.2}", t.elapsed().as_secs_f64())
        } else {
            "-".into()
        };
        println!(
            "| {shape} | {n} | {prepare:.3} | {full:.2} | {full_cpu:.2} | {:.3} | {:.1} | {:.1} | {diam:.4} | {dij} |",
            1e3 * full_cpu / n as f64,
            peak.saturating_sub(base) as f64 / 1024.0,
            (n * n * 4) as f64 / 1048576.0,
        );
    }
}
