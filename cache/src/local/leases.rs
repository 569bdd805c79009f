//! `leases/<host>-<pid>-<n>.lease`: what each open store of each process holds.
//!
//! There is no global lock, so gc must know what other processes are using right now: every
//! lookup hit and every put leases its key and blobs *before* they can be collected, by appending
//! lines to this store's own lease file (created on first use, removed on release or drop). The
//! header names the process (host, pid, start time), so gc can tell a lease of a live process
//! from one a crash left behind; a torn last line (a crash mid-append) is skipped.
//!
//! ```text
//! cycomatch-lease 1 host=<host> pid=<pid> start=<ticks>
//! a <action key hex>
//! b <blob digest hex>
//! ```

use std::collections::HashSet;
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::PathBuf;
use std::time::SystemTime;

use super::{is_old, not_found, remove_if_present, unique_suffix, LocalBackend};
use crate::backend::LeaseInfo;
use crate::digest::{ActionKey, Digest};
use crate::error::{io_err, Result};
use crate::process;

/// This store's lease file (once created) and what it already holds, so each key or blob is
/// written once.
#[derive(Default)]
pub(super) struct LeaseState {
    file: Option<(PathBuf, File)>,
    keys: HashSet<ActionKey>,
    blobs: HashSet<Digest>,
}

/// The lines for the keys and blobs not yet held, recording them as held.
fn lease_line(keys: &[ActionKey], blobs: &[Digest], st: &mut LeaseState) -> String {
    let mut text = String::new();
    for k in keys {
        if st.keys.insert(*k) {
            text.push_str("a ");
            text.push_str(&k.to_hex());
            text.push('\n');
        }
    }
    for b in blobs {
        if st.blobs.insert(*b) {
            text.push_str("b ");
            text.push_str(&b.to_hex());
            text.push('\n');
        }
    }
    text
}

/// A lease file's header fields and held items.
struct ParsedLease {
    host: String,
    pid: u32,
    start: u64,
    keys: Vec<ActionKey>,
    blobs: Vec<Digest>,
}

fn parse_lease(text: &str) -> Option<ParsedLease> {
    let mut lines = text.lines();
    let head = lines.next()?;
    let mut fields = head.split_whitespace();
    if fields.next()? != "cycomatch-lease" || fields.next()? != "1" {
        return None;
    }
    let (mut host, mut pid, mut start) = (None, None, 0u64);
    for f in fields {
        if let Some(v) = f.strip_prefix("host=") {
            host = Some(v.to_string());
        } else if let Some(v) = f.strip_prefix("pid=") {
            pid = v.parse().ok();
        } else if let Some(v) = f.strip_prefix("start=") {
            start = v.parse().ok()?;
        }
    }
    let (mut keys, mut blobs) = (Vec::new(), Vec::new());
    for line in lines {
        // A line cut short by a crash is simply skipped.
        if let Some(h) = line.strip_prefix("a ") {
            if let Ok(k) = ActionKey::from_hex(h) {
                keys.push(k);
            }
        } else if let Some(h) = line.strip_prefix("b ") {
            if let Ok(d) = Digest::from_hex(h) {
                blobs.push(d);
            }
        }
    }
    Some(ParsedLease {
        host: host?,
        pid: pid?,
        start,
        keys,
        blobs,
    })
}

/// Hold `keys` and `blobs` for this process until `release` or the store is dropped.
pub(super) fn lease(b: &LocalBackend, keys: &[ActionKey], blobs: &[Digest]) -> Result<()> {
    let mut st = b.lease.lock().unwrap_or_else(|p| p.into_inner());
    let text = lease_line(keys, blobs, &mut st);
    if text.is_empty() {
        return Ok(());
    }
    if st.file.is_none() {
        let me = process::current();
        let path =
            b.root
                .join("leases")
                .join(format!("{}-{}-{}.lease", me.host, me.pid, unique_suffix()));
        let mut file = OpenOptions::new()
            .append(true)
            .create_new(true)
            .open(&path)
            .map_err(io_err(&path))?;
        writeln!(
            file,
            "cycomatch-lease 1 host={} pid={} start={}",
            me.host, me.pid, me.start
        )
        .map_err(io_err(&path))?;
        st.file = Some((path, file));
    }
    if let Some((path, file)) = st.file.as_mut() {
        // One append per call; gc reads whole lines and skips a torn last line.
        file.write_all(text.as_bytes())
            .map_err(io_err(path.clone()))?;
    }
    Ok(())
}

pub(super) fn release(b: &LocalBackend) -> Result<()> {
    let mut st = b.lease.lock().unwrap_or_else(|p| p.into_inner());
    st.keys.clear();
    st.blobs.clear();
    if let Some((path, file)) = st.file.take() {
        drop(file);
        remove_if_present(&path)?;
    }
    Ok(())
}

/// Every lease file of every process, with whether its process still runs. Leases of other
/// hosts count as live until they are a day old; a file whose header is incomplete counts as
/// live only while it is empty and young (its writer may be creating it now).
pub(super) fn list(b: &LocalBackend) -> Result<Vec<LeaseInfo>> {
    let mut files = Vec::new();
    LocalBackend::list_dir_files(&b.root.join("leases"), 0, &mut files)?;
    let now = SystemTime::now();
    let mut out = Vec::new();
    for (path, meta) in files {
        let Some(id) = path
            .file_name()
            .and_then(|n| n.to_str())
            .map(str::to_string)
        else {
            continue;
        };
        let text = match fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if not_found(&e) => continue,
            Err(e) => return Err(io_err(&path)(e)),
        };
        let old = is_old(&meta, now);
        match parse_lease(&text) {
            Some(ParsedLease {
                host,
                pid,
                start,
                keys,
                blobs,
            }) => {
                let same_host = host == process::current().host;
                let live = process::is_alive(&host, pid, start) && (same_host || !old);
                out.push(LeaseInfo {
                    id,
                    host,
                    pid,
                    live,
                    keys,
                    blobs,
                });
            }
            // Header not written completely: the writer died at creation (or is creating it now).
            None => out.push(LeaseInfo {
                id,
                host: String::new(),
                pid: 0,
                live: !old && text.is_empty(),
                keys: Vec::new(),
                blobs: Vec::new(),
            }),
        }
    }
    Ok(out)
}

pub(super) fn delete(b: &LocalBackend, id: &str) -> Result<()> {
    remove_if_present(&b.root.join("leases").join(id))
}
