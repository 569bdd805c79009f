//! Output layouts shared by several stages: a point map with its functional map (the edge
//! stages), every edge's maps in one entry (the collection stages that end in maps), one small
//! decoded value (the cycle stages).

use super::Outputs;
use crate::engine::artifacts::{row_major, ArtifactError, MapArtifact};
use crate::engine::{EngineError, ShapeInput};
use cycomatch_cache::{Manifest, Store};
use faer::MatRef;
use serde::de::DeserializeOwned;
use std::collections::BTreeMap;

/// An edge stage's outputs: `map` u32 [n_source] and, when it has one, `fmap` f64 [k_i, k_j].
pub(crate) fn map_outputs(
    store: &Store,
    map: &[u32],
    fmap: Option<faer::MatRef<'_, f64>>,
) -> Result<Outputs, EngineError> {
    let mut out = BTreeMap::from([("map".to_string(), store.put_array(map, &[map.len()])?)]);
    if let Some(c) = fmap {
        out.insert(
            "fmap".to_string(),
            store.put_array(&row_major(c), &[c.nrows(), c.ncols()])?,
        );
    }
    Ok(out)
}

/// A collection stage's per-edge outputs: `fmap/{e}` and `map/{e}` for every edge `e`.
pub(crate) fn put_edge_maps(
    store: &Store,
    fmaps: &[MatRef<'_, f64>],
    point_maps: &[Vec<u32>],
) -> Result<Outputs, EngineError> {
    let mut out = BTreeMap::new();
    for (e, (c, t)) in fmaps.iter().zip(point_maps).enumerate() {
        out.insert(
            format!("fmap/{e}"),
            store.put_array(&row_major(*c), &[c.nrows(), c.ncols()])?,
        );
        out.insert(format!("map/{e}"), store.put_array(t, &[t.len()])?);
    }
    Ok(out)
}

/// The per-edge maps of a collection stage's entry, as [`put_edge_maps`] stored them,
/// range-checked against the shapes of each edge.
pub(crate) fn open_edge_maps(
    store: &Store,
    m: &Manifest,
    shapes: &[ShapeInput],
    edges: &[(usize, usize)],
) -> Result<Vec<MapArtifact>, ArtifactError> {
    edges
        .iter()
        .enumerate()
        .map(|(e, &(i, j))| {
            MapArtifact::open_named(
                store,
                m,
                &format!("map/{e}"),
                Some(&format!("fmap/{e}")),
                (shapes[i].mesh.n_vertices(), shapes[j].mesh.n_vertices()),
            )
        })
        .collect()
}

/// The one small value `output` of entry `m`, decoded (`get_value` verifies the blob first).
pub(crate) fn value<T: DeserializeOwned>(
    store: &Store,
    m: &Manifest,
    output: &str,
) -> Result<T, ArtifactError> {
    let r = m
        .outputs
        .get(output)
        .ok_or_else(|| ArtifactError::MissingOutput {
            key: m.key.to_hex(),
            stage: m.description.stage.clone(),
            output: output.into(),
        })?;
    Ok(store.get_value(r)?)
}
