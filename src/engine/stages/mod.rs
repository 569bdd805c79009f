//! One definition per stage, and the one table of them (docs/architecture.md, "Adding a stage").
//!
//! Each file here defines one stage for the pipeline ([`PipelineStage`]): its `stages/` marker
//! (name, version, parameter type), the pipeline-file section its parameters come from, the
//! stages whose outputs its key names (by marker), its key (through `engine::keys`, the one
//! place keys are derived), how a miss is computed and stored, and how its entry is opened.
//! [`Engine::run_stage`] is the one path every stage goes through the store by: key, label,
//! look up, compute and put on a miss, open.
//!
//! [`ALL`] lists every stage once, in the order `status` lists instances. The instance list
//! (`crate::instances`) names stages by these definitions, `status` and `cache why` derive each
//! instance's key and section from its table row ([`StageInfo::key`], [`StageInfo::section`]),
//! `graph` labels per-shape nodes from it, and a test checks every instance reads only the stages
//! its row declares ([`StageInfo::inputs`]). The scheduler runs the tasks `instances::tasks`
//! derives from that list, a sharded run's phase of a task being its stages' scope
//! (`scheduler::Phase::of`).
//!
//! | file | stage |
//! |---|---|
//! | `eigenbasis.rs`, `geodesics.rs`, `sampled_geodesics.rs`, `shot.rs` | per shape |
//! | `initial_map.rs`, `given_map.rs`, `algorithm1.rs`, `zoomout.rs`, `start_selection.rs` | per edge |
//! | `cycle_basis.rs`, `cycle_weights.rs`, `consistency.rs`, `consistent_pointmaps.rs`, `consistent_zoomout.rs` | per collection |
//! | `evaluation.rs` | per method |

pub mod algorithm1;
pub mod consistency;
pub mod consistent_pointmaps;
pub mod consistent_zoomout;
pub mod cycle_basis;
pub mod cycle_weights;
pub mod eigenbasis;
pub mod evaluation;
pub mod geodesics;
pub mod given_map;
pub mod initial_map;
pub mod sampled_geodesics;
pub mod shot;
pub mod start_selection;
pub mod zoomout;

mod collection;
mod key_inputs;
mod outputs;

pub use collection::OnCollection;
pub use key_inputs::KeyInputs;
pub(crate) use outputs::{map_outputs, open_edge_maps, put_edge_maps, value};

use super::artifacts::ArtifactError;
use super::{Engine, EngineError};
use cycomatch_cache::{BlobRef, KeyDescription, Manifest, Store};
use cycomatch_stages::Stage;
use std::collections::BTreeMap;

/// What a stage's miss stores: its outputs by name.
pub type Outputs = BTreeMap<String, BlobRef>;

/// How many instances a stage has: one per shape, per directed edge, for the whole
/// collection, or per evaluated method.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    Shape,
    Edge,
    Collection,
    Method,
}

/// One stage of the pipeline: everything about it the engine, `status`, `graph` and the
/// scheduler need, in the stage's own file.
pub trait PipelineStage {
    /// The `stages/` marker: the name and version that enter the key, and the parameter type.
    type Marker: Stage;
    /// Its instances' scope.
    const SCOPE: Scope;
    /// The pipeline-file section its parameters come from (`None`: it has none of its own).
    const SECTION: Option<&'static str>;
    /// Whether its key names the section's keys bare (`k`), so that a changed one is reported
    /// as `section.k`, as users write it. Keys that already name them in full
    /// (`consistency.beta`) or by other names (the start selection's `criterion`) say `false`.
    const BARE_PARAMS: bool;
    /// The stages whose outputs its key names (an instance reads some of these, by marker name).
    const INPUTS: &'static [&'static str];
    /// Per-shape stages of its edge's two shapes that its key may name beyond its instance's
    /// inputs (the start selection's criterion reads what its two refinements read).
    const ALSO_READS: &'static [&'static str] = &[];

    /// What one instance is computed from: the opened upstream artifacts, shapes, parameters.
    type Inputs<'a>;
    /// The typed view of its stored outputs.
    type Artifact;

    /// The label's target: a shape name, `source->target`, `collection`, a method.
    fn target(inputs: &Self::Inputs<'_>) -> String;
    /// Its key from the opened inputs (the run's).
    fn describe(inputs: &Self::Inputs<'_>) -> Result<KeyDescription, EngineError>;
    /// Its key from its inputs' digests alone (the dry run's: `status`, `cache why`); the same
    /// `engine::keys` function as [`PipelineStage::describe`], so the two cannot disagree.
    fn key(k: &KeyInputs) -> Result<KeyDescription, EngineError>;
    /// Computes a miss and stores its outputs (verifying first the input blobs it reads).
    fn compute(
        engine: &Engine,
        store: &Store,
        inputs: &Self::Inputs<'_>,
    ) -> Result<Outputs, EngineError>;
    /// Opens a stored entry (a hit, or what `compute` just stored), with its cheap checks.
    fn open(
        store: &Store,
        m: &Manifest,
        inputs: &Self::Inputs<'_>,
    ) -> Result<Self::Artifact, ArtifactError>;
}

/// A per-shape stage's inputs: the shape and its parameters (the section with its overrides).
pub struct OnShape<'a, P> {
    pub shape: &'a super::ShapeInput,
    pub params: &'a P,
}

