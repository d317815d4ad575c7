//! Cloud uploads: the body streams to a temporary file while its SHA-256 is computed and its
//! size is held to the limit; then it is parsed and validated off the async runtime, and only
//! a valid cloud goes into its content-addressed place in the blob store (renamed into the
//! folder, or sent to S3) and is recorded.

use bytes::Bytes;
use futures_util::{Stream, StreamExt};
use serde::Serialize;
use serde_json::{json, Value};
use sha2::{Digest, Sha256};
use std::io::Write;

use super::auth::Owner;
use super::db::{now, CloudRow};
use super::problem::{ApiResult, Problem};
use super::AppState;
use crate::io::read::{self, Format};
use crate::io::sample::{mesh_summary, training_points, InputError, DEFAULT_SAMPLE_POINTS};

/// The cloud resource as the API shows it.
#[derive(Debug, Serialize)]
pub struct CloudView {
    pub id: String,
    pub points: i64,
    pub bbox: Value,
    pub sha256: String,
    pub format: String,
    pub bytes: i64,
    pub created_at: String,
    /// `points` or `mesh` (a file with faces, sampled uniformly over its area).
    pub source: String,
    /// For a mesh: `faces`, `vertices`, `area`, `sample_points`, `seed`, `file_sha256`.
    pub mesh: Value,
}

impl From<&CloudRow> for CloudView {
    fn from(r: &CloudRow) -> CloudView {
        CloudView {
            id: r.id.clone(),
            points: r.points,
            bbox: serde_json::from_str(&r.bbox).unwrap_or(Value::Null),
            sha256: r.sha256.clone(),
            format: r.format.clone(),
            bytes: r.bytes,
            created_at: r.created_at.clone(),
            source: r.source.clone(),
            mesh: r
                .mesh
                .as_deref()
                .and_then(|m| serde_json::from_str(m).ok())
                .unwrap_or(Value::Null),
        }
    }
}

/// Parses `?format=` and the like.
pub fn parse_format(s: Option<&str>) -> ApiResult<Option<Format>> {
    match s {
        None | Some("") => Ok(None),
        Some(f) => f.parse::<Format>().map(Some).map_err(|_| {
            Problem::invalid(
                "format",
                format!("unknown format {f:?}; use ply, obj, xyz or glb"),
            )
        }),
    }
}

/// How a file with faces becomes a cloud: this many samples, uniform by area, with this seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sampling {
    pub points: usize,
    pub seed: u64,
}

impl Default for Sampling {
    fn default() -> Sampling {
        Sampling {
            points: DEFAULT_SAMPLE_POINTS,
            seed: 0,
        }
    }
}

/// Parses `?sample_points=` and `?seed=` (each optional; `sample_points` in `1..=max_points`).
pub fn parse_sampling(
    points: Option<&str>,
    seed: Option<&str>,
    max_points: usize,
) -> ApiResult<Sampling> {
    let mut s = Sampling::default();
    if let Some(p) = points.filter(|p| !p.is_empty()) {
        s.points = match p.parse::<usize>() {
            Ok(n) if (1..=max_points).contains(&n) => n,
            _ => {
                return Err(Problem::invalid(
                    "sample_points",
                    format!("sample_points must be an integer from 1 to {max_points}, not {p:?}"),
                ))
            }
        };
    }
    if let Some(x) = seed.filter(|x| !x.is_empty()) {
        s.seed = x.parse::<u64>().map_err(|_| {
            Problem::invalid(
                "seed",
                format!("seed must be an unsigned 64-bit integer, not {x:?}"),
            )
        })?;
    }
    Ok(s)
}

/// The content address of a mesh sampled as `sampling`: one file sampled two ways is two
/// clouds.
fn mesh_key(file_sha: &str, sampling: Sampling) -> String {
    hex::encode(Sha256::digest(format!(
        "{file_sha}:mesh:{}:{}",
        sampling.points, sampling.seed
    )))
}

