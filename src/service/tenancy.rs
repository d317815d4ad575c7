//! Many tenants, one service (issue 13): what one owner (one API key; `anonymous` without
//! keys) may hold, and `GET /v1/usage`, which shows it.
//!
//! - **Jobs:** at most `--max-queued-per-owner` queued and running jobs per owner (default 16;
//!   0 = none), checked in the job's insert transaction ([`super::db::Db::insert_job`]), so
//!   concurrent creations cannot overshoot it; beyond, `429` (type `too-many-jobs`, `limit:
//!   max_queued_per_owner`) with a `Retry-After` from the ETA of the owner's running jobs.
//!   The global `--queue-capacity` still holds across all owners.
//! - **Stored bytes:** `--max-stored-bytes-per-owner` (default 0 = none) over the owner's
//!   clouds (each upload's size) and its jobs' artifacts (meshes, reports, snapshots). An
//!   upload that would take the owner over it, and a job while the owner is at or over it,
//!   answer `403` (type `storage-quota-exceeded`). Not `507`: that says the server's disk is
//!   full, a transient fault of the server that a client retries; this is the caller's own
//!   allowance. Not `413`: the request itself may be tiny (a job), and the same upload is fine
//!   for an owner with room. Not `429`: waiting frees nothing, so a `Retry-After` would be a
//!   lie. `403` says the server understood and refuses this caller as things stand, until the
//!   caller deletes clouds or jobs. A running job's results are never refused (its
//!   computation is done), so an owner may end above the limit by what its running jobs
//!   write; nothing new is accepted until it is below.
//! - **Request rate:** [`super::ratelimit`].
//! - **Fair turns:** workers take queued jobs round-robin across owners
//!   ([`super::db::Db::claim_next`]).

use axum::extract::State;
use axum::http::StatusCode;
use axum::{Extension, Json};
use serde_json::{json, Value};

use super::auth::Owner;
use super::problem::{ApiResult, Problem};
use super::ratelimit::Decision;
use super::AppState;

/// `--max-queued-per-owner`, `None` when 0 (no limit of its own).
pub fn max_jobs(state: &AppState) -> Option<u64> {
    Some(state.config.max_queued_per_owner).filter(|&n| n > 0)
}

/// `--max-stored-bytes-per-owner`, `None` when 0 (no limit).
pub fn max_stored(state: &AppState) -> Option<u64> {
    Some(state.config.max_stored_bytes_per_owner).filter(|&n| n > 0)
}

fn quota_exceeded(detail: String) -> Problem {
    Problem::new(StatusCode::FORBIDDEN, "storage-quota-exceeded", detail)
        .with_limit("max_stored_bytes_per_owner")
}

/// What the owner stores and its limit, when it has one.
async fn stored_and_limit(state: &AppState, owner: &Owner) -> ApiResult<Option<(u64, u64)>> {
    let Some(limit) = max_stored(state) else {
        return Ok(None);
    };
    let stored = state.jobs.db.owner_storage(&owner.0).await?.total().max(0) as u64;
    Ok(Some((stored, limit)))
}

/// Before an upload of `bytes` new bytes is stored: `403` when it would take the owner over
/// its limit. Called under the store's clouds lock, so two uploads cannot both fit in the
/// same room.
pub async fn check_upload(state: &AppState, owner: &Owner, bytes: u64) -> ApiResult<()> {
    match stored_and_limit(state, owner).await? {
        Some((stored, limit)) if stored.saturating_add(bytes) > limit => Err(quota_exceeded(format!(
            "this key stores {stored} bytes; the upload's {bytes} bytes would exceed its limit of {limit} bytes: delete clouds or jobs (GET /v1/usage shows what it stores)"
        ))),
        _ => Ok(()),
    }
}

/// Before a job is queued: `403` when the owner is at or over its limit (the job's results
/// would have no room).
pub async fn check_job(state: &AppState, owner: &Owner) -> ApiResult<()> {
    match stored_and_limit(state, owner).await? {
        Some((stored, limit)) if stored >= limit => Err(quota_exceeded(format!(
            "this key stores {stored} bytes, at or over its limit of {limit} bytes, so a job's results have no room: delete clouds or jobs (GET /v1/usage shows what it stores)"
        ))),
        _ => Ok(()),
    }
}

/// The `429` for an owner with its `max_queued_per_owner` jobs queued or running. It may
/// queue another once one of them ends: `Retry-After` is the soonest ETA of its running
/// jobs (1 s to 1 h), or 5 s when none has one yet.
pub async fn too_many_jobs(state: &AppState, owner: &Owner, limit: u64) -> Problem {
    let eta = state
        .jobs
        .db
        .owner_running_progress(&owner.0)
        .await
        .unwrap_or_default()
        .iter()
        .filter_map(|p| serde_json::from_str::<Value>(p).ok())
        .filter_map(|p| p["eta_s"].as_f64())
        .filter(|s| s.is_finite() && *s >= 0.0)
        .fold(None, |m: Option<f64>, s| Some(m.map_or(s, |m| m.min(s))));
    let retry = eta.map_or(5, |s| s.ceil().clamp(1.0, 3600.0) as u64);
    let mut p = Problem::new(
        StatusCode::TOO_MANY_REQUESTS,
        "too-many-jobs",
        format!(
            "this key has {limit} jobs queued or running, the most one key may have; retry when one has finished, or cancel one"
        ),
    )
    .with_limit("max_queued_per_owner");
    p.retry_after_s = Some(retry);
    p
}

const STATES: [&str; 5] = ["queued", "running", "succeeded", "failed", "cancelled"];

/// `GET /v1/usage`: the caller's jobs by state, what it stores, its limits and its request
/// rate's state (after this request).
pub async fn usage(
    State(state): State<AppState>,
    owner: Owner,
    rate: Option<Extension<Decision>>,
) -> ApiResult<Json<Value>> {
    let db = &state.jobs.db;
    let by_state = db.owner_jobs_by_state(&owner.0).await?;
    let count = |st: &str| {
        by_state
            .iter()
            .find(|(k, _)| k == st)
            .map_or(0, |(_, n)| *n)
    };
    let jobs: serde_json::Map<String, Value> = STATES
        .iter()
        .map(|s| (s.to_string(), json!(count(s))))
        .collect();
    let storage = db.owner_storage(&owner.0).await?;
    let rate_limit = state.rate.as_ref().map(|l| {
        json!({
            "per_second": l.rate_per_s(),
            "burst": l.burst(),
            "policy": l.policy(),
        })
    });
    let rate_state = rate.map(|Extension(d)| {
        json!({
            "remaining": d.remaining,
            "reset_s": d.reset_s,
        })
    });
    Ok(Json(json!({
        "owner": owner.0,
        "jobs": jobs,
        "active_jobs": count("queued") + count("running"),
        "clouds": storage.clouds,
        "stored_bytes": {
            "clouds": storage.cloud_bytes,
            "artifacts": storage.artifact_bytes,
            "total": storage.total(),
        },
        "limits": {
            "max_queued_per_owner": max_jobs(&state),
            "max_stored_bytes_per_owner": max_stored(&state),
            "queue_capacity": state.config.queue_capacity,
            "rate_limit": rate_limit,
        },
        "rate_limit": rate_state,
    })))
}
