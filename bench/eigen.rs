//! Benchmark of the `eigenbasis` stage on real meshes, k = 200 and 500, against SciPy's
//! shift-invert `eigsh` on the very same matrices (bench/peer_eigsh.py).
//!
//! Run: `cargo bench --bench eigen` (all rayon threads), or
//! `cargo bench --bench eigen -- --threads 1 --k 200,500 --block-size 8 --export target/eigen_mats SHAPE ...`
//! with SHAPE paths relative to `../shared/data`. `--export DIR` writes, per shape, W (CSC
//! arrays), the mass, σ and this solver's eigenvalues, for the peer:
//! `PY=$(bench/venv.sh); "$PY" bench/peer_eigsh.py target/eigen_mats`.
//! The time is the whole `eigenbasis()` call: Laplacian assembly, factorisations, Lanczos,
//! inertia check, Rayleigh quotients and residuals; wall and CPU seconds (all threads).

use cycomatch::io::read_mesh;
use cycomatch_stages::cotangent_laplacian;
use cycomatch_stages::eigen::{eigenbasis_with_stats, EigenParams};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

const DEFAULT_SHAPES: [&str; 3] = [
    "FAUST_r/off/tr_reg_000.off",
    "FAUST_orig/off/tr_reg_000.off",
    "SCAPE_orig/off/mesh000.off",
];

/// CPU seconds (user + system, all threads) of this process so far, from /proc/self/stat
/// (in USER_HZ = 100 ticks, a fixed Linux ABI); NaN where /proc is not available. The machine
/// is shared, so CPU time is reported next to wall time: it is less affected by other load.
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name: state is field 3, utime 14, stime 15.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok());
    match (tick(11), tick(12)) {
        (Some(u), Some(s)) => (u + s) / 100.0,
        _ => f64::NAN,
    }
}

fn write_raw(path: &Path, bytes: impl Iterator<Item = [u8; 8]>) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).expect("create export file"));
    for b in bytes {
        f.write_all(&b).expect("write export file");
    }
}

fn main() {
    let mut threads = 0usize;
    let mut ks = vec![200usize, 500];
    let mut export: Option<PathBuf> = None;
    let mut block_size: Option<usize> = None;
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
            "--k" => {
                ks = args
                    .next()
                    .expect("--k K1,K2")
                    .split(',')
                    .map(|s| s.parse().expect("--k takes integers"))
                    .collect()
            }
            "--block-size" => {
                block_size = Some(
                    args.next()
                        .and_then(|t| t.parse().ok())
                        .expect("--block-size B"),
                )
            }
            "--export" => export = Some(PathBuf::from(args.next().expect("--export DIR"))),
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
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    println!("threads: {}", pool.current_num_threads());
    println!("| shape | n | k | time (s) | CPU (s) | Krylov dims | max rel. residual | λ_k |");
    println!("|---|---|---|---|---|---|---|---|");
    if let Some(dir) = &export {
        std::fs::create_dir_all(dir).expect("create export dir");
    }
    for shape in &shapes {
        let mesh = read_mesh(data.join(shape)).expect("mesh");
        let tag = shape.replace(['/', '.'], "_");
        let mut meta = serde_json::json!({ "shape": shape, "n": mesh.n_vertices() });
        for &k in &ks {
            let mut params = EigenParams {
                k,
                ..Default::default()
            };
            if let Some(b) = block_size {
                params.block_size = b;
            }
            let t = Instant::now();
            let c = cpu_seconds();
            let (basis, stats) = pool
                .install(|| eigenbasis_with_stats(&mesh, &params))
                .expect("eigenbasis");
            let secs = t.elapsed().as_secs_f64();
            let cpu = cpu_seconds() - c;
            println!(
                "| {shape} | {} | {k} | {secs:.2} | {cpu:.2} | {:?} | {:.1e} | {:.4} |",
                mesh.n_vertices(),
                stats.krylov_dims,
                stats.max_residual,
                basis.values[k - 1]
            );
            meta["sigma"] = serde_json::json!(stats.sigma);
            meta[format!("values_{k}")] = serde_json::json!(basis.values);
            meta[format!("seconds_{k}")] = serde_json::json!(secs);
            meta[format!("cpu_seconds_{k}")] = serde_json::json!(cpu);
        }
        if let Some(dir) = &export {
            let (w, mass) = cotangent_laplacian(&mesh);
            let w = w.as_ref();
            write_raw(
                &dir.join(format!("{tag}.colptr")),
                w.col_ptr().iter().map(|&x| (x as u64).to_le_bytes()),
            );
            write_raw(
                &dir.join(format!("{tag}.rowidx")),
                w.row_idx().iter().map(|&x| (x as u64).to_le_bytes()),
            );
            write_raw(
                &dir.join(format!("{tag}.val")),
                w.val().iter().map(|x| x.to_le_bytes()),
            );
            write_raw(
                &dir.join(format!("{tag}.mass")),
                mass.iter().map(|x| x.to_le_bytes()),
            );
            std::fs::write(dir.join(format!("{tag}.json")), meta.to_string()).expect("write meta");
        }
    }
}
