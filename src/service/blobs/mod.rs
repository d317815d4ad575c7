//! The blob boundary: every byte the service keeps outside its database (uploaded clouds, job
//! artifacts, snapshots, checkpoints, final weights) goes through [`Blobs`], whichever store
//! runs, so that uploads, downloads, the job runner, retention and the start-up sweep do not
//! know which one it is.
//!
//! ```text
//! --blob-store unset        the data folder, as before (super::store::Store): tmp + fsync + rename
//! --blob-store /a/folder    the same layout in another folder (the database stays in --data-dir)
//! --blob-store s3://b/p     S3 or an S3-compatible store (s3::S3), objects under the prefix p/
//! ```
//!
//! Keys are the same in every store (the local folder's relative paths):
//!
//! ```text
//! clouds/<sha256>              a cloud's bytes, content-addressed (deduplicated through the
//!                              database: an upload whose address has a row is not stored again)
//! jobs/<id>/mesh.glb …         a job's artifacts (job ids are UUIDs: keys never collide)
//! jobs/<id>/snapshots/<e>.glb  its snapshots
//! jobs/<id>/checkpoint.bin     its last checkpoint: any worker resumes the job from it
//! jobs/<id>/weights.bin        a succeeded job's weights (the start of `init_job_id` jobs)
//! probes/<uuid>                S3 only: `/readyz`'s put + delete
//! ```
//!
//! A blob is written whole before any row names it (a local rename; a single S3 put, or a
//! multipart upload that becomes visible only when completed), so every listed blob is
//! complete. Uploads always stream to a temporary file in the local folder first (the parser
//! needs the whole file); the S3 store then sends it in parts ([`s3::PART_BYTES`]).
//!
//! The job runner works on rayon threads: its calls (`*_blocking`) run the store's futures
//! on the runtime's handle; they are never called from a tokio thread. A running attempt's
//! snapshots, artifacts and weights are staged first ([`Blobs::stage_blocking`]) and placed
//! ([`Blobs::place`]) while the attempt's row is locked and its fence checked (cluster mode,
//! `Jobs::place`); its checkpoints are written straight ([`Blobs::write_blocking`]).

pub mod s3;

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use bytes::Bytes;
use futures_util::stream::BoxStream;
use futures_util::StreamExt;
use tokio::io::{AsyncReadExt, AsyncSeekExt};

use super::store::{JobFiles, Store, Swept};

/// `--blob-store` / `CSSM_BLOB_STORE`: where blobs live.
#[derive(Clone, PartialEq, Eq)]
pub enum BlobStore {
    /// A local folder with the data folder's layout.
    Folder(PathBuf),
    /// `s3://bucket/prefix` (the prefix may be empty).
    S3 { bucket: String, prefix: String },
}

impl std::fmt::Debug for BlobStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BlobStore::Folder(p) => write!(f, "{}", p.display()),
            BlobStore::S3 { bucket, prefix } => write!(f, "s3://{bucket}/{prefix}"),
        }
    }
}

impl std::str::FromStr for BlobStore {
    type Err = String;

    fn from_str(s: &str) -> Result<BlobStore, String> {
        if let Some(rest) = s.strip_prefix("s3://") {
            let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
            let prefix = prefix.trim_matches('/');
            if bucket.is_empty()
                || !bucket
                    .bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b"-.".contains(&b))
            {
                return Err(format!(
                    "{s:?}: the bucket name must be lowercase letters, digits, '-' and '.'"
                ));
            }
            if prefix.split('/').any(|p| p == "." || p == "..")
                || prefix.contains("//")
                || prefix.chars().any(|c| c.is_control())
            {
                return Err(format!("{s:?}: the prefix has an empty, '.' or '..' part"));
            }
            return Ok(BlobStore::S3 {
                bucket: bucket.to_string(),
                prefix: prefix.to_string(),
            });
        }
        if s.contains("://") {
            return Err(format!(
                "{s:?}: use a folder or s3://bucket/prefix (other schemes are not supported)"
            ));
        }
        if s.is_empty() {
            return Err("the blob store is empty; leave it unset for the data folder".into());
        }
        Ok(BlobStore::Folder(PathBuf::from(s)))
    }
}

/// The key of a cloud's bytes.
pub fn cloud_key(sha256: &str) -> String {
    format!("clouds/{sha256}")
}

