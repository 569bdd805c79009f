//! `cycomatch cache ...`: look inside the store.

use crate::collection::load_collection;
use crate::pipeline::Pipeline;
use clap::Subcommand;
use cycomatch_cache::GcOptions;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Store folder (default: the built-in demo's, `.cycomatch-cache` here; CYCOMATCH_CACHE overrides).
    #[arg(long, global = true)]
    pub store: Option<PathBuf>,
    /// Print one JSON document.
    #[arg(long, global = true)]
    pub json: bool,
    #[command(subcommand)]
    pub command: CacheCommand,
}

#[derive(Subcommand, Debug)]
pub enum CacheCommand {
    /// Entries by stage: key, label, size, age, last use.
    Ls,
    /// One entry: its decoded key (stage, version, parameters, inputs) and outputs (digest, size, dtype, shape).
    Show {
        /// A key or a unique prefix of one.
        key: String,
    },
    /// Why a stage would rerun for a pipeline: which parameter or input changed, old and new value.
    Why {
        pipeline: PathBuf,
        /// eigenbasis, geodesics, shot, initial_map, algorithm1, zoomout.
        stage: String,
        /// A shape name, or SOURCE->TARGET for an edge stage (default: all of that stage).
        target: Option<String>,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Re-hash every blob and manifest; report the corrupt and the missing.
    Verify {
        /// Quarantine what is corrupt and drop the entries that reference it (they recompute).
        #[arg(long)]
        repair: bool,
    },
    /// Delete what the last run of each pipeline and the pins do not reach.
    Gc {
        /// Keep at most this much (e.g. 500M, 20G), evicting least recently used first.
        #[arg(long, value_parser = parse_size)]
        max_size: Option<u64>,
        /// Evict entries not used for this many days.
        #[arg(long)]
        max_age: Option<f64>,
        /// Only say what would be deleted.
        #[arg(long)]
        dry_run: bool,
    },
    /// Bytes used, by stage (`by_stage`: referenced by its entries; `stored_by_stage`: each blob
    /// once, under the oldest entry that refers to it) and by kind.
    Du,
}

/// What follows a repair, as it happens: a dropped entry is recomputed only when a command
/// needs it, and what was computed from it stays cached (the recompute gives the same bytes,
/// so the keys downstream do not change).
const DROPPED_NOTE: &str = "each is recomputed by the next run, eval, export, report or match that needs it \
(entries no pipeline asks for stay dropped); entries computed from them stay cached and are reused, \
since a recompute gives the same bytes";
const NEXT_RUN_NOTE: &str = "without that, the next run, eval, export, report or match that needs \
them finds the damage itself and recomputes those entries";

fn parse_size(s: &str) -> Result<u64, String> {
    let s = s.trim();
    let (num, mult) = match s.chars().last() {
        Some('K' | 'k') => (&s[..s.len() - 1], 1u64 << 10),
        Some('M' | 'm') => (&s[..s.len() - 1], 1 << 20),
        Some('G' | 'g') => (&s[..s.len() - 1], 1 << 30),
        Some('T' | 't') => (&s[..s.len() - 1], 1 << 40),
        _ => (s, 1),
    };
    let v: f64 = num
        .parse()
        .map_err(|_| format!("expected a size such as 500M or 20G, not {s:?}"))?;
    if v.is_nan() || v < 0.0 {
        return Err(format!("a size must be non-negative, not {s:?}"));
    }
    Ok((v * mult as f64) as u64)
}

fn human(bytes: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1024.0 && u < units.len() - 1 {
        v /= 1024.0;
        u += 1;
    }
    format!("{v:.1} {}", units[u])
}

fn age(secs: u64) -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let d = now.saturating_sub(secs);
    match d {
        0..=119 => format!("{d} s ago"),
        120..=7199 => format!("{} min ago", d / 60),
        7200..=172_799 => format!("{} h ago", d / 3600),
        _ => format!("{} days ago", d / 86400),
    }
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    // A read-only store (not writable, or CYCOMATCH_CACHE_READ_ONLY) opens read-only: what
    // only reads works, and gc and verify --repair refuse it with the reason (the store's
    // `require_writable`), never an I/O error halfway through.
    let open = |dir: PathBuf| crate::run::store::open_for_inspection(&dir, None);
    let default_dir = || crate::run::store::store_dir(a.store.as_deref());
    match a.command {
        CacheCommand::Ls => {
            let store = open(default_dir())?;
            let mut entries = store.list()?;
            entries.sort_by(|x, y| (&x.stage, &x.label).cmp(&(&y.stage, &y.label)));
            if a.json {
                println!("{}", serde_json::to_string_pretty(&entries)?);
            } else {
                println!(
                    "{:<14} {:<16} {:<44} {:>10} {:>14} {:>14}",
                    "stage", "key", "label", "size", "created", "last used"
                );
                for e in &entries {
                    println!(
                        "{:<14} {:<16} {:<44} {:>10} {:>14} {:>14}",
                        e.stage,
                        &e.key.to_hex()[..16],
                        e.label,
                        human(e.total_size),
                        age(e.created),
                        age(e.last_used)
                    );
                }
                println!("{} entries", entries.len());
            }
        }
        CacheCommand::Show { key } => {
            let store = open(default_dir())?;
            let d = store.show(&key)?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&d)?);
            } else {
                let k = &d.description;
                println!(
                    "key      {}\nlabel    {}\nstage    {} (version {})",
                    d.key.to_hex(),
                    d.label,
                    k.stage,
                    k.version
                );
                println!("created  {}\nused     {}", age(d.created), age(d.last_used));
                if let Some(s) = d.compute_seconds {
                    println!("compute  {s:.3} s");
                }
                println!("parameters:");
                for (name, value) in k.params.iter() {
                    println!("  {name} = {value}");
                }
                println!("inputs:");
                for (name, digest) in &k.inputs {
                    println!("  {name}: {}", digest.to_hex());
                }
                println!("outputs:");
                for o in &d.outputs {
                    let shape = match (&o.dtype, &o.shape) {
                        (Some(t), Some(s)) => format!("{} {:?}", t.name(), s),
                        _ => "bytes".to_string(),
                    };
                    println!(
                        "  {:<12} {:<20} {:>10}  {}{}",
                        o.name,
                        shape,
                        human(o.size),
                        &o.digest.to_hex()[..16],
                        if o.present { "" } else { "  MISSING" }
                    );
                }
            }
        }
        CacheCommand::Why {
            pipeline,
            stage,
            target,
            set,
        } => {
            let p = Pipeline::load(Some(&pipeline), &set)?;
            let store = open(
                a.store
                    .clone()
                    .map(|s| cycomatch_cache::resolve_store_dir(&s))
                    .unwrap_or_else(|| p.store_dir()),
            )?;
            let collection = load_collection(&p)?;
            let edges = crate::run::graph_edges(&p, &collection, None)?;
            let all = crate::status::status(&p, &collection, &edges, &store)?;
            let known: std::collections::BTreeSet<&str> =
                all.iter().map(|t| t.stage.as_str()).collect();
            anyhow::ensure!(
                known.contains(stage.as_str()),
                "this pipeline has no stage {stage:?}; its stages are {:?}",
                known
            );
            let chosen: Vec<_> = all
                .iter()
                .filter(|t| t.stage == stage && target.as_deref().is_none_or(|x| t.target == x))
                .collect();
            anyhow::ensure!(
                !chosen.is_empty(),
                "stage {stage} has no instance for {:?}",
                target.unwrap_or_default()
            );
            if a.json {
                println!("{}", serde_json::to_string_pretty(&chosen)?);
            } else {
                for t in chosen {
                    match t.state {
                        crate::status::State::Fresh => {
                            println!("{}: fresh (cached; a run reuses it)", t.label)
                        }
                        _ => println!("{}: would rerun: {}", t.label, t.reasons.join("; ")),
                    }
                }
            }
        }
        CacheCommand::Verify { repair } => {
            let store = open(default_dir())?;
            let r = store.verify(repair)?;
            let clean = r.issues.is_empty();
            if a.json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                println!(
                    "checked {} blobs ({}) and {} records",
                    r.blobs_checked,
                    human(r.bytes_checked),
                    r.records_checked
                );
                for issue in &r.issues {
                    println!("  problem: {}", serde_json::to_string(issue)?);
                }
                if repair {
                    println!("repaired: {} entries dropped", r.dropped_entries.len());
                    for label in &r.dropped_labels {
                        println!("  dropped {label}");
                    }
                    if !r.dropped_entries.is_empty() {
                        println!("{}", DROPPED_NOTE);
                    }
                } else if !clean {
                    println!("run `cycomatch cache verify --repair` to quarantine them and drop the entries that name them; {}", NEXT_RUN_NOTE);
                } else {
                    println!("the store is clean");
                }
            }
            if !clean && !repair {
                return Ok(ExitCode::FAILURE);
            }
        }
        CacheCommand::Gc {
            max_size,
            max_age,
            dry_run,
        } => {
            let store = open(default_dir())?;
            let r = store.gc(GcOptions {
                max_size,
                max_age: max_age.map(|d| std::time::Duration::from_secs_f64(d * 86400.0)),
                dry_run,
            })?;
            println!("{}", serde_json::to_string_pretty(&r)?);
        }
        CacheCommand::Du => {
            let store = open(default_dir())?;
            let r = store.du()?;
            println!("{}", serde_json::to_string_pretty(&r)?);
        }
    }
    Ok(ExitCode::SUCCESS)
}
