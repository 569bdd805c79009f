//! `cycomatch inspect`: what a mesh file contains, defects included.

use crate::io;
use crate::stages::topology;
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Load each mesh (OFF, OBJ or PLY) and report its vertex, face and edge counts, \
boundary edges, connected components, the defects found (duplicate or degenerate faces, non-manifold \
edges and vertices, inconsistent winding, unreferenced vertices), its area and bounding box. \
The exit status is non-zero when any file cannot be loaded; the others are still reported."
)]
pub struct Args {
    /// Mesh files.
    #[arg(required = true)]
    pub meshes: Vec<PathBuf>,
    /// Print one JSON document (an array, one object per file) instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct MeshSummary {
    file: String,
    #[serde(flatten)]
    topology: topology::TopologyReport,
    defects: Vec<String>,
    area: f64,
    bounding_box: [[f64; 3]; 2],
}

#[derive(Serialize)]
#[serde(untagged)]
enum Entry {
    Ok(Box<MeshSummary>),
    Failed { file: String, error: String },
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let mut entries = Vec::new();
    let mut failed = false;
    for path in &a.meshes {
        let file = path.display().to_string();
        match io::read_mesh(path) {
            Ok(mesh) => {
                let t = topology::report(&mesh);
                let (lo, hi) = mesh.bounding_box();
                entries.push(Entry::Ok(Box::new(MeshSummary {
                    file,
                    defects: t.defects(),
                    topology: t,
                    area: mesh.total_area(),
                    bounding_box: [lo, hi],
                })));
            }
            Err(e) => {
                failed = true;
                entries.push(Entry::Failed {
                    file,
                    error: e.to_string(),
                });
            }
        }
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&entries)?);
    } else {
        for e in &entries {
            match e {
                Entry::Ok(s) => print_summary(s),
                Entry::Failed { error, .. } => eprintln!("error: {error}"),
            }
        }
    }
    Ok(if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

fn print_summary(s: &MeshSummary) {
    let t = &s.topology;
    println!("{}", s.file);
    println!(
        "  vertices {}  faces {}  edges {}  (Euler characteristic {})",
        t.n_vertices, t.n_faces, t.n_edges, t.euler_characteristic
    );
    println!(
        "  components {}  boundary edges {}",
        t.components, t.boundary_edges
    );
    println!("  area {:.6}", s.area);
    let [lo, hi] = s.bounding_box;
    println!(
        "  bounding box [{:.4}, {:.4}, {:.4}] .. [{:.4}, {:.4}, {:.4}]",
        lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
    );
    if s.defects.is_empty() {
        println!("  defects: none");
    } else {
        println!("  defects: {}", s.defects.join(", "));
    }
}