/// The key of one of a job's files (`mesh.glb`, `snapshots/3.glb`, `checkpoint.bin`, …).
pub fn job_key(job_id: &str, name: &str) -> String {
    format!("jobs/{job_id}/{name}")
}

#[derive(Debug, Clone)]
enum Backend {
    Local(Store),
    S3(std::sync::Arc<s3::S3>),
}

/// The one handle on the blob store (cheap to clone).
#[derive(Debug, Clone)]
pub struct Blobs {
    /// The data folder: the SQLite database, temporary files of uploads and, unless
    /// `--blob-store` says otherwise, the blobs themselves.
    data: Store,
    backend: Backend,
    /// Runs the store's futures for the job runner's rayon threads.
    rt: tokio::runtime::Handle,
}

impl Blobs {
    /// Opens the data folder and the blob store; called on the runtime.
    pub async fn open(data_dir: &Path, spec: Option<&BlobStore>) -> anyhow::Result<Blobs> {
        let data = Store::open(data_dir)
            .map_err(|e| anyhow::anyhow!("cannot use data folder {}: {e}", data_dir.display()))?;
        let backend = match spec {
            None => Backend::Local(data.clone()),
            Some(BlobStore::Folder(p)) if p == data_dir => Backend::Local(data.clone()),
            Some(BlobStore::Folder(p)) => Backend::Local(
                Store::open(p)
                    .map_err(|e| anyhow::anyhow!("cannot use blob folder {}: {e}", p.display()))?,
            ),
            Some(BlobStore::S3 { bucket, prefix }) => {
                Backend::S3(std::sync::Arc::new(s3::S3::from_env(bucket, prefix)?))
            }
        };
        Ok(Blobs {
            data,
            backend,
            rt: tokio::runtime::Handle::current(),
        })
    }

