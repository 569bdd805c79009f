//! The directed edges of a pipeline's shape graph: every ordered pair, the listed pairs, or the
//! k nearest shapes by shape-DNA distance, which reads every shape's eigenvalues from the store.

use crate::collection::Collection;
use crate::pipeline::config::GraphKind;
use crate::pipeline::Pipeline;
use anyhow::Context;
use cycomatch_cache::Store;
use std::path::Path;

/// A k-nearest graph is chosen from the shapes' eigenvalues, so before their eigenbases are
/// stored its edges are not known (`status` and `graph` then show the shapes' stages only).
#[derive(Debug, thiserror::Error)]
#[error("graph.kind = \"knn\" needs the eigenbasis of {shape:?}, which is not in the cache yet: `cycomatch run` computes the eigenbases first")]
pub struct GraphNeedsEigenbases {
    pub shape: String,
}

/// The graph's edges for commands that only look (`status`, `graph`): none yet, with a note on
/// stderr, while a k-nearest graph waits for the eigenbases it is chosen from.
pub fn edges_known_so_far(
    p: &Pipeline,
    c: &Collection,
    overlay: Option<&Path>,
) -> anyhow::Result<Vec<(usize, usize)>> {
    match graph_edges(p, c, overlay) {
        Err(e) if e.downcast_ref::<GraphNeedsEigenbases>().is_some() => {
            let shape = &e
                .downcast_ref::<GraphNeedsEigenbases>()
                .expect("checked")
                .shape;
            eprintln!(
                "note: graph.kind = \"knn\" chooses the edges from the shapes' eigenvalues, and the \
                 eigenbasis of {shape:?} is not in the cache yet: only the per-shape stages are listed \
                 (a run computes the eigenbases first, then the edges)"
            );
            Ok(Vec::new())
        }
        r => r,
    }
}

/// The directed edges of the pipeline's graph. `kind = "knn"` reads every shape's eigenvalues
/// (of its own eigenbasis, per-shape overrides included) from the pipeline's store (opened here only for that; a run computes the eigenbases before
/// it asks; `status`, `graph` and `cache` report the missing ones instead of computing them).
pub fn graph_edges(
    p: &Pipeline,
    c: &Collection,
    overlay: Option<&Path>,
) -> anyhow::Result<Vec<(usize, usize)>> {
    match p.config.graph.kind {
        GraphKind::Knn => {
            let store = super::store::open_for_compute(&p.store_dir(), overlay)?;
            graph_edges_in(p, c, Some(&store))
        }
        _ => graph_edges_in(p, c, None),
    }
}

/// [`graph_edges`] with the eigenvalues read from `store` (a run's own; only a k-nearest graph
/// reads it, and must be given one).
pub fn graph_edges_in(
    p: &Pipeline,
    c: &Collection,
    store: Option<&Store>,
) -> anyhow::Result<Vec<(usize, usize)>> {
    let n = c.shapes.len();
    match p.config.graph.kind {
        GraphKind::Knn => {
            let store = store.context("a k-nearest graph reads the eigenvalues from a store")?;
            let mut values = Vec::with_capacity(n);
            for s in &c.shapes {
                // Each shape's own eigenbasis (with its `[shapes.<name>.eigenbasis]`
                // overrides), the one the pipeline computes for it anyway.
                let params = p.config.shape_params(&s.name)?.eigenbasis;
                let desc = crate::engine::keys::eigenbasis(s.digest, &params)?;
                match store.lookup(&desc.key())? {
                    cycomatch_cache::Lookup::Hit(m) => {
                        // Only the eigenvalues are read, after their full check.
                        if let Some(r) = m.outputs.get("values") {
                            store.verify_blob(r)?;
                        }
                        values.push(crate::engine::EigenArtifact::open(store, &m)?)
                    }
                    cycomatch_cache::Lookup::Miss(_) => {
                        return Err(GraphNeedsEigenbases {
                            shape: s.name.clone(),
                        }
                        .into())
                    }
                }
            }
            let spectra: Vec<&[f64]> = values.iter().map(|e| e.spectrum().values).collect();
            let defaults = cycomatch_stages::cycles::GraphParams::default();
            let params = cycomatch_stages::cycles::GraphParams {
                kind: cycomatch_stages::cycles::GraphKind::KNearest {
                    k: p.config.graph.k.unwrap_or(3),
                },
                shape_dna_count: p
                    .config
                    .graph
                    .shape_dna_count
                    .unwrap_or(defaults.shape_dna_count),
            };
            let graph = cycomatch_stages::cycles::ShapeGraph::from_params(&params, &spectra)
                .context("building the k-nearest shape graph ([graph] kind = \"knn\")")?;
            Ok(graph.edges().to_vec())
        }
        GraphKind::Complete => Ok((0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .collect()),
        GraphKind::Edges => {
            let find = |name: &str| {
                c.shapes
                    .iter()
                    .position(|s| s.name == name)
                    .with_context(|| {
                        format!("graph.edges names {name:?}, which is not in the collection")
                    })
            };
            p.config
                .graph
                .edges
                .iter()
                .map(|[a, b]| Ok((find(a)?, find(b)?)))
                .collect()
        }
    }
}
