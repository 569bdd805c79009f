//! `cycomatch synth`: writes the built-in synthetic collection.

use crate::collection::write_synthetic_collection;
use crate::stages::synth::SynthParams;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Generate a collection of near-isometric deformations of one asymmetric closed \
surface, each with its vertex order shuffled, plus exact ground truth. The layout follows the \
benchmark datasets: DIR/off/<shape>.off and DIR/corres/<shape>.vts (1-based template indices), so \
any shape pair has ground truth. The same seed always gives the same bytes."
)]
pub struct Args {
    /// Number of shapes.
    #[arg(long, default_value_t = SynthParams::default().shapes)]
    pub shapes: usize,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Random seed: the collection is a pure function of it and the other options.
    #[arg(long, default_value_t = SynthParams::default().seed)]
    pub seed: u64,
    /// Icosphere subdivisions of the base surface (4: 2562 vertices, 5: 10242).
    #[arg(long, default_value_t = SynthParams::default().subdivisions, value_parser = clap::value_parser!(u32).range(1..=6))]
    pub subdivisions: u32,
    /// Print a JSON summary instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if a.shapes < 2 {
        anyhow::bail!(
            "--shapes must be at least 2 to form a collection (got {})",
            a.shapes
        );
    }
    let params = SynthParams {
        shapes: a.shapes,
        seed: a.seed,
        subdivisions: a.subdivisions,
        ..SynthParams::default()
    };
    let written = write_synthetic_collection(&params, &a.out)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&written)?);
    } else {
        println!(
            "wrote {} shapes of {} vertices to {} (meshes in off/, ground truth in corres/)",
            written.shapes.len(),
            written.vertices_per_shape,
            a.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
