//! Streaming execution of a pipeline's stage instances.
//!
//! The plan is a DAG of tasks: per shape (eigenbasis, geodesics, SHOT) and per directed edge
//! (initial map, each refiner), derived with their dependencies from the pipeline's stage
//! instances (`crate::instances`, the one place the DAG is spelled). A coordinator keeps each task's count of unfinished inputs and
//! sends a task to the workers (a crossbeam channel) the moment that count reaches zero, so an
//! edge starts as soon as its two shapes are done, not when all shapes are. Workers run stages
//! through the cache (`Engine`), which makes every finished task durable the moment it
//! returns: a run killed at any point loses nothing, and the next run resumes from the cache.
//! Per-shape and collection stages parallelise inside with rayon; per-edge stages run one per
//! worker on a single thread each (see `per_edge_pool`). The number of workers bounds how many
//! run at once, and with it how many large per-shape buffers are being built at the same time.
//! A task whose entry another process on the same store is computing is put aside and tried again
//! every `CLAIM_POLL`, so concurrent runs compute each entry once (engine/sharing.rs).

mod progress;
pub mod shard;

pub use progress::Progress;
pub use shard::{Phase, Shard, ShardRun};

use crate::engine::sharing::with_miss_policy;
use crate::engine::sharing::CLAIM_POLL;
use crate::engine::EdgeName;
use crate::engine::{ClaimMode, MissPolicy};
use crate::engine::{
    EigenArtifact, Engine, EngineError, GeodesicArtifact, MapArtifact, ShapeInput, ShotArtifact,
};
use crate::pipeline::config::{InitKind, PipelineConfig, RefinerKind};
use crate::pipeline::ShapeParams;
use crossbeam_channel::{unbounded, RecvTimeoutError};
use std::sync::{Arc, OnceLock};
use std::time::Instant;

pub use crate::instances::Task;

/// What the pipeline asks for.
pub struct Plan<'a> {
    pub shapes: &'a [ShapeInput],
    pub edges: &'a [(usize, usize)],
    pub config: &'a PipelineConfig,
    /// Geodesic matrices are computed when a refiner or the evaluation needs them.
    pub geodesics: bool,
    /// A sharded run computes only its share of the phases up to this one (`shard.rs`).
    pub shard: Option<ShardRun>,
}

/// Everything the run produced, by shape and by edge.
#[derive(Default)]
pub struct Outputs {
    pub eigen: Vec<OnceLock<Arc<EigenArtifact>>>,
    pub geodesics: Vec<OnceLock<Arc<GeodesicArtifact>>>,
    pub shot: Vec<OnceLock<Arc<ShotArtifact>>>,
    pub initial: Vec<OnceLock<Arc<MapArtifact>>>,
    /// The second initial map with `init = "fit_and_shot"` (SHOT's; `initial` holds the fit's).
    pub alternative_initial: Vec<OnceLock<Arc<MapArtifact>>>,
    /// Per refiner in the order of `pairwise.refiners`, per edge.
    pub refined: Vec<(RefinerKind, Vec<OnceLock<Arc<MapArtifact>>>)>,
    /// The consistency-refined maps, per edge (when the collection stage runs).
    pub consistent: OnceLock<Vec<Arc<MapArtifact>>>,
    /// The Consistent ZoomOut maps, per edge (when that stage runs).
    pub consistent_zoomout: OnceLock<Vec<Arc<MapArtifact>>>,
}

fn slots<T>(n: usize) -> Vec<OnceLock<T>> {
    (0..n).map(|_| OnceLock::new()).collect()
}

