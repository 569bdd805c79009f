//! What enters each stage's cache key, in one place (change a stage's VERSION when this list
//! changes for it). Both the engine (to run) and `status` / `cache why` (to explain without
//! running) derive keys from here, so they can never disagree.
//!
//! | stage | parameters | inputs |
//! |---|---|---|
//! | eigenbasis | `[eigenbasis]` with the shape's overrides | mesh content digest |
//! | geodesics | `[geodesics]` with the shape's overrides | mesh content digest |
//! | shot | `[shot]` with the shape's overrides | mesh content digest |
//! | initial_map (SHOT) | method | both shapes' SHOT outputs |
//! | initial_map (fit) | method, `[descriptor_fit]` | both shapes' eigenbasis outputs and mesh digests |
//! | algorithm1 | `[refine]` | initial map (and the alternative one with `init = "fit_and_shot"`), both eigenbases, both geodesic matrices |
//! | zoomout | `[zoomout]` | initial map, both eigenbases |
//! | cycle_basis | the edge list | – |
//! | cycle_weights | `[cycles]`, the edge list | the cycle basis |
//! | consistency (the Eq. 12 solve) | `[consistency]` `k beta mu max_iterations tolerance gradient_tolerance memory`, the edge list | the weighted cycles, every edge's pairwise map, every eigenbasis |
//! | consistent_pointmaps | `[consistency]` `point_maps latent_k latent_ratio latent_objective_tolerance repair repair_threshold` (the tolerance only where the iterative solver may run), the edge list | the weighted cycles, the solve, every edge's pairwise map, every eigenbasis, every mesh |
//! | consistent_zoomout | `[consistent_zoomout]`, the edge list | every edge's pairwise map, every eigenbasis, every mesh |
//!
//! A shape's parameters come from `PipelineConfig::shape_params` (the global section with its
//! `[shapes.<name>.<section>]` overrides), so an override changes that shape's key only.
//!
//! Inputs are digests of the upstream *outputs*, never of upstream keys: a recomputation
//! that reproduces the same bytes leaves everything downstream valid.

use super::stages::start_selection::SelectionInputs;
use super::{describe, EngineError};
use cycomatch_cache::{Digest, KeyDescription};
use cycomatch_stages::eigen::EigenbasisStage;
use cycomatch_stages::fmap::algorithm1::Algorithm1;
use cycomatch_stages::fmap::initial::{InitialMap, InitialMapParams, InitialMethod};
use cycomatch_stages::fmap::lmd::LmdVariant;
use cycomatch_stages::fmap::multistart::{StartSelection, StartSelectionStage};
use cycomatch_stages::fmap::zoomout::ZoomOut;
use cycomatch_stages::fmap::{Algorithm1Params, DescriptorFitParams, ZoomOutParams};
use cycomatch_stages::geodesic::{GeodesicParams, Geodesics};
use cycomatch_stages::shot::{Shot, ShotParams};

pub fn eigenbasis(
    mesh: Digest,
    p: &cycomatch_stages::eigen::EigenParams,
) -> Result<KeyDescription, EngineError> {
    Ok(describe::<EigenbasisStage>(p)?.input("mesh", mesh))
}

pub fn geodesics(mesh: Digest, p: &GeodesicParams) -> Result<KeyDescription, EngineError> {
    Ok(describe::<Geodesics>(p)?.input("mesh", mesh))
}

pub fn shot(mesh: Digest, p: &ShotParams) -> Result<KeyDescription, EngineError> {
    Ok(describe::<Shot>(p)?.input("mesh", mesh))
}

pub fn initial_shot(
    source_shot: Digest,
    target_shot: Digest,
) -> Result<KeyDescription, EngineError> {
    let params = InitialMapParams {
        method: InitialMethod::Shot,
        descriptor_fit: None,
        fit_version: None,
    };
    Ok(describe::<InitialMap>(&params)?
        .input("source_shot", source_shot)
        .input("target_shot", target_shot))
}

/// The fit's inputs: both eigenbases, and both meshes (the orientation term needs the faces).
pub struct FitDigests {
    pub source_eigen: Digest,
    pub target_eigen: Digest,
    pub source_mesh: Digest,
    pub target_mesh: Digest,
}

