//! The stage instances of a pipeline on a collection, with what each reads: derived here once,
//! and iterated by the scheduler (its tasks and their dependencies), `graph` (the DOT nodes and
//! arrows), `status` and `cache why` (checked to list the same instances, `tests/instances_agree.rs`),
//! so that the DAG and its conditions ("geodesics needed", "a collection stage needs a cycle")
//! are written in one place.
//!
//! An instance is one cache entry a run uses; a scheduler [`Task`] runs one or more of them in
//! order (an edge's two Algorithm 1 starts and the choice; the consistency refinement's cycle
//! basis, cycle weights, solve and point maps). The evaluation's instances belong to no task: a run evaluates
//! after the DAG.

use crate::engine::stages;
use crate::pipeline::config::{InitKind, PipelineConfig, RefinerKind};

/// One unit of the scheduler's work.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Task {
    Eigenbasis(usize),
    Geodesics(usize),
    Shot(usize),
    Initial(usize),
    Refine(usize, RefinerKind),
    /// The consistency refinement (cycle basis, cycle weights, Eq. 12 solve, point maps), over
    /// every edge's pairwise map.
    Consistency,
    /// Consistent ZoomOut, the second collection stage, over the same inputs.
    ConsistentZoomOut,
}

impl Task {
    /// The stage kind, for progress bars.
    pub fn kind(&self) -> &'static str {
        match self {
            Task::Eigenbasis(_) => stage::EIGENBASIS,
            Task::Geodesics(_) => stage::GEODESICS,
            Task::Shot(_) => stage::SHOT,
            Task::Initial(_) => stage::INITIAL_MAP,
            Task::Refine(_, r) => r.name(),
            Task::Consistency => stage::CONSISTENCY,
            Task::ConsistentZoomOut => stage::CONSISTENT_ZOOMOUT,
        }
    }
}

/// The stages' names, from their definitions (`engine::stages`, each its `stages/` marker's
/// `NAME`: the one place each is spelled).
pub mod stage {
    use crate::engine::stages::{self as s, name};
    pub const EIGENBASIS: &str = name::<s::eigenbasis::Eigenbasis>();
    pub const GEODESICS: &str = name::<s::geodesics::GeodesicsStage>();
    pub const SHOT: &str = name::<s::shot::ShotStage>();
    pub const INITIAL_MAP: &str = name::<s::initial_map::InitialMapStage>();
    pub const ALGORITHM1: &str = name::<s::algorithm1::Algorithm1Stage>();
    pub const ZOOMOUT: &str = name::<s::zoomout::ZoomOutStage>();
    pub const START_SELECTION: &str = name::<s::start_selection::StartSelectionStep>();
    pub const CYCLE_BASIS: &str = name::<s::cycle_basis::CycleBasis>();
    pub const CYCLE_WEIGHTS: &str = name::<s::cycle_weights::CycleWeights>();
    pub const CONSISTENCY: &str = name::<s::consistency::ConsistencySolve>();
    pub const CONSISTENT_POINTMAPS: &str = name::<s::consistent_pointmaps::ConsistentPointMaps>();
    pub const CONSISTENT_ZOOMOUT: &str = name::<s::consistent_zoomout::ConsistentZoomOut>();
    pub const EVALUATION: &str = name::<s::evaluation::Evaluation>();
    /// A map given by the caller (`match --init-map`): an entry keyed by its content.
    pub const GIVEN_MAP: &str = name::<s::given_map::GivenMapStage>();
}

/// The suffix of the second start's instances on a two-start edge (`A->B (shot)`).
pub const ALTERNATIVE_SUFFIX: &str = " (shot)";

/// One stage instance: one cache entry a run uses.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Instance {
    pub stage: &'static str,
    /// A shape name, `source->target` (with [`ALTERNATIVE_SUFFIX`] for a second start),
    /// `collection`, or for the evaluation the method.
    pub target: String,
    /// The per-shape stages' shape, by index.
    pub shape: Option<usize>,
    /// The scheduler task that computes it (`None`: the evaluation, after the DAG).
    pub task: Option<Task>,
    /// The instances it reads, by index into the list (each earlier in it).
    pub inputs: Vec<usize>,
}

impl Instance {
    /// `stage/target`, the label its entry is recorded under.
    pub fn label(&self) -> String {
        format!("{}/{}", self.stage, self.target)
    }
}

/// Whether the geodesic matrices are computed: Algorithm 1 reads them, and so does the
/// evaluation against ground truth.
pub fn needs_geodesics(config: &PipelineConfig, truth_known: bool) -> bool {
    config.pairwise.refiners.contains(&RefinerKind::Algorithm1) || truth_known
}

