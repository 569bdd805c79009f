//! Sharded runs: `cycomatch run --shard I/N [--phase shapes|edges|collection]` computes only the
//! stage instances assigned to shard I of N, against one shared store, so that N processes — on
//! one machine or as the tasks of a cluster job array — split a pipeline between them.
//!
//! Every shard derives the same assignment from the same plan, with no coordination: within a
//! phase, tasks are taken longest expected time first (ties by a hash of their name, so that the
//! order does not follow the collection's) and each goes to the shard with the least expected
//! time so far. A shard opens the other shards' entries from the store when its own tasks need
//! them, waiting (like for a claimed entry) until they are stored. With `--phase`, the instances
//! of earlier phases must already be stored (a miss is an error naming the phase to run), and
//! later phases are not run; without it a shard runs the phases in order.

use super::Task;
use crate::pipeline::config::RefinerKind;

/// The three phases of a pipeline, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum)]
pub enum Phase {
    /// Per-shape stages: eigenbasis, geodesics, SHOT.
    Shapes,
    /// Per-edge stages: initial maps and refiners.
    Edges,
    /// Collection stages: consistency, Consistent ZoomOut.
    Collection,
}

impl Phase {
    pub const ALL: [Phase; 3] = [Phase::Shapes, Phase::Edges, Phase::Collection];

    pub fn name(self) -> &'static str {
        match self {
            Phase::Shapes => "shapes",
            Phase::Edges => "edges",
            Phase::Collection => "collection",
        }
    }

    /// The phase of `task`: the scope of its stages (`Task::kind`'s row in the stage table;
    /// the stages one task runs share their scope).
    pub fn of(task: Task) -> Phase {
        use crate::engine::stages::{find, Scope};
        match find(task.kind()).map(|s| s.scope) {
            Some(Scope::Shape) => Phase::Shapes,
            Some(Scope::Edge) => Phase::Edges,
            Some(Scope::Collection | Scope::Method) => Phase::Collection,
            None => unreachable!("{} has no row in the stage table", task.kind()),
        }
    }
}

/// Shard `index` of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// `I/N` with 0 ≤ I < N.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("--shard {s:?}: expected I/N with 0 <= I < N, e.g. 0/4");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// A sharded plan: which shard this process is and which phase it runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShardRun {
    pub shard: Shard,
    /// The tasks of this phase are run (this shard's computed, the others' awaited), and those
    /// of earlier phases opened from the store.
    pub phase: Phase,
    /// The user named the phase (`--phase`): earlier phases must be stored already. Otherwise a
    /// shard runs the phases one after another and has waited for every earlier one.
    pub strict: bool,
}

/// Relative expected cost of a task, in seconds of one 5k-vertex FAUST_r instance on one core
/// (BENCHMARKS.md, "Pipeline end to end"); only the ratios matter for the balance.
pub(super) fn expected_cost(task: Task, two_starts: bool) -> f64 {
    match task {
        Task::Eigenbasis(_) => 6.0,
        Task::Geodesics(_) => 3.6,
        Task::Shot(_) => 0.2,
        Task::Initial(_) => 0.3,
        Task::Refine(_, RefinerKind::Algorithm1) if two_starts => 8.6,
        Task::Refine(_, RefinerKind::Algorithm1) => 4.3,
        Task::Refine(_, RefinerKind::Zoomout) => 1.0,
        Task::Consistency => 20.0,
        Task::ConsistentZoomOut => 20.0,
    }
}