impl Plan<'_> {
    /// The tasks in order, each with the tasks it waits for, from the one derivation of the
    /// pipeline's stage instances (`crate::instances`).
    fn task_graph(&self) -> Vec<(Task, Vec<Task>)> {
        let names: Vec<String> = self.shapes.iter().map(|s| s.name.clone()).collect();
        task_graph(self.config, &names, self.edges, self.geodesics)
    }

    /// The tasks this process runs and what each does on a miss. A plain run: every task,
    /// computed. A sharded one (`shard.rs`): this shard's tasks of its phase, computed, and the
    /// earlier-phase tasks they depend on — awaited from the other shards, or, with `--phase`,
    /// required in the store already.
    fn runnable(&self, graph: &[(Task, Vec<Task>)]) -> Vec<(Task, MissPolicy)> {
        let tasks: Vec<Task> = graph.iter().map(|(t, _)| *t).collect();
        let Some(run) = self.shard else {
            return tasks
                .into_iter()
                .map(|t| (t, MissPolicy::Compute))
                .collect();
        };
        let names: Vec<String> = self.shapes.iter().map(|s| s.name.clone()).collect();
        let shard_of = shard_assignment(self.config, &names, self.edges, &tasks, run.shard.count);
        let index: std::collections::HashMap<Task, usize> =
            tasks.iter().enumerate().map(|(k, t)| (*t, k)).collect();
        let mut keep = vec![false; tasks.len()];
        let mut stack: Vec<usize> = (0..tasks.len())
            .filter(|&k| Phase::of(tasks[k]) == run.phase && shard_of[k] == run.shard.index)
            .collect();
        while let Some(k) = stack.pop() {
            if !std::mem::replace(&mut keep[k], true) {
                stack.extend(graph[k].1.iter().map(|d| index[d]));
            }
        }
        tasks
            .iter()
            .enumerate()
            .filter(|&(k, _)| keep[k])
            .map(|(k, &t)| {
                let phase = Phase::of(t);
                let policy = if phase < run.phase && run.strict {
                    MissPolicy::RequireEarlierPhase(phase.name())
                } else if shard_of[k] == run.shard.index {
                    MissPolicy::Compute
                } else {
                    MissPolicy::AwaitOtherShard
                };
                (t, policy)
            })
            .collect()
    }

    fn edge_name(&self, e: usize) -> EdgeName {
        let (i, j) = self.edges[e];
        EdgeName {
            source: self.shapes[i].name.clone(),
            target: self.shapes[j].name.clone(),
        }
    }
}

/// The unit `task` is assigned to a shard with (`shard.rs`), named as every process running the
/// plan names it: a per-shape stage and its shape; an edge (all its tasks); a collection stage.
fn shard_unit(task: Task, names: &[String], edges: &[(usize, usize)]) -> String {
    match task {
        Task::Eigenbasis(i) | Task::Geodesics(i) | Task::Shot(i) => {
            format!("{}/{}", task.kind(), names[i])
        }
        Task::Initial(e) | Task::Refine(e, _) => {
            let (i, j) = edges[e];
            let name = EdgeName {
                source: names[i].clone(),
                target: names[j].clone(),
            };
            format!("edge/{name}")
        }
        Task::Consistency | Task::ConsistentZoomOut => task.kind().to_string(),
    }
}

/// A pipeline's tasks in order, each with the tasks it waits for, from the one derivation of its
/// stage instances (`crate::instances`).
fn task_graph(
    config: &PipelineConfig,
    names: &[String],
    edges: &[(usize, usize)],
    geodesics: bool,
) -> Vec<(Task, Vec<Task>)> {
    crate::instances::tasks(&crate::instances::instances(&crate::instances::Pipeline {
        config,
        shapes: names,
        edges,
        geodesics,
        evaluation: false,
    }))
}

/// Every task of a pipeline's plan with the shard `run --shard I/count` gives it and the
/// expected cost the split balanced (`shard.rs`).
pub fn shard_plan(
    config: &PipelineConfig,
    names: &[String],
    edges: &[(usize, usize)],
    geodesics: bool,
    count: usize,
) -> Vec<(Task, usize, f64)> {
    let tasks: Vec<Task> = task_graph(config, names, edges, geodesics)
        .into_iter()
        .map(|(t, _)| t)
        .collect();
    let shard_of = shard_assignment(config, names, edges, &tasks, count);
    let two_starts = two_starts(config);
    tasks
        .into_iter()
        .zip(shard_of)
        .map(|(t, s)| (t, s, shard::expected_cost(t, two_starts)))
        .collect()
}

/// Whether an edge refines two starts (`init = "fit_and_shot"`), which doubles its expected cost.
fn two_starts(config: &PipelineConfig) -> bool {
    config.pairwise.init == InitKind::FitAndShot
}

/// The shard of each of `tasks` (a pipeline's scheduler tasks over shapes `names` and `edges`)
/// when the plan is split `count` ways: what `run --shard I/count` computes, and what
/// `status --shards count` reports, from one function.
pub fn shard_assignment(
    config: &PipelineConfig,
    names: &[String],
    edges: &[(usize, usize)],
    tasks: &[Task],
    count: usize,
) -> Vec<usize> {
    let units: Vec<String> = tasks.iter().map(|&t| shard_unit(t, names, edges)).collect();
    shard::assign(tasks, &units, count, two_starts(config))
}

