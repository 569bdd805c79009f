//! Collections on disk: the benchmark layout `DIR/off/<shape>.off` with optional ground truth
//! `DIR/corres/<shape>.vts`, as FAUST_r and TOSCA_r ship and as `synth` writes.

use crate::io::{self, IoError};
use crate::stages::synth::{synth_collection, SynthParams};
use serde::Serialize;
use std::path::Path;

#[derive(Debug, Serialize)]
pub struct WrittenCollection {
    pub dir: String,
    pub vertices_per_shape: usize,
    pub shapes: Vec<String>,
    pub params: SynthParams,
}

/// Generates the synthetic collection and writes it in the benchmark layout.
pub fn write_synthetic_collection(
    params: &SynthParams,
    dir: &Path,
) -> Result<WrittenCollection, IoError> {
    let shapes = synth_collection(params);
    let off = dir.join("off");
    let corres = dir.join("corres");
    for s in &shapes {
        io::write_mesh(off.join(format!("{}.off", s.name)), &s.mesh)?;
        let vts: String = s.template.iter().map(|v| format!("{}\n", v + 1)).collect();
        io::write_atomically(&corres.join(format!("{}.vts", s.name)), vts.as_bytes())?;
    }
    Ok(WrittenCollection {
        dir: dir.display().to_string(),
        vertices_per_shape: shapes.first().map_or(0, |s| s.mesh.n_vertices()),
        shapes: shapes.into_iter().map(|s| s.name).collect(),
        params: params.clone(),
    })
}