pub fn initial_fit(
    d: &FitDigests,
    fit: &DescriptorFitParams,
) -> Result<KeyDescription, EngineError> {
    let params = InitialMapParams {
        method: InitialMethod::DescriptorFit,
        descriptor_fit: Some(fit.clone()),
        fit_version: Some(
            <cycomatch_stages::fmap::fit::DescriptorFit as cycomatch_stages::Stage>::VERSION,
        ),
    };
    Ok(describe::<InitialMap>(&params)?
        .input("source_eigen", d.source_eigen)
        .input("target_eigen", d.target_eigen)
        .input("source_mesh", d.source_mesh)
        .input("target_mesh", d.target_mesh))
}

pub struct PairDigests {
    pub initial: Digest,
    pub source_eigen: Digest,
    pub target_eigen: Digest,
}

/// Algorithm 1 from `d.initial` (each start of a two-start edge is one such instance).
pub fn algorithm1(
    d: &PairDigests,
    source_geo: Digest,
    target_geo: Digest,
    p: &Algorithm1Params,
) -> Result<KeyDescription, EngineError> {
    Ok(describe::<Algorithm1>(p)?
        .input("initial", d.initial)
        .input("source_eigen", d.source_eigen)
        .input("target_eigen", d.target_eigen)
        .input("source_geodesics", source_geo)
        .input("target_geodesics", target_geo))
}

/// The choice between two refined maps: both maps' outputs are inputs, and what the criterion
/// reads (coverage: the target's eigenbasis, for its vertex count; distortion: both eigenbases
/// and geodesic matrices, and the LMD variant; SHOT agreement: the source eigenbasis, for its
/// vertex areas, and both shapes' SHOT descriptors).
pub fn start_selection(
    first: Digest,
    second: Digest,
    inputs: &SelectionInputs,
    criterion: StartSelection,
) -> Result<KeyDescription, EngineError> {
    start_selection_from_digests(
        first,
        second,
        &SelectionDigests {
            source_eigen: inputs.source.digest,
            target_eigen: inputs.target.digest,
            source_geodesics: inputs.source_geo.digest,
            target_geodesics: inputs.target_geo.digest,
            source_shot: inputs.source_shot.digest,
            target_shot: inputs.target_shot.digest,
        },
        inputs.lmd,
        criterion,
    )
}

/// The digests [`start_selection`] may name (what `status` knows before anything is opened).
pub struct SelectionDigests {
    pub source_eigen: Digest,
    pub target_eigen: Digest,
    pub source_geodesics: Digest,
    pub target_geodesics: Digest,
    pub source_shot: Digest,
    pub target_shot: Digest,
}

pub fn start_selection_from_digests(
    first: Digest,
    second: Digest,
    d: &SelectionDigests,
    lmd: LmdVariant,
    criterion: StartSelection,
) -> Result<KeyDescription, EngineError> {
    #[derive(serde::Serialize)]
    struct Params {
        criterion: StartSelection,
        #[serde(skip_serializing_if = "Option::is_none")]
        lmd: Option<LmdVariant>,
    }
    let uses_distortion = matches!(
        criterion,
        StartSelection::Distortion | StartSelection::Combined
    );
    let lmd = uses_distortion.then_some(lmd);
    let desc = KeyDescription::from_serialize(
        <StartSelectionStage as cycomatch_stages::Stage>::NAME,
        <StartSelectionStage as cycomatch_stages::Stage>::VERSION,
        &Params { criterion, lmd },
    )
    .map_err(|e| {
        EngineError::stage(
            <StartSelectionStage as cycomatch_stages::Stage>::NAME,
            "parameters",
            e,
        )
    })?
    .input("first", first)
    .input("second", second);
    Ok(match criterion {
        StartSelection::Coverage => desc.input("target_eigen", d.target_eigen),
        StartSelection::Distortion => desc
            .input("source_eigen", d.source_eigen)
            .input("target_eigen", d.target_eigen)
            .input("source_geodesics", d.source_geodesics)
            .input("target_geodesics", d.target_geodesics),
        StartSelection::ShotAgreement => desc
            .input("source_eigen", d.source_eigen)
            .input("source_shot", d.source_shot)
            .input("target_shot", d.target_shot),
        StartSelection::Combined => desc
            .input("source_eigen", d.source_eigen)
            .input("target_eigen", d.target_eigen)
            .input("source_geodesics", d.source_geodesics)
            .input("target_geodesics", d.target_geodesics)
            .input("source_shot", d.source_shot)
            .input("target_shot", d.target_shot),
    })
}

