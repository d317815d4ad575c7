//! Cloud uploads: the body streams to a temporary file while its SHA-256 is computed and its
//! size is held to the limit; then it is parsed and validated off the async runtime, and only
//! a valid cloud is renamed into its content-addressed place and recorded.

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

/// Streams `body` into the store, parses it and records the cloud as `owner`'s. Returns the
/// stored row and whether it is new (an identical upload by the same owner returns the
/// existing cloud; another owner's identical upload shares the blob, not the row).
pub async fn store_cloud<S, E>(
    state: &AppState,
    owner: &Owner,
    mut body: S,
    format: Option<Format>,
) -> ApiResult<(CloudRow, bool)>
where
    S: Stream<Item = Result<Bytes, E>> + Unpin,
    E: std::fmt::Display,
{
    let limit = state.config.max_upload_bytes;
    let store = state.jobs.store.clone();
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
    let max_points = state.config.max_points;
    let parsed = tokio::task::spawn_blocking(
        move || -> ApiResult<(usize, [f64; 3], [f64; 3], Format, _)> {
            let bytes = std::fs::read(tmp.path())?;
            let (cloud, fmt) =
                read::read_cloud(&bytes, format).map_err(|e| Problem::unreadable_cloud(&e))?;
            if cloud.points.len() > max_points {
                return Err(Problem::new(
                    axum::http::StatusCode::UNPROCESSABLE_ENTITY,
                    "too-many-points",
                    format!(
                        "the cloud has {} points; the limit is {max_points}",
                        cloud.points.len()
                    ),
                )
                .with_limit("max_points"));
            }
            let (lo, hi) = crate::engine::measures::bbox(&cloud.points);
            Ok((cloud.points.len(), lo.to_array(), hi.to_array(), fmt, tmp))
        },
    )
    .await
    .map_err(Problem::internal)??;
    let (points, lo, hi, fmt, tmp) = parsed;
    // The file is renamed into place and its row inserted under the clouds lock, so that a
    // concurrent delete of the same bytes cannot remove the file under the new row.
    let _clouds = store.lock_clouds().await;
    if let Some(existing) = state.jobs.db.cloud_by_sha(&owner.0, &sha).await? {
        return Ok((existing, false));
    }
    let dest = store.cloud_path(&sha);
    let persisting = store.clone();
    tokio::task::spawn_blocking(move || persisting.persist(tmp, &dest))
        .await
        .map_err(Problem::internal)??;
    let row = CloudRow {
        id: uuid::Uuid::now_v7().to_string(),
        owner: owner.0.clone(),
        sha256: sha,
        format: fmt.as_str().to_string(),
        points: points as i64,
        bbox: json!({"min": lo, "max": hi}).to_string(),
        bytes: size as i64,
        created_at: now(),
    };
    Ok(state.jobs.db.insert_cloud(&row).await?)
}

/// Deletes a cloud's row and then, unless another owner's row shares the blob, its file
/// (under the clouds lock, see [`store_cloud`]): `Ok(None)` when unknown, `Ok(Some(false))`
/// when a queued or running job uses it.
pub async fn delete_cloud(state: &AppState, row: &CloudRow) -> ApiResult<Option<bool>> {
    let store = &state.jobs.store;
    let _clouds = store.lock_clouds().await;
    let outcome = state.jobs.db.delete_cloud(&row.id).await?;
    if outcome == Some(true) && !state.jobs.db.blob_in_use(&row.sha256).await? {
        // A failure here leaves a file without a row, which the next start-up removes.
        let _ = std::fs::remove_file(store.cloud_path(&row.sha256));
    }
    Ok(outcome)
}
