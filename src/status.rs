//! What a run would do, without running anything: each stage instance fresh (its entry is in
//! the store) or stale, and why (the changed parameter with its old and new value, the changed
//! input, never computed). The instances are `crate::instances`' (the list the scheduler runs
//! and `graph` draws, so the three agree by construction), each keyed by `engine::keys` from
//! the digests of the instances it reads, exactly as a run derives it.

use crate::collection::Collection;
use crate::engine::artifacts::outputs_digest;
use crate::engine::{keys, EngineError};
use crate::instances::{self, stage, Instance, Task};
use crate::pipeline::overrides::toml_key;
use crate::pipeline::Pipeline;
use crate::pipeline::ShapeParams;
use cycomatch_cache::{Backend, Digest, DirtyReason, KeyDescription, Lookup, Store};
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
    /// Records the status of one instance; returns its output digest when fresh.
    fn check(
        &mut self,
        stage: &str,
        target: &str,
        desc: Option<KeyDescription>,
        waiting_on: Vec<String>,
    ) -> Result<Option<Digest>, EngineError> {
        let label = format!("{stage}/{target}");
        let Some(desc) = desc else {
            self.out.push(TaskStatus {
                stage: stage.into(),
                target: target.into(),
                label,
                state: State::Waiting,
                reasons: waiting_on,
            });
            return Ok(None);
        };
        let (state, reasons, digest) = match self.store.lookup(&desc.key())? {
            Lookup::Hit(m) => (State::Fresh, vec![], Some(outputs_digest(&m))),
            Lookup::Miss(_) => {
                let section = section_of(stage);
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
        });
        Ok(digest)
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

/// The pipeline-file section holding a stage's parameters, so reasons name keys as users write them.
fn section_of(stage: &str) -> Option<&'static str> {
    use crate::instances::stage as s;
    Some(match stage {
        s::EIGENBASIS => "eigenbasis",
        s::GEODESICS => "geodesics",
        s::SHOT => "shot",
        s::ALGORITHM1 => "refine",
        s::ZOOMOUT => "zoomout",
        _ => return None,
    })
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
        fresh: vec![None; list.len()],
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
        k.fresh[n] = p.check(inst.stage, &inst.target, desc, waits)?;
    }
    Ok(p.out)
}

/// Derives each instance's key from the instance list and the digests found so far.
struct Keyer<'a> {
    pipeline: &'a Pipeline,
    collection: &'a Collection,
    edges: &'a [(usize, usize)],
    names: &'a [String],
    list: &'a [Instance],
    /// Per instance, its output digest once found fresh.
    fresh: Vec<Option<Digest>>,
}

