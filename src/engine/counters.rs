//! How many instances of each stage were computed and how many came from the cache, and the
//! time spent computing: the numbers `run --json` reports and the tests count.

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

#[derive(Debug, Default)]
pub struct StageCounts {
    inner: Mutex<BTreeMap<&'static str, StageCount>>,
}

impl StageCounts {
    pub fn record(&self, stage: &'static str, event: StageEvent) {
        let mut map = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        let c = map.entry(stage).or_default();
        match event {
            StageEvent::Computed(d) => {
                c.computed += 1;
                c.compute_seconds += d.as_secs_f64();
            }
            StageEvent::Cached => c.cached += 1,
        }
    }

    pub fn snapshot(&self) -> BTreeMap<String, StageCount> {
        let map = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        map.iter()
            .map(|(k, v)| (k.to_string(), v.clone()))
            .collect()
    }
}