pub fn zoomout(d: &PairDigests, p: &ZoomOutParams) -> Result<KeyDescription, EngineError> {
    Ok(describe::<ZoomOut>(p)?
        .input("initial", d.initial)
        .input("source_eigen", d.source_eigen)
        .input("target_eigen", d.target_eigen))
}

/// What the collection stages read, as digests: the graph (shape names, edge list), every
/// edge's pairwise output, every shape's eigenbasis output and mesh.
pub struct CollectionDigests<'a> {
    pub edges: &'a [(usize, usize)],
    pub names: &'a [String],
    pub pairwise: &'a [Digest],
    pub eigen: &'a [Digest],
    pub meshes: &'a [Digest],
}

impl CollectionDigests<'_> {
    fn edge_list(&self) -> Vec<[usize; 2]> {
        self.edges.iter().map(|&(i, j)| [i, j]).collect()
    }

    fn with_pairwise(&self, mut d: KeyDescription) -> KeyDescription {
        for (e, digest) in self.pairwise.iter().enumerate() {
            let (i, j) = self.edges[e];
            d = d.input(
                &format!("pairwise/{}->{}", self.names[i], self.names[j]),
                *digest,
            );
        }
        d
    }

    fn with_eigen(&self, mut d: KeyDescription) -> KeyDescription {
        for (i, digest) in self.eigen.iter().enumerate() {
            d = d.input(&format!("eigenbasis/{}", self.names[i]), *digest);
        }
        d
    }

    fn with_meshes(&self, mut d: KeyDescription) -> KeyDescription {
        for (i, digest) in self.meshes.iter().enumerate() {
            d = d.input(&format!("mesh/{}", self.names[i]), *digest);
        }
        d
    }
}

fn collection_key<S: cycomatch_stages::Stage>(
    params: &impl serde::Serialize,
) -> Result<KeyDescription, EngineError> {
    KeyDescription::from_serialize(S::NAME, S::VERSION, params)
        .map_err(|e| EngineError::stage(S::NAME, "parameters", e))
}

/// The cycle basis: the graph (shape names, edge list) alone; no parameter and no input.
pub fn cycle_basis(c: &CollectionDigests) -> Result<KeyDescription, EngineError> {
    #[derive(serde::Serialize)]
    struct Params<'a> {
        shapes: &'a [String],
        edges: Vec<[usize; 2]>,
    }
    collection_key::<cycomatch_stages::cycles::CycleBasisStage>(&Params {
        shapes: c.names,
        edges: c.edge_list(),
    })
}

/// The cycle weights, the sampling and the orientation: `[cycles]` and the graph; input the
/// cycle basis stage's output (it does not look at the maps).
pub fn cycle_weights(
    c: &CollectionDigests,
    cycle_basis: Digest,
    cycles: &cycomatch_stages::cycles::CycleWeightsParams,
) -> Result<KeyDescription, EngineError> {
    #[derive(serde::Serialize)]
    struct Params<'a> {
        cycles: &'a cycomatch_stages::cycles::CycleWeightsParams,
        shapes: &'a [String],
        edges: Vec<[usize; 2]>,
    }
    Ok(
        collection_key::<cycomatch_stages::cycles::CycleWeightsStage>(&Params {
            cycles,
            shapes: c.names,
            edges: c.edge_list(),
        })?
        .input(
            <cycomatch_stages::cycles::CycleBasisStage as cycomatch_stages::Stage>::NAME,
            cycle_basis,
        ),
    )
}

