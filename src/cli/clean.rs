//! `cycomatch clean IN OUT`: remove duplicate and degenerate faces and unreferenced vertices.

use crate::io;
use crate::stages::topology;
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Write a cleaned copy of a mesh: duplicate faces (either winding) and \
degenerate faces removed, then unreferenced vertices. The surface is unchanged. Since vertex \
indices change when vertices are removed, the index map is written too (line k: the input \
vertex that became vertex k), so ground truth and results can be carried across."
)]
pub struct Args {
    /// Input mesh (OFF, OBJ or PLY).
    pub input: PathBuf,
    /// Output mesh (format by extension).
    pub output: PathBuf,
    /// Where to write the index map (default: OUTPUT with `.index.txt` appended).
    #[arg(long)]
    pub index_map: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Summary {
    input: String,
    output: String,
    index_map: String,
    removed_duplicate_faces: usize,
    removed_degenerate_faces: usize,
    removed_vertices: usize,
    defects_after: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let mesh = io::read_mesh(&a.input)?;
    let c = topology::clean(&mesh)
        .map_err(|e| anyhow::anyhow!("{}: nothing left after cleaning: {e}", a.input.display()))?;
    io::write_mesh(&a.output, &c.mesh)?;
    let index_path = a.index_map.clone().unwrap_or_else(|| {
        let mut p = a.output.clone().into_os_string();
        p.push(".index.txt");
        PathBuf::from(p)
    });
    let mut text = format!("# cycomatch clean: line k (after comments) is the 0-based vertex of {} that became vertex k of {}\n", a.input.display(), a.output.display());
    for v in &c.to_original {
        text.push_str(&format!("{v}\n"));
    }
    io::write_atomically(&index_path, text.as_bytes())?;
    let s = Summary {
        input: a.input.display().to_string(),
        output: a.output.display().to_string(),
        index_map: index_path.display().to_string(),
        removed_duplicate_faces: c.removed_duplicate_faces,
        removed_degenerate_faces: c.removed_degenerate_faces,
        removed_vertices: c.removed_vertices,
        defects_after: topology::report(&c.mesh).defects(),
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        println!(
            "{} -> {}: removed {} duplicate faces, {} degenerate faces, {} vertices; index map in {}",
            s.input, s.output, s.removed_duplicate_faces, s.removed_degenerate_faces, s.removed_vertices, s.index_map
        );
        if !s.defects_after.is_empty() {
            println!(
                "  remaining (not removable without changing the surface): {}",
                s.defects_after.join(", ")
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
