//! `cycomatch match A B`: one pair end to end, through the cache.
//!
//! A thin wrapper over the run service's [`crate::run::pair::match_pair`]: this reads the mesh,
//! map and ground-truth files and writes the map and the report.

use crate::engine::ShapeInput;
use crate::io;
use crate::run::pair::{self, PairInit, PairOptions, PairRefiner, PairRequest, PairTruth};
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
    start_choice: Option<crate::engine::stages::start_selection::StartChoice>,
    seconds: f64,
    stages: std::collections::BTreeMap<String, crate::engine::counters::StageCount>,
    /// Entries found damaged, quarantined and recomputed.
    repaired: Vec<crate::engine::Repair>,
    /// One line per mesh that is not one manifold component (`mesh_checks`).
    warnings: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let started = std::time::Instant::now();
    let mut config = pair::settings(&a.set)?;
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
    let init = match &a.init_map {
        Some(file) => {
            let base = a.init_map_base.parse().map_err(anyhow::Error::msg)?;
            PairInit::Given(io::read_map(
                file,
                base,
                Some(sa.mesh.n_vertices()),
                Some(sb.mesh.n_vertices()),
            )?)
        }
        None => match a.init {
            InitArg::Shot => PairInit::Shot,
            InitArg::DescriptorFit => PairInit::DescriptorFit,
            InitArg::FitAndShot => PairInit::FitAndShot,
        },
    };
    let refiner = match a.refiner {
        RefinerArg::Algorithm1 => PairRefiner::Algorithm1,
        RefinerArg::Zoomout => PairRefiner::Zoomout,
        RefinerArg::None => PairRefiner::None,
    };
    let auto_note = pair::auto_samples::apply(
        &mut config,
        pair::auto_samples::samples_chosen(&a.set),
        [sa.mesh.n_vertices(), sb.mesh.n_vertices()],
        refiner,
    );
    if let Some(note) = &auto_note {
        eprintln!("note: {note}");
    }
    let truth = ground_truth(&a, &sa, &sb)?;
    let options = PairOptions {
        store: Some(crate::run::store::store_dir(a.cache.as_deref())),
        overlay: a.overlay.dir(),
        cancel: None,
    };
    let request = PairRequest {
        source: sa.clone(),
        target: sb.clone(),
        init,
        refiner,
        config,
        truth,
    };
    let result = pair::match_pair(request, &options)?;
    let map_file = match &a.out {
        Some(out) => {
            io::write_map(out, &result.map, &sa.name, &sb.name)?;
            Some(out.display().to_string())
        }
        None => None,
    };
    let errors = result.errors.as_ref();
    let report = MatchReport {
        source: a.a.display().to_string(),
        target: a.b.display().to_string(),
        init: match &a.init_map {
            Some(f) => format!("map file {}", f.display()),
            None => format!("{:?}", a.init).to_lowercase(),
        },
        refiner: format!("{:?}", a.refiner).to_lowercase(),
        mean_error_diameter: errors.map(|e| e.mean_error_diameter),
        mean_error_sqrt_area: errors.map(|e| e.mean_error_sqrt_area),
        initial_mean_error_diameter: errors.map(|e| e.initial_mean_error_diameter),
        flip_rate: errors.and_then(|e| e.flip_rate),
        orientation_agreement: result.orientation_agreement,
        map_file,
        algorithm1_rounds: result.rounds,
        start_choice: result.start_choice,
        seconds: started.elapsed().as_secs_f64(),
        stages: result.stages,
        repaired: result.repaired,
        warnings: result.warnings.into_iter().chain(auto_note).collect(),
    };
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

/// Ground truth from the flags, in the meshes' input numbering (as the files give it).
fn ground_truth(a: &Args, sa: &ShapeInput, sb: &ShapeInput) -> anyhow::Result<Option<PairTruth>> {
    let (na, nb) = (sa.mesh.n_vertices(), sb.mesh.n_vertices());
    if a.gt.is_some() {
        anyhow::ensure!(
            na == nb,
            "--gt identity needs meshes with the same vertex count ({} has {na}, {} has {nb})",
            a.a.display(),
            a.b.display()
        );
        return Ok(Some(PairTruth {
            pairs: (0..na as u32).map(|i| (i, i)).collect(),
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
            Some(
                io::groundtruth::vts_pairs(&va, &vs)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?,
            )
        }
        None => None,
    };
    Ok(Some(PairTruth { pairs, symmetric }))
}
