//! Garbage collection.
//!
//! Roots, strongest first:
//! 1. **protected**: keys in a pin, and keys and blobs in the lease of a live process. Never deleted.
//! 2. **run roots**: the keys of the latest recorded run of each pipeline. Kept, unless the limits
//!    below evict them.
//! 3. everything else (entries no root names, corrupt manifests, stale temporary files, leases of
//!    dead processes, claims of dead or silent ones) is deleted.
//!
//! Limits apply to run roots only, least recently used first (last use = the manifest's mtime,
//! set on every hit): `max_age` evicts those not used within the age; `max_size` then evicts until
//! manifests plus the blobs the kept entries (and live leases) reference fit. If protected data alone
//! exceeds `max_size`, gc keeps it and says so (`over_limit`).
//!
//! A blob is deleted when no kept entry references it and no live lease holds it. Everything is
//! listed *before* leases are read and leases are read again just before deleting, so a process that
//! leases a blob before committing it (as `Backend::put_blob` does) never loses it to a concurrent gc.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::time::Duration;

use serde::Serialize;

use crate::backend::{Backend, Namespace};
use crate::digest::{ActionKey, Digest};
use crate::error::Result;
use crate::record::{unseal, PinRecord, RunRecord};
use crate::store::{now_secs, Store};

/// What gc may delete beyond the unreachable.
#[derive(Clone, Copy, Debug, Default)]
pub struct GcOptions {
    /// Evict least recently used run-rooted entries until blobs + manifests fit in this many bytes.
    pub max_size: Option<u64>,
    /// Evict run-rooted entries not used within this long.
    pub max_age: Option<Duration>,
    /// Plan only: report what would be deleted, delete nothing.
    pub dry_run: bool,
}

/// An entry gc deletes.
#[derive(Clone, Debug, Serialize)]
pub struct GcEntry {
    pub key: String,
    pub stage: String,
    pub label: String,
    pub last_used: u64,
    /// Why it goes: `unreachable`, `max_age`, `max_size` or `corrupt`.
    pub why: &'static str,
}

/// What gc deleted (or, with `dry_run`, would delete).
#[derive(Clone, Debug, Default, Serialize)]
pub struct GcReport {
    pub dry_run: bool,
    pub deleted_entries: Vec<GcEntry>,
    pub deleted_blobs: Vec<Digest>,
    pub deleted_temp: Vec<String>,
    pub deleted_leases: Vec<String>,
    /// Claims of processes that died or fell silent (key hex).
    pub deleted_claims: Vec<String>,
    pub bytes_freed: u64,
    pub kept_entries: usize,
    /// Blobs and manifests kept, in bytes.
    pub kept_bytes: u64,
    /// `max_size` could not be met without deleting protected data.
    pub over_limit: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Class {
    Loose,
    Rooted,
    Protected,
}

impl<B: Backend> Store<B> {
    fn root_keys(&self) -> Result<(HashSet<ActionKey>, HashSet<ActionKey>)> {
        let b = self.backend();
        let mut runs = HashSet::new();
        let mut pins = HashSet::new();
        for info in b.list_records(Namespace::Run)? {
            if let Some(bytes) = b.get_record(Namespace::Run, &info.name)? {
                // A corrupt run record roots nothing; `verify` reports it.
                if let Ok(r) = unseal::<RunRecord>(&bytes) {
                    runs.extend(r.keys);
                }
            }
        }
        for info in b.list_records(Namespace::Pin)? {
            if let Some(bytes) = b.get_record(Namespace::Pin, &info.name)? {
                if let Ok(p) = unseal::<PinRecord>(&bytes) {
                    pins.extend(p.keys);
                }
            }
        }
        Ok((runs, pins))
    }

    fn live_leases(&self) -> Result<(HashSet<ActionKey>, HashSet<Digest>, Vec<String>)> {
        let (mut keys, mut blobs, mut stale) = (HashSet::new(), HashSet::new(), Vec::new());
        for l in self.backend().leases()? {
            if l.live {
                keys.extend(l.keys);
                blobs.extend(l.blobs);
            } else {
                stale.push(l.id);
            }
        }
        Ok((keys, blobs, stale))
    }

