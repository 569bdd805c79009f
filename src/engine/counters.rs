//! How many instances of each stage were computed and how many came from the cache, and the
//! time spent computing: the numbers `run --json` reports and the tests count.

use cycomatch_cache::ActionKey;
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::Duration;

#[derive(Debug, Clone, Copy)]
pub enum StageEvent {
    Computed(Duration),
    Cached,
}

#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct StageCount {
    pub computed: usize,
    pub cached: usize,
    pub compute_seconds: f64,
}

/// The events of the current pass over the plan, and what earlier passes computed.
///
/// A plan runs again when a blob about to be read is found damaged (`Executed::with_inputs`):
/// the counts are those of the last pass, except that an entry an earlier pass computed (and
/// the last pass therefore found cached) counts as computed, once.
#[derive(Debug, Default)]
pub struct StageCounts {
    inner: Mutex<Passes>,
}

#[derive(Debug, Default)]
struct Passes {
    current: Vec<(&'static str, ActionKey, StageEvent)>,
    /// The entries the current pass has counted: a task put aside while another process
    /// computes one of its entries looks the others up again when retried, and a sharded run's
    /// later phase meets what an earlier phase computed; each counts once.
    seen: std::collections::HashSet<(&'static str, ActionKey)>,
    earlier_computed: Vec<(&'static str, ActionKey, Duration)>,
}

impl StageCounts {
    pub fn record(&self, stage: &'static str, key: &ActionKey, event: StageEvent) {
        let mut p = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let first = p.seen.insert((stage, *key));
        if first || matches!(event, StageEvent::Computed(_)) {
            p.current.push((stage, *key, event));
        }
    }

    /// The plan runs again: keep what this pass computed, forget what it found cached.
    pub fn begin_pass(&self) {
        let mut p = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let current = std::mem::take(&mut p.current);
        p.seen.clear();
        for (stage, key, event) in current {
            if let StageEvent::Computed(d) = event {
                p.earlier_computed.push((stage, key, d));
            }
        }
    }

    pub fn snapshot(&self) -> BTreeMap<String, StageCount> {
        let p = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let mut events: Vec<(&'static str, ActionKey, StageEvent)> = p.current.clone();
        for &(stage, key, d) in &p.earlier_computed {
            match events
                .iter_mut()
                .find(|(s, k, e)| *s == stage && *k == key && matches!(e, StageEvent::Cached))
            {
                Some(e) => e.2 = StageEvent::Computed(d),
                None => events.push((stage, key, StageEvent::Computed(d))),
            }
        }
        let mut map: BTreeMap<String, StageCount> = BTreeMap::new();
        for (stage, _, event) in events {
            let c = map.entry(stage.to_string()).or_default();
            match event {
                StageEvent::Computed(d) => {
                    c.computed += 1;
                    c.compute_seconds += d.as_secs_f64();
                }
                StageEvent::Cached => c.cached += 1,
            }
        }
        map
    }
}