/// The name under which the solve and the point maps take the weighted cycles (the
/// `cycle_weights` stage's output) as an input. It is the name of the stage that made those
/// cycles up to its version 2, when basis and weights were one stage: the output is the same
/// value under the same output name, so its digest, and with it the solve's and the point maps'
/// keys, are those of a store filled before the split (their entries still hit). It is written
/// out rather than taken from a marker because it is frozen: renaming a stage must not rename it.
const CYCLES_INPUT: &str = "cycle_basis";

/// The parameters of the Eq. 12 solve (`consistency` minus the point-map extraction's).
#[derive(serde::Serialize)]
struct SolveParams {
    k: usize,
    beta: f64,
    mu: f64,
    max_iterations: usize,
    tolerance: f64,
    gradient_tolerance: f64,
    memory: usize,
}

impl SolveParams {
    fn of(p: &cycomatch_stages::cycles::ConsistencyParams) -> Self {
        SolveParams {
            k: p.k,
            beta: p.beta,
            mu: p.mu,
            max_iterations: p.max_iterations,
            tolerance: p.tolerance,
            gradient_tolerance: p.gradient_tolerance,
            memory: p.memory,
        }
    }
}

/// The parameters of the point-map extraction (`consistency` minus the solve's).
#[derive(serde::Serialize)]
struct ExtractionParams {
    point_maps: cycomatch_stages::cycles::PointMapExtraction,
    latent_k: usize,
    latent_ratio: f64,
    /// Absent where it cannot change the result ([`ExtractionParams::of`]), and at 1e-4, the
    /// solver's fixed stopping rule before it was a parameter: the keys of stores filled then
    /// still hit.
    #[serde(skip_serializing_if = "Option::is_none")]
    latent_objective_tolerance: Option<f64>,
    /// Absent when "threshold" (the default, and the only rule before the vote): the keys of
    /// stores filled before it existed still hit.
    #[serde(skip_serializing_if = "cycomatch_stages::cycles::RepairRule::is_threshold")]
    repair: cycomatch_stages::cycles::RepairRule,
    repair_threshold: f64,
}

/// The latent solver's objective tolerance before `latent_objective_tolerance` existed.
const FIXED_OBJECTIVE_TOLERANCE: f64 = 1e-4;

impl ExtractionParams {
    /// For a collection of `shapes` shapes. The iterative solver's objective tolerance enters only
    /// where that solver may run: not for pairwise extraction, and not where `shapes × latent_k`
    /// is within the dense solver's range (the latent block can only be smaller than
    /// `latent_k`; 0, the whole map, is of unknown size here), so that a small collection's
    /// point maps do not rerun for a parameter they do not read.
    fn of(p: &cycomatch_stages::cycles::ConsistencyParams, shapes: usize) -> Self {
        use cycomatch_stages::cycles::{PointMapExtraction, DENSE_MAX_NK};
        let dense = p.latent_k > 0 && shapes * p.latent_k <= DENSE_MAX_NK;
        let read = p.point_maps == PointMapExtraction::Latent && !dense;
        let tolerance = p.latent_objective_tolerance;
        ExtractionParams {
            point_maps: p.point_maps,
            latent_k: p.latent_k,
            latent_ratio: p.latent_ratio,
            latent_objective_tolerance: (read && tolerance != FIXED_OBJECTIVE_TOLERANCE)
                .then_some(tolerance),
            repair: p.repair,
            repair_threshold: p.repair_threshold,
        }
    }
}

/// The Eq. 12 solve: its parameters of `[consistency]` and the graph; inputs the weighted
/// cycles (the `cycle_weights` stage's output, as [`CYCLES_INPUT`]), every pairwise map, every
/// eigenbasis (for the areas).
pub fn consistency_solve(
    c: &CollectionDigests,
    cycles: Digest,
    p: &cycomatch_stages::cycles::ConsistencyParams,
) -> Result<KeyDescription, EngineError> {
    #[derive(serde::Serialize)]
    struct Params<'a> {
        consistency: SolveParams,
        shapes: &'a [String],
        edges: Vec<[usize; 2]>,
    }
    let d = collection_key::<cycomatch_stages::cycles::ConsistencyStage>(&Params {
        consistency: SolveParams::of(p),
        shapes: c.names,
        edges: c.edge_list(),
    })?
    .input(CYCLES_INPUT, cycles);
    Ok(c.with_eigen(c.with_pairwise(d)))
}

