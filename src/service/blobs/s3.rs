//! The S3 blob store (`--blob-store s3://bucket/prefix`), through the `object_store` crate.
//!
//! Settings come from the usual variables (`AmazonS3Builder::from_env`): `AWS_ACCESS_KEY_ID`,
//! `AWS_SECRET_ACCESS_KEY`, `AWS_SESSION_TOKEN`, `AWS_REGION` / `AWS_DEFAULT_REGION`,
//! `AWS_ENDPOINT_URL` or `AWS_ENDPOINT` for an S3-compatible store (path-style requests),
//! `AWS_ALLOW_HTTP=true` for a plain-HTTP endpoint (an `http://` endpoint allows it by
//! itself), and the rest of the crate's credential chain (web identity, ECS, IMDS).
//!
//! Every key lives under the prefix. Objects are written whole: a single put up to
//! [`PART_BYTES`], a multipart upload above it (visible only once completed; aborted on
//! failure). Failures become `std::io::Error`s, so the service's storage-fault mapping
//! ([`crate::service::problem::StorageFault`]) answers them: a store that cannot be reached or
//! refuses us is `503 storage-unavailable`, as an unwritable data folder is.

use std::collections::{HashMap, HashSet};
use std::ops::Range;
use std::sync::Arc;
use std::time::Duration;

use bytes::Bytes;
use futures_util::stream::BoxStream;
use futures_util::{StreamExt, TryStreamExt};
use object_store::aws::AmazonS3Builder;
use object_store::path::Path as Key;
use object_store::prefix::PrefixStore;
use object_store::{ObjectStore, ObjectStoreExt, PutPayload, RetryConfig, WriteMultipart};
use tokio::io::AsyncReadExt;

use crate::service::store::{job_keeps, JobFiles, Swept};

/// Parts of a multipart upload (S3's minimum is 5 MiB, except the last); files up to this
/// size go in one put.
pub const PART_BYTES: usize = 8 * 1024 * 1024;
/// Parts in flight at once per upload.
const PARTS_IN_FLIGHT: usize = 4;
/// The start-up sweep leaves younger objects alone: with several nodes, an object without a
/// row may be one another node is writing now (its row comes right after). An upload's row
/// follows its object within seconds and a job's files come after its row, so an object that
/// has had no row for an hour never gets one.
pub const SWEEP_MIN_AGE: Duration = Duration::from_secs(3600);

pub struct S3 {
    store: PrefixStore<Arc<dyn ObjectStore>>,
    bucket: String,
    prefix: String,
}

impl std::fmt::Debug for S3 {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "S3(s3://{}/{})", self.bucket, self.prefix)
    }
}

impl S3 {
    /// The store of `bucket` under `prefix`, with the `AWS_*` settings of the environment.
    pub fn from_env(bucket: &str, prefix: &str) -> anyhow::Result<S3> {
        let mut b = AmazonS3Builder::from_env()
            .with_bucket_name(bucket)
            .with_retry(RetryConfig {
                max_retries: 3,
                retry_timeout: Duration::from_secs(30),
                ..Default::default()
            });
        let endpoint = std::env::var("AWS_ENDPOINT_URL")
            .or_else(|_| std::env::var("AWS_ENDPOINT"))
            .ok();
        if let Some(e) = endpoint.as_deref() {
            if e.starts_with("http://") && std::env::var_os("AWS_ALLOW_HTTP").is_none() {
                b = b.with_allow_http(true);
            }
        }
        if std::env::var_os("AWS_REGION").is_none()
            && std::env::var_os("AWS_DEFAULT_REGION").is_none()
        {
            b = b.with_region("us-east-1");
        }
        let inner: Arc<dyn ObjectStore> = Arc::new(
            b.build()
                .map_err(|e| anyhow::anyhow!("--blob-store s3://{bucket}/{prefix}: {e}"))?,
        );
        Ok(S3 {
            store: PrefixStore::new(inner, prefix),
            bucket: bucket.to_string(),
            prefix: prefix.to_string(),
        })
    }

    pub fn url(&self, key: &str) -> String {
        if self.prefix.is_empty() {
            format!("s3://{}/{key}", self.bucket)
        } else {
            format!("s3://{}/{}/{key}", self.bucket, self.prefix)
        }
    }

    pub async fn put_bytes(&self, key: &str, bytes: Bytes) -> std::io::Result<()> {
        if bytes.len() <= PART_BYTES {
            self.store
                .put(&Key::from(key), PutPayload::from(bytes))
                .await
                .map_err(io)?;
            return Ok(());
        }
        let mut w = WriteMultipart::new_with_chunk_size(
            self.store
                .put_multipart(&Key::from(key))
                .await
                .map_err(io)?,
            PART_BYTES,
        );
        w.put(bytes);
        match w.finish().await {
            Ok(_) => Ok(()),
            Err(e) => Err(io(e)),
        }
    }

    /// Sends a finished temporary file: one put when small, else a multipart upload read
    /// from the file part by part (never the whole file in memory).
    pub async fn put_file(&self, key: &str, tmp: tempfile::NamedTempFile) -> std::io::Result<()> {
        let len = tmp.as_file().metadata()?.len();
        let mut file = tokio::fs::File::from_std(tmp.reopen()?);
        if len <= PART_BYTES as u64 {
            let mut buf = Vec::with_capacity(len as usize);
            file.read_to_end(&mut buf).await?;
            return self.put_bytes(key, Bytes::from(buf)).await;
        }
        let upload = self
            .store
            .put_multipart(&Key::from(key))
            .await
            .map_err(io)?;
        let mut w = WriteMultipart::new_with_chunk_size(upload, PART_BYTES);
        let sent: std::io::Result<()> = async {
            loop {
                let mut part = Vec::with_capacity(PART_BYTES);
                (&mut file)
                    .take(PART_BYTES as u64)
                    .read_to_end(&mut part)
                    .await?;
                if part.is_empty() {
                    return Ok(());
                }
                w.wait_for_capacity(PARTS_IN_FLIGHT).await.map_err(io)?;
                w.put(Bytes::from(part));
            }
        }
        .await;
        match sent {
            Ok(()) => w.finish().await.map(drop).map_err(io),
            Err(e) => {
                let _ = w.abort().await;
                Err(e)
            }
        }
    }

