//! Stage outputs as they live in the store: typed views over memory-mapped blobs.
//!
//! Layouts (all little-endian, row-major as the store writes them):
//! * eigenbasis: `values` f64 [k]; `vectors` f64 [k, n] — row-major [k, n] is column-major
//!   n × k, faer's own layout, so the basis is viewed in place; `mass` f64 [n].
//! * geodesics: `distances` f32 [n, n]; `diameter` f64 [1].
//! * shot: `descriptors` f32 [n, 352].
//! * maps: `map` u32 [n_source] (one target vertex per source vertex); `fmap` f64 [k_i, k_j].
//!
//! Point maps are index arrays: every map is range-checked when it is opened (its length is the
//! source's vertex count, every entry below the target's), so a corrupt value is an
//! [`ArtifactError::Corrupt`] — which `Engine::cached` turns into a quarantine and a recompute —
//! and never an out-of-bounds panic in a stage, the evaluation or an export.
//!
//! Opening checks sizes, headers and index ranges only. Each artifact keeps the references of
//! the blobs it reads ([`Provenance`]); whoever is about to read their bytes — a stage on its
//! miss path, a command writing maps — has them fully verified first (`Engine::verify_inputs`),
//! so a hit that nothing reads is never hashed.

use cycomatch_cache::{ActionKey, ArrayBlob, BlobRef, Digest, Manifest, Store};
use cycomatch_stages::fmap::{DistanceMatrix, Spectrum};
use faer::MatRef;

/// Errors reading an artifact: the store's, or a manifest missing an output it should have.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactError {
    #[error(transparent)]
    Cache(#[from] cycomatch_cache::CacheError),
    #[error("cache entry {key} (stage {stage}) has no output named {output:?}: the store was written by another version; run `cycomatch cache verify --repair`")]
    MissingOutput {
        key: String,
        stage: String,
        output: String,
    },
    /// An output whose values cannot be what its stage wrote (an index out of range).
    #[error("cache entry {key}: output {output:?} (blob {digest}) {detail}")]
    Corrupt {
        key: String,
        output: String,
        digest: Digest,
        detail: String,
    },
    #[error("cache entry {key}: output {output:?} has shape {shape:?}, expected {expected}")]
    Shape {
        key: String,
        output: &'static str,
        shape: Vec<usize>,
        expected: String,
    },
}

/// The blobs an artifact reads and the entry that made them: what is verified before they are
/// read, and what is reported (and recomputed) when one fails.
#[derive(Debug, Clone)]
pub struct Provenance {
    pub key: ActionKey,
    pub stage: String,
    /// The entry's label as its manifest records it (`eigenbasis/tr_reg_000`).
    pub label: String,
    /// (output name, blob).
    pub blobs: Vec<(String, BlobRef)>,
}

impl Provenance {
    /// The outputs `names` of entry `m` (those it has).
    pub(crate) fn of(m: &Manifest, names: &[&str]) -> Provenance {
        Provenance {
            key: m.key,
            stage: m.description.stage.clone(),
            label: m.label.clone(),
            blobs: names
                .iter()
                .filter_map(|n| m.outputs.get(*n).map(|r| (n.to_string(), r.clone())))
                .collect(),
        }
    }
}

pub(crate) fn output<T: cycomatch_cache::Element>(
    store: &Store,
    m: &Manifest,
    name: &str,
) -> Result<ArrayBlob<T>, ArtifactError> {
    let r = m
        .outputs
        .get(name)
        .ok_or_else(|| ArtifactError::MissingOutput {
            key: m.key.to_hex(),
            stage: m.description.stage.clone(),
            output: name.to_string(),
        })?;
    Ok(store.open_array::<T>(r)?)
}

pub(crate) fn shape_error(
    m: &Manifest,
    output: &'static str,
    shape: &[usize],
    expected: String,
) -> ArtifactError {
    ArtifactError::Shape {
        key: m.key.to_hex(),
        output,
        shape: shape.to_vec(),
        expected,
    }
}

/// A digest of everything an entry produced: downstream keys use it, so a recomputation that
/// gives the same bytes leaves them unchanged.
pub fn outputs_digest(m: &Manifest) -> Digest {
    let mut bytes = Vec::new();
    for (name, r) in &m.outputs {
        bytes.extend_from_slice(&(name.len() as u64).to_le_bytes());
        bytes.extend_from_slice(name.as_bytes());
        bytes.extend_from_slice(r.digest.to_hex().as_bytes());
    }
    Digest::of_bytes(&bytes)
}

pub struct EigenArtifact {
    pub digest: Digest,
    pub provenance: Provenance,
    values: ArrayBlob<f64>,
    vectors: ArrayBlob<f64>,
    mass: ArrayBlob<f64>,
    n: usize,
    k: usize,
}

