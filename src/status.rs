//! What a run would do, without running anything: each stage instance fresh (its entry is in
//! the store) or stale, and why (the changed parameter with its old and new value, the changed
//! input, never computed). Keys come from `engine::keys`, exactly as a run derives them.

use crate::collection::Collection;
use crate::engine::artifacts::outputs_digest;
use crate::engine::edge_stages::ALTERNATIVE_SUFFIX;
use crate::engine::{keys, EngineError};
use crate::pipeline::config::{InitKind, RefinerKind};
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

/// The status of every stage instance of the pipeline.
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
    let geodesics = crate::instances::needs_geodesics(c, collection.truth.is_known());
    let mut eigen = Vec::new();
    let mut geo = Vec::new();
    let mut shot = Vec::new();
    for s in &collection.shapes {
        let sp = c
            .shape_params(&s.name)
            .map_err(|e| EngineError::stage("pipeline", &s.name, e))?;
        p.shape = Some(sp.clone());
        eigen.push(p.check(
            "eigenbasis",
            &s.name,
            Some(keys::eigenbasis(s.digest, &sp.eigenbasis)?),
            vec![],
        )?);
        geo.push(if geodesics {
            p.check(
                "geodesics",
                &s.name,
                Some(keys::geodesics(s.digest, &sp.geodesics)?),
                vec![],
            )?
        } else {
            None
        });
        shot.push(if c.pairwise.init.uses_shot() {
            p.check(
                "shot",
                &s.name,
                Some(keys::shot(s.digest, &sp.shot)?),
                vec![],
            )?
        } else {
            None
        });
    }
    p.shape = None;
    let waits = |names: &[(&str, &str, Option<Digest>)]| -> Vec<String> {
        names
            .iter()
            .filter(|(_, _, d)| d.is_none())
            .map(|(stage, t, _)| format!("waits on {stage}/{t}"))
            .collect()
    };
    let mut pairwise: Vec<(String, Option<Digest>)> = Vec::new();
    // Per method (as `run` names them), each edge's map digest: what the evaluation reads.
    let mut initial_maps: Vec<Option<Digest>> = Vec::new();
    let mut refined_maps: Vec<Vec<Option<Digest>>> = vec![Vec::new(); c.pairwise.refiners.len()];
    for &(i, j) in edges {
        let (a, b) = (&collection.shapes[i].name, &collection.shapes[j].name);
        let target = format!("{a}->{b}");
        let shot_key = || -> Result<_, EngineError> {
            Ok(match (shot[i], shot[j]) {
                (Some(x), Some(y)) => (Some(keys::initial_shot(x, y)?), vec![]),
                _ => (None, waits(&[("shot", a, shot[i]), ("shot", b, shot[j])])),
            })
        };
        let (initial_desc, initial_waits) = if c.pairwise.init.uses_fit() {
            match (eigen[i], eigen[j]) {
                (Some(x), Some(y)) => (
                    Some(keys::initial_fit(
                        &keys::FitDigests {
                            source_eigen: x,
                            target_eigen: y,
                            source_mesh: collection.shapes[i].digest,
                            target_mesh: collection.shapes[j].digest,
                        },
                        &c.descriptor_fit,
                    )?),
                    vec![],
                ),
                _ => (
                    None,
                    waits(&[("eigenbasis", a, eigen[i]), ("eigenbasis", b, eigen[j])]),
                ),
            }
        } else {
            shot_key()?
        };
        let alternative = if c.pairwise.init == InitKind::FitAndShot {
            let (desc, w) = shot_key()?;
            Some(p.check("initial_map", &format!("{target} (shot)"), desc, w)?)
        } else {
            None
        };
        let initial = p.check("initial_map", &target, initial_desc, initial_waits)?;
        initial_maps.push(initial);
        for (ri, &r) in c.pairwise.refiners.iter().enumerate() {
            // One refinement from `start` (an initial map's digest, None while it is stale).
            let mut refine = |instance: &str, start_stage: &str, start: Option<Digest>| {
                let mut deps = vec![
                    ("initial_map", start_stage, start),
                    ("eigenbasis", a.as_str(), eigen[i]),
                    ("eigenbasis", b.as_str(), eigen[j]),
                ];
                if r == RefinerKind::Algorithm1 {
                    deps.extend([
                        ("geodesics", a.as_str(), geo[i]),
                        ("geodesics", b.as_str(), geo[j]),
                    ]);
                }
                let desc = match (start, eigen[i], eigen[j]) {
                    (Some(init), Some(ei), Some(ej)) => {
                        let pair = keys::PairDigests {
                            initial: init,
                            source_eigen: ei,
                            target_eigen: ej,
                        };
                        match r {
                            RefinerKind::Algorithm1 => match (geo[i], geo[j]) {
                                (Some(gi), Some(gj)) => {
                                    Some(keys::algorithm1(&pair, gi, gj, &c.refine)?)
                                }
                                _ => None,
                            },
                            RefinerKind::Zoomout => Some(keys::zoomout(&pair, &c.zoomout)?),
                        }
                    }
                    _ => None,
                };
                p.check(r.name(), instance, desc, waits(&deps))
            };
            let d = refine(&target, &target, initial)?;
            let (stage, d) = match (r, alternative) {
                (RefinerKind::Algorithm1, Some(alt)) => {
                    let shot_target = format!("{target}{ALTERNATIVE_SUFFIX}");
                    let second = refine(&shot_target, &shot_target, alt)?;
                    let inputs = (eigen[i], eigen[j], geo[i], geo[j], shot[i], shot[j]);
                    let desc = match (d, second, inputs) {
                        (
                            Some(x),
                            Some(y),
                            (Some(ei), Some(ej), Some(gi), Some(gj), Some(si), Some(sj)),
                        ) => Some(keys::start_selection_from_digests(
                            x,
                            y,
                            &keys::SelectionDigests {
                                source_eigen: ei,
                                target_eigen: ej,
                                source_geodesics: gi,
                                target_geodesics: gj,
                                source_shot: si,
                                target_shot: sj,
                            },
                            c.refine.lmd,
                            c.pairwise.start_selection,
                        )?),
                        _ => None,
                    };
                    let w = waits(&[
                        ("algorithm1", target.as_str(), d),
                        ("algorithm1", shot_target.as_str(), second),
                    ]);
                    (
                        "start_selection",
                        p.check("start_selection", &target, desc, w)?,
                    )
                }
                _ => (r.name(), d),
            };
            if ri == 0 {
                pairwise.push((format!("{stage}/{target}"), d));
            }
            refined_maps[ri].push(d);
        }
    }
    let mut collection_maps: Vec<(&str, Vec<Option<Digest>>)> = Vec::new();
    let collection_stage = crate::instances::has_cycles(collection.shapes.len(), edges.len());
    if collection_stage && (c.consistency.enabled || c.consistent_zoomout.enabled) {
        let names: Vec<String> = collection.shapes.iter().map(|s| s.name.clone()).collect();
        let mut waiting: Vec<String> = pairwise
            .iter()
            .filter(|(_, d)| d.is_none())
            .map(|(label, _)| format!("waits on {label}"))
            .collect();
        waiting.extend(
            names
                .iter()
                .zip(&eigen)
                .filter(|(_, d)| d.is_none())
                .map(|(n, _)| format!("waits on eigenbasis/{n}")),
        );
        let digests = waiting.is_empty().then(|| {
            let pw: Vec<Digest> = pairwise.iter().map(|(_, d)| d.expect("fresh")).collect();
            let eg: Vec<Digest> = eigen.iter().map(|d| d.expect("fresh")).collect();
            (pw, eg)
        });
        let meshes: Vec<Digest> = collection.shapes.iter().map(|s| s.digest).collect();
        if c.consistency.enabled {
            // Four stages in a row (engine/cycle_stages.rs, engine/consistency_stages.rs): the
            // cycle basis needs only the graph; the weights the basis; the solve the weighted
            // cycles and the pairwise maps; the point maps both.
            let (no_pw, no_eg) = (Vec::new(), Vec::new());
            let (pw, eg) = digests
                .as_ref()
                .map_or((&no_pw, &no_eg), |(pw, eg)| (pw, eg));
            let cd = keys::CollectionDigests {
                edges,
                names: &names,
                pairwise: pw,
                eigen: eg,
                meshes: &meshes,
            };
            use crate::instances::stage as s;
            let basis = p.check(
                s::CYCLE_BASIS,
                "collection",
                Some(keys::cycle_basis(&cd)?),
                vec![],
            )?;
            let weights_desc = match basis {
                Some(b) => Some(keys::cycle_weights(&cd, b, &c.cycles)?),
                None => None,
            };
            let weights_waits = vec![format!("waits on {}/collection", s::CYCLE_BASIS)];
            let cycles = p.check(s::CYCLE_WEIGHTS, "collection", weights_desc, weights_waits)?;
            let params = c.consistency.params();
            let solve_desc = match (&digests, cycles) {
                (Some(_), Some(w)) => Some(keys::consistency_solve(&cd, w, &params)?),
                _ => None,
            };
            let mut solve_waits = waiting.clone();
            if cycles.is_none() {
                solve_waits.push(format!("waits on {}/collection", s::CYCLE_WEIGHTS));
            }
            let solved = p.check(
                s::CONSISTENCY,
                "collection",
                solve_desc,
                solve_waits.clone(),
            )?;
            let desc = match (&digests, cycles, solved) {
                (Some(_), Some(w), Some(s)) => {
                    Some(keys::consistent_pointmaps(&cd, w, s, &params)?)
                }
                _ => None,
            };
            if solved.is_none() {
                solve_waits.push(format!("waits on {}/collection", s::CONSISTENCY));
            }
            let d = p.check(
                s::CONSISTENT_POINTMAPS,
                "collection",
                desc.clone(),
                solve_waits,
            )?;
            collection_maps.push(("refined", collection_map_digests(&p, desc, d, edges)?));
        }
        if c.consistent_zoomout.enabled {
            let desc = match &digests {
                Some((pw, eg)) => Some(keys::consistent_zoomout_from_digests(
                    edges,
                    &names,
                    pw,
                    eg,
                    &meshes,
                    &c.consistent_zoomout.params(),
                )?),
                None => None,
            };
            let d = p.check("consistent_zoomout", "collection", desc.clone(), waiting)?;
            collection_maps.push((
                "consistent_zoomout",
                collection_map_digests(&p, desc, d, edges)?,
            ));
        }
    }
    // No edge yet (a k-nearest graph before its eigenbases): nothing to evaluate.
    if geodesics && !edges.is_empty() {
        let mut methods = vec![("initial", initial_maps)];
        for (ri, (r, maps)) in c.pairwise.refiners.iter().zip(refined_maps).enumerate() {
            let name = if ri == 0 {
                crate::evaluation::PAIRWISE
            } else {
                r.name()
            };
            methods.push((name, maps));
        }
        methods.extend(collection_maps);
        let names: Vec<&str> = collection.shapes.iter().map(|s| s.name.as_str()).collect();
        for (method, maps) in methods {
            let mut waits: Vec<String> = names
                .iter()
                .zip(&geo)
                .filter(|(_, d)| d.is_none())
                .map(|(n, _)| format!("waits on geodesics/{n}"))
                .collect();
            if maps.iter().any(|d| d.is_none()) {
                waits.push(format!("waits on the {method} maps"));
            }
            let desc = match waits.is_empty() {
                true => {
                    let maps: Vec<Digest> = maps.iter().map(|d| d.expect("fresh")).collect();
                    Some(keys::evaluation(collection, edges, &maps, &geo)?)
                }
                false => None,
            };
            p.check("evaluation", method, desc, waits)?;
        }
    }
    Ok(p.out)
}

/// Each edge's map digest in a collection stage's entry (as `MapArtifact::open_named` gives it),
/// when the entry is fresh.
fn collection_map_digests(
    p: &Probe,
    desc: Option<KeyDescription>,
    fresh: Option<Digest>,
    edges: &[(usize, usize)],
) -> Result<Vec<Option<Digest>>, EngineError> {
    let hit = match (desc, fresh) {
        (Some(desc), Some(_)) => p.store.lookup(&desc.key())?.hit(),
        _ => None,
    };
    Ok((0..edges.len())
        .map(|e| {
            hit.as_ref().map(|m| {
                crate::engine::artifacts::named_map_digest(
                    m,
                    &format!("map/{e}"),
                    Some(&format!("fmap/{e}")),
                )
            })
        })
        .collect())
}