/// Streams `body` into the store, parses it and records the cloud as `owner`'s. Returns the
/// stored row and whether it is new (an identical upload by the same owner returns the
/// existing cloud; another owner's identical upload shares the blob, not the row).
pub async fn store_cloud<S, E>(
    state: &AppState,
    owner: &Owner,
    mut body: S,
    format: Option<Format>,
    sampling: Sampling,
) -> ApiResult<(CloudRow, bool)>
where
    S: Stream<Item = Result<Bytes, E>> + Unpin,
    E: std::fmt::Display,
{
    let limit = state.config.max_upload_bytes;
    let store = state.jobs.blobs.clone();
    // A write that fails (full disk, unwritable folder) does not end the request at once:
    // the rest of the body is read and dropped (still held to the limit) so that the client
    // gets its 507 / 503 instead of a connection reset mid-send.
    let (mut tmp, mut write_err) = match store.temp_file() {
        Ok(t) => (Some(t), None),
        Err(e) => (None, Some(e)),
    };
    let mut hasher = Sha256::new();
    let mut size: u64 = 0;
    while let Some(chunk) = body.next().await {
        let chunk = chunk.map_err(|e| {
            let msg = e.to_string();
            if msg.contains("length limit") {
                Problem::too_large(
                    "max_upload_bytes",
                    format!("the upload exceeds the limit of {limit} bytes"),
                )
            } else {
                Problem::bad_request(format!("the upload was interrupted: {msg}"))
            }
        })?;
        size += chunk.len() as u64;
        if size > limit {
            return Err(Problem::too_large(
                "max_upload_bytes",
                format!("the upload exceeds the limit of {limit} bytes"),
            ));
        }
        hasher.update(&chunk);
        if let Some(file) = tmp.as_mut() {
            if let Err(e) = file.write_all(&chunk) {
                write_err = Some(e);
                tmp = None; // deletes the partial file now, freeing its space
            }
        }
    }
    if let Some(e) = write_err {
        return Err(e.into());
    }
    let tmp = tmp.expect("a temporary file when no write failed");
    if size == 0 {
        return Err(Problem::new(
            axum::http::StatusCode::UNPROCESSABLE_ENTITY,
            "unreadable-cloud/empty",
            "the upload is empty",
        ));
    }
    let sha = hex::encode(hasher.finalize());
    // Known already (checked again under the clouds lock below): no need to parse it.
    if let Some(existing) = state.jobs.db.cloud_by_sha(&owner.0, &sha).await? {
        return Ok((existing, false));
    }
    // Over the owner's storage allowance: no need to parse it either (checked again, exactly,
    // under the lock).
    super::tenancy::check_upload(state, owner, size).await?;
    let max_points = state.config.max_points;
    let file_sha = sha.clone();
    let parsed = tokio::task::spawn_blocking(move || -> ApiResult<Parsed> {
        let bytes = std::fs::read(tmp.path())?;
        let (surface, fmt) =
            read::read_surface(&bytes, format).map_err(|e| Problem::unreadable_cloud(&e))?;
        let (samples, mesh) =
            training_points(surface, sampling.points, sampling.seed).map_err(|e| match e {
                InputError::Invalid(e) => Problem::unreadable_cloud(&e),
                InputError::NoArea => Problem::new(
                    axum::http::StatusCode::UNPROCESSABLE_ENTITY,
                    "unreadable-cloud/no-area",
                    e.to_string(),
                ),
            })?;
        let (lo, hi) = crate::engine::geom::bbox::bbox(&samples);
        let points = samples.len();
        let (key, mesh) = match mesh {
            None => (file_sha, None),
            Some(m) => {
                let mut summary = mesh_summary(&m, sampling.points, sampling.seed);
                summary["file_sha256"] = json!(file_sha);
                (mesh_key(&file_sha, sampling), Some(summary))
            }
        };
        if points > max_points {
            return Err(Problem::new(
                axum::http::StatusCode::UNPROCESSABLE_ENTITY,
                "too-many-points",
                format!("the cloud has {points} points; the limit is {max_points}"),
            )
            .with_limit("max_points"));
        }
        Ok(Parsed {
            points,
            key,
            mesh,
            lo: lo.to_array(),
            hi: hi.to_array(),
            format: fmt,
            tmp,
        })
    })
    .await
    .map_err(Problem::internal)??;
    let sha = parsed.key;
    // The file is renamed into place and its row inserted under this node's clouds lock and
    // the blob's own lock across nodes (`Db::lock_cloud_blob`), so that a concurrent delete
    // of the same bytes, here or on another node, cannot remove the file under the new row.
    let lock = lock_cloud(state, &sha).await?;
    if let Some(existing) = state.jobs.db.cloud_by_sha(&owner.0, &sha).await? {
        lock.release().await;
        return Ok((existing, false));
    }
    // Only new bytes count against the owner's storage limit (a repeat upload is free).
    super::tenancy::check_upload(state, owner, size).await?;
    // Into the blob store whole (a rename in the folder; a put, or a multipart upload for a
    // large file, on S3) before the row names it.
    store
        .put_file(&super::blobs::cloud_key(&sha), parsed.tmp)
        .await?;
    let row = CloudRow {
        id: uuid::Uuid::now_v7().to_string(),
        owner: owner.0.clone(),
        sha256: sha,
        format: parsed.format.as_str().to_string(),
        points: parsed.points as i64,
        bbox: json!({"min": parsed.lo, "max": parsed.hi}).to_string(),
        bytes: size as i64,
        created_at: now(),
        source: if parsed.mesh.is_some() {
            "mesh"
        } else {
            "points"
        }
        .to_string(),
        mesh: parsed.mesh.map(|m| m.to_string()),
    };
    let stored = state.jobs.db.insert_cloud(&row).await?;
    lock.release().await;
    Ok(stored)
}