impl Keyer<'_> {
    /// The per-shape instance of `stage` for shape `s`.
    fn shape_instance(&self, stage: &str, s: usize) -> Option<usize> {
        self.list
            .iter()
            .position(|i| i.stage == stage && i.shape == Some(s))
    }

    /// The edge an edge stage's instance belongs to.
    fn edge(&self, n: usize) -> (usize, usize) {
        match self.list[n].task {
            Some(Task::Initial(e) | Task::Refine(e, _)) => self.edges[e],
            t => unreachable!("{} is not an edge stage ({t:?})", self.list[n].label()),
        }
    }

    /// What instance `n`'s key names: its inputs, and for the start selection also the edge's
    /// per-shape outputs its criterion may read (which its two refinements read too).
    fn reads(&self, n: usize) -> Vec<usize> {
        let inst = &self.list[n];
        let mut reads = inst.inputs.clone();
        if inst.stage == stage::START_SELECTION {
            let (i, j) = self.edge(n);
            for st in [stage::EIGENBASIS, stage::GEODESICS, stage::SHOT] {
                reads.extend([i, j].iter().filter_map(|&s| self.shape_instance(st, s)));
            }
        }
        reads
    }

    /// The output digest of instance `x` (fresh: every instance a key is made for reads only
    /// fresh ones).
    fn digest(&self, x: usize) -> Digest {
        self.fresh[x].expect("a key is derived only from fresh inputs")
    }

    /// The digest of shape `s`'s `stage` output, when that instance exists (and is fresh).
    fn shape_digest(&self, stage: &str, s: usize) -> Option<Digest> {
        self.shape_instance(stage, s).and_then(|x| self.fresh[x])
    }

    /// What the collection stages' keys read: the graph, and the given digests.
    fn collection_digests<'b>(
        &'b self,
        pairwise: &'b [Digest],
        eigen: &'b [Digest],
        meshes: &'b [Digest],
    ) -> keys::CollectionDigests<'b> {
        keys::CollectionDigests {
            edges: self.edges,
            names: self.names,
            pairwise,
            eigen,
            meshes,
        }
    }

    /// Instance `n`'s key description, as the engine derives it (`engine::keys`).
    fn key(&self, n: usize, p: &Probe) -> Result<KeyDescription, EngineError> {
        let c = &self.pipeline.config;
        let inst = &self.list[n];
        let input = |r: usize| self.digest(inst.inputs[r]);
        let shapes = &self.collection.shapes;
        let meshes: Vec<Digest> = shapes.iter().map(|s| s.digest).collect();
        // A collection stage's pairwise maps and eigenbases: its inputs after the first `skip`.
        let collection = |skip: usize| -> (Vec<Digest>, Vec<Digest>) {
            let rest: Vec<Digest> = inst.inputs[skip..]
                .iter()
                .map(|&x| self.digest(x))
                .collect();
            let (pw, eg) = rest.split_at(rest.len() - shapes.len());
            (pw.to_vec(), eg.to_vec())
        };
        let cd = |pw, eg| self.collection_digests(pw, eg, &meshes);
        Ok(match inst.stage {
            stage::EIGENBASIS | stage::GEODESICS | stage::SHOT => {
                let sp = p.shape.as_ref().expect("a per-shape instance's parameters");
                let mesh = shapes[inst.shape.expect("a per-shape instance")].digest;
                match inst.stage {
                    stage::EIGENBASIS => keys::eigenbasis(mesh, &sp.eigenbasis)?,
                    stage::GEODESICS => keys::geodesics(mesh, &sp.geodesics)?,
                    _ => keys::shot(mesh, &sp.shot)?,
                }
            }
            stage::INITIAL_MAP => {
                let (i, j) = self.edge(n);
                match self.list[inst.inputs[0]].stage {
                    stage::SHOT => keys::initial_shot(input(0), input(1))?,
                    _ => keys::initial_fit(
                        &keys::FitDigests {
                            source_eigen: input(0),
                            target_eigen: input(1),
                            source_mesh: meshes[i],
                            target_mesh: meshes[j],
                        },
                        &c.descriptor_fit,
                    )?,
                }
            }
            stage::ALGORITHM1 | stage::ZOOMOUT => {
                let pair = keys::PairDigests {
                    initial: input(0),
                    source_eigen: input(1),
                    target_eigen: input(2),
                };
                match inst.stage {
                    stage::ALGORITHM1 => keys::algorithm1(&pair, input(3), input(4), &c.refine)?,
                    _ => keys::zoomout(&pair, &c.zoomout)?,
                }
            }
            stage::START_SELECTION => {
                let (i, j) = self.edge(n);
                let per_shape = |st: &str, s: usize| {
                    self.shape_digest(st, s)
                        .expect("the start selection's per-shape inputs exist and are fresh")
                };
                keys::start_selection_from_digests(
                    input(0),
                    input(1),
                    &keys::SelectionDigests {
                        source_eigen: per_shape(stage::EIGENBASIS, i),
                        target_eigen: per_shape(stage::EIGENBASIS, j),
                        source_geodesics: per_shape(stage::GEODESICS, i),
                        target_geodesics: per_shape(stage::GEODESICS, j),
                        source_shot: per_shape(stage::SHOT, i),
                        target_shot: per_shape(stage::SHOT, j),
                    },
                    c.refine.lmd,
                    c.pairwise.start_selection,
                )?
            }
            stage::CYCLE_BASIS => keys::cycle_basis(&cd(&[], &[]))?,
            stage::CYCLE_WEIGHTS => keys::cycle_weights(&cd(&[], &[]), input(0), &c.cycles)?,
            stage::CONSISTENCY => {
                let (pw, eg) = collection(1);
                let params = c.consistency.params();
                keys::consistency_solve(&cd(&pw, &eg), input(0), &params)?
            }
            stage::CONSISTENT_POINTMAPS => {
                let (pw, eg) = collection(2);
                keys::consistent_pointmaps(
                    &cd(&pw, &eg),
                    input(0),
                    input(1),
                    &c.consistency.params(),
                )?
            }
            stage::CONSISTENT_ZOOMOUT => {
                let (pw, eg) = collection(0);
                keys::consistent_zoomout_from_digests(
                    self.edges,
                    self.names,
                    &pw,
                    &eg,
                    &meshes,
                    &c.consistent_zoomout.params(),
                )?
            }
            stage::EVALUATION => {
                let first = inst.inputs[0];
                let maps: Vec<Digest> = match self.list[first].target == "collection" {
                    // One collection entry holds every edge's map (`map/{e}`, `fmap/{e}`).
                    true => collection_map_digests(p, &self.key(first, p)?, self.edges.len())?,
                    false => (0..self.edges.len()).map(input).collect(),
                };
                let geo: Vec<Option<Digest>> = (0..shapes.len())
                    .map(|s| self.shape_digest(stage::GEODESICS, s))
                    .collect();
                keys::evaluation(self.collection, self.edges, &maps, &geo)?
            }
            other => unreachable!("no key derivation for stage {other}"),
        })
    }
}

/// Each edge's map digest in a fresh collection stage's entry (as `MapArtifact::open_named`
/// gives it).
fn collection_map_digests(
    p: &Probe,
    desc: &KeyDescription,
    edges: usize,
) -> Result<Vec<Digest>, EngineError> {
    let m = p
        .store
        .lookup(&desc.key())?
        .hit()
        .ok_or_else(|| EngineError::stage("status", "collection", "the entry went missing"))?;
    Ok((0..edges)
        .map(|e| {
            crate::engine::artifacts::named_map_digest(
                &m,
                &format!("map/{e}"),
                Some(&format!("fmap/{e}")),
            )
        })
        .collect())
}