fn get<T>(slot: &OnceLock<Arc<T>>) -> &Arc<T> {
    slot.get()
        .expect("the scheduler runs a task only after its inputs")
}

/// A counting semaphore: at most `n` holders at once.
struct Slots {
    free: std::sync::Mutex<usize>,
    released: std::sync::Condvar,
}

impl Slots {
    fn new(n: usize) -> Self {
        Slots {
            free: std::sync::Mutex::new(n.max(1)),
            released: std::sync::Condvar::new(),
        }
    }

    fn hold<R>(&self, f: impl FnOnce() -> R) -> R {
        let mut free = self.free.lock().unwrap_or_else(|p| p.into_inner());
        while *free == 0 {
            free = self.released.wait(free).unwrap_or_else(|p| p.into_inner());
        }
        *free -= 1;
        drop(free);
        let r = f();
        *self.free.lock().unwrap_or_else(|p| p.into_inner()) += 1;
        self.released.notify_one();
        r
    }
}

impl Plan<'_> {
    /// Each shape's per-shape parameters (the global sections with its overrides), by shape
    /// index, from the one function that derives them (`PipelineConfig::shape_params`).
    pub fn shape_params(&self) -> Result<Vec<ShapeParams>, EngineError> {
        self.shapes
            .iter()
            .map(|s| {
                self.config
                    .shape_params(&s.name)
                    .map_err(|e| EngineError::stage("pipeline", &s.name, e))
            })
            .collect()
    }
}

fn execute(
    plan: &Plan,
    engine: &Engine,
    out: &Outputs,
    shape_params: &[ShapeParams],
    geodesic_slots: &Slots,
    task: Task,
) -> Result<(), EngineError> {
    let c = plan.config;
    match task {
        Task::Eigenbasis(i) => {
            let e = engine.eigenbasis(&plan.shapes[i], &shape_params[i].eigenbasis)?;
            let _ = out.eigen[i].set(Arc::new(e));
        }
        Task::Geodesics(i) => {
            let p = &shape_params[i].geodesics;
            let g = geodesic_slots.hold(|| engine.geodesics(&plan.shapes[i], p))?;
            let _ = out.geodesics[i].set(Arc::new(g));
        }
        Task::Shot(i) => {
            let s = engine.shot(&plan.shapes[i], &shape_params[i].shot)?;
            let _ = out.shot[i].set(Arc::new(s));
        }
        Task::Initial(e) => {
            let (i, j) = plan.edges[e];
            let name = plan.edge_name(e);
            let init = c.pairwise.init;
            let shot = || engine.initial_map_shot(&name, get(&out.shot[i]), get(&out.shot[j]));
            let m = if init.uses_fit() {
                engine.initial_map_fit(
                    &name,
                    (&plan.shapes[i], &plan.shapes[j]),
                    get(&out.eigen[i]),
                    get(&out.eigen[j]),
                    &c.descriptor_fit,
                )?
            } else {
                shot()?
            };
            if init == InitKind::FitAndShot {
                let _ = out.alternative_initial[e].set(Arc::new(shot()?));
            }
            let _ = out.initial[e].set(Arc::new(m));
        }
        Task::Refine(e, r) => {
            let (i, j) = plan.edges[e];
            let name = plan.edge_name(e);
            let initial = get(&out.initial[e]);
            let (ei, ej) = (get(&out.eigen[i]), get(&out.eigen[j]));
            let selection = out.alternative_initial[e].get().map(|a| {
                let shot = (get(&out.shot[i]).as_ref(), get(&out.shot[j]).as_ref());
                let s = crate::engine::stages::start_selection::Selection {
                    criterion: c.pairwise.start_selection,
                    shot,
                };
                (a.as_ref(), s)
            });
            let m = match r {
                RefinerKind::Algorithm1 => engine.algorithm1(
                    &name,
                    initial,
                    selection.as_ref().map(|(a, s)| (*a, s)),
                    ei,
                    ej,
                    get(&out.geodesics[i]),
                    get(&out.geodesics[j]),
                    &c.refine,
                )?,
                RefinerKind::Zoomout => engine.zoomout(&name, initial, ei, ej, &c.zoomout)?,
            };
            let slot = out
                .refined
                .iter()
                .find(|(k, _)| *k == r)
                .expect("a slot per refiner");
            let _ = slot.1[e].set(Arc::new(m));
        }
        Task::Consistency => {
            let pairwise: Vec<Arc<MapArtifact>> =
                out.refined[0].1.iter().map(|s| get(s).clone()).collect();
            let eigen: Vec<Arc<EigenArtifact>> = out.eigen.iter().map(|s| get(s).clone()).collect();
            let maps = engine.consistency(
                plan.shapes,
                plan.edges,
                &pairwise,
                &eigen,
                &c.cycles,
                &c.consistency.params(),
            )?;
            let _ = out.consistent.set(maps.into_iter().map(Arc::new).collect());
        }
        Task::ConsistentZoomOut => {
            let pairwise: Vec<Arc<MapArtifact>> =
                out.refined[0].1.iter().map(|s| get(s).clone()).collect();
            let eigen: Vec<Arc<EigenArtifact>> = out.eigen.iter().map(|s| get(s).clone()).collect();
            let maps = engine.consistent_zoomout(
                plan.shapes,
                plan.edges,
                &pairwise,
                &eigen,
                &c.consistent_zoomout.params(),
            )?;
            let _ = out
                .consistent_zoomout
                .set(maps.into_iter().map(Arc::new).collect());
        }
    }
    Ok(())
}