/// A cloud blob's locks, taken in this order: this node's clouds lock, then the blob's own
/// across nodes ([`super::db::Db::lock_cloud_blob`]).
struct CloudLock<'a> {
    _node: tokio::sync::MutexGuard<'a, ()>,
    blob: super::db::BlobLock,
}

async fn lock_cloud<'a>(state: &'a AppState, address: &str) -> ApiResult<CloudLock<'a>> {
    let node = state.jobs.blobs.lock_clouds().await;
    let blob = state.jobs.db.lock_cloud_blob(address).await?;
    Ok(CloudLock { _node: node, blob })
}

impl CloudLock<'_> {
    /// Ends both. What they guarded is done (and committed) by now, so a failure to end the
    /// blob's lock is only logged: its connection's rollback ends it all the same.
    async fn release(self) {
        if let Err(e) = self.blob.release().await {
            tracing::warn!(error = %e, "cannot end a cloud blob's lock; its connection's rollback will");
        }
    }
}

/// What parsing an upload found (off the async runtime).
struct Parsed {
    points: usize,
    /// The content address: the file's SHA-256, or [`mesh_key`] for a mesh.
    key: String,
    mesh: Option<Value>,
    lo: [f64; 3],
    hi: [f64; 3],
    format: Format,
    tmp: tempfile::NamedTempFile,
}

/// Deletes a cloud's row and then, unless another owner's row shares the blob, its file
/// (under the cloud's locks, [`lock_cloud`]): `Ok(None)` when unknown, `Ok(Some(false))` when
/// a queued or running job uses it.
pub async fn delete_cloud(state: &AppState, row: &CloudRow) -> ApiResult<Option<bool>> {
    let store = &state.jobs.blobs;
    let lock = lock_cloud(state, &row.sha256).await?;
    let outcome = state.jobs.db.delete_cloud(&row.id).await?;
    if outcome == Some(true) && !state.jobs.db.blob_in_use(&row.sha256).await? {
        // A failure here leaves a blob without a row, which a later start-up removes.
        let _ = store.delete(&super::blobs::cloud_key(&row.sha256)).await;
    }
    lock.release().await;
    Ok(outcome)
}
