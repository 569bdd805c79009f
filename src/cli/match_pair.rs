//! `cycomatch match A B`: one pair end to end, through the cache.

use crate::engine::artifacts::ShotArtifact;
use crate::engine::edge_stages::EdgeName;
use crate::engine::{Engine, EngineError, MapArtifact, ShapeInput};
use crate::io;
use crate::stages::eval;
use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Match mesh A to mesh B: one vertex of B for each vertex of A. Computes the \
eigenbasis, geodesic distances and SHOT descriptors of both shapes, an initial map, and refines it \
(Algorithm 1 of CyCoMatch by default), all through the cache, so a rerun with other refinement \
parameters reuses the per-shape work. With ground truth it prints the mean geodesic error, \
normalised by B's geodesic diameter and by the square root of B's area.\n\n\
Examples:\n  cycomatch match a.off b.off --gt identity\n  cycomatch match a.off b.off --gt-vts a.vts b.vts --out a-to-b.map.txt\n  cycomatch match a.off b.off --refiner zoomout --set zoomout.k_end=80"
)]
pub struct Args {
    /// Source mesh A.
    pub a: PathBuf,
    /// Target mesh B.
    pub b: PathBuf,
    /// Ground truth given by vertex order: vertex i of A is vertex i of B.
    #[arg(long, value_parser = ["identity"])]
    pub gt: Option<String>,
    /// Ground truth as two .vts files (1-based template indices, line k of each the same point).
    #[arg(long, num_args = 2, value_names = ["A_VTS", "B_VTS"], conflicts_with = "gt")]
    pub gt_vts: Option<Vec<PathBuf>>,
    /// Symmetric ground truth for B (`B.sym.vts`), to report the symmetric-flip rate.
    #[arg(long, requires = "gt_vts")]
    pub gt_sym_vts: Option<PathBuf>,
    /// Write the map here (0-based, one line per vertex of A).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Initial map: both the descriptor fit (with the orientation term) and SHOT nearest
    /// neighbours, Algorithm 1 from each, one refinement kept by `--set
    /// pairwise.start_selection=...` (default: combined); either alone;
    /// `shot` is the paper's.
    #[arg(long, value_enum, default_value = "fit-and-shot")]
    pub init: InitArg,
    /// Start from this point map instead (one target index per line for each vertex of A),
    /// e.g. another tool's output: with `--refiner none` this evaluates it.
    #[arg(long, conflicts_with = "init")]
    pub init_map: Option<PathBuf>,
    /// Index base of --init-map.
    #[arg(long, default_value = "0", value_parser = ["0", "1"])]
    pub init_map_base: String,
    /// Refinement.
    #[arg(long, value_enum, default_value = "algorithm1")]
    pub refiner: RefinerArg,
    /// Override any stage parameter, as in pipeline files: --set refine.alpha=0.4 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Cache folder (default: .cycomatch-cache in the working directory; CYCOMATCH_CACHE overrides).
    #[arg(long)]
    pub cache: Option<PathBuf>,
    #[command(flatten)]
    pub overlay: super::OverlayArg,
    /// Print one JSON document.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum InitArg {
    Shot,
    DescriptorFit,
    FitAndShot,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum RefinerArg {
    Algorithm1,
    Zoomout,
    None,
}

#[derive(Serialize)]
struct MatchReport {
    source: String,
    target: String,
    init: String,
    refiner: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    mean_error_diameter: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    mean_error_sqrt_area: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    initial_mean_error_diameter: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    flip_rate: Option<f64>,
    /// The final map's orientation agreement (ground-truth free, in [−1, 1]: 1 keeps every
    /// triangle's winding, −1 mirrors them all; see `fmap::orientation_agreement`).
    #[serde(skip_serializing_if = "Option::is_none")]
    orientation_agreement: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    map_file: Option<String>,
    /// Algorithm 1's outer iterations: threshold, landmarks kept, extracted dimension, mean LMD.
    #[serde(skip_serializing_if = "Option::is_none")]
    algorithm1_rounds: Option<Vec<crate::stages::fmap::algorithm1::IterationReport>>,
    /// With two initial maps: which refined map was kept (0: the fit, 1: SHOT), and each one's
    /// coverage and mean distortion (`fmap::multistart`).
    #[serde(skip_serializing_if = "Option::is_none")]
    start_choice: Option<crate::engine::edge_stages::StartChoice>,
    seconds: f64,
    stages: std::collections::BTreeMap<String, crate::engine::counters::StageCount>,
    /// Entries found damaged, quarantined and recomputed.
    repaired: Vec<crate::engine::Repair>,
    /// One line per mesh that is not one manifold component (`mesh_checks`).
    warnings: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let started = std::time::Instant::now();
    let mut config = crate::pipeline::settings::stage_settings(&a.set)?;
    let needs_k = match a.refiner {
        RefinerArg::Algorithm1 => config.refine.k,
        RefinerArg::Zoomout => config.zoomout.k_end,
        RefinerArg::None => 0,
    };
    // The fit's sizes count only when the fit runs: `--init shot` or `--init-map` on a small
    // mesh must not ask for more eigenpairs than the mesh can give.
    let uses_fit =
        a.init_map.is_none() && matches!(a.init, InitArg::DescriptorFit | InitArg::FitAndShot);
    let f = &config.descriptor_fit;
    let fit_k = match (uses_fit, a.refiner) {
        (false, _) => 0,
        // The fit's own (upsampled) map is the result: room for all of it.
        (true, RefinerArg::None) => f.k.max(f.upsample_to).max(f.descriptor_k),
        (true, _) => f.descriptor_k,
    };
    config.eigenbasis.k = config.eigenbasis.k.max(needs_k).max(fit_k);
    let load = |p: &Path| -> anyhow::Result<ShapeInput> {
        let mesh = io::read_mesh(p)?;
        let name = p
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("shape")
            .to_string();
        Ok(ShapeInput::new(name, mesh))
    };
    let (sa, sb) = (load(&a.a)?, load(&a.b)?);
    let warnings = crate::mesh_checks::shape_warnings(&[&sa, &sb]);
    crate::mesh_checks::print_warnings(&warnings);
    let store_dir = cycomatch_cache::resolve_store_dir(
        a.cache.as_deref().unwrap_or(Path::new(".cycomatch-cache")),
    );
    let engine = Engine::new(
        crate::engine::open_store(&store_dir, a.overlay.dir().as_deref())
            .with_context(|| format!("opening the cache at {}", store_dir.display()))?,
    );
    let edge = EdgeName {
        source: sa.name.clone(),
        target: sb.name.clone(),
    };