/// Whether the collection stages can run: the graph needs a cycle, so at least three shapes
/// and three edges.
pub fn has_cycles(shapes: usize, edges: usize) -> bool {
    shapes >= 3 && edges >= 3
}

/// The stage name of refiner `r` (its marker's).
pub fn refiner_stage(r: RefinerKind) -> &'static str {
    match r {
        RefinerKind::Algorithm1 => stage::ALGORITHM1,
        RefinerKind::Zoomout => stage::ZOOMOUT,
    }
}

/// What the instances are derived from.
pub struct Pipeline<'a> {
    pub config: &'a PipelineConfig,
    pub shapes: &'a [String],
    pub edges: &'a [(usize, usize)],
    /// [`needs_geodesics`].
    pub geodesics: bool,
    /// Whether the evaluation's instances are listed (a run evaluates when it has geodesics).
    pub evaluation: bool,
}

/// Every stage instance of the pipeline, in the order `status` lists them: per shape
/// (eigenbasis, geodesics, SHOT), per edge (the initial map(s), each refiner with a two-start
/// edge's second start and choice), the collection stages, the evaluation per method.
pub fn instances(p: &Pipeline) -> Vec<Instance> {
    let c = p.config;
    let init = c.pairwise.init;
    let mut out: Vec<Instance> = Vec::new();
    let push = |out: &mut Vec<Instance>, i: Instance| -> usize {
        out.push(i);
        out.len() - 1
    };
    let (mut eigen, mut geo, mut shot) = (Vec::new(), Vec::new(), Vec::new());
    for (s, name) in p.shapes.iter().enumerate() {
        let one = |stage, task| Instance {
            stage,
            target: name.clone(),
            shape: Some(s),
            task: Some(task),
            inputs: vec![],
        };
        eigen.push(push(&mut out, one(stage::EIGENBASIS, Task::Eigenbasis(s))));
        geo.push(
            p.geodesics
                .then(|| push(&mut out, one(stage::GEODESICS, Task::Geodesics(s)))),
        );
        shot.push(
            init.uses_shot()
                .then(|| push(&mut out, one(stage::SHOT, Task::Shot(s)))),
        );
    }
    let shots = |i: usize, j: usize| -> Vec<usize> { shot[i].into_iter().chain(shot[j]).collect() };
    // A refiner reads, besides its start, the per-shape stages its table row declares
    // (`engine::stages::ALL`), in the row's order, the source's then the target's.
    let shape_instance: std::collections::HashMap<(&str, usize), usize> = out
        .iter()
        .enumerate()
        .filter_map(|(k, x)| x.shape.map(|s| ((x.stage, s), k)))
        .collect();
    let per_shape_inputs = |r: RefinerKind, i: usize, j: usize| -> Vec<usize> {
        let row = stages::find(refiner_stage(r)).expect("every refiner has a row");
        row.inputs
            .iter()
            .filter(|st| stages::find(st).is_some_and(|s| s.scope == stages::Scope::Shape))
            .flat_map(|&st| [i, j].map(|s| shape_instance.get(&(st, s)).copied()))
            .flatten()
            .collect()
    };
    // Per edge: the initial map, and each refiner's final instance.
    let mut initial = Vec::new();
    let mut refined: Vec<Vec<usize>> = vec![Vec::new(); c.pairwise.refiners.len()];
    for (e, &(i, j)) in p.edges.iter().enumerate() {
        let target = format!("{}->{}", p.shapes[i], p.shapes[j]);
        let edge = |stage, target: String, task, inputs| Instance {
            stage,
            target,
            shape: None,
            task: Some(task),
            inputs,
        };
        let alternative = (init == InitKind::FitAndShot).then(|| {
            let t = format!("{target}{ALTERNATIVE_SUFFIX}");
            push(
                &mut out,
                edge(stage::INITIAL_MAP, t, Task::Initial(e), shots(i, j)),
            )
        });
        let first_inputs = match init.uses_fit() {
            true => vec![eigen[i], eigen[j]],
            false => shots(i, j),
        };
        let first = push(
            &mut out,
            edge(
                stage::INITIAL_MAP,
                target.clone(),
                Task::Initial(e),
                first_inputs,
            ),
        );
        initial.push(first);
        for (ri, &r) in c.pairwise.refiners.iter().enumerate() {
            let task = Task::Refine(e, r);
            let refine = |start: usize| {
                let mut inputs = vec![start];
                inputs.extend(per_shape_inputs(r, i, j));
                inputs
            };
            let mut last = push(
                &mut out,
                edge(refiner_stage(r), target.clone(), task, refine(first)),
            );
            if let (RefinerKind::Algorithm1, Some(alt)) = (r, alternative) {
                let second = push(
                    &mut out,
                    edge(
                        refiner_stage(r),
                        format!("{target}{ALTERNATIVE_SUFFIX}"),
                        task,
                        refine(alt),
                    ),
                );
                last = push(
                    &mut out,
                    edge(
                        stage::START_SELECTION,
                        target.clone(),
                        task,
                        vec![last, second],
                    ),
                );
            }
            refined[ri].push(last);
        }
    }
    let mut collection_maps: Vec<(&'static str, usize)> = Vec::new();
    if has_cycles(p.shapes.len(), p.edges.len()) {
        let mut pairwise_and_eigen: Vec<usize> = refined.first().cloned().unwrap_or_default();
        pairwise_and_eigen.extend(&eigen);
        let collection = |stage, task, inputs| Instance {
            stage,
            target: "collection".into(),
            shape: None,
            task: Some(task),
            inputs,
        };
        if c.consistency.enabled {
            let basis = push(
                &mut out,
                collection(stage::CYCLE_BASIS, Task::Consistency, vec![]),
            );
            let weights = push(
                &mut out,
                collection(stage::CYCLE_WEIGHTS, Task::Consistency, vec![basis]),
            );
            let mut inputs = vec![weights];
            inputs.extend(&pairwise_and_eigen);
            let solve = push(
                &mut out,
                collection(stage::CONSISTENCY, Task::Consistency, inputs.clone()),
            );
            inputs.insert(1, solve);
            let maps = push(
                &mut out,
                collection(stage::CONSISTENT_POINTMAPS, Task::Consistency, inputs),
            );
            collection_maps.push((crate::evaluation::REFINED, maps));
        }
        if c.consistent_zoomout.enabled {
            let maps = push(
                &mut out,
                collection(
                    stage::CONSISTENT_ZOOMOUT,
                    Task::ConsistentZoomOut,
                    pairwise_and_eigen.clone(),
                ),
            );
            collection_maps.push((crate::evaluation::CONSISTENT_ZOOMOUT, maps));
        }
    }
    // No edge yet (a k-nearest graph before its eigenbases): nothing to evaluate.
    if p.evaluation && p.geodesics && !p.edges.is_empty() {
        let mut methods: Vec<(&str, Vec<usize>)> = vec![(crate::evaluation::INITIAL, initial)];
        for (ri, (r, maps)) in c.pairwise.refiners.iter().zip(refined).enumerate() {
            let name = match ri {
                0 => crate::evaluation::PAIRWISE,
                _ => r.name(),
            };
            methods.push((name, maps));
        }
        methods.extend(collection_maps.into_iter().map(|(m, i)| (m, vec![i])));
        for (method, mut inputs) in methods {
            inputs.extend(geo.iter().flatten());
            push(
                &mut out,
                Instance {
                    stage: stage::EVALUATION,
                    target: method.to_string(),
                    shape: None,
                    task: None,
                    inputs,
                },
            );
        }
    }
    out
}

/// The stage instances of `match` on one pair (the shapes `source` and `target`, the one edge
/// between them): a pipeline's, with the pair's initial map (`None`: a map given by the caller)
/// and refiner (`None`: the initial map is the result). A given map takes the initial map's
/// place as a `given_map` instance that reads nothing, and no SHOT is computed for it.
pub fn pair(
    config: &PipelineConfig,
    init: Option<InitKind>,
    refiner: Option<RefinerKind>,
    truth_known: bool,
) -> Vec<Instance> {
    let mut c = config.clone();
    // The fit's initial map reads only the eigenbases, which every pair computes: in its
    // place a given map leaves exactly the given map's instances.
    c.pairwise.init = init.unwrap_or(InitKind::DescriptorFit);
    c.pairwise.refiners = refiner.into_iter().collect();
    let shapes = ["source".to_string(), "target".to_string()];
    let mut list = instances(&Pipeline {
        config: &c,
        shapes: &shapes,
        edges: &[(0, 1)],
        geodesics: needs_geodesics(&c, truth_known),
        evaluation: false,
    });
    if init.is_none() {
        for i in list.iter_mut().filter(|i| i.stage == stage::INITIAL_MAP) {
            i.stage = stage::GIVEN_MAP;
            i.inputs.clear();
        }
    }
    list
}

/// The scheduler's tasks in the order of their first instance, each with the tasks it waits
/// for (deduplicated; never itself).
pub fn tasks(instances: &[Instance]) -> Vec<(Task, Vec<Task>)> {
    let mut order: Vec<Task> = Vec::new();
    let mut deps: std::collections::HashMap<Task, Vec<Task>> = Default::default();
    for i in instances {
        let Some(t) = i.task else { continue };
        if !deps.contains_key(&t) {
            order.push(t);
        }
        let d = deps.entry(t).or_default();
        for &k in &i.inputs {
            if let Some(u) = instances[k].task {
                if u != t && !d.contains(&u) {
                    d.push(u);
                }
            }
        }
    }
    order
        .into_iter()
        .map(|t| {
            let d = deps.remove(&t).unwrap_or_default();
            (t, d)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stages(list: &[Instance]) -> Vec<&'static str> {
        list.iter().map(|i| i.stage).collect()
    }

    /// `match`'s instances: per shape, then the edge's, with the conditions of a pipeline.
    #[test]
    fn a_pairs_instances_follow_its_initial_map_and_refiner() {
        let config = crate::run::pair::settings(&[]).unwrap();
        use stage::*;
        let two_starts = pair(
            &config,
            Some(InitKind::FitAndShot),
            Some(RefinerKind::Algorithm1),
            false,
        );
        let per_shape = [EIGENBASIS, GEODESICS, SHOT];
        let expected: Vec<&str> = [per_shape, per_shape]
            .concat()
            .into_iter()
            .chain([
                INITIAL_MAP,
                INITIAL_MAP,
                ALGORITHM1,
                ALGORITHM1,
                START_SELECTION,
            ])
            .collect();
        assert_eq!(stages(&two_starts), expected);
        // A given map, evaluated as it is: no SHOT, no refiner, geodesics only for the truth.
        let given = pair(&config, None, None, true);
        assert_eq!(
            stages(&given),
            [EIGENBASIS, GEODESICS, EIGENBASIS, GEODESICS, GIVEN_MAP]
        );
        assert!(given.last().unwrap().inputs.is_empty());
        let zoomout = pair(
            &config,
            Some(InitKind::Shot),
            Some(RefinerKind::Zoomout),
            false,
        );
        assert_eq!(
            stages(&zoomout),
            [EIGENBASIS, SHOT, EIGENBASIS, SHOT, INITIAL_MAP, ZOOMOUT]
        );
    }

    /// Every instance's stage has a row in the stage table (`engine::stages::ALL`) of its
    /// scope, shared by the other stages of its task, and reads only stages that row declares
    /// as inputs: the table's input lists are
    /// checked against the one derivation of the DAG, on a pipeline with every stage (both
    /// initial maps, two refiners, both collection stages, the evaluation) and on `match`'s
    /// pairs (a given map in the initial map's place).
    #[test]
    fn instances_read_only_what_their_table_row_declares() {
        use crate::engine::stages::{find, Scope};
        let (config, _) = crate::pipeline::load::config_from(
            "[collection]\nsynthetic = {}\n\
             [pairwise]\ninit = \"fit_and_shot\"\nrefiners = [\"algorithm1\", \"zoomout\"]\n\
             [consistent_zoomout]\nenabled = true\n",
            &[],
            std::path::Path::new("p.toml"),
        )
        .unwrap();
        let shapes: Vec<String> = (0..4).map(|s| format!("s{s}")).collect();
        let edges: Vec<(usize, usize)> = (0..4)
            .flat_map(|i| (0..4).filter(move |&j| j != i).map(move |j| (i, j)))
            .collect();
        let all = instances(&Pipeline {
            config: &config,
            shapes: &shapes,
            edges: &edges,
            geodesics: true,
            evaluation: true,
        });
        let given = pair(&config, None, Some(RefinerKind::Zoomout), true);
        let mut seen = std::collections::BTreeSet::new();
        for list in [&all, &given] {
            for i in list.iter() {
                let row = find(i.stage).unwrap_or_else(|| panic!("{} has no row", i.stage));
                seen.insert(i.stage);
                assert_eq!(
                    i.shape.is_some(),
                    row.scope == Scope::Shape,
                    "{}",
                    i.label()
                );
                assert_eq!(
                    i.task.is_none(),
                    row.scope == Scope::Method,
                    "{}",
                    i.label()
                );
                // A task's phase is its kind's scope (`scheduler::Phase::of`): its stages share it.
                if let Some(t) = i.task {
                    assert_eq!(find(t.kind()).map(|k| k.scope), Some(row.scope));
                }
                for &k in &i.inputs {
                    assert!(
                        row.inputs.contains(&list[k].stage),
                        "{} reads {}, which its row does not declare",
                        i.label(),
                        list[k].label()
                    );
                }
            }
        }
        // Every row of the table is met above, so none of its input lists goes unchecked.
        let rows: std::collections::BTreeSet<&str> =
            crate::engine::stages::ALL.iter().map(|s| s.name).collect();
        assert_eq!(seen, rows, "every stage of the table is exercised");
    }
}