/// How long only waiting for other processes' entries may go on before a note says so, and how
/// often the note repeats.
const WAIT_NOTE_AFTER: std::time::Duration = std::time::Duration::from_secs(30);
const WAIT_NOTE_EVERY: std::time::Duration = std::time::Duration::from_secs(60);

/// A one-thread rayon pool for a worker's per-edge tasks when there are several workers.
///
/// The edge phase has n(n − 1) independent tasks, so the cores are best used one edge each:
/// run on the shared pool, two edges' parallel loops and matrix products interleave on the
/// same threads, and splitting each small product and loop costs synchronisation (Algorithm 1
/// took 4.5 CPU-seconds per FAUST_r edge on two threads against 3.8 on one). Per-shape and
/// collection stages, few and large, keep the shared pool. The answers are the same either
/// way: the edge stages' results do not depend on the thread count (`fmap/dense.rs`).
fn per_edge_pool(workers: usize) -> Option<rayon::ThreadPool> {
    if workers < 2 {
        return None;
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .thread_name(|_| "cycomatch-edge".into())
        .build()
        .ok()
}

/// Runs the plan with `workers` threads; stops scheduling at the first failure and returns it
/// once the tasks already running have finished (their results are cached all the same).
pub fn run(
    plan: &Plan,
    engine: &Engine,
    workers: usize,
    progress: &Progress,
) -> Result<Outputs, EngineError> {
    let shape_params = plan.shape_params()?;
    let graph = plan.task_graph();
    let dependencies: std::collections::HashMap<Task, &[Task]> =
        graph.iter().map(|(t, d)| (*t, d.as_slice())).collect();
    let (tasks, policies): (Vec<Task>, Vec<MissPolicy>) = plan.runnable(&graph).into_iter().unzip();
    let index: std::collections::HashMap<Task, usize> =
        tasks.iter().enumerate().map(|(k, t)| (*t, k)).collect();
    let mut waiting: Vec<usize> = vec![0; tasks.len()];
    let mut dependents: Vec<Vec<usize>> = vec![Vec::new(); tasks.len()];
    for (k, t) in tasks.iter().enumerate() {
        for d in dependencies[t] {
            let dk = index[d];
            waiting[k] += 1;
            dependents[dk].push(k);
        }
    }
    for t in &tasks {
        progress.add(t.kind());
    }
    let outputs = Outputs {
        eigen: slots(plan.shapes.len()),
        geodesics: slots(plan.shapes.len()),
        shot: slots(plan.shapes.len()),
        initial: slots(plan.edges.len()),
        alternative_initial: slots(plan.edges.len()),
        refined: plan
            .config
            .pairwise
            .refiners
            .iter()
            .map(|&r| (r, slots(plan.edges.len())))
            .collect(),
        consistent: OnceLock::new(),
        consistent_zoomout: OnceLock::new(),
    };
    let (ready_tx, ready_rx) = unbounded::<usize>();
    let (done_tx, done_rx) = unbounded::<(usize, Result<(), EngineError>)>();
    let mut first_error = None;
    let geodesic_slots = Slots::new(plan.config.run.max_concurrent_geodesics);
    // An entry another process is computing comes back as `Busy`: the task is put aside and
    // retried while the workers go on with others (engine/sharing.rs).
    engine.set_claim_mode(ClaimMode::Defer);
    std::thread::scope(|scope| {
        for _ in 0..workers.max(1) {
            let (ready_rx, done_tx) = (ready_rx.clone(), done_tx.clone());
            let (tasks, outputs, slots) = (&tasks, &outputs, &geodesic_slots);
            let (shape_params, policies) = (&shape_params, &policies);
            scope.spawn(move || {
                let edge_pool = per_edge_pool(workers);
                while let Ok(k) = ready_rx.recv() {
                    let run = || {
                        with_miss_policy(policies[k], || {
                            execute(plan, engine, outputs, shape_params, slots, tasks[k])
                        })
                    };
                    let r = match (&edge_pool, tasks[k]) {
                        (Some(pool), Task::Initial(_) | Task::Refine(..)) => pool.install(run),
                        _ => run(),
                    };
                    if done_tx.send((k, r)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(done_tx);
        let mut in_flight = 0usize;
        for (k, w) in waiting.iter().enumerate() {
            if *w == 0 {
                in_flight += 1;
                let _ = ready_tx.send(k);
            }
        }
        // Tasks whose entry another process is computing, with when to look again and why.
        let mut deferred: Vec<(usize, Instant, String)> = Vec::new();
        // When nothing but waiting has happened for a while, say what is awaited (a shard that
        // was never started, say, would otherwise look like a hang).
        let (mut last_progress, mut next_note) = (Instant::now(), Instant::now());
        while in_flight > 0 || !deferred.is_empty() {
            // Cancelled: dispatch nothing more, let the running tasks finish (engine/cancel.rs).
            if first_error.is_none() && engine.is_cancelled() {
                first_error = Some(EngineError::Cancelled);
                deferred.clear();
                if in_flight == 0 {
                    break;
                }
            }
            let now = Instant::now();
            if let Some((_, _, why)) = deferred.first() {
                if now.duration_since(last_progress) > WAIT_NOTE_AFTER && now >= next_note {
                    eprintln!(
                        "note: waiting for {} entr{} other processes or shards are computing, e.g. {why}",
                        deferred.len(),
                        if deferred.len() == 1 { "y" } else { "ies" }
                    );
                    next_note = now + WAIT_NOTE_EVERY;
                }
            }
            deferred.retain(|(k, due, _)| {
                let (k, due) = (*k, *due);
                let resend = due <= now;
                if resend {
                    in_flight += 1;
                    let _ = ready_tx.send(k);
                }
                !resend
            });
            let next_due = deferred.iter().map(|(_, due, _)| *due).min();
            if in_flight == 0 {
                // Only deferred tasks are left: wait for the first to come due.
                if let Some(due) = next_due {
                    std::thread::sleep(due.saturating_duration_since(now));
                }
                continue;
            }
            let received = match next_due {
                Some(due) => done_rx.recv_timeout(due.saturating_duration_since(now)),
                None => done_rx.recv().map_err(|_| RecvTimeoutError::Disconnected),
            };
            let (k, result) = match received {
                Ok(r) => r,
                Err(RecvTimeoutError::Timeout) => continue,
                Err(RecvTimeoutError::Disconnected) => break,
            };
            in_flight -= 1;
            if let Err(e) = result.as_ref() {
                if e.is_deferred() {
                    if first_error.is_none() {
                        deferred.push((k, Instant::now() + CLAIM_POLL, e.to_string()));
                    }
                    continue;
                }
            }
            last_progress = Instant::now();
            progress.finish_one(tasks[k].kind());
            match result {
                Err(e) => {
                    if first_error.is_none() {
                        first_error = Some(e);
                    }
                    deferred.clear();
                }
                Ok(()) if first_error.is_none() && engine.is_cancelled() => {
                    // Finished after the cancellation: its dependents are not dispatched.
                    first_error = Some(EngineError::Cancelled);
                    deferred.clear();
                }
                Ok(()) if first_error.is_none() => {
                    for &d in &dependents[k] {
                        waiting[d] -= 1;
                        if waiting[d] == 0 {
                            in_flight += 1;
                            let _ = ready_tx.send(d);
                        }
                    }
                }
                Ok(()) => {}
            }
        }
        drop(ready_tx);
    });
    engine.set_claim_mode(ClaimMode::Wait);
    progress.done();
    match first_error {
        Some(e) => Err(e),
        None => Ok(outputs),
    }
}