/// The point maps of the refined functional maps: the extraction's parameters of
/// `[consistency]` and the graph; inputs the solve's output and the weighted cycles' (as
/// [`CYCLES_INPUT`]: its summary counts them), every pairwise map (the repair keeps their
/// images where the collection agrees), every eigenbasis and every mesh (the repair measures
/// on the target's vertices).
pub fn consistent_pointmaps(
    c: &CollectionDigests,
    cycles: Digest,
    solve: Digest,
    p: &cycomatch_stages::cycles::ConsistencyParams,
) -> Result<KeyDescription, EngineError> {
    #[derive(serde::Serialize)]
    struct Params<'a> {
        consistency: ExtractionParams,
        shapes: &'a [String],
        edges: Vec<[usize; 2]>,
    }
    let d = collection_key::<cycomatch_stages::cycles::ConsistentPointMapsStage>(&Params {
        consistency: ExtractionParams::of(p, c.names.len()),
        shapes: c.names,
        edges: c.edge_list(),
    })?
    .input(CYCLES_INPUT, cycles)
    .input(
        <cycomatch_stages::cycles::ConsistencyStage as cycomatch_stages::Stage>::NAME,
        solve,
    );
    Ok(c.with_meshes(c.with_eigen(c.with_pairwise(d))))
}

/// Consistent ZoomOut: parameters include the graph, inputs every edge's pairwise output, every
/// eigenbasis and every mesh (its farthest-point subsamples).
pub fn consistent_zoomout_from_digests(
    edges: &[(usize, usize)],
    names: &[String],
    pairwise: &[Digest],
    eigen: &[Digest],
    meshes: &[Digest],
    p: &cycomatch_stages::cycles::ConsistentZoomOutParams,
) -> Result<KeyDescription, EngineError> {
    use cycomatch_stages::cycles::ConsistentZoomOutStage;
    #[derive(serde::Serialize)]
    struct Params<'a> {
        consistent_zoomout: &'a cycomatch_stages::cycles::ConsistentZoomOutParams,
        shapes: &'a [String],
        edges: Vec<[usize; 2]>,
    }
    let params = Params {
        consistent_zoomout: p,
        shapes: names,
        edges: edges.iter().map(|&(i, j)| [i, j]).collect(),
    };
    let mut d = KeyDescription::from_serialize(
        <ConsistentZoomOutStage as cycomatch_stages::Stage>::NAME,
        <ConsistentZoomOutStage as cycomatch_stages::Stage>::VERSION,
        &params,
    )
    .map_err(|e| {
        EngineError::stage(
            <ConsistentZoomOutStage as cycomatch_stages::Stage>::NAME,
            "parameters",
            e,
        )
    })?;
    for (e, digest) in pairwise.iter().enumerate() {
        d = d.input(
            &format!("pairwise/{}->{}", names[edges[e].0], names[edges[e].1]),
            *digest,
        );
    }
    for (i, digest) in eigen.iter().enumerate() {
        d = d.input(&format!("eigenbasis/{}", names[i]), *digest);
    }
    for (i, digest) in meshes.iter().enumerate() {
        d = d.input(&format!("mesh/{}", names[i]), *digest);
    }
    Ok(d)
}