impl EigenArtifact {
    pub fn open(store: &Store, m: &Manifest) -> Result<Self, ArtifactError> {
        let values = output::<f64>(store, m, "values")?;
        let vectors = output::<f64>(store, m, "vectors")?;
        let mass = output::<f64>(store, m, "mass")?;
        let &[k, n] = vectors.shape() else {
            return Err(shape_error(m, "vectors", vectors.shape(), "[k, n]".into()));
        };
        if values.len() != k || mass.len() != n {
            return Err(shape_error(
                m,
                "values",
                values.shape(),
                format!("[{k}] with mass [{n}]"),
            ));
        }
        Ok(EigenArtifact {
            digest: outputs_digest(m),
            provenance: Provenance::of(m, &["values", "vectors", "mass"]),
            values,
            vectors,
            mass,
            n,
            k,
        })
    }

    pub fn spectrum(&self) -> Spectrum<'_> {
        Spectrum {
            values: self.values.as_slice(),
            vectors: MatRef::from_column_major_slice(self.vectors.as_slice(), self.n, self.k),
            mass: self.mass.as_slice(),
        }
    }

    pub fn area(&self) -> f64 {
        self.mass.as_slice().iter().sum()
    }

    /// The shape's vertex count.
    pub fn vertices(&self) -> usize {
        self.n
    }

    /// The stored `vectors` blob as it is mapped: k rows of n (row-major [k, n]), so column-major
    /// n × k. For callers that view the bytes in place (the Python bindings).
    pub fn vectors_mapped(&self) -> &[f64] {
        self.vectors.as_slice()
    }
}

pub struct GeodesicArtifact {
    pub digest: Digest,
    pub provenance: Provenance,
    distances: ArrayBlob<f32>,
    pub diameter: f64,
    n: usize,
}

impl GeodesicArtifact {
    pub fn open(store: &Store, m: &Manifest) -> Result<Self, ArtifactError> {
        let distances = output::<f32>(store, m, "distances")?;
        let diameter = output::<f64>(store, m, "diameter")?;
        let &[n, n2] = distances.shape() else {
            return Err(shape_error(
                m,
                "distances",
                distances.shape(),
                "[n, n]".into(),
            ));
        };
        if n != n2 || diameter.len() != 1 {
            return Err(shape_error(
                m,
                "distances",
                distances.shape(),
                "a square matrix and one diameter".into(),
            ));
        }
        Ok(GeodesicArtifact {
            digest: outputs_digest(m),
            provenance: Provenance::of(m, &["distances", "diameter"]),
            diameter: diameter[0],
            distances,
            n,
        })
    }

    pub fn matrix(&self) -> DistanceMatrix<'_> {
        DistanceMatrix::new(self.n, self.distances.as_slice()).expect("shape checked on open")
    }

    /// The mapped n × n matrix, row-major, in canonical vertex order.
    pub fn distances(&self) -> &[f32] {
        self.distances.as_slice()
    }

    /// The shape's vertex count.
    pub fn vertices(&self) -> usize {
        self.n
    }
}

pub struct ShotArtifact {
    pub digest: Digest,
    pub provenance: Provenance,
    descriptors: ArrayBlob<f32>,
    n: usize,
    dim: usize,
}

impl ShotArtifact {
    pub fn open(store: &Store, m: &Manifest) -> Result<Self, ArtifactError> {
        let descriptors = output::<f32>(store, m, "descriptors")?;
        let &[n, dim] = descriptors.shape() else {
            return Err(shape_error(
                m,
                "descriptors",
                descriptors.shape(),
                "[n, dim]".into(),
            ));
        };
        Ok(ShotArtifact {
            digest: outputs_digest(m),
            provenance: Provenance::of(m, &["descriptors"]),
            descriptors,
            n,
            dim,
        })
    }

    pub fn matrix(&self) -> MatRef<'_, f32> {
        MatRef::from_row_major_slice(self.descriptors.as_slice(), self.n, self.dim)
    }

    /// The mapped n × dim descriptors, row-major, in canonical vertex order.
    pub fn descriptors(&self) -> (&[f32], [usize; 2]) {
        (self.descriptors.as_slice(), [self.n, self.dim])
    }

    /// The shape's vertex count.
    pub fn vertices(&self) -> usize {
        self.n
    }
}

/// Range check of a point map from a shape of `n_source` vertices to one of `n_target`.
fn check_map(
    m: &Manifest,
    output: &str,
    map: &ArrayBlob<u32>,
    (n_source, n_target): (usize, usize),
) -> Result<(), ArtifactError> {
    let corrupt = |detail: String| ArtifactError::Corrupt {
        key: m.key.to_hex(),
        output: output.to_string(),
        digest: map.digest(),
        detail,
    };
    if map.len() != n_source {
        return Err(corrupt(format!(
            "holds {} entries for a source of {n_source} vertices",
            map.len()
        )));
    }
    if let Some((i, &v)) = map
        .iter()
        .enumerate()
        .find(|&(_, &v)| v as usize >= n_target)
    {
        return Err(corrupt(format!(
            "maps source vertex {i} to vertex {v}, but the target has {n_target} vertices"
        )));
    }
    Ok(())
}