/// The shard of each task. `units[k]` names the unit `tasks[k]` belongs to — a name every
/// process gives it (a shape's stage, or an edge: all of an edge's tasks form one unit, so that a
/// shard never waits for another within a phase). Units are balanced by longest-expected-time-first
/// greedy assignment within each phase.
pub fn assign(tasks: &[Task], units: &[String], count: usize, two_starts: bool) -> Vec<usize> {
    let mut shard_of = vec![0; tasks.len()];
    for phase in Phase::ALL {
        // (unit name, its tasks, its expected cost), in a stable order.
        let mut grouped: std::collections::BTreeMap<&str, (Vec<usize>, f64)> = Default::default();
        for (k, &t) in tasks.iter().enumerate() {
            if Phase::of(t) == phase {
                let g = grouped.entry(units[k].as_str()).or_default();
                g.0.push(k);
                g.1 += expected_cost(t, two_starts);
            }
        }
        let mut order: Vec<(&str, Vec<usize>, f64)> =
            grouped.into_iter().map(|(u, (ks, c))| (u, ks, c)).collect();
        let hash = |u: &str| *blake3::hash(u.as_bytes()).as_bytes();
        order.sort_by(|a, b| b.2.total_cmp(&a.2).then_with(|| hash(a.0).cmp(&hash(b.0))));
        let mut load = vec![0.0f64; count.max(1)];
        for (_, ks, cost) in order {
            let least = (0..load.len())
                .min_by(|&a, &b| load[a].total_cmp(&load[b]))
                .unwrap_or(0);
            load[least] += cost;
            for k in ks {
                shard_of[k] = least;
            }
        }
    }
    shard_of
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(shapes: usize, edges: usize) -> (Vec<Task>, Vec<String>) {
        let mut t = Vec::new();
        for i in 0..shapes {
            t.extend([Task::Eigenbasis(i), Task::Geodesics(i), Task::Shot(i)]);
        }
        for e in 0..edges {
            t.extend([Task::Initial(e), Task::Refine(e, RefinerKind::Algorithm1)]);
        }
        t.push(Task::Consistency);
        let units = t
            .iter()
            .map(|t| match t {
                Task::Initial(e) | Task::Refine(e, _) => format!("edge {e}"),
                other => format!("{other:?}"),
            })
            .collect();
        (t, units)
    }

    #[test]
    fn every_task_has_one_shard_and_the_phases_are_balanced() {
        let (tasks, names) = plan(10, 90);
        for count in [1, 2, 3, 4, 7] {
            let shard_of = assign(&tasks, &names, count, true);
            assert!(shard_of.iter().all(|&s| s < count));
            for phase in Phase::ALL {
                let mut load = vec![0.0; count];
                let mut unit_cost: std::collections::BTreeMap<&str, f64> = Default::default();
                for (k, t) in tasks.iter().enumerate() {
                    if Phase::of(*t) == phase {
                        let c = expected_cost(*t, true);
                        load[shard_of[k]] += c;
                        *unit_cost.entry(names[k].as_str()).or_default() += c;
                    }
                }
                let biggest = unit_cost.values().fold(0.0f64, |a, &b| a.max(b));
                let (lo, hi) = load
                    .iter()
                    .fold((f64::MAX, 0.0f64), |(lo, hi), &l| (lo.min(l), hi.max(l)));
                // Greedy longest-first: no shard exceeds another by more than one unit.
                assert!(
                    hi - lo <= biggest + 1e-9,
                    "{phase:?} over {count}: {load:?}"
                );
            }
        }
    }

    #[test]
    fn an_edges_tasks_go_to_one_shard() {
        let (tasks, units) = plan(5, 20);
        let shard_of = assign(&tasks, &units, 3, true);
        for e in 0..20 {
            let of = |t: Task| shard_of[tasks.iter().position(|&x| x == t).unwrap()];
            assert_eq!(
                of(Task::Initial(e)),
                of(Task::Refine(e, RefinerKind::Algorithm1))
            );
        }
    }

    #[test]
    fn the_assignment_depends_on_names_not_on_the_order_of_the_collection() {
        let (tasks, names) = plan(6, 30);
        let a = assign(&tasks, &names, 3, false);
        let mut rev_tasks = tasks.clone();
        let mut rev_names = names.clone();
        rev_tasks.reverse();
        rev_names.reverse();
        let mut b = assign(&rev_tasks, &rev_names, 3, false);
        b.reverse();
        assert_eq!(a, b);
    }

    #[test]
    fn shard_arguments_are_checked() {
        assert_eq!("2/5".parse::<Shard>(), Ok(Shard { index: 2, count: 5 }));
        for bad in ["5/5", "1/0", "x/3", "3", "-1/2"] {
            let e = bad.parse::<Shard>().unwrap_err();
            assert!(e.contains("expected I/N"), "{bad}: {e}");
        }
    }
}
