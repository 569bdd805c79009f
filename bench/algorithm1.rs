//! Benchmark: Algorithm 1 per edge (k = 500, all defaults) on real pairs, the stage alone.
//!
//! Run: `cargo bench --bench algorithm1 -- [--cache DIR] [--reps N] [--save DIR] [--compare DIR]
//! PAIR ...` with `PAIR = DATASET:SOURCE:TARGET`, e.g. `FAUST_r:tr_reg_000:tr_reg_001` or
//! `FAUST_orig:tr_reg_000:tr_reg_001` (meshes under `../shared/data/DATASET/off`; ground truth
//! from `corres/*.vts` where the dataset has it, else the identity).
//!
//! The per-shape inputs (eigenbasis k = 500, geodesic matrices, SHOT and the initial map) come
//! through the cache at `--cache` (default `target/a1-bench-cache`), so only the first run pays for
//! them; the timed part is `fmap::refine` itself, called directly (never a cache hit), best of
//! `--reps` (default 3) wall-clock runs. `--save DIR` writes each refined map (raw u32 LE) and
//! `--compare DIR` compares with maps saved by another build: the count of identical vertices
//! and the geodesic-error difference, so a speed-up can be checked to leave the answer alone.

use cycomatch::data::shared_data_dir;
use cycomatch::engine::edge_stages::EdgeName;
use cycomatch::engine::{Engine, ShapeInput};
use cycomatch::io::{read_mesh, read_vts};
use cycomatch::stages::eval;
use cycomatch::stages::fmap::{refine, Algorithm1Params};
use cycomatch::stages::knn;
use std::path::PathBuf;
use std::time::Instant;

struct Args {
    cache: PathBuf,
    reps: usize,
    save: Option<PathBuf>,
    compare: Option<PathBuf>,
    pairs: Vec<(String, String, String)>,
}