/// A point map, and the functional map behind it when there is one.
pub struct MapArtifact {
    pub digest: Digest,
    /// The point map's blob alone (what most readers read) and the functional map's.
    pub map_provenance: Provenance,
    pub fmap_provenance: Provenance,
    map: ArrayBlob<u32>,
    fmap: Option<ArrayBlob<f64>>,
    /// What each outer iteration of Algorithm 1 did (landmarks, dimension), when it made this map.
    pub rounds: Option<Vec<cycomatch_stages::fmap::algorithm1::IterationReport>>,
    /// Which start Algorithm 1 kept, when it refined two.
    pub start: Option<super::stages::start_selection::StartChoice>,
}

impl MapArtifact {
    /// The entry's `map` (and `fmap`) between shapes of `vertices` = (source, target) vertex
    /// counts, range-checked; its digest is that of all the entry's outputs, as `status`
    /// derives it.
    pub fn open(
        store: &Store,
        m: &Manifest,
        vertices: (usize, usize),
    ) -> Result<Self, ArtifactError> {
        let map = output::<u32>(store, m, "map")?;
        check_map(m, "map", &map, vertices)?;
        let fmap = match m.outputs.contains_key("fmap") {
            true => Some(output::<f64>(store, m, "fmap")?),
            false => None,
        };
        let rounds = match m.outputs.get("iterations") {
            Some(r) => Some(store.get_value(r)?),
            None => None,
        };
        let start = match m.outputs.get("start") {
            Some(r) => Some(store.get_value(r)?),
            None => None,
        };
        Ok(MapArtifact {
            digest: outputs_digest(m),
            map_provenance: Provenance::of(m, &["map"]),
            fmap_provenance: Provenance::of(m, &["fmap"]),
            map,
            fmap,
            rounds,
            start,
        })
    }

    /// One map among several in an entry (the collection stage stores `map/{edge}`), with
    /// its digest taken from just those outputs.
    pub fn open_named(
        store: &Store,
        m: &Manifest,
        map_name: &str,
        fmap_name: Option<&str>,
        vertices: (usize, usize),
    ) -> Result<Self, ArtifactError> {
        let map = output::<u32>(store, m, map_name)?;
        check_map(m, map_name, &map, vertices)?;
        let fmap = match fmap_name {
            Some(f) => Some(output::<f64>(store, m, f)?),
            None => None,
        };
        Ok(MapArtifact {
            digest: named_map_digest(m, map_name, fmap_name),
            map_provenance: Provenance::of(m, &[map_name]),
            fmap_provenance: Provenance::of(m, fmap_name.as_slice()),
            map,
            fmap,
            rounds: None,
            start: None,
        })
    }

    pub fn map(&self) -> &[u32] {
        self.map.as_slice()
    }

    /// The mapped functional map, row-major, with its shape [k_source, k_target].
    pub fn fmap_mapped(&self) -> Option<(&[f64], [usize; 2])> {
        self.fmap.as_ref().map(|f| {
            let s = f.shape();
            (f.as_slice(), [s[0], s[1]])
        })
    }

    /// The point map's blob and, when there is one, the functional map's.
    pub fn provenance(&self) -> Provenance {
        let mut p = self.map_provenance.clone();
        p.blobs.extend(self.fmap_provenance.blobs.iter().cloned());
        p
    }

    /// The functional map as a k_i × k_j view (stored row-major, so viewed transposed-free by rows).
    pub fn fmap(&self) -> Option<MatRef<'_, f64>> {
        self.fmap.as_ref().map(|f| {
            let s = f.shape();
            MatRef::from_row_major_slice(f.as_slice(), s[0], s[1])
        })
    }
}

/// The digest of one map of a collection entry (`map/{e}`, with `fmap/{e}`), as
/// [`MapArtifact::open_named`] gives it and `status` derives it: of those outputs' digests.
pub fn named_map_digest(m: &Manifest, map_name: &str, fmap_name: Option<&str>) -> Digest {
    let hex = |n: &str| {
        m.outputs
            .get(n)
            .map(|r| r.digest.to_hex())
            .unwrap_or_default()
    };
    let mut bytes = hex(map_name).into_bytes();
    if let Some(f) = fmap_name {
        bytes.extend_from_slice(hex(f).as_bytes());
    }
    Digest::of_bytes(&bytes)
}

/// A faer matrix as row-major data for `put_array` with shape [rows, cols].
pub fn row_major(m: MatRef<'_, f64>) -> Vec<f64> {
    let mut out = Vec::with_capacity(m.nrows() * m.ncols());
    for r in 0..m.nrows() {
        for c in 0..m.ncols() {
            out.push(m[(r, c)]);
        }
    }
    out
}
