//! What a stage's key is derived from in a dry run (`status`, `cache why`): the pipeline, the
//! collection, the instance, and the output digests of the instances it reads, which the dry
//! run found in the store.

use crate::collection::Collection;
use crate::engine::keys::CollectionDigests;
use crate::instances::{Instance, Task};
use crate::pipeline::config::PipelineConfig;
use crate::pipeline::ShapeParams;
use cycomatch_cache::{Digest, Manifest};

/// One instance's key inputs (see the module doc). Every instance it reads is fresh: a dry run
/// keys an instance only once all its inputs are in the store.
pub struct KeyInputs<'a> {
    pub config: &'a PipelineConfig,
    pub collection: &'a Collection,
    pub names: &'a [String],
    pub edges: &'a [(usize, usize)],
    /// Every shape's mesh digest, by shape index.
    pub meshes: &'a [Digest],
    /// The whole instance list, and the instance keyed.
    pub list: &'a [Instance],
    pub instance: &'a Instance,
    /// A per-shape instance's parameters (its shape's, with its overrides).
    pub shape_params: Option<&'a ShapeParams>,
    /// Per input of the instance: its output digest.
    pub inputs: Vec<Digest>,
    /// Per input of the instance: its manifest, kept for collection stages (whose one entry
    /// holds every edge's map).
    pub input_manifests: Vec<Option<&'a Manifest>>,
    /// The output digest of a per-shape stage (by name) of shape `s`, when it is fresh.
    pub per_shape: &'a dyn Fn(&str, usize) -> Option<Digest>,
}

impl KeyInputs<'_> {
    /// The output digest of input `r`.
    pub fn input(&self, r: usize) -> Digest {
        self.inputs[r]
    }

    /// The stage of input `r`.
    pub fn input_stage(&self, r: usize) -> &'static str {
        self.list[self.instance.inputs[r]].stage
    }

    /// A per-shape instance's mesh digest and parameters.
    pub fn shape(&self) -> (Digest, &ShapeParams) {
        let s = self.instance.shape.expect("a per-shape instance");
        let p = self
            .shape_params
            .expect("a per-shape instance's parameters");
        (self.meshes[s], p)
    }

    /// The edge (shape indices) an edge stage's instance belongs to.
    pub fn edge(&self) -> (usize, usize) {
        match self.instance.task {
            Some(Task::Initial(e) | Task::Refine(e, _)) => self.edges[e],
            t => unreachable!("{} is not an edge stage ({t:?})", self.instance.label()),
        }
    }

    /// The digest of shape `s`'s `stage` output, which the stage's key needs.
    pub fn per_shape_digest(&self, stage: &str, s: usize) -> Digest {
        (self.per_shape)(stage, s)
            .unwrap_or_else(|| panic!("{stage} of shape {s} exists and is fresh"))
    }

    /// A collection stage's pairwise maps and eigenbases: its inputs after the first `skip`
    /// (every edge's pairwise output, then every shape's eigenbasis).
    pub fn pairwise_and_eigen(&self, skip: usize) -> (Vec<Digest>, Vec<Digest>) {
        let rest = &self.inputs[skip..];
        let (pw, eg) = rest.split_at(rest.len() - self.names.len());
        (pw.to_vec(), eg.to_vec())
    }

    /// What the collection stages' keys read: the graph, and the given digests.
    pub fn collection_digests<'b>(
        &'b self,
        pairwise: &'b [Digest],
        eigen: &'b [Digest],
    ) -> CollectionDigests<'b> {
        CollectionDigests {
            edges: self.edges,
            names: self.names,
            pairwise,
            eigen,
            meshes: self.meshes,
        }
    }
}
