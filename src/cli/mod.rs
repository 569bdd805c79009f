//! The command line: one file per subcommand. Every command that reports results takes
//! `--json` and then prints exactly one JSON document on stdout.

pub mod cache;
pub mod clean;
pub mod eval;
pub mod export;
pub mod graph;
pub mod inspect;
pub mod match_pair;
pub mod report;
pub mod run;
pub mod run_shard;
pub mod slurm;
pub mod status;
pub mod synth;
pub mod table;

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// `--cache-overlay DIR`, for the commands that compute through the cache (run, eval, export,
/// report, match) or look into it (status).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct OverlayArg {
    /// A writable store for what the cache lacks when the cache is read-only (a shared store,
    /// a read-only mount, or CYCOMATCH_CACHE_READ_ONLY=1): lookups try it first, then the cache;
    /// every write goes to it, and the cache is never modified. CYCOMATCH_CACHE_OVERLAY sets it
    /// too (this flag wins).
    #[arg(long = "cache-overlay", value_name = "DIR")]
    pub cache_overlay: Option<PathBuf>,
}

impl OverlayArg {
    /// The overlay directory from the flag or the environment, if any.
    pub fn dir(&self) -> Option<PathBuf> {
        cycomatch_cache::resolve_overlay_dir(self.cache_overlay.as_deref())
    }
}

#[derive(Parser, Debug)]
#[command(
    name = "cycomatch",
    version,
    about = "Dense, cycle-consistent correspondences across collections of non-rigid 3D shapes",
    long_about = "cycomatch finds dense point-to-point correspondences between triangle meshes of \
deformable shapes (humans in many poses, animals, remeshed scans) with functional maps, and makes \
them consistent around cycles of the collection (CyCoMatch, AAAI 2025).\n\n\
Start with `cycomatch synth --out demo` for a small collection with exact ground truth, and \
`cycomatch inspect MESH...` to see what a mesh contains before matching it."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run a pipeline (the built-in demo when none is given), incrementally through the cache.
    Run(run::Args),
    /// Write maps, functional maps and colour-transfer meshes of a pipeline's results.
    Export(export::Args),
    /// Dry run: which stage instances are fresh and which would rerun, and why.
    Status(status::Args),
    /// The pipeline's DAG of stage instances as Graphviz DOT.
    Graph(graph::Args),
    /// Inspect the cache: ls, show, why, verify, gc, du.
    Cache(cache::Args),
    /// Generate the built-in synthetic collection (meshes plus exact ground truth).
    Synth(synth::Args),
    /// Report counts, topology and defects of mesh files.
    Inspect(inspect::Args),
    /// Remove duplicate/degenerate faces and unreferenced vertices, keeping an index map.
    Clean(clean::Args),
    /// Match one pair of meshes end to end (with ground truth: print the geodesic error).
    Match(match_pair::Args),
    /// Evaluate every method a pipeline ran: errors, flip rates, cycle errors, CQC (CSV/JSON).
    Eval(eval::Args),
    /// One self-contained HTML report: tables, CQC plot, colour-transfer pictures, stage times.
    Report(report::Args),
    /// Run the pipeline on a Slurm cluster: one job array of shards per phase, then evaluation.
    Slurm(slurm::Args),
}

pub fn run(cli: Cli) -> anyhow::Result<std::process::ExitCode> {
    match cli.command {
        Command::Run(a) => run::run(a),
        Command::Status(a) => status::run(a),
        Command::Export(a) => export::run(a),
        Command::Graph(a) => graph::run(a),
        Command::Cache(a) => cache::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Match(a) => match_pair::run(a),
        Command::Clean(a) => clean::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Report(a) => report::run(a),
        Command::Slurm(a) => slurm::run(a),
    }
}
