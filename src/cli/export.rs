//! `cycomatch export PIPELINE`: maps, functional maps and colour-transfer meshes.

use crate::io;
use crate::report::colour::{position_colours, pull_back};
use anyhow::Context;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Write a pipeline's results: point maps (0-based, one target vertex per \
source vertex), functional maps (k × k text, Φ_source C ≈ Φ_target[T]) and colour-transfer \
meshes (PLY with vertex colours: each target shape coloured by position, and each source shape \
coloured with its target's colours pulled back through the map, so that a correct map shows the \
same colours on both). File names carry the map direction: SOURCE-to-TARGET. The pipeline is \
run first through the cache, so after `run` this only reads."
)]
pub struct Args {
    pub pipeline: Option<PathBuf>,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Output folder (default: the pipeline's export folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Only this method (initial, pairwise, zoomout, ...); default: all.
    #[arg(long)]
    pub method: Option<String>,
    /// What to write (`eigenbases`: each shape's eigenvalues, eigenvectors and mass, as .npy).
    #[arg(long, value_delimiter = ',', default_value = "maps,fmaps,colour")]
    pub what: Vec<What>,
    /// File formats of maps and functional maps: `text` (one line per vertex; k rows of k
    /// numbers), `npy` (NumPy), or both (`text,npy`). Colour meshes are always PLY and
    /// eigenbases always .npy.
    #[arg(long, value_delimiter = ',', default_value = "text")]
    pub format: Vec<Format>,
    #[arg(long, short)]
    pub quiet: bool,
    #[command(flatten)]
    pub overlay: super::OverlayArg,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum What {
    Maps,
    Fmaps,
    Colour,
    Eigenbases,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq)]
pub enum Format {
    Text,
    Npy,
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let overlay = a.overlay.dir();
    let mut x = crate::run::execute(
        a.pipeline.as_deref(),
        &a.set,
        &crate::run::RunOptions {
            show_progress: !a.quiet,
            overlay,
            cancel: None,
        },
    )?;
    let out = a.out.clone().unwrap_or_else(|| x.pipeline.export_dir());
    let names: Vec<&str> = x.methods.iter().map(|m| m.name.as_str()).collect();
    if let Some(m) = &a.method {
        anyhow::ensure!(
            names.contains(&m.as_str()),
            "--method {m:?}: this pipeline's methods are {names:?}"
        );
    }
    // Every point map the loop below reads (and with `fmaps` every functional map) is
    // verified before anything is written.
    x.with_inputs(|x| {
        let chosen = x
            .methods
            .iter()
            .filter(|m| a.method.as_ref().is_none_or(|w| *w == m.name));
        x.verify_maps(chosen, a.what.contains(&What::Fmaps))?;
        if a.what.contains(&What::Eigenbases) {
            let mut read = Vec::new();
            for (s, e) in x.collection.shapes.iter().zip(&x.outputs.eigen) {
                let e = e.get().with_context(|| {
                    format!(
                        "--what eigenbases: this pipeline computes no eigenbasis of {}",
                        s.name
                    )
                })?;
                read.push(&e.provenance);
            }
            x.engine.verify_inputs(&read)?;
        }
        Ok(())
    })?;
    let (text, npy) = (
        a.format.contains(&Format::Text),
        a.format.contains(&Format::Npy),
    );
    let mut written = 0usize;
    let shapes = &x.collection.shapes;
    if a.what.contains(&What::Eigenbases) {
        for (s, e) in shapes.iter().zip(&x.outputs.eigen) {
            let e = e.get().expect("checked above");
            let spectrum = e.spectrum();
            let (n, k) = (e.vertices(), spectrum.values.len());
            // Rows in the file's vertex order: input vertex v is canonical row to_canonical(v).
            let rows: Vec<usize> = (0..n as u32).map(|v| s.to_canonical(v) as usize).collect();
            let dir = out.join("eigenbases");
            io::npy::write_npy(
                &dir.join(format!("{}.evals.npy", s.name)),
                &[k],
                spectrum.values.iter().copied(),
            )?;
            io::npy::write_npy(
                &dir.join(format!("{}.evecs.npy", s.name)),
                &[n, k],
                rows.iter()
                    .flat_map(|&r| (0..k).map(move |j| spectrum.vectors[(r, j)])),
            )?;
            io::npy::write_npy(
                &dir.join(format!("{}.mass.npy", s.name)),
                &[n],
                rows.iter().map(|&r| spectrum.mass[r]),
            )?;
            written += 3;
        }
    }
    if a.what.contains(&What::Colour) {
        for s in shapes {
            io::write_coloured_ply(
                out.join("colour").join(format!("{}.ply", s.name)),
                &s.input,
                &position_colours(&s.input),
            )?;
            written += 1;
        }
    }
    for m in x
        .methods
        .iter()
        .filter(|m| a.method.as_ref().is_none_or(|w| *w == m.name))
    {
        for (e, &(i, j)) in x.edges.iter().enumerate() {
            let (s, t) = (&shapes[i], &shapes[j]);
            // Files use the input vertex numbering; the stages' maps use the canonical one.
            let canonical_map = m.maps[e].map();
            let map = &s.map_to_input(t, canonical_map)[..];
            let stem = format!("{}-to-{}", s.name, t.name);
            if a.what.contains(&What::Maps) && npy {
                io::npy::write_npy(
                    &out.join("maps")
                        .join(&m.name)
                        .join(format!("{stem}.map.npy")),
                    &[map.len()],
                    map.iter().map(|&v| v as i64),
                )?;
                written += 1;
            }
            if a.what.contains(&What::Maps) && text {
                io::write_map(
                    out.join("maps")
                        .join(&m.name)
                        .join(format!("{stem}.map.txt")),
                    map,
                    &s.name,
                    &t.name,
                )?;
                written += 1;
            }
            if a.what.contains(&What::Fmaps) && npy {
                if let Some(c) = m.maps[e].fmap() {
                    io::npy::write_npy(
                        &out.join("fmaps")
                            .join(&m.name)
                            .join(format!("{stem}.fmap.npy")),
                        &[c.nrows(), c.ncols()],
                        (0..c.nrows()).flat_map(|r| (0..c.ncols()).map(move |k| c[(r, k)])),
                    )?;
                    written += 1;
                }
            }
            if a.what.contains(&What::Fmaps) && text {
                if let Some(c) = m.maps[e].fmap() {
                    let mut text = format!("# cycomatch functional map {} -> {}: {} x {} (rows: {} basis, columns: {} basis), Phi_source C ~ Phi_target[T]\n", s.name, t.name, c.nrows(), c.ncols(), s.name, t.name);
                    for r in 0..c.nrows() {
                        let row: Vec<String> =
                            (0..c.ncols()).map(|k| format!("{:e}", c[(r, k)])).collect();
                        let _ = writeln!(text, "{}", row.join(" "));
                    }
                    io::write_atomically(
                        &out.join("fmaps")
                            .join(&m.name)
                            .join(format!("{stem}.fmap.txt")),
                        text.as_bytes(),
                    )?;
                    written += 1;
                }
            }
            if a.what.contains(&What::Colour) {
                let target_colours = position_colours(&t.input);
                let pulled = pull_back(&target_colours, map)?;
                io::write_coloured_ply(
                    out.join("colour").join(&m.name).join(format!("{stem}.ply")),
                    &s.input,
                    &pulled,
                )?;
                written += 1;
            }
        }
    }
    if !a.quiet {
        println!("wrote {written} files to {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}