/// The evaluation of one method's maps (`stages/evaluation.rs`): the shapes and edges, and as
/// inputs each edge's map (`maps`, the digests `MapArtifact` and `status` give) and the digests
/// of its ground-truth pairs (and symmetric pairs), each shape's mesh (vertex count and area)
/// and, where computed, its geodesic outputs (matrix and diameter).
pub fn evaluation(
    collection: &crate::collection::Collection,
    edges: &[(usize, usize)],
    maps: &[Digest],
    geodesics: &[Option<Digest>],
) -> Result<KeyDescription, EngineError> {
    use cycomatch_stages::eval::{EvaluationParams, EvaluationStage};
    let params = EvaluationParams {
        shapes: collection.shapes.iter().map(|s| s.name.clone()).collect(),
        edges: edges.iter().map(|&(i, j)| [i, j]).collect(),
    };
    let pairs_digest = |pairs: &[(u32, u32)]| {
        let mut bytes = Vec::with_capacity(8 + pairs.len() * 8);
        bytes.extend_from_slice(&(pairs.len() as u64).to_le_bytes());
        for &(a, b) in pairs {
            bytes.extend_from_slice(&a.to_le_bytes());
            bytes.extend_from_slice(&b.to_le_bytes());
        }
        Digest::of_bytes(&bytes)
    };
    let mut d = describe::<EvaluationStage>(&params)?;
    for (e, &(i, j)) in edges.iter().enumerate() {
        let edge = format!(
            "{}->{}",
            collection.shapes[i].name, collection.shapes[j].name
        );
        d = d.input(&format!("map/{edge}"), maps[e]);
        if let Some(p) = collection.truth.pairs(i, j) {
            d = d.input(&format!("truth/{edge}"), pairs_digest(&p));
        }
        if let Some(p) = collection.symmetric_pairs(i, j) {
            d = d.input(&format!("symmetric/{edge}"), pairs_digest(&p));
        }
    }
    for (s, g) in collection.shapes.iter().zip(geodesics) {
        d = d.input(&format!("mesh/{}", s.name), s.digest);
        if let Some(g) = g {
            d = d.input(&format!("geodesics/{}", s.name), *g);
        }
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field of `[consistency]` enters exactly one of the solve's and the point maps'
    /// keys: a field added to `ConsistencyParams` and to neither would change no key.
    #[test]
    fn the_consistency_parameters_are_split_between_the_two_stages() {
        // Every optional field at a value that enters the key.
        let p = cycomatch_stages::cycles::ConsistencyParams {
            repair: cycomatch_stages::cycles::RepairRule::Vote,
            latent_objective_tolerance: 1e-3,
            ..Default::default()
        };
        let fields = |v: serde_json::Value| -> Vec<String> {
            let mut f: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            f.sort();
            f
        };
        let all = fields(serde_json::to_value(&p).unwrap());
        let mut split = fields(serde_json::to_value(SolveParams::of(&p)).unwrap());
        let extraction = fields(serde_json::to_value(ExtractionParams::of(&p, 80)).unwrap());
        assert!(split.iter().all(|f| !extraction.contains(f)));
        split.extend(extraction);
        split.sort();
        assert_eq!(split, all);
    }

    /// The default repair rule leaves the point maps' parameters as they were before the vote
    /// existed, and the latent solver's objective tolerance enters only where the iterative
    /// solver may run and at a value other than its fixed one from before it was a parameter:
    /// so stores filled before either existed are still hits.
    #[test]
    fn the_default_repair_rule_is_not_in_the_key() {
        use cycomatch_stages::cycles::{ConsistencyParams, PointMapExtraction};
        let names = |p: &ConsistencyParams, shapes: usize| -> Vec<String> {
            let v = serde_json::to_value(ExtractionParams::of(p, shapes)).unwrap();
            let mut names: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
            names.sort();
            names
        };
        let before = ["latent_k", "latent_ratio", "point_maps", "repair_threshold"];
        let p = ConsistencyParams::default();
        assert_eq!(p.latent_k, 200);
        // 10 and 20 shapes × 200 latent unknowns: the dense solver, which has no such tolerance.
        assert_eq!(names(&p, 10), before);
        assert_eq!(names(&p, 20), before);
        let tolerance = |p: &ConsistencyParams, shapes| {
            serde_json::to_value(ExtractionParams::of(p, shapes)).unwrap()
                ["latent_objective_tolerance"]
                .as_f64()
        };
        assert_eq!(tolerance(&p, 21), Some(p.latent_objective_tolerance));
        let fixed = ConsistencyParams {
            latent_objective_tolerance: FIXED_OBJECTIVE_TOLERANCE,
            ..p.clone()
        };
        assert_eq!(names(&fixed, 80), before);
        let whole = ConsistencyParams {
            latent_k: 0,
            ..p.clone()
        };
        assert_eq!(tolerance(&whole, 10), Some(p.latent_objective_tolerance));
        let pairwise = ConsistencyParams {
            point_maps: PointMapExtraction::Pairwise,
            ..p
        };
        assert_eq!(names(&pairwise, 80), before);
    }
}
