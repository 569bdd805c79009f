//! What a run would do, without running anything: each stage instance fresh (its entry is in
//! the store) or stale, and why (the changed parameter with its old and new value, the changed
//! input, never computed). The instances are `crate::instances`' (the list the scheduler runs
//! and `graph` draws, so the three agree by construction), each keyed from the digests of the
//! instances it reads by its stage's row in the stage table (`engine::stages::ALL`), whose key
//! function calls the same `engine::keys` function a run does.

use crate::collection::Collection;
use crate::engine::artifacts::outputs_digest;
use crate::engine::stages::{self, KeyInputs, Scope};
use crate::engine::EngineError;
use crate::instances::{self, Instance, Task};
use crate::pipeline::overrides::toml_key;
use crate::pipeline::Pipeline;
use crate::pipeline::ShapeParams;
use cycomatch_cache::{Backend, Digest, DirtyReason, KeyDescription, Lookup, Manifest, Store};
use serde::Serialize;

#[derive(Debug, Clone, Serialize, PartialEq)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Its entry is in the store: a run opens it.
    Fresh,
    /// A run computes it.
    Stale,
    /// An input is stale: a run recomputes that first, and this too unless the input's new
    /// outputs are byte-identical to the old ones.
    Waiting,
}

#[derive(Debug, Clone, Serialize)]
pub struct TaskStatus {
    pub stage: String,
    /// A shape name, or `source->target` for an edge.
    pub target: String,
    pub label: String,
    pub state: State,
    /// Human-readable reasons (for `Stale`: what changed; for `Waiting`: which inputs).
    pub reasons: Vec<String>,
    /// The scheduler task that computes it (`None`: the evaluation, which runs after the DAG).
    #[serde(skip)]
    pub task: Option<Task>,
    /// A fresh entry's recorded compute time in seconds (stores written before it was recorded
    /// have none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compute_seconds: Option<f64>,
}

struct Probe<'a> {
    store: &'a Store,
    out: Vec<TaskStatus>,
    /// The parameters of the shape being probed, while probing its per-shape stages: a changed
    /// key it overrides is named `shapes.<name>.<section>.<key>`, as the user wrote it.
    shape: Option<ShapeParams>,
    /// Live claims by key hex: entries another process is computing now.
    claims: std::collections::HashMap<String, cycomatch_cache::ClaimHolder>,
}

impl Probe<'_> {
    /// Records the status of one instance; returns its manifest when fresh.
    fn check(
        &mut self,
        stage: &str,
        target: &str,
        task: Option<Task>,
        desc: Option<KeyDescription>,
        waiting_on: Vec<String>,
    ) -> Result<Option<Manifest>, EngineError> {
        let label = format!("{stage}/{target}");
        let Some(desc) = desc else {
            self.out.push(TaskStatus {
                stage: stage.into(),
                target: target.into(),
                label,
                state: State::Waiting,
                reasons: waiting_on,
                task,
                compute_seconds: None,
            });
            return Ok(None);
        };
        let (state, reasons, manifest) = match self.store.lookup(&desc.key())? {
            Lookup::Hit(m) => (State::Fresh, vec![], Some(m)),
            Lookup::Miss(_) => {
                let section = stages::find(stage).and_then(|s| s.reason_section());
                let mut reasons = self
                    .store
                    .why(&label, &desc)?
                    .iter()
                    .map(|r| match section {
                        Some(sec) => {
                            let prefix = match (param_name(r), &self.shape) {
                                (Some(key), Some(sp)) if sp.is_overridden(sec, key) => {
                                    format!("shapes.{}.{sec}.", toml_key(target))
                                }
                                _ => format!("{sec}."),
                            };
                            r.to_string().replacen(
                                "parameter `",
                                &format!("parameter `{prefix}"),
                                1,
                            )
                        }
                        None => r.to_string(),
                    })
                    .collect::<Vec<_>>();
                if let Some(h) = self.claims.get(&desc.key().to_hex()) {
                    reasons.push(format!("being computed now by {h}"));
                }
                (State::Stale, reasons, None)
            }
        };
        self.out.push(TaskStatus {
            stage: stage.into(),
            target: target.into(),
            label,
            state,
            reasons,
            task,
            compute_seconds: manifest.as_ref().and_then(|m| m.compute_seconds),
        });
        Ok(manifest)
    }
}

/// The parameter a reason is about, if it is about one.
fn param_name(r: &DirtyReason) -> Option<&str> {
    match r {
        DirtyReason::ParamChanged { name, .. }
        | DirtyReason::ParamAdded { name, .. }
        | DirtyReason::ParamRemoved { name, .. } => Some(name),
        _ => None,
    }
}