/// The name a stage is keyed, labelled and listed under: its marker's.
pub const fn name<S: PipelineStage>() -> &'static str {
    <S::Marker as Stage>::NAME
}

/// A stage's row in [`ALL`]: what is known of it without any input.
#[derive(Debug, Clone, Copy)]
pub struct StageInfo {
    pub name: &'static str,
    pub version: u32,
    pub scope: Scope,
    pub section: Option<&'static str>,
    pub bare_params: bool,
    pub inputs: &'static [&'static str],
    pub also_reads: &'static [&'static str],
    /// [`PipelineStage::key`].
    pub key: fn(&KeyInputs) -> Result<KeyDescription, EngineError>,
}

impl StageInfo {
    /// The section a changed parameter of this stage is reported under (`eigenbasis.k`).
    pub fn reason_section(&self) -> Option<&'static str> {
        self.section.filter(|_| self.bare_params)
    }
}

/// The table row of `S`.
pub const fn info<S: PipelineStage>() -> StageInfo {
    StageInfo {
        name: name::<S>(),
        version: <S::Marker as Stage>::VERSION,
        scope: S::SCOPE,
        section: S::SECTION,
        bare_params: S::BARE_PARAMS,
        inputs: S::INPUTS,
        also_reads: S::ALSO_READS,
        key: S::key,
    }
}

/// Every stage, once, in the order `status` lists their instances. The sampled geodesics are
/// the `geodesics` stage in another form (same marker, same key function; `geodesics.rs` keys
/// both), so they have no row of their own.
pub const ALL: &[StageInfo] = &[
    info::<eigenbasis::Eigenbasis>(),
    info::<geodesics::GeodesicsStage>(),
    info::<shot::ShotStage>(),
    info::<initial_map::InitialMapStage>(),
    info::<given_map::GivenMapStage>(),
    info::<algorithm1::Algorithm1Stage>(),
    info::<zoomout::ZoomOutStage>(),
    info::<start_selection::StartSelectionStep>(),
    info::<cycle_basis::CycleBasis>(),
    info::<cycle_weights::CycleWeights>(),
    info::<consistency::ConsistencySolve>(),
    info::<consistent_pointmaps::ConsistentPointMaps>(),
    info::<consistent_zoomout::ConsistentZoomOut>(),
    info::<evaluation::Evaluation>(),
];

/// The table row of the stage named `name`.
pub fn find(name: &str) -> Option<&'static StageInfo> {
    ALL.iter().find(|s| s.name == name)
}

