//! The command line: one file per subcommand. Every command that reports results takes
//! `--json` and then prints exactly one JSON document on stdout.

pub mod inspect;
pub mod synth;

use clap::{Parser, Subcommand};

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
    /// Generate the built-in synthetic collection (meshes plus exact ground truth).
    Synth(synth::Args),
    /// Report counts, topology and defects of mesh files.
    Inspect(inspect::Args),
}

pub fn run(cli: Cli) -> anyhow::Result<std::process::ExitCode> {
    match cli.command {
        Command::Synth(a) => synth::run(a),
        Command::Inspect(a) => inspect::run(a),
    }
}