    /// Collect garbage (see the module doc). With `dry_run`, only the plan is returned.
    pub fn gc(&self, options: GcOptions) -> Result<GcReport> {
        if !options.dry_run {
            self.require_writable("collect garbage (`cache gc`; `--dry-run` only reads)")?;
        }
        let b = self.backend();
        // List first, read leases after (see the module doc).
        let scan = self.scan_entries()?;
        let blob_sizes: HashMap<Digest, u64> = b
            .list_blobs()?
            .into_iter()
            .filter_map(|i| Some((Digest::from_hex(&i.name).ok()?, i.size)))
            .collect();
        let temps = b.temp_files()?;
        let (runs, pins) = self.root_keys()?;
        let (leased_keys, leased_blobs, stale_leases) = self.live_leases()?;

        let now = now_secs();
        let mut class: BTreeMap<ActionKey, Class> = BTreeMap::new();
        let mut report = GcReport {
            dry_run: options.dry_run,
            ..Default::default()
        };
        let mut why: HashMap<ActionKey, &'static str> = HashMap::new();
        for (info, m) in &scan.good {
            let c = if pins.contains(&m.key) || leased_keys.contains(&m.key) {
                Class::Protected
            } else if runs.contains(&m.key) {
                match options.max_age {
                    Some(age) if info.modified.saturating_add(age.as_secs()) < now => {
                        why.insert(m.key, "max_age");
                        Class::Loose
                    }
                    _ => Class::Rooted,
                }
            } else {
                why.insert(m.key, "unreachable");
                Class::Loose
            };
            class.insert(m.key, c);
        }

        // Size limit: refcount the blobs of kept entries, evict LRU run-rooted entries.
        let mut refs: HashMap<Digest, usize> = HashMap::new();
        let mut usage: u64 = 0;
        let add_blob = |d: &Digest, refs: &mut HashMap<Digest, usize>, usage: &mut u64| {
            let n = refs.entry(*d).or_insert(0);
            if *n == 0 {
                *usage += blob_sizes.get(d).copied().unwrap_or(0);
            }
            *n += 1;
        };
        for d in &leased_blobs {
            add_blob(d, &mut refs, &mut usage);
        }
        for (info, m) in &scan.good {
            if class[&m.key] != Class::Loose {
                usage += info.size;
                for r in m.outputs.values() {
                    add_blob(&r.digest, &mut refs, &mut usage);
                }
            }
        }
        if let Some(limit) = options.max_size {
            let mut rooted: Vec<_> = scan
                .good
                .iter()
                .filter(|(_, m)| class[&m.key] == Class::Rooted)
                .collect();
            rooted.sort_by_key(|(info, m)| (info.modified, m.key));
            for (info, m) in rooted {
                if usage <= limit {
                    break;
                }
                class.insert(m.key, Class::Loose);
                why.insert(m.key, "max_size");
                usage -= info.size;
                for r in m.outputs.values() {
                    if let Some(n) = refs.get_mut(&r.digest) {
                        *n -= 1;
                        if *n == 0 {
                            usage -= blob_sizes.get(&r.digest).copied().unwrap_or(0);
                        }
                    }
                }
            }
            report.over_limit = usage > limit;
        }
        report.kept_bytes = usage;

        // The plan.
        let doomed_entries: Vec<_> = scan
            .good
            .iter()
            .filter(|(_, m)| class[&m.key] == Class::Loose)
            .collect();
        let kept_blobs: HashSet<Digest> = refs
            .iter()
            .filter(|(_, &n)| n > 0)
            .map(|(d, _)| *d)
            .collect();
        let doomed_blobs: BTreeSet<Digest> = blob_sizes
            .keys()
            .filter(|d| !kept_blobs.contains(d))
            .copied()
            .collect();
        report.kept_entries = scan.good.len() - doomed_entries.len();

        // Leases taken since the plan was made are honoured.
        let (late_keys, late_blobs) = if options.dry_run {
            (HashSet::new(), HashSet::new())
        } else {
            let (k, bl, _) = self.live_leases()?;
            (k, bl)
        };
        for (info, m) in doomed_entries {
            if late_keys.contains(&m.key) {
                report.kept_entries += 1;
                continue;
            }
            if !options.dry_run {
                b.delete_record(Namespace::Action, &info.name)?;
            }
            report.bytes_freed += info.size;
            report.deleted_entries.push(GcEntry {
                key: m.key.to_hex(),
                stage: m.description.stage.clone(),
                label: m.label.clone(),
                last_used: info.modified,
                why: why.get(&m.key).copied().unwrap_or("unreachable"),
            });
        }
        for (info, _) in &scan.corrupt {
            if !options.dry_run {
                b.delete_record(Namespace::Action, &info.name)?;
            }
            report.bytes_freed += info.size;
            report.deleted_entries.push(GcEntry {
                key: info.name.clone(),
                stage: String::new(),
                label: String::new(),
                last_used: info.modified,
                why: "corrupt",
            });
        }
        for d in doomed_blobs {
            if late_blobs.contains(&d) {
                continue;
            }
            if !options.dry_run {
                b.delete_blob(&d)?;
            }
            report.bytes_freed += blob_sizes[&d];
            report.deleted_blobs.push(d);
        }
        for t in temps.into_iter().filter(|t| t.stale) {
            if !options.dry_run {
                b.delete_temp(&t.name)?;
            }
            report.bytes_freed += t.size;
            report.deleted_temp.push(t.name);
        }
        for id in stale_leases {
            if !options.dry_run {
                b.delete_lease(&id)?;
            }
            report.deleted_leases.push(id);
        }
        for c in b.claims()?.into_iter().filter(|c| c.stale) {
            if !options.dry_run {
                b.delete_stale_claim(&c.key)?;
            }
            report.deleted_claims.push(c.key);
        }
        Ok(report)
    }
}
