//! `Box<dyn Backend>` is a backend: every method, provided ones included, forwards to the box's
//! contents, so a backend's own overrides are kept.

use std::io;
use std::path::PathBuf;

use super::{Backend, BlobFile, LeaseInfo, Namespace, ObjectInfo, TempInfo};
use crate::claim::{ClaimInfo, ClaimOutcome};
use crate::digest::{ActionKey, Digest};
use crate::error::Result;

/// A boxed backend is a backend: what [`BackendConfig::open`] returns serves a `Store` as
/// it is (each call forwards to the box's contents).
impl<B: Backend + ?Sized> Backend for Box<B> {
    fn put_blob(
        &self,
        write: &mut dyn FnMut(&mut dyn io::Write) -> io::Result<()>,
    ) -> Result<(Digest, u64)> {
        (**self).put_blob(write)
    }
    fn open_blob(&self, digest: &Digest) -> Result<Option<BlobFile>> {
        (**self).open_blob(digest)
    }
    fn blob_size(&self, digest: &Digest) -> Result<Option<u64>> {
        (**self).blob_size(digest)
    }
    fn hash_blob(&self, digest: &Digest) -> Result<Option<Digest>> {
        (**self).hash_blob(digest)
    }
    fn quarantine_blob(&self, digest: &Digest, reason: &str) -> Result<()> {
        (**self).quarantine_blob(digest, reason)
    }
    fn delete_blob(&self, digest: &Digest) -> Result<()> {
        (**self).delete_blob(digest)
    }
    fn list_blobs(&self) -> Result<Vec<ObjectInfo>> {
        (**self).list_blobs()
    }
    fn blob_location(&self, digest: &Digest) -> PathBuf {
        (**self).blob_location(digest)
    }
    fn get_record(&self, ns: Namespace, name: &str) -> Result<Option<Vec<u8>>> {
        (**self).get_record(ns, name)
    }
    fn put_record(&self, ns: Namespace, name: &str, bytes: &[u8], overwrite: bool) -> Result<bool> {
        (**self).put_record(ns, name, bytes, overwrite)
    }
    fn delete_record(&self, ns: Namespace, name: &str) -> Result<()> {
        (**self).delete_record(ns, name)
    }
    fn quarantine_record(&self, ns: Namespace, name: &str, reason: &str) -> Result<()> {
        (**self).quarantine_record(ns, name, reason)
    }
    fn list_records(&self, ns: Namespace) -> Result<Vec<ObjectInfo>> {
        (**self).list_records(ns)
    }
    fn touch_record(&self, ns: Namespace, name: &str) -> Result<()> {
        (**self).touch_record(ns, name)
    }
    fn record_location(&self, ns: Namespace, name: &str) -> PathBuf {
        (**self).record_location(ns, name)
    }
    fn lease(&self, keys: &[ActionKey], blobs: &[Digest]) -> Result<()> {
        (**self).lease(keys, blobs)
    }
    fn release_leases(&self) -> Result<()> {
        (**self).release_leases()
    }
    fn leases(&self) -> Result<Vec<LeaseInfo>> {
        (**self).leases()
    }
    fn delete_lease(&self, id: &str) -> Result<()> {
        (**self).delete_lease(id)
    }
    fn claim(&self, key: &ActionKey) -> Result<ClaimOutcome> {
        (**self).claim(key)
    }
    fn release_claim(&self, key: &ActionKey) -> Result<()> {
        (**self).release_claim(key)
    }
    fn claims(&self) -> Result<Vec<ClaimInfo>> {
        (**self).claims()
    }
    fn delete_stale_claim(&self, key_hex: &str) -> Result<()> {
        (**self).delete_stale_claim(key_hex)
    }
    fn temp_files(&self) -> Result<Vec<TempInfo>> {
        (**self).temp_files()
    }
    fn delete_temp(&self, name: &str) -> Result<()> {
        (**self).delete_temp(name)
    }
    fn quarantine_usage(&self) -> Result<(u64, u64)> {
        (**self).quarantine_usage()
    }
}