    pub async fn get(&self, key: &str) -> std::io::Result<Bytes> {
        let got = self.store.get(&Key::from(key)).await.map_err(io)?;
        got.bytes().await.map_err(io)
    }

    pub async fn get_range(&self, key: &str, range: Range<u64>) -> std::io::Result<Bytes> {
        self.store
            .get_range(&Key::from(key), range)
            .await
            .map_err(io)
    }

    pub async fn get_stream(
        &self,
        key: &str,
    ) -> std::io::Result<BoxStream<'static, std::io::Result<Bytes>>> {
        let got = self.store.get(&Key::from(key)).await.map_err(io)?;
        Ok(got.into_stream().map_err(io).boxed())
    }

    pub async fn delete(&self, key: &str) -> std::io::Result<()> {
        self.store.delete(&Key::from(key)).await.map_err(io)
    }

    /// Removes every object under `prefix` (relative to the store's prefix, ending in `/`).
    pub async fn delete_prefix(&self, prefix: &str) -> std::io::Result<()> {
        let keys: Vec<Key> = self
            .store
            .list(Some(&Key::from(prefix.trim_end_matches('/'))))
            .map_ok(|m| m.location)
            .try_collect()
            .await
            .map_err(io)?;
        for key in keys {
            match self.store.delete(&key).await {
                Err(object_store::Error::NotFound { .. }) | Ok(()) => {}
                Err(e) => return Err(io(e)),
            }
        }
        Ok(())
    }

    /// A small put and its delete, under a key of its own.
    pub async fn probe(&self) -> std::io::Result<()> {
        let key = format!("probes/{}", uuid::Uuid::new_v4());
        let done = async {
            self.put_bytes(&key, Bytes::from_static(&[0u8; 64])).await?;
            self.delete(&key).await
        };
        tokio::time::timeout(Duration::from_secs(10), done)
            .await
            .map_err(|_| {
                std::io::Error::new(
                    std::io::ErrorKind::TimedOut,
                    "the blob store did not answer",
                )
            })?
    }

    /// A listing's error, where the store answered that the bucket is missing or closed to
    /// these credentials: `NotFound` or `PermissionDenied` naming the bucket (the operator's
    /// to fix, so the server does not start); else as [`io`].
    fn refusal(&self, e: object_store::Error) -> std::io::Error {
        use std::io::ErrorKind;
        let text = e.to_string();
        let (kind, what) = if text.contains("NoSuchBucket") {
            (ErrorKind::NotFound, "does not exist")
        } else if text.contains("AccessDenied") || text.contains("InvalidAccessKeyId") {
            (ErrorKind::PermissionDenied, "refuses these credentials")
        } else {
            return io(e);
        };
        std::io::Error::new(kind, format!("the bucket {:?} {what}", self.bucket))
    }

    /// Removes the objects no row names that are older than [`SWEEP_MIN_AGE`] (the rules of
    /// [`crate::service::store::Store::sweep`]); objects outside `clouds/`, `jobs/` and
    /// `probes/` are not the service's and stay.
    pub async fn sweep(
        &self,
        cloud_shas: &HashSet<String>,
        jobs: &HashMap<String, JobFiles>,
    ) -> std::io::Result<Swept> {
        let cutoff = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .saturating_sub(SWEEP_MIN_AGE)
            .as_secs() as i64;
        let mut swept = Swept::default();
        let mut listing = self.store.list(None);
        let mut doomed = Vec::new();
        let mut dirs = HashSet::new();
        while let Some(meta) = listing.next().await {
            let meta = meta.map_err(|e| self.refusal(e))?;
            if meta.last_modified.timestamp() > cutoff {
                continue;
            }
            let key = meta.location.to_string();
            let parts: Vec<&str> = key.splitn(3, '/').collect();
            let remove = match parts.as_slice() {
                ["clouds", sha] => {
                    let r = !cloud_shas.contains(*sha);
                    swept.clouds += r as usize;
                    r
                }
                ["jobs", id, rel] => match jobs.get(*id) {
                    None => {
                        dirs.insert(id.to_string());
                        true
                    }
                    Some(job) => {
                        let r = !job_keeps(job, rel);
                        swept.job_files += r as usize;
                        r
                    }
                },
                ["probes", _] => true,
                _ => false,
            };
            if remove {
                doomed.push(meta.location);
            }
        }
        swept.job_dirs = dirs.len();
        for key in doomed {
            match self.store.delete(&key).await {
                Err(object_store::Error::NotFound { .. }) | Ok(()) => {}
                Err(e) => return Err(io(e)),
            }
        }
        Ok(swept)
    }
}

/// An object store error as the I/O error the service's fault mapping knows: a missing object
/// is `NotFound`, a refusal `PermissionDenied`, anything else (unreachable, 5xx, time-out)
/// `NotConnected`; all three answer 503.
fn io(e: object_store::Error) -> std::io::Error {
    use std::io::ErrorKind;
    let kind = match &e {
        object_store::Error::NotFound { .. } => ErrorKind::NotFound,
        object_store::Error::PermissionDenied { .. }
        | object_store::Error::Unauthenticated { .. } => ErrorKind::PermissionDenied,
        _ => ErrorKind::NotConnected,
    };
    std::io::Error::new(kind, e)
}