/// The status of every stage instance of the pipeline: the instances `crate::instances` lists
/// (those a run computes, in its order), each keyed as the engine keys it from the digests of
/// what it reads. An instance whose inputs are all fresh is looked up; one with a stale input
/// waits on it.
pub fn status(
    pipeline: &Pipeline,
    collection: &Collection,
    edges: &[(usize, usize)],
    store: &Store,
) -> Result<Vec<TaskStatus>, EngineError> {
    let c = &pipeline.config;
    let mut p = Probe {
        store,
        out: Vec::new(),
        shape: None,
        claims: store
            .backend()
            .claims()?
            .into_iter()
            .filter(|c| !c.stale)
            .map(|c| (c.key, c.holder))
            .collect(),
    };
    let names: Vec<String> = collection.shapes.iter().map(|s| s.name.clone()).collect();
    let list = instances::instances(&instances::Pipeline {
        config: c,
        shapes: &names,
        edges,
        geodesics: instances::needs_geodesics(c, collection.truth.is_known()),
        evaluation: true,
    });
    let mut k = Keyer {
        pipeline,
        collection,
        edges,
        names: &names,
        list: &list,
        meshes: collection.shapes.iter().map(|s| s.digest).collect(),
        fresh: vec![None; list.len()],
        manifests: vec![None; list.len()],
    };
    for (n, inst) in list.iter().enumerate() {
        let waits: Vec<String> = k
            .reads(n)
            .into_iter()
            .filter(|&x| k.fresh[x].is_none())
            .map(|x| format!("waits on {}", list[x].label()))
            .collect();
        p.shape = match inst.shape {
            Some(s) => Some(
                c.shape_params(&names[s])
                    .map_err(|e| EngineError::stage("pipeline", &names[s], e))?,
            ),
            None => None,
        };
        let desc = match waits.is_empty() {
            true => Some(k.key(n, &p)?),
            false => None,
        };
        let manifest = p.check(inst.stage, &inst.target, inst.task, desc, waits)?;
        k.fresh[n] = manifest.as_ref().map(outputs_digest);
        // A collection entry holds every edge's map: the evaluation's key names them one by one.
        if info(inst)?.scope == Scope::Collection {
            k.manifests[n] = manifest;
        }
    }
    Ok(p.out)
}

/// The table row of `inst`'s stage (`engine::stages::ALL`).
fn info(inst: &Instance) -> Result<&'static stages::StageInfo, EngineError> {
    stages::find(inst.stage).ok_or_else(|| {
        EngineError::stage("status", &inst.label(), "a stage missing from the table")
    })
}

/// Derives each instance's key from the instance list and the digests found so far.
struct Keyer<'a> {
    pipeline: &'a Pipeline,
    collection: &'a Collection,
    edges: &'a [(usize, usize)],
    names: &'a [String],
    list: &'a [Instance],
    meshes: Vec<Digest>,
    /// Per instance, its output digest once found fresh.
    fresh: Vec<Option<Digest>>,
    /// Per collection instance, its manifest once found fresh.
    manifests: Vec<Option<Manifest>>,
}

impl Keyer<'_> {
    /// The per-shape instance of `stage` for shape `s`.
    fn shape_instance(&self, stage: &str, s: usize) -> Option<usize> {
        self.list
            .iter()
            .position(|i| i.stage == stage && i.shape == Some(s))
    }

    /// What instance `n`'s key names: its inputs, and the per-shape outputs of its edge's two
    /// shapes its table row says it also reads (the start selection's criterion's).
    fn reads(&self, n: usize) -> Vec<usize> {
        let inst = &self.list[n];
        let mut reads = inst.inputs.clone();
        let also = stages::find(inst.stage).map_or(&[][..], |s| s.also_reads);
        if !also.is_empty() {
            let (i, j) = match inst.task {
                Some(Task::Initial(e) | Task::Refine(e, _)) => self.edges[e],
                t => unreachable!("{} is not an edge stage ({t:?})", inst.label()),
            };
            for st in also {
                reads.extend([i, j].iter().filter_map(|&s| self.shape_instance(st, s)));
            }
        }
        reads
    }

    /// Instance `n`'s key description, from its stage's table row (`engine::stages`, which
    /// derives it with the same `engine::keys` function as a run).
    fn key(&self, n: usize, p: &Probe) -> Result<KeyDescription, EngineError> {
        let inst = &self.list[n];
        let per_shape =
            |stage: &str, s: usize| self.shape_instance(stage, s).and_then(|x| self.fresh[x]);
        let inputs = KeyInputs {
            config: &self.pipeline.config,
            collection: self.collection,
            names: self.names,
            edges: self.edges,
            meshes: &self.meshes,
            list: self.list,
            instance: inst,
            shape_params: p.shape.as_ref(),
            inputs: inst
                .inputs
                .iter()
                .map(|&x| self.fresh[x].expect("a key is derived only from fresh inputs"))
                .collect(),
            input_manifests: inst
                .inputs
                .iter()
                .map(|&x| self.manifests[x].as_ref())
                .collect(),
            per_shape: &per_shape,
        };
        (info(inst)?.key)(&inputs)
    }
}