    /// `folder` or `s3`, for the log and `/readyz`.
    pub fn kind(&self) -> &'static str {
        match self.backend {
            Backend::Local(_) => "folder",
            Backend::S3(_) => "s3",
        }
    }

    /// The data folder's SQLite database (the default `--database-url`).
    pub fn database_path(&self) -> PathBuf {
        self.data.database_path()
    }

    /// The lock of cloud blobs and rows on this node (see [`Store::lock_clouds`]).
    pub async fn lock_clouds(&self) -> tokio::sync::MutexGuard<'_, ()> {
        self.data.lock_clouds().await
    }

    /// A fresh temporary file for an upload in progress, in the folder its blob will be
    /// renamed into (the data folder when blobs are remote).
    pub fn temp_file(&self) -> std::io::Result<tempfile::NamedTempFile> {
        match &self.backend {
            Backend::Local(store) => store.temp_file(),
            Backend::S3(_) => self.data.temp_file(),
        }
    }

    /// Where a key lives, in words (an artifact row's `path`).
    pub fn location(&self, key: &str) -> String {
        match &self.backend {
            Backend::Local(store) => store.root().join(key).display().to_string(),
            Backend::S3(s3) => s3.url(key),
        }
    }

    /// Makes a finished temporary file the blob `key` (durable before it returns).
    pub async fn put_file(&self, key: &str, tmp: tempfile::NamedTempFile) -> std::io::Result<()> {
        match &self.backend {
            Backend::Local(store) => {
                let store = store.clone();
                let dest = store.root().join(key);
                tokio::task::spawn_blocking(move || store.persist(tmp, &dest))
                    .await
                    .map_err(std::io::Error::other)?
            }
            Backend::S3(s3) => s3.put_file(key, tmp).await,
        }
    }

    /// Bytes `start..=end` of a blob (a `Range` request).
    pub async fn get_range(&self, key: &str, start: u64, end: u64) -> std::io::Result<Bytes> {
        match &self.backend {
            Backend::Local(store) => {
                let mut file = tokio::fs::File::open(store.root().join(key)).await?;
                file.seek(std::io::SeekFrom::Start(start)).await?;
                let mut buf = vec![0u8; (end - start + 1) as usize];
                file.read_exact(&mut buf).await?;
                Ok(Bytes::from(buf))
            }
            Backend::S3(s3) => s3.get_range(key, start..end + 1).await,
        }
    }

    /// A whole blob as a stream of chunks; opening it fails at once if it is missing.
    pub async fn get_stream(
        &self,
        key: &str,
    ) -> std::io::Result<BoxStream<'static, std::io::Result<Bytes>>> {
        match &self.backend {
            Backend::Local(store) => {
                let file = tokio::fs::File::open(store.root().join(key)).await?;
                Ok(file_stream(file))
            }
            Backend::S3(s3) => s3.get_stream(key).await,
        }
    }

    /// Removes a blob (a missing one is not an error).
    pub async fn delete(&self, key: &str) -> std::io::Result<()> {
        let gone = match &self.backend {
            Backend::Local(store) => tokio::fs::remove_file(store.root().join(key)).await,
            Backend::S3(s3) => s3.delete(key).await,
        };
        match gone {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// Removes every blob of a job (a job without any is not an error).
    pub async fn delete_job(&self, job_id: &str) -> std::io::Result<()> {
        let gone = match &self.backend {
            Backend::Local(store) => tokio::fs::remove_dir_all(store.job_dir(job_id)).await,
            Backend::S3(s3) => s3.delete_prefix(&format!("jobs/{job_id}/")).await,
        };
        match gone {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// Whether the store takes a small write now (for `/readyz`): a durable write in the
    /// data folder (uploads pass through it whatever the store), and on S3 a put and a delete
    /// of `probes/<uuid>`.
    pub async fn probe(&self) -> std::io::Result<()> {
        let data = self.data.clone();
        tokio::task::spawn_blocking(move || data.probe_writable())
            .await
            .map_err(std::io::Error::other)??;
        match &self.backend {
            Backend::Local(store) if store.root() != self.data.root() => {
                let store = store.clone();
                tokio::task::spawn_blocking(move || store.probe_writable())
                    .await
                    .map_err(std::io::Error::other)?
            }
            Backend::Local(_) => Ok(()),
            Backend::S3(s3) => s3.probe().await,
        }
    }

    /// Removes blobs no row names (see [`Store::sweep`]); at start-up, before serving. On S3,
    /// and in a folder when `shared` (a database other nodes use), only blobs older than
    /// [`s3::SWEEP_MIN_AGE`]: other nodes may be writing the newer ones, whose rows come
    /// after them.
    pub async fn sweep(
        &self,
        cloud_shas: &HashSet<String>,
        jobs: &HashMap<String, JobFiles>,
        shared: bool,
    ) -> std::io::Result<Swept> {
        match &self.backend {
            Backend::Local(store) => {
                store.sweep(cloud_shas, jobs, shared.then_some(s3::SWEEP_MIN_AGE))
            }
            Backend::S3(s3) => s3.sweep(cloud_shas, jobs).await,
        }
    }

    /// Prepares a job's place for its files (the local folder; nothing on S3).
    pub fn prepare_job_blocking(&self, job_id: &str) -> std::io::Result<()> {
        match &self.backend {
            Backend::Local(store) => std::fs::create_dir_all(store.job_dir(job_id)),
            Backend::S3(_) => Ok(()),
        }
    }

    /// Writes `bytes` as the blob `key`, whole or not at all; returns their SHA-256 (hex).
    /// On the job runner's threads.
    pub fn write_blocking(&self, key: &str, bytes: &[u8]) -> std::io::Result<String> {
        match &self.backend {
            Backend::Local(store) => store.write_atomic(&store.root().join(key), bytes),
            Backend::S3(s3) => {
                self.rt
                    .block_on(s3.put_bytes(key, Bytes::copy_from_slice(bytes)))?;
                Ok(super::store::sha256_hex(bytes))
            }
        }
    }

    /// Writes `bytes` where [`Blobs::place`] will make them the blob `key`, without making
    /// them visible yet: the folder store writes a temporary file in its folder and syncs it;
    /// the S3 store keeps the bytes (a put is the only way to an object). Returns them and
    /// their SHA-256 (hex). On the job runner's threads.
    pub fn stage_blocking(&self, key: &str, bytes: &[u8]) -> std::io::Result<(Staged, String)> {
        let body = match &self.backend {
            Backend::Local(store) => {
                use std::io::Write as _;
                let mut tmp = store.temp_file()?;
                tmp.write_all(bytes)?;
                tmp.as_file().sync_all()?;
                StagedBody::File(tmp)
            }
            Backend::S3(_) => StagedBody::Bytes(Bytes::copy_from_slice(bytes)),
        };
        let staged = Staged {
            key: key.to_string(),
            body,
        };
        Ok((staged, super::store::sha256_hex(bytes)))
    }

    /// Makes staged blobs their keys, durably: folder store, a rename each (see
    /// [`Store::persist`]); S3, their puts, concurrently. The job runner calls it while the
    /// attempt's row is locked and still its own (`Jobs::place`), so it should be short.
    /// A failure may leave some of them placed.
    pub async fn place(&self, staged: Vec<Staged>) -> std::io::Result<()> {
        match &self.backend {
            Backend::Local(store) => {
                // On a rayon thread (inside the job runner's `block_on`): the renames and
                // fsyncs block it, not a tokio worker.
                for s in staged {
                    match s.body {
                        StagedBody::File(tmp) => store.persist(tmp, &store.root().join(&s.key))?,
                        StagedBody::Bytes(b) => {
                            store.write_atomic(&store.root().join(&s.key), &b)?;
                        }
                    }
                }
                Ok(())
            }
            Backend::S3(s3) => {
                let puts = staged.into_iter().map(|s| async move {
                    match s.body {
                        StagedBody::Bytes(b) => s3.put_bytes(&s.key, b).await,
                        StagedBody::File(tmp) => s3.put_file(&s.key, tmp).await,
                    }
                });
                futures_util::future::try_join_all(puts).await.map(drop)
            }
        }
    }

    /// A whole blob (`NotFound` when there is none). On the job runner's threads.
    pub fn read_blocking(&self, key: &str) -> std::io::Result<Vec<u8>> {
        match &self.backend {
            Backend::Local(store) => std::fs::read(store.root().join(key)),
            Backend::S3(s3) => self.rt.block_on(s3.get(key)).map(|b| b.to_vec()),
        }
    }

    /// Removes a blob, ignoring failures (the sweep or retention removes what is left). On
    /// the job runner's threads.
    pub fn remove_blocking(&self, key: &str) {
        match &self.backend {
            Backend::Local(store) => {
                let _ = std::fs::remove_file(store.root().join(key));
            }
            Backend::S3(s3) => {
                let _ = self.rt.block_on(s3.delete(key));
            }
        }
    }
}

/// A blob written but not yet at its key ([`Blobs::stage_blocking`], [`Blobs::place`]);
/// dropped unplaced, nothing of it stays (a temporary file is removed, the sweep takes what
/// a crash leaves in `tmp/`).
pub struct Staged {
    key: String,
    body: StagedBody,
}

enum StagedBody {
    /// A synced temporary file in the folder store's `tmp/`.
    File(tempfile::NamedTempFile),
    /// The bytes of an S3 object to be.
    Bytes(Bytes),
}

/// A file as a stream of 64 KiB chunks.
fn file_stream(file: tokio::fs::File) -> BoxStream<'static, std::io::Result<Bytes>> {
    futures_util::stream::unfold(file, |mut f| async move {
        let mut buf = vec![0u8; 64 * 1024];
        match f.read(&mut buf).await {
            Ok(0) => None,
            Ok(n) => {
                buf.truncate(n);
                Some((Ok(Bytes::from(buf)), f))
            }
            Err(e) => Some((Err(e), f)),
        }
    })
    .boxed()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blob_store_settings_parse_and_refuse() {
        assert_eq!(
            "s3://my-bucket/a/b/".parse::<BlobStore>(),
            Ok(BlobStore::S3 {
                bucket: "my-bucket".into(),
                prefix: "a/b".into()
            })
        );
        assert_eq!(
            "s3://b".parse::<BlobStore>(),
            Ok(BlobStore::S3 {
                bucket: "b".into(),
                prefix: String::new()
            })
        );
        assert_eq!(
            "./blobs".parse::<BlobStore>(),
            Ok(BlobStore::Folder("./blobs".into()))
        );
        for bad in [
            "s3://",
            "s3://Bad_Bucket/x",
            "s3://b/../x",
            "s3://b/a//c",
            "gs://b/x",
            "",
        ] {
            assert!(bad.parse::<BlobStore>().is_err(), "{bad:?}");
        }
    }
}
