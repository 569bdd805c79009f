//! One progress bar per stage kind (count, rate, ETA), drawn on stderr; hidden with `--quiet`
//! or `--json`.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::collections::BTreeMap;
use std::sync::Mutex;

pub struct Progress {
    multi: MultiProgress,
    bars: Mutex<BTreeMap<&'static str, ProgressBar>>,
    visible: bool,
}

impl Progress {
    pub fn new(visible: bool) -> Self {
        let target = if visible {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        };
        Progress {
            multi: MultiProgress::with_draw_target(target),
            bars: Mutex::new(BTreeMap::new()),
            visible,
        }
    }

    fn bar(&self, kind: &'static str) -> ProgressBar {
        let mut bars = self.bars.lock().unwrap_or_else(|p| p.into_inner());
        bars.entry(kind)
            .or_insert_with(|| {
                let b = self.multi.add(ProgressBar::new(0));
                let style = ProgressStyle::with_template(
                    "{prefix:>12} [{bar:30}] {pos}/{len} {per_sec:>9} eta {eta}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> ");
                b.set_style(style);
                b.set_prefix(kind);
                b
            })
            .clone()
    }

    pub fn add(&self, kind: &'static str) {
        self.bar(kind).inc_length(1);
    }

    pub fn finish_one(&self, kind: &'static str) {
        self.bar(kind).inc(1);
    }

    pub fn done(&self) {
        for b in self.bars.lock().unwrap_or_else(|p| p.into_inner()).values() {
            b.finish();
        }
        if self.visible {
            let _ = self.multi.clear();
        }
    }
}