fn parse_args() -> Args {
    let mut a = Args {
        cache: PathBuf::from("target/a1-bench-cache"),
        reps: 3,
        save: None,
        compare: None,
        pairs: Vec::new(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(s) = it.next() {
        let mut value = |name: &str| it.next().unwrap_or_else(|| panic!("{name} needs a value"));
        match s.as_str() {
            "--cache" => a.cache = value("--cache").into(),
            "--reps" => a.reps = value("--reps").parse().expect("--reps takes an integer"),
            "--save" => a.save = Some(value("--save").into()),
            "--compare" => a.compare = Some(value("--compare").into()),
            "--bench" => {}
            p => {
                let parts: Vec<&str> = p.split(':').collect();
                assert_eq!(parts.len(), 3, "a pair is DATASET:SOURCE:TARGET, got {p}");
                a.pairs
                    .push((parts[0].into(), parts[1].into(), parts[2].into()));
            }
        }
    }
    if a.pairs.is_empty() {
        a.pairs = ["000:001", "002:007", "005:008"]
            .iter()
            .map(|p| {
                let (s, t) = p.split_once(':').expect("default pairs");
                (
                    "FAUST_r".into(),
                    format!("tr_reg_{s}"),
                    format!("tr_reg_{t}"),
                )
            })
            .collect();
    }
    a.reps = a.reps.max(1);
    a
}

/// CPU seconds (user + system) of this process so far, from `/proc/self/stat` (Linux; 0 where
/// it cannot be read). On a shared machine CPU time moves less than wall time.
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the command name (which ends with the last ')'): utime and stime are the
    // 12th and 13th of those, in clock ticks (100 per second on Linux).
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn map_bytes(map: &[u32]) -> Vec<u8> {
    map.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn main() {
    let args = parse_args();
    let Some(data) = shared_data_dir() else {
        eprintln!("algorithm1 bench: ../shared/data not found, nothing to run");
        return;
    };
    let engine = Engine::new(cycomatch_cache::Store::open(&args.cache).expect("open the cache"));
    let params = Algorithm1Params::default();
    let eigen = cycomatch::stages::eigen::EigenParams {
        k: params.k,
        ..Default::default()
    };
    println!(
        "| pair | n | refine wall s (best of {}) | CPU s (best) | k* per round | err / diameter | vs --compare \
         | searches (GEMM queries / all) | GEMM G mult-add | candidates G mult-add |",
        args.reps
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut total = 0.0;
    let mut nn_throughput = String::new();
    let mut total_cpu = 0.0;
    let mut profile = Vec::new();
    for (ds, s, t) in &args.pairs {
        let dir = data.join(ds);
        let load = |name: &str| {
            ShapeInput::new(
                name.to_string(),
                read_mesh(dir.join("off").join(format!("{name}.off"))).expect("read mesh"),
            )
        };
        let (a, b) = (load(s), load(t));
        let (na, nb) = (a.mesh.n_vertices(), b.mesh.n_vertices());
        // In input indices (files, identity), converted to the canonical ones the stages use.
        let truth_input: Vec<(u32, u32)> = {
            let (va, vb) = (
                dir.join("corres").join(format!("{s}.vts")),
                dir.join("corres").join(format!("{t}.vts")),
            );
            if va.exists() && vb.exists() {
                let (va, vb) = (
                    read_vts(&va, Some(na)).expect("vts"),
                    read_vts(&vb, Some(nb)).expect("vts"),
                );
                eval::pairs_from_template(&va, &vb)
            } else {
                (0..na.min(nb) as u32).map(|v| (v, v)).collect()
            }
        };
        let truth = a.pairs_from_input(&b, &truth_input);
        let (ea, eb) = (
            engine.eigenbasis(&a, &eigen).expect("eigenbasis"),
            engine.eigenbasis(&b, &eigen).expect("eigenbasis"),
        );
        let (ga, gb) = (
            engine
                .geodesics(&a, &Default::default())
                .expect("geodesics"),
            engine
                .geodesics(&b, &Default::default())
                .expect("geodesics"),
        );
        let (ha, hb) = (
            engine.shot(&a, &Default::default()).expect("shot"),
            engine.shot(&b, &Default::default()).expect("shot"),
        );
        let edge = EdgeName {
            source: s.clone(),
            target: t.clone(),
        };
        let init = engine
            .initial_map_shot(&edge, &ha, &hb)
            .expect("initial map");
        if nn_throughput.is_empty() {
            // The exact NN alone, once: Φ_i[:, :k] against Φ_j[:, :k] (a point map of the
            // identity functional map), best of the reps.
            let (q, p) = (
                ea.spectrum().basis(params.k).expect("k eigenfunctions"),
                eb.spectrum().basis(params.k).expect("k eigenfunctions"),
            );
            let mut secs = f64::INFINITY;
            for _ in 0..args.reps {
                let started = Instant::now();
                knn::nearest_neighbors(q, p).expect("nn");
                secs = secs.min(started.elapsed().as_secs_f64());
            }
            let work = (q.nrows() * p.nrows() * params.k) as f64;
            nn_throughput = format!(
                "exact NN {} × {} × {} (queries × points × dims, {s} → {t}): {secs:.3} s, {:.2e} per second",
                q.nrows(),
                p.nrows(),
                params.k,
                work / secs
            );
        }
        let mut best = f64::INFINITY;
        let mut best_cpu = f64::INFINITY;
        let mut report = None;
        let mut phases = cycomatch::stages::fmap::algorithm1::PhaseSeconds::default();
        for _ in 0..args.reps {
            let started = Instant::now();
            let cpu = cpu_seconds();
            let r = refine(
                &ea.spectrum(),
                &eb.spectrum(),
                ga.matrix(),
                gb.matrix(),
                init.map(),
                &params,
            )
            .expect("refine");
            let elapsed = started.elapsed().as_secs_f64();
            best_cpu = best_cpu.min(cpu_seconds() - cpu);
            if elapsed < best {
                best = elapsed;
                phases = r.seconds.clone();
            }
            if let Some(prev) = &report {
                let prev: &cycomatch::stages::fmap::RefineReport = prev;
                assert_eq!(prev.map, r.map, "refine is deterministic");
            }
            report = Some(r);
        }
        total += best;
        total_cpu += best_cpu;
        let r = report.expect("reps >= 1");
        let error = |map: &[u32]| {
            eval::geodesic_error(
                map,
                &truth,
                na,
                gb.matrix(),
                gb.diameter,
                b.mesh.total_area(),
            )
            .expect("geodesic error")
            .mean_error_diameter
        };
        let err = error(&r.map);
        let file = format!("{ds}__{s}__{t}.map");
        // Saved and compared in the input numbering, so that builds before and after the
        // canonical numbering compare.
        let input_map = a.map_to_input(&b, &r.map);
        if let Some(dir) = &args.save {
            std::fs::create_dir_all(dir).expect("create --save folder");
            std::fs::write(dir.join(&file), map_bytes(&input_map)).expect("write map");
        }
        let versus = match &args.compare {
            None => "-".to_string(),
            Some(dir) => match std::fs::read(dir.join(&file)) {
                Err(e) => format!("no map to compare ({}: {e})", dir.join(&file).display()),
                Ok(bytes) => {
                    let other: Vec<u32> = bytes
                        .chunks_exact(4)
                        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                        .collect();
                    let same = other.iter().zip(&input_map).filter(|(x, y)| x == y).count();
                    let other = a.map_from_input(&b, &other);
                    format!("{same}/{na} identical, Δerr {:+.2e}", err - error(&other))
                }
            },
        };
        let dims: Vec<String> = r
            .iterations
            .iter()
            .map(|it| format!("{} ({} lm)", it.dimension, it.landmarks))
            .collect();
        let w = r.search_work;
        println!(
            "| {ds} {s} → {t} | {na} | {best:.2} | {best_cpu:.2} | {} | {err:.5} | {versus} | {} ({} / {}) | {:.1} | {:.2} |",
            dims.join(", "),
            w.calls,
            w.gemm_queries,
            w.calls * na,
            w.gemm_madds / 1e9,
            w.candidate_madds / 1e9,
        );
        profile.push(format!(
            "| {s} → {t} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} |",
            phases.distortion,
            phases.landmark_maps,
            phases.rematch,
            phases.wavelet_setup,
            phases.wavelet_fit,
            phases.wavelet_nn,
            phases.blend_nn,
            phases.total()
        ));
    }
    println!("\nPhase split of the best run, seconds:\n");
    println!("| pair | distortion | landmark maps | re-match NN | wavelet setup | wavelet fit | wavelet NN | blend NN | total |");
    println!("|---|---|---|---|---|---|---|---|---|");
    profile.iter().for_each(|l| println!("{l}"));
    println!("total refine time {total:.2} s wall, {total_cpu:.2} s CPU");
    println!("{nn_throughput}");
}