    let truth = ground_truth(&a, &sa, &sb)?;
    // A blob found damaged on the way to being read is quarantined: run the stages again
    // (its entry then recomputes), as `run` does.
    let attempt = || -> anyhow::Result<MatchReport> {
        // The per-shape stages first, all of them even when one fails on a read-only store, so that
        // the error names every missing entry, not only the first.
        let mut misses = ReadOnlyMisses::default();
        let (ea, eb) = (
            misses.note(engine.eigenbasis(&sa, &config.eigenbasis))?,
            misses.note(engine.eigenbasis(&sb, &config.eigenbasis))?,
        );
        let needs_geodesics = a.refiner == RefinerArg::Algorithm1 || truth.is_some();
        let geo = if needs_geodesics {
            Some((
                misses.note(engine.geodesics(&sa, &config.geodesics))?,
                misses.note(engine.geodesics(&sb, &config.geodesics))?,
            ))
        } else {
            None
        };
        let needs_shot =
            a.init_map.is_none() && matches!(a.init, InitArg::Shot | InitArg::FitAndShot);
        let shots = if needs_shot {
            Some((
                misses.note(engine.shot(&sa, &config.shot))?,
                misses.note(engine.shot(&sb, &config.shot))?,
            ))
        } else {
            None
        };
        // The edge stages wait on these: the initial map(s), and the refiner with its choice.
        let edge_stages = 1
            + usize::from(matches!(a.init, InitArg::FitAndShot))
            + match (a.refiner, a.init) {
                (RefinerArg::None, _) => 0,
                (RefinerArg::Algorithm1, InitArg::FitAndShot) => 3,
                _ => 1,
            };
        misses.finish(edge_stages)?;
        let (ea, eb) = (ea.expect("present"), eb.expect("present"));
        let geo = geo.map(|(ga, gb)| (ga.expect("present"), gb.expect("present")));
        let shots = shots.map(|(ha, hb)| (ha.expect("present"), hb.expect("present")));
        let shot_map = |shots: Option<(ShotArtifact, ShotArtifact)>| -> anyhow::Result<(MapArtifact, ShotArtifact, ShotArtifact)> {
            let (ha, hb) = shots.expect("SHOT computed for a SHOT initial map");
            Ok((engine.initial_map_shot(&edge, &ha, &hb)?, ha, hb))
        };
        let mut alternative = None;
        let initial: MapArtifact = match (&a.init_map, a.init) {
            (Some(file), _) => {
                let base = a.init_map_base.parse().map_err(anyhow::Error::msg)?;
                let map = io::read_map(
                    file,
                    base,
                    Some(sa.mesh.n_vertices()),
                    Some(sb.mesh.n_vertices()),
                )?;
                engine.given_map(&edge, &sa.map_from_input(&sb, &map), sb.mesh.n_vertices())?
            }
            (None, InitArg::Shot) => shot_map(shots)?.0,
            (None, InitArg::DescriptorFit) => {
                engine.initial_map_fit(&edge, (&sa, &sb), &ea, &eb, &config.descriptor_fit)?
            }
            (None, InitArg::FitAndShot) => {
                alternative = Some(shot_map(shots)?);
                engine.initial_map_fit(&edge, (&sa, &sb), &ea, &eb, &config.descriptor_fit)?
            }
        };
        let refined = match a.refiner {
            RefinerArg::Algorithm1 => {
                let (ga, gb) = geo.as_ref().expect("geodesics computed for Algorithm 1");
                let selection = alternative.as_ref().map(|(m, ha, hb)| {
                    let s = crate::engine::edge_stages::Selection {
                        criterion: config.pairwise.start_selection,
                        shot: (ha, hb),
                    };
                    (m, s)
                });
                Some(engine.algorithm1(
                    &edge,
                    &initial,
                    selection.as_ref().map(|(m, s)| (*m, s)),
                    &ea,
                    &eb,
                    ga,
                    gb,
                    &config.refine,
                )?)
            }
            RefinerArg::Zoomout => {
                Some(engine.zoomout(&edge, &initial, &ea, &eb, &config.zoomout)?)
            }
            RefinerArg::None => None,
        };
        // What is read below: both maps, and with ground truth the target's geodesics.
        let mut read = vec![&initial.map_provenance];
        if let Some(r) = &refined {
            read.push(&r.map_provenance);
        }
        if let (Some(_), Some((_, gb))) = (&truth, &geo) {
            read.push(&gb.provenance);
        }
        engine.verify_inputs(&read)?;
        let final_map = refined.as_ref().unwrap_or(&initial).map();

        let mut report = MatchReport {
            source: a.a.display().to_string(),
            target: a.b.display().to_string(),
            init: match &a.init_map {
                Some(f) => format!("map file {}", f.display()),
                None => format!("{:?}", a.init).to_lowercase(),
            },
            refiner: format!("{:?}", a.refiner).to_lowercase(),
            mean_error_diameter: None,
            mean_error_sqrt_area: None,
            initial_mean_error_diameter: None,
            flip_rate: None,
            orientation_agreement:
                crate::stages::fmap::orientation_agreement::orientation_agreement(
                    &sa.mesh, &sb.mesh, final_map,
                ),
            map_file: None,
            algorithm1_rounds: refined.as_ref().and_then(|r| r.rounds.clone()),
            start_choice: refined.as_ref().and_then(|r| r.start.clone()),
            seconds: 0.0,
            stages: Default::default(),
            repaired: Vec::new(),
            warnings: warnings.clone(),
        };
        if let (Some(truth), Some((_, gb))) = (&truth, &geo) {
            let area = sb.mesh.total_area();
            let e = eval::geodesic_error(
                final_map,
                &truth.pairs,
                sa.mesh.n_vertices(),
                gb.matrix(),
                gb.diameter,
                area,
            )?;
            let e0 = eval::geodesic_error(
                initial.map(),
                &truth.pairs,
                sa.mesh.n_vertices(),
                gb.matrix(),
                gb.diameter,
                area,
            )?;
            report.mean_error_diameter = Some(e.mean_error_diameter);
            report.mean_error_sqrt_area = Some(e.mean_error_sqrt_area);
            report.initial_mean_error_diameter = Some(e0.mean_error_diameter);
            if let Some(sym) = &truth.symmetric {
                let s = eval::geodesic_error(
                    final_map,
                    sym,
                    sa.mesh.n_vertices(),
                    gb.matrix(),
                    gb.diameter,
                    area,
                )?;
                report.flip_rate = Some(eval::flip_rate(&e.per_point, &s.per_point));
            }
        }
        if let Some(out) = &a.out {
            io::write_map(out, &sa.map_to_input(&sb, final_map), &sa.name, &sb.name)?;
            report.map_file = Some(out.display().to_string());
        }
        Ok(report)
    };
    let mut pass = 1;
    let mut report = loop {
        match attempt() {
            Err(e)
                if pass < super::run::MAX_PASSES
                    && matches!(
                        e.downcast_ref::<crate::engine::EngineError>(),
                        Some(crate::engine::EngineError::InputDamaged(_))
                    ) =>
            {
                pass += 1;
                engine.counts.begin_pass();
            }
            other => break other?,
        }
    };
    report.seconds = started.elapsed().as_secs_f64();
    report.stages = engine.counts.snapshot();
    report.repaired = engine.repairs.snapshot();
    super::run::print_repairs(&engine);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} -> {} ({} init, {} refinement), {:.2} s",
            report.source, report.target, report.init, report.refiner, report.seconds
        );
        if let (Some(d), Some(s), Some(d0)) = (
            report.mean_error_diameter,
            report.mean_error_sqrt_area,
            report.initial_mean_error_diameter,
        ) {
            println!("  mean geodesic error: {d:.5} (diameter-normalised), {s:.5} (sqrt-area-normalised); initial map {d0:.5}");
        }
        if let Some(f) = report.flip_rate {
            println!("  symmetric-flip rate: {:.1} %", 100.0 * f);
        }
        if let Some(o) = report.orientation_agreement {
            println!("  orientation agreement: {o:.3} (1: every triangle keeps its winding, -1: mirrored)");
        }
        if let Some(m) = &report.map_file {
            println!("  map written to {m}");
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Ground truth in canonical indices (the files' input indices converted).
struct Truth {
    pairs: Vec<(u32, u32)>,
    symmetric: Option<Vec<(u32, u32)>>,
}

fn ground_truth(a: &Args, sa: &ShapeInput, sb: &ShapeInput) -> anyhow::Result<Option<Truth>> {
    let (na, nb) = (sa.mesh.n_vertices(), sb.mesh.n_vertices());
    if a.gt.is_some() {
        anyhow::ensure!(
            na == nb,
            "--gt identity needs meshes with the same vertex count ({} has {na}, {} has {nb})",
            a.a.display(),
            a.b.display()
        );
        let identity: Vec<(u32, u32)> = (0..na as u32).map(|i| (i, i)).collect();
        return Ok(Some(Truth {
            pairs: sa.pairs_from_input(sb, &identity),
            symmetric: None,
        }));
    }
    let Some(v) = &a.gt_vts else { return Ok(None) };
    let va = io::read_vts(&v[0], Some(na))?;
    let vb = io::read_vts(&v[1], Some(nb))?;
    let pairs = io::groundtruth::vts_pairs(&va, &vb)
        .map_err(|e| anyhow::anyhow!("{} and {}: {e}", v[0].display(), v[1].display()))?;
    let symmetric = match &a.gt_sym_vts {
        Some(p) => {
            let vs = io::read_vts(p, Some(nb))?;
            let sym = io::groundtruth::vts_pairs(&va, &vs)
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
            Some(sa.pairs_from_input(sb, &sym))
        }
        None => None,
    };
    Ok(Some(Truth {
        pairs: sa.pairs_from_input(sb, &pairs),
        symmetric,
    }))
}

/// The entries a read-only store lacks, collected over independent stages so that one error
/// names them all (`EngineError::ReadOnlyMiss`).
#[derive(Default)]
struct ReadOnlyMisses {
    store: Option<std::path::PathBuf>,
    missing: Vec<String>,
}

impl ReadOnlyMisses {
    /// The stage's result, `None` when the read-only store lacks it (noted), any other error as it is.
    fn note<T>(&mut self, r: Result<T, EngineError>) -> Result<Option<T>, EngineError> {
        match r {
            Ok(t) => Ok(Some(t)),
            Err(EngineError::ReadOnlyMiss { store, missing, .. }) => {
                self.store = Some(store);
                self.missing.extend(missing);
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    /// An error naming every noted miss, with `waiting` more that depend on them.
    fn finish(self, waiting: usize) -> Result<(), EngineError> {
        match self.store {
            None => Ok(()),
            Some(store) => Err(EngineError::ReadOnlyMiss {
                store,
                missing: self.missing,
                waiting,
            }),
        }
    }
}