impl Engine {
    /// One instance of stage `S` through the store: its key and label from `S`, a hit opened
    /// with `S::open`, a miss computed with `S::compute`, stored and recorded (`Engine::cached`).
    pub fn run_stage<S: PipelineStage>(
        &self,
        inputs: &S::Inputs<'_>,
    ) -> Result<S::Artifact, EngineError> {
        let stage = name::<S>();
        let description = S::describe(inputs)?;
        let label = format!("{stage}/{}", S::target(inputs));
        self.cached(
            stage,
            &label,
            &description,
            |store| S::compute(self, store, inputs),
            |store, m| S::open(store, m, inputs),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every stage has one row, under its marker's name, and reads only stages listed before it
    /// (the table is in dependency order, as `status` walks it).
    #[test]
    fn the_table_lists_each_stage_once_after_its_inputs() {
        for (n, s) in ALL.iter().enumerate() {
            assert_eq!(find(s.name).map(|f| f.version), Some(s.version));
            assert_eq!(ALL.iter().filter(|t| t.name == s.name).count(), 1);
            for input in s.inputs.iter().chain(s.also_reads) {
                let at = ALL.iter().position(|t| t.name == *input);
                assert!(at.is_some_and(|a| a < n), "{} reads {input}", s.name);
            }
        }
    }

    /// Every stage's section is a section of the pipeline file (a field of `PipelineConfig`,
    /// whose serde name is what users write).
    #[test]
    fn every_section_is_one_of_the_pipeline_file() {
        let config = crate::run::pair::settings(&[]).unwrap();
        let file = serde_json::to_value(&config).unwrap();
        for s in ALL {
            if let Some(section) = s.section {
                assert!(file.get(section).is_some(), "{}: no [{section}]", s.name);
            }
        }
    }

    /// The per-shape stages' sections are exactly those that take per-shape overrides.
    #[test]
    fn per_shape_sections_are_the_overridable_ones() {
        let sections: Vec<&str> = ALL
            .iter()
            .filter(|s| s.scope == Scope::Shape)
            .filter_map(|s| s.section)
            .collect();
        assert_eq!(sections, crate::pipeline::overrides::PER_SHAPE_SECTIONS);
    }

    /// Every row's dry-run key names its stage and its marker's VERSION, on every instance of a
    /// pipeline with every stage: bumping a marker's VERSION changes the key of each instance
    /// of its stage, and no stage is keyed under another's name. (The given map, which no dry
    /// run can key, says so.)
    #[test]
    fn every_key_names_its_stage_and_version() {
        use crate::instances::{instances, pair, Pipeline};
        let (config, _) = crate::pipeline::load::config_from(
            "[collection]\nsynthetic = {}\n\
             [pairwise]\ninit = \"fit_and_shot\"\nrefiners = [\"algorithm1\", \"zoomout\"]\n\
             [consistent_zoomout]\nenabled = true\n",
            &[],
            std::path::Path::new("p.toml"),
        )
        .unwrap();
        let shapes: Vec<crate::engine::ShapeInput> = (0..3)
            .map(|s| {
                let mesh = cycomatch_stages::primitives::icosphere(1);
                crate::engine::ShapeInput::new(format!("s{s}"), mesh)
            })
            .collect();
        let collection = crate::collection::Collection {
            shapes,
            truth: crate::collection::GroundTruth::None,
            symmetric: None,
            source: "synthetic".into(),
        };
        let names: Vec<String> = collection.shapes.iter().map(|s| s.name.clone()).collect();
        let meshes: Vec<_> = collection.shapes.iter().map(|s| s.digest).collect();
        let params: Vec<_> = names
            .iter()
            .map(|n| config.shape_params(n).unwrap())
            .collect();
        let edges = [(0, 1), (1, 2), (2, 0), (1, 0)];
        let list = instances(&Pipeline {
            config: &config,
            shapes: &names,
            edges: &edges,
            geodesics: true,
            evaluation: true,
        });
        // Each instance's output digest stands in for what a store would hold; a collection
        // entry's manifest (whose per-edge maps the evaluation names) is an empty one.
        let digest = |x: usize| cycomatch_cache::Digest::of_bytes(&(x as u64).to_le_bytes());
        let empty = cycomatch_cache::KeyDescription::from_serialize("test", 1, &()).unwrap();
        let manifest = Manifest {
            key: empty.key(),
            description: empty,
            label: "test/collection".into(),
            outputs: BTreeMap::new(),
            created: 0,
            compute_seconds: None,
        };
        let per_shape = |st: &str, s: usize| {
            list.iter()
                .position(|i| i.stage == st && i.shape == Some(s))
                .map(digest)
        };
        let key_of = |list: &[crate::instances::Instance], n: usize| {
            let inst = &list[n];
            let row = find(inst.stage).unwrap();
            let k = KeyInputs {
                config: &config,
                collection: &collection,
                names: &names,
                edges: &edges,
                meshes: &meshes,
                list,
                instance: inst,
                shape_params: inst.shape.map(|s| &params[s]),
                inputs: inst.inputs.iter().map(|&x| digest(x)).collect(),
                input_manifests: inst
                    .inputs
                    .iter()
                    .map(|&x| {
                        (find(list[x].stage).unwrap().scope == Scope::Collection)
                            .then_some(&manifest)
                    })
                    .collect(),
                per_shape: &per_shape,
            };
            ((row.key)(&k), row)
        };
        for n in 0..list.len() {
            let (d, row) = key_of(&list, n);
            let d = d.unwrap_or_else(|e| panic!("{}: {e}", list[n].label()));
            assert_eq!((d.stage.as_str(), d.version), (row.name, row.version));
        }
        let given = pair(&config, None, None, false);
        let at = given
            .iter()
            .position(|i| i.stage == name::<given_map::GivenMapStage>());
        assert!(key_of(&given, at.unwrap()).0.is_err());
    }
}
