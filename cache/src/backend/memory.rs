//! A backend in memory that implements only the required methods of [`Backend`]: the proof
//! (tests.rs) that a new backend is one file and that the store, verify and gc work on the
//! provided defaults alone.

use std::collections::{BTreeMap, HashMap};
use std::io;
use std::sync::Mutex;
use std::time::{SystemTime, UNIX_EPOCH};

use memmap2::MmapMut;

use super::{Backend, BlobFile, LeaseInfo, Namespace, ObjectInfo};
use crate::claim::{ClaimHolder, ClaimInfo, ClaimOutcome};
use crate::digest::{ActionKey, Digest};
use crate::error::{io_err, Result};

/// Blobs, records, one lease and the claims of this process, behind one mutex.
#[derive(Default)]
pub(crate) struct MemoryBackend {
    state: Mutex<State>,
}

#[derive(Default)]
struct State {
    blobs: BTreeMap<Digest, (Vec<u8>, u64)>,
    records: HashMap<(Namespace, String), (Vec<u8>, u64)>,
    leased_keys: Vec<ActionKey>,
    leased_blobs: Vec<Digest>,
    claims: HashMap<ActionKey, u64>,
}

fn now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

fn this_process(since: u64) -> ClaimHolder {
    ClaimHolder {
        host: "memory".into(),
        pid: std::process::id(),
        since,
        silent_for: 0,
    }
}

impl MemoryBackend {
    /// Flip one byte of a stored blob, as a failing disk would.
    pub(crate) fn corrupt(&self, digest: &Digest) {
        let mut s = self.state.lock().unwrap();
        let (bytes, _) = s.blobs.get_mut(digest).expect("no such blob");
        let last = bytes.len() - 1;
        bytes[last] ^= 0xff;
    }
}

impl Backend for MemoryBackend {
    fn put_blob(
        &self,
        write: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<(Digest, u64)> {
        let mut bytes = Vec::new();
        write(&mut bytes).map_err(io_err("memory blob"))?;
        let digest = Digest::of_bytes(&bytes);
        let size = bytes.len() as u64;
        let mut s = self.state.lock().unwrap();
        s.blobs.entry(digest).or_insert((bytes, now()));
        s.leased_blobs.push(digest);
        Ok((digest, size))
    }

    fn open_blob(&self, digest: &Digest) -> Result<Option<BlobFile>> {
        let s = self.state.lock().unwrap();
        let Some((bytes, _)) = s.blobs.get(digest) else {
            return Ok(None);
        };
        // A copy in an anonymous map: the store reads every blob through a mapped view.
        let map = if bytes.is_empty() {
            None
        } else {
            let mut m = MmapMut::map_anon(bytes.len()).map_err(io_err("memory blob"))?;
            m.copy_from_slice(bytes);
            Some(m.make_read_only().map_err(io_err("memory blob"))?)
        };
        Ok(Some(BlobFile {
            map,
            size: bytes.len() as u64,
            location: self.blob_location(digest),
        }))
    }

    fn delete_blob(&self, digest: &Digest) -> Result<()> {
        self.state.lock().unwrap().blobs.remove(digest);
        Ok(())
    }

    fn list_blobs(&self) -> Result<Vec<ObjectInfo>> {
        let s = self.state.lock().unwrap();
        Ok(s.blobs
            .iter()
            .map(|(d, (b, t))| ObjectInfo {
                name: d.to_hex(),
                size: b.len() as u64,
                modified: *t,
            })
            .collect())
    }

    fn get_record(&self, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>> {
        let s = self.state.lock().unwrap();
        Ok(s.records
            .get(&(ns, name.to_string()))
            .map(|(b, _)| b.clone()))
    }

    fn put_record(&self, ns: Namespace, name: &str, bytes: &[u8], overwrite: bool) -> Result<bool> {
        let mut s = self.state.lock().unwrap();
        let key = (ns, name.to_string());
        if !overwrite && s.records.contains_key(&key) {
            return Ok(false);
        }
        s.records.insert(key, (bytes.to_vec(), now()));
        Ok(true)
    }

    fn delete_record(&self, ns: Namespace, name: &str) -> Result<()> {
        self.state
            .lock()
            .unwrap()
            .records
            .remove(&(ns, name.to_string()));
        Ok(())
    }

    fn list_records(&self, ns: Namespace) -> Result<Vec<ObjectInfo>> {
        let s = self.state.lock().unwrap();
        Ok(s.records
            .iter()
            .filter(|((n, _), _)| *n == ns)
            .map(|((_, name), (b, t))| ObjectInfo {
                name: name.clone(),
                size: b.len() as u64,
                modified: *t,
            })
            .collect())
    }

    fn lease(&self, keys: &[ActionKey], blobs: &[Digest]) -> Result<()> {
        let mut s = self.state.lock().unwrap();
        s.leased_keys.extend_from_slice(keys);
        s.leased_blobs.extend_from_slice(blobs);
        Ok(())
    }

    fn release_leases(&self) -> Result<()> {
        let mut s = self.state.lock().unwrap();
        s.leased_keys.clear();
        s.leased_blobs.clear();
        Ok(())
    }

    fn leases(&self) -> Result<Vec<LeaseInfo>> {
        let s = self.state.lock().unwrap();
        if s.leased_keys.is_empty() && s.leased_blobs.is_empty() {
            return Ok(Vec::new());
        }
        Ok(vec![LeaseInfo {
            id: "memory".into(),
            host: "memory".into(),
            pid: std::process::id(),
            live: true,
            keys: s.leased_keys.clone(),
            blobs: s.leased_blobs.clone(),
        }])
    }

    fn delete_lease(&self, _id: &str) -> Result<()> {
        self.release_leases()
    }

    fn claim(&self, key: &ActionKey) -> Result<ClaimOutcome> {
        let mut s = self.state.lock().unwrap();
        match s.claims.get(key) {
            Some(&since) => Ok(ClaimOutcome::HeldBy(this_process(since))),
            None => {
                s.claims.insert(*key, now());
                Ok(ClaimOutcome::Acquired { taken_over: None })
            }
        }
    }

    fn release_claim(&self, key: &ActionKey) -> Result<()> {
        self.state.lock().unwrap().claims.remove(key);
        Ok(())
    }

    fn claims(&self) -> Result<Vec<ClaimInfo>> {
        let s = self.state.lock().unwrap();
        Ok(s.claims
            .iter()
            .map(|(k, &since)| ClaimInfo {
                key: k.to_hex(),
                holder: this_process(since),
                stale: false,
            })
            .collect())
    }

    fn delete_stale_claim(&self, _key_hex: &str) -> Result<()> {
        Ok(()) // the holder is this process, never stale
    }
}
