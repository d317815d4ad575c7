//! A data folder's blobs as the tests see them from outside the server: the folder itself, or,
//! on [`super::backend::Backend::PostgresS3`], the folder's prefix on the tests' S3 server,
//! read with `object_store` (the client the server uses, not the server's code). Keys are the
//! blob store's (`clouds/<sha256>`, `jobs/<id>/mesh.glb`, …) in both.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use cssm::service::blobs::BlobStore;
use futures_util::StreamExt;
use object_store::aws::{AmazonS3, AmazonS3Builder};
use object_store::path::Path as Key;
use object_store::prefix::PrefixStore;
use object_store::{ObjectStore, ObjectStoreExt};

use super::backend;

pub enum BlobView {
    /// The data folder (`--blob-store` unset).
    Folder(PathBuf),
    /// `--blob-store s3://…`: its prefix, and the URL (an artifact row's `path` is
    /// `<url>/<key>`).
    S3 {
        store: PrefixStore<AmazonS3>,
        url: String,
    },
}

/// One blob: its key, and how long ago it was last written (`None`: not known).
#[derive(Debug, Clone)]
pub struct Blob {
    pub key: String,
    pub age: Option<Duration>,
}

impl Blob {
    /// Younger than an hour (or of unknown age): the start-up sweep on a shared database
    /// leaves it (`blobs::s3::SWEEP_MIN_AGE`).
    pub fn young(&self) -> bool {
        self.age
            .is_none_or(|a| a < cssm::service::blobs::s3::SWEEP_MIN_AGE)
    }
}

impl BlobView {
    /// The blob store of the data folder `data` (the one its servers run on).
    pub fn of(data: &Path) -> BlobView {
        if !backend::blobs_remote(data) {
            return BlobView::Folder(data.to_path_buf());
        }
        let (url, env) = backend::blob_store(data).expect("a remote blob store");
        let Ok(BlobStore::S3 { bucket, prefix }) = url.parse::<BlobStore>() else {
            panic!("{url} is not an S3 blob store");
        };
        let var = |name: &str| {
            env.iter()
                .find(|(k, _)| k == name)
                .map(|(_, v)| v.clone())
                .unwrap_or_else(|| panic!("the S3 server's settings lack {name}"))
        };
        let s3 = AmazonS3Builder::new()
            .with_bucket_name(bucket)
            .with_endpoint(var("AWS_ENDPOINT_URL"))
            .with_access_key_id(var("AWS_ACCESS_KEY_ID"))
            .with_secret_access_key(var("AWS_SECRET_ACCESS_KEY"))
            .with_region(var("AWS_REGION"))
            .with_allow_http(true)
            .build()
            .expect("an S3 client");
        BlobView::S3 {
            store: PrefixStore::new(s3, prefix),
            url,
        }
    }

    pub fn is_remote(&self) -> bool {
        matches!(self, BlobView::S3 { .. })
    }

    /// The blobs whose keys start with `under` (`clouds/`, `jobs/<id>/`, or `""` for all),
    /// sorted by key.
    pub async fn list(&self, under: &str) -> Vec<Blob> {
        let mut out = match self {
            BlobView::Folder(root) => super::files_under(&root.join(under))
                .into_iter()
                .map(|f| Blob {
                    key: f.strip_prefix(root).unwrap().to_string_lossy().into_owned(),
                    age: std::fs::metadata(&f)
                        .and_then(|m| m.modified())
                        .ok()
                        .and_then(|t| t.elapsed().ok()),
                })
                .collect(),
            BlobView::S3 { store, .. } => {
                let now = SystemTime::now()
                    .duration_since(SystemTime::UNIX_EPOCH)
                    .unwrap()
                    .as_secs_f64();
                let prefix = under.trim_end_matches('/');
                let mut listing =
                    store.list((!prefix.is_empty()).then(|| Key::from(prefix)).as_ref());
                let mut out = Vec::new();
                while let Some(meta) = listing.next().await {
                    let meta = meta.expect("list the S3 prefix");
                    let written = meta.last_modified.timestamp_millis() as f64 / 1000.0;
                    out.push(Blob {
                        key: meta.location.to_string(),
                        age: Some(Duration::from_secs_f64((now - written).max(0.0))),
                    });
                }
                out
            }
        };
        out.retain(|b| b.key.starts_with(under));
        out.sort_by(|a, b| a.key.cmp(&b.key));
        out
    }

    /// The bytes of the blob `key`.
    pub async fn read(&self, key: &str) -> std::io::Result<Vec<u8>> {
        match self {
            BlobView::Folder(root) => std::fs::read(root.join(key)),
            BlobView::S3 { store, .. } => {
                let got = store.get(&Key::from(key)).await.map_err(|e| match e {
                    object_store::Error::NotFound { .. } => std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        format!("no object {key} in the bucket"),
                    ),
                    e => std::io::Error::other(e),
                })?;
                Ok(got.bytes().await.map_err(std::io::Error::other)?.to_vec())
            }
        }
    }

    /// Whether the blob `key` exists.
    pub async fn exists(&self, key: &str) -> bool {
        match self {
            BlobView::Folder(root) => root.join(key).exists(),
            BlobView::S3 { store, .. } => store.head(&Key::from(key)).await.is_ok(),
        }
    }

    /// The bytes an artifact row's `path` names: a file in the folder store, `<url>/<key>`
    /// on S3 (a path outside the store is an error).
    pub async fn read_artifact(&self, path: &str) -> std::io::Result<Vec<u8>> {
        match self {
            BlobView::Folder(_) => std::fs::read(path),
            BlobView::S3 { url, .. } => match path.strip_prefix(&format!("{url}/")) {
                Some(key) => self.read(key).await,
                None => Err(std::io::Error::other(format!("{path} is not in {url}"))),
            },
        }
    }
}
