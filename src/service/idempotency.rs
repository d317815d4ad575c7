//! Idempotency keys on `POST /v1/clouds` and `POST /v1/jobs` (the IETF httpapi draft
//! "The Idempotency-Key HTTP Header Field"): a client that retries a request with the same
//! `Idempotency-Key` gets the first answer again instead of a second cloud or job.
//!
//! ```text
//! request with a key ──claim──▶ no row: this request holds the key ──▶ runs ──▶ 2xx: answer recorded (done)
//!                                                                        └──▶ error: key released
//!                      ├──▶ in progress (live holder)       ──▶ 409 idempotency-key-in-use
//!                      ├──▶ done, another endpoint          ──▶ 422 idempotency-key-mismatch
//!                      └──▶ done ──fingerprint of this request──▶ same: the recorded answer again
//!                                                             └──▶ different: 422 idempotency-key-mismatch
//! ```
//!
//! What a caller may rely on:
//! - Keys are per owner (the API key's owner; everyone is one owner without API keys) and
//!   kept [`KEEP`] (24 h) from their first request, then forgotten (and pruned).
//! - The fingerprint is the SHA-256 of the endpoint, the query string, the content type and
//!   the body: for a raw body the body's SHA-256, computed while it streams (for a cloud, the
//!   hash the upload computes anyway); for a `multipart/form-data` body each part's name and
//!   the SHA-256 of its content, so that the same form sent again with another boundary is
//!   the same request.
//! - A job and the answer recorded under its key are written in one transaction
//!   ([`super::db::Db::insert_job`]): a job exists exactly when its key's answer does, so a
//!   retried job creation never makes a second job, whenever the first attempt was cut off.
//! - An answer that is not 2xx is not recorded: the key is released, and the request may be
//!   retried with the same key after the client has fixed what was wrong (or the server's
//!   trouble has passed). Dropping the connection mid-request releases the key too.
//! - A key whose request was cut off by a crash or kill does not block it: an in-progress row
//!   of an earlier server start is taken over by the next request with that key, and so is
//!   one of this process older than the body time-out plus five minutes.
//! - A cloud upload records its answer after the cloud's row (not in one transaction); if
//!   the server dies between the two, the retry stores the same bytes again, which finds the
//!   cloud stored and answers `200` instead of `201`, with the same cloud.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use axum::body::Body;
use axum::extract::{FromRequest, Multipart, Request};
use axum::http::{header, HeaderMap, HeaderName, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use futures_util::StreamExt;
use serde_json::Value;
use sha2::{Digest, Sha256};

use super::auth::Owner;
use super::db::{Db, KeyAnswer, KeyClaim, KeyRow};
use super::problem::{ApiResult, Problem};

/// The request header.
pub const KEY_HEADER: HeaderName = HeaderName::from_static("idempotency-key");
/// On a replayed answer: `Idempotent-Replayed: true`.
pub const REPLAYED_HEADER: HeaderName = HeaderName::from_static("idempotent-replayed");
/// How long a key is kept, from its first request.
pub const KEEP: Duration = Duration::from_secs(24 * 3600);
/// How often expired keys are pruned.
const PRUNE_EVERY: Duration = Duration::from_secs(600);
/// Keys pruned per statement.
const PRUNE_BATCH: i64 = 1000;

/// The operations that take a key; a key belongs to the first one it was used on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    Clouds,
    Jobs,
}

impl Endpoint {
    pub fn as_str(self) -> &'static str {
        match self {
            Endpoint::Clouds => "POST /v1/clouds",
            Endpoint::Jobs => "POST /v1/jobs",
        }
    }
}

/// The service's idempotency keys: the database and this process's start id.
pub struct Keys {
    db: Db,
    /// A fresh id per server start: an in-progress key of another start was cut off.
    process: String,
    /// An in-progress key of this process older than this is taken to be leaked.
    stale_after: Duration,
}

/// What a request with (or without) a key does next.
pub enum Begin {
    /// No `Idempotency-Key`: the request runs as it always has.
    Unkeyed,
    /// The request holds the key: it runs, and [`Guard::finish`] records or releases.
    Claimed(Guard),
    /// The key's request was answered: [`Recorded::replay`] answers this one.
    Answered(Recorded),
}

impl Keys {
    pub fn new(db: Db, stale_after: Duration) -> Keys {
        Keys {
            db,
            process: uuid::Uuid::new_v4().to_string(),
            stale_after,
        }
    }

    /// Reads the request's key and claims it for `owner`, or finds its recorded answer.
    /// `400` for a malformed key, `409` while another request holds it, `422` when it was
    /// used on the other endpoint.
    pub async fn begin(
        &self,
        owner: &Owner,
        headers: &HeaderMap,
        endpoint: Endpoint,
    ) -> ApiResult<Begin> {
        match key_of(headers)? {
            None => Ok(Begin::Unkeyed),
            Some(key) => self.begin_at(&owner.0, key, endpoint, unix_now()).await,
        }
    }

    /// [`Keys::begin`] with the clock given (unix seconds).
    pub async fn begin_at(
        &self,
        owner: &str,
        key: String,
        endpoint: Endpoint,
        now: i64,
    ) -> ApiResult<Begin> {
        let keep = KEEP.as_secs() as i64;
        let stale = self.stale_after.as_secs() as i64;
        // A few rounds: between the insert that fails and the read, the row may be released
        // or taken over by another request.
        for _ in 0..4 {
            let holder = uuid::Uuid::new_v4().to_string();
            let claim = KeyClaim {
                owner,
                key: &key,
                endpoint: endpoint.as_str(),
                holder: &holder,
                process: &self.process,
                created_at: now,
            };
            if self.db.claim_key(&claim).await? {
                return Ok(Begin::Claimed(self.guard(owner, &key, holder)));
            }
            let Some(row) = self.db.idempotency_key(owner, &key).await? else {
                continue;
            };
            let expired = row.created_at <= now - keep;
            let abandoned = row.state == "in_progress"
                && (row.process != self.process || row.created_at <= now - stale);
            if expired || abandoned {
                if abandoned && !expired {
                    tracing::warn!(
                        endpoint = endpoint.as_str(),
                        "taking over an idempotency key whose request was cut off"
                    );
                }
                if self.db.reclaim_key(&claim, &row.holder).await? {
                    return Ok(Begin::Claimed(self.guard(owner, &key, holder)));
                }
                continue;
            }
            if row.state == "in_progress" {
                return Err(in_use());
            }
            if row.endpoint != endpoint.as_str() {
                return Err(mismatch(format!(
                    "this Idempotency-Key was used for {} and cannot be used for {}; use a new key for a new request",
                    row.endpoint,
                    endpoint.as_str()
                )));
            }
            return Ok(Begin::Answered(Recorded(row)));
        }
        Err(in_use())
    }

    fn guard(&self, owner: &str, key: &str, holder: String) -> Guard {
        Guard {
            db: self.db.clone(),
            owner: owner.to_string(),
            key: key.to_string(),
            holder,
            recorded: AtomicBool::new(false),
            settled: false,
        }
    }

    /// Deletes the keys older than [`KEEP`] at `now` (unix seconds), in batches; returns
    /// how many.
    pub async fn prune_at(&self, now: i64) -> Result<u64, sqlx::Error> {
        let before = now - KEEP.as_secs() as i64;
        let mut total = 0;
        loop {
            let n = self.db.prune_keys(before, PRUNE_BATCH).await?;
            total += n;
            if n < PRUNE_BATCH as u64 {
                return Ok(total);
            }
            tokio::task::yield_now().await;
        }
    }

    /// Prunes expired keys now and every ten minutes, on the runtime (database work only).
    pub fn spawn_pruner(self: Arc<Keys>) {
        tokio::spawn(async move {
            loop {
                match self.prune_at(unix_now()).await {
                    Ok(0) => {}
                    Ok(n) => tracing::info!(keys = n, "pruned expired idempotency keys"),
                    Err(e) => tracing::warn!(error = %e, "cannot prune idempotency keys"),
                }
                tokio::time::sleep(PRUNE_EVERY).await;
            }
        });
    }
}

/// The request's `Idempotency-Key`: `None` without one; `400` unless it is one header of 1 to
/// 255 visible ASCII characters. The whole field value is the key (the draft's quoted form
/// `"…"` works, its quotes part of the key).
pub fn key_of(headers: &HeaderMap) -> ApiResult<Option<String>> {
    let mut values = headers.get_all(&KEY_HEADER).iter();
    let Some(value) = values.next() else {
        return Ok(None);
    };
    let bad = |detail: String| Problem::bad_request(detail).with_field("Idempotency-Key");
    if values.next().is_some() {
        return Err(bad(
            "send one Idempotency-Key header, not several".to_string()
        ));
    }
    let b = value.as_bytes();
    if b.is_empty() || b.len() > 255 || !b.iter().all(u8::is_ascii_graphic) {
        return Err(bad(format!(
            "Idempotency-Key must be 1 to 255 visible ASCII characters (no spaces or control characters); this one has {} bytes{}",
            b.len(),
            if b.iter().all(u8::is_ascii_graphic) { "" } else { " and characters outside that set" }
        )));
    }
    Ok(Some(String::from_utf8_lossy(b).into_owned()))
}

fn in_use() -> Problem {
    Problem::conflict(
        "idempotency-key-in-use",
        "a request with this Idempotency-Key is still in progress; retry once it has been answered",
    )
    .with_field("Idempotency-Key")
}

fn mismatch(detail: String) -> Problem {
    Problem::new(
        StatusCode::UNPROCESSABLE_ENTITY,
        "idempotency-key-mismatch",
        detail,
    )
    .with_field("Idempotency-Key")
}

/// Unix seconds now.
pub fn unix_now() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0)
}

// ---------------------------------------------------------------- answers

/// A `2xx` answer that can be recorded under a key and sent again: status, `Location` and a
/// JSON body.
#[derive(Debug, Clone)]
pub struct Answer {
    pub status: StatusCode,
    pub location: String,
    pub body: Vec<u8>,
}

impl Answer {
    pub fn json(status: StatusCode, location: String, body: &Value) -> Answer {
        Answer {
            status,
            location,
            body: serde_json::to_vec(body).unwrap_or_default(),
        }
    }

    /// The headers that are recorded and replayed, as JSON `[[name, value], …]`.
    pub fn headers_json(&self) -> String {
        serde_json::to_string(&[
            ["content-type", "application/json"],
            ["location", self.location.as_str()],
        ])
        .unwrap_or_default()
    }

    pub fn into_response(self) -> Response {
        let headers = self.headers_json();
        response(self.status, &headers, self.body)
    }
}

/// The response of a status, recorded headers and body (the first answer and every replay
/// are built here, so that they are the same).
fn response(status: StatusCode, headers_json: &str, body: Vec<u8>) -> Response {
    let mut resp = (status, Body::from(body)).into_response();
    let pairs: Vec<(String, String)> = serde_json::from_str(headers_json).unwrap_or_default();
    for (name, value) in pairs {
        if let (Ok(n), Ok(v)) = (
            HeaderName::from_bytes(name.as_bytes()),
            HeaderValue::from_str(&value),
        ) {
            resp.headers_mut().insert(n, v);
        }
    }
    resp
}

/// The recorded answer of a key.
pub struct Recorded(KeyRow);

impl Recorded {
    /// The recorded answer again if `fingerprint` is the recorded request's, else `422`.
    pub fn replay(self, fingerprint: &str) -> ApiResult<Response> {
        let row = self.0;
        if row.fingerprint.as_deref() != Some(fingerprint) {
            return Err(mismatch(format!(
                "this Idempotency-Key was used for a different request to {} (its body, content type or query differ); use a new key for a new request",
                row.endpoint
            )));
        }
        let status = row
            .status
            .and_then(|s| StatusCode::from_u16(s as u16).ok())
            .ok_or_else(|| Problem::internal("an idempotency key recorded without a status"))?;
        let mut resp = response(
            status,
            row.headers.as_deref().unwrap_or("[]"),
            row.body.unwrap_or_default(),
        );
        resp.headers_mut()
            .insert(REPLAYED_HEADER, HeaderValue::from_static("true"));
        Ok(resp)
    }
}

/// A key held by the request that runs under it. [`Guard::finish`] records a `2xx` answer
/// or releases the key; a guard dropped unfinished (the client went away) releases it.
pub struct Guard {
    db: Db,
    owner: String,
    key: String,
    holder: String,
    /// The answer was recorded with the resource (in [`super::db::Db::insert_job`]).
    recorded: AtomicBool,
    settled: bool,
}

impl Guard {
    /// The answer to record under the key, for a transaction that creates the resource.
    pub fn key_answer<'a>(
        &'a self,
        fingerprint: &'a str,
        answer: &'a Answer,
        headers_json: &'a str,
    ) -> KeyAnswer<'a> {
        KeyAnswer {
            owner: &self.owner,
            key: &self.key,
            holder: &self.holder,
            fingerprint,
            status: answer.status.as_u16() as i64,
            headers: headers_json,
            body: &answer.body,
        }
    }

    /// Says that the answer was recorded in the resource's own transaction.
    pub fn mark_recorded(&self) {
        self.recorded.store(true, Ordering::SeqCst);
    }

    /// Records a `2xx` answer under the key (unless already recorded) and sends it; on an
    /// error, releases the key and answers the error.
    pub async fn finish(
        mut self,
        fingerprint: String,
        result: ApiResult<Answer>,
    ) -> ApiResult<Response> {
        match result {
            Ok(answer) => {
                if !self.recorded.load(Ordering::SeqCst) {
                    let headers = answer.headers_json();
                    match self
                        .db
                        .record_key(&self.key_answer(&fingerprint, &answer, &headers))
                        .await
                    {
                        Ok(true) => {}
                        Ok(false) => tracing::warn!(
                            "an idempotency key was taken over before its answer was recorded"
                        ),
                        Err(e) => {
                            // The resource exists; a retry must not be blocked: it runs again
                            // (a cloud upload then finds its cloud stored).
                            tracing::warn!(error = %e, "cannot record the answer of an idempotency key; releasing it");
                            let _ = self
                                .db
                                .release_key(&self.owner, &self.key, &self.holder)
                                .await;
                        }
                    }
                }
                self.settled = true;
                Ok(answer.into_response())
            }
            Err(problem) => {
                if self
                    .db
                    .release_key(&self.owner, &self.key, &self.holder)
                    .await
                    .is_ok()
                {
                    self.settled = true;
                }
                Err(problem)
            }
        }
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if self.settled {
            return;
        }
        let (db, owner, key, holder) = (
            self.db.clone(),
            std::mem::take(&mut self.owner),
            std::mem::take(&mut self.key),
            std::mem::take(&mut self.holder),
        );
        if let Ok(rt) = tokio::runtime::Handle::try_current() {
            rt.spawn(async move {
                if let Err(e) = db.release_key(&owner, &key, &holder).await {
                    tracing::warn!(error = %e, "cannot release an idempotency key; it is taken over after its stale time");
                }
            });
        }
    }
}

// ---------------------------------------------------------------- fingerprints

/// The fingerprint of a request, fed while its body streams (see the module doc).
#[derive(Clone)]
pub struct Fingerprint {
    outer: Sha256,
    part: Option<Sha256>,
    /// Body bytes fed so far.
    pub bytes: u64,
}

impl Fingerprint {
    /// Starts the fingerprint of a request to `endpoint` with these headers and query.
    pub fn new(endpoint: Endpoint, query: Option<&str>, headers: &HeaderMap) -> Fingerprint {
        let ct = headers
            .get(header::CONTENT_TYPE)
            .map(|v| {
                String::from_utf8_lossy(v.as_bytes())
                    .trim()
                    .to_ascii_lowercase()
            })
            .unwrap_or_default();
        // A form's boundary is framing, not content.
        let ct = if ct.starts_with("multipart/form-data") {
            "multipart/form-data".to_string()
        } else {
            ct
        };
        let mut outer = Sha256::new();
        for field in [
            "cssm-idempotency-1",
            endpoint.as_str(),
            query.unwrap_or(""),
            ct.as_str(),
        ] {
            outer.update((field.len() as u64).to_le_bytes());
            outer.update(field.as_bytes());
        }
        Fingerprint {
            outer,
            part: None,
            bytes: 0,
        }
    }

    /// Of a request, from its URI and headers.
    pub fn of(endpoint: Endpoint, req: &Request) -> Fingerprint {
        Fingerprint::new(endpoint, req.uri().query(), req.headers())
    }

    /// Starts the next part of a form.
    pub fn begin_part(&mut self, name: &str) {
        self.close_part();
        self.outer.update(b"part");
        self.outer.update((name.len() as u64).to_le_bytes());
        self.outer.update(name.as_bytes());
        self.part = Some(Sha256::new());
    }

    fn close_part(&mut self) {
        if let Some(p) = self.part.take() {
            self.outer.update(p.finalize());
        }
    }

    /// Feeds body bytes (of the current part; a raw body is one part).
    pub fn update(&mut self, bytes: &[u8]) {
        self.bytes += bytes.len() as u64;
        self.part.get_or_insert_with(Sha256::new).update(bytes);
    }

    /// Feeds the content of the current part (or of a raw body) by its SHA-256, already
    /// computed by whoever read it (a stored cloud's hash), instead of its `bytes` bytes:
    /// the same fingerprint as feeding the bytes, without hashing them twice.
    pub fn content_sha256(&mut self, sha_hex: &str, bytes: u64) {
        self.part = None;
        self.bytes += bytes;
        match hex::decode(sha_hex) {
            Ok(d) => self.outer.update(d),
            // Never from a stored cloud; still a fingerprint no other content has.
            Err(_) => self.outer.update(sha_hex.as_bytes()),
        }
    }

    /// The fingerprint of everything fed so far, as hex.
    pub fn hex(&self) -> String {
        let mut f = self.clone();
        f.close_part();
        hex::encode(f.outer.finalize())
    }
}

/// Reads a request whose key has an answer, stores nothing, and returns its fingerprint:
/// the raw body, or every part of a form, hashed as they stream, held to `limit` bytes of
/// content (`over` beyond it).
pub async fn fingerprint_request(
    endpoint: Endpoint,
    req: Request,
    limit: u64,
    over: Problem,
) -> ApiResult<String> {
    let mut fp = Fingerprint::of(endpoint, &req);
    let interrupted = |e: &dyn std::fmt::Display| {
        Problem::bad_request(format!("the request body was interrupted: {e}"))
    };
    let is_form = req.headers().get(header::CONTENT_TYPE).is_some_and(|v| {
        v.as_bytes()
            .to_ascii_lowercase()
            .starts_with(b"multipart/form-data")
    });
    if is_form {
        let mut mp = Multipart::from_request(req, &())
            .await
            .map_err(|e| Problem::bad_request(format!("malformed multipart request: {e}")))?;
        while let Some(mut field) = mp
            .next_field()
            .await
            .map_err(|e| Problem::bad_request(format!("malformed multipart body: {e}")))?
        {
            fp.begin_part(field.name().unwrap_or(""));
            while let Some(chunk) = field.chunk().await.map_err(|e| interrupted(&e))? {
                fp.update(&chunk);
                if fp.bytes > limit {
                    return Err(over);
                }
            }
        }
    } else {
        let mut body = req.into_body().into_data_stream();
        while let Some(chunk) = body.next().await {
            fp.update(&chunk.map_err(|e| interrupted(&e))?);
            if fp.bytes > limit {
                return Err(over);
            }
        }
    }
    Ok(fp.hex())
}

#[cfg(test)]
mod tests {
    use super::*;

    async fn keys(dir: &std::path::Path) -> (Db, Keys) {
        let db = Db::open(&dir.join("cssm.sqlite")).await.unwrap();
        let keys = Keys::new(db.clone(), Duration::from_secs(900));
        (db, keys)
    }

    fn answer() -> Answer {
        Answer::json(
            StatusCode::ACCEPTED,
            "/v1/jobs/j1".into(),
            &serde_json::json!({"id": "j1"}),
        )
    }

    async fn claimed(keys: &Keys, owner: &str, key: &str, now: i64) -> Guard {
        match keys
            .begin_at(owner, key.into(), Endpoint::Jobs, now)
            .await
            .unwrap()
        {
            Begin::Claimed(g) => g,
            _ => panic!("{key} should be free at {now}"),
        }
    }

    fn status(r: ApiResult<Begin>) -> u16 {
        match r {
            Ok(Begin::Claimed(_)) => 0,
            Ok(Begin::Answered(_)) => 200,
            Ok(Begin::Unkeyed) => 1,
            Err(p) => p.status,
        }
    }

    /// The life of one key on a real database: held (409 for others, even across owners'
    /// same key: none), answered (replayed with the same fingerprint, 422 otherwise and on
    /// the other endpoint), expired after 24 h (free again), pruned.
    #[tokio::test]
    async fn a_key_is_held_answered_replayed_and_expires_after_a_day() {
        let dir = tempfile::tempdir().unwrap();
        let (db, keys) = keys(dir.path()).await;
        let t0 = 1_700_000_000;
        let g = claimed(&keys, "alice", "k1", t0).await;
        assert_eq!(
            status(
                keys.begin_at("alice", "k1".into(), Endpoint::Jobs, t0 + 1)
                    .await
            ),
            409
        );
        // Another owner's key of the same name is another key.
        let other = claimed(&keys, "bob", "k1", t0 + 1).await;
        drop(other);
        let fp = "f".repeat(64);
        let resp = g.finish(fp.clone(), Ok(answer())).await.unwrap();
        assert_eq!(resp.status(), StatusCode::ACCEPTED);
        let rec = match keys
            .begin_at("alice", "k1".into(), Endpoint::Jobs, t0 + 2)
            .await
            .unwrap()
        {
            Begin::Answered(r) => r,
            _ => panic!("answered"),
        };
        let again = rec.replay(&fp).unwrap();
        assert_eq!(again.status(), StatusCode::ACCEPTED);
        assert_eq!(again.headers()[header::LOCATION], "/v1/jobs/j1");
        assert_eq!(again.headers()[REPLAYED_HEADER], "true");
        let rec = match keys
            .begin_at("alice", "k1".into(), Endpoint::Jobs, t0 + 3)
            .await
            .unwrap()
        {
            Begin::Answered(r) => r,
            _ => panic!("answered"),
        };
        assert_eq!(rec.replay(&"0".repeat(64)).unwrap_err().status, 422);
        assert_eq!(
            status(
                keys.begin_at("alice", "k1".into(), Endpoint::Clouds, t0 + 3)
                    .await
            ),
            422
        );
        // A day later the key is free again; pruning at that time removes what is older.
        let day = KEEP.as_secs() as i64;
        assert_eq!(keys.prune_at(t0 + day - 10).await.unwrap(), 0);
        let g = claimed(&keys, "alice", "k1", t0 + day).await;
        drop(g);
        tokio::task::yield_now().await;
        let g = claimed(&keys, "alice", "k2", t0).await;
        g.finish(fp.clone(), Ok(answer())).await.unwrap();
        assert_eq!(keys.prune_at(t0 + day).await.unwrap(), 1);
        assert!(db.idempotency_key("alice", "k2").await.unwrap().is_none());
    }

    /// An error answer releases the key; an in-progress key of an earlier server start (a
    /// crash) or a leaked one of this process past its stale time is taken over, and the
    /// request that lost it can no longer record under it.
    #[tokio::test]
    async fn errors_release_and_cut_off_requests_are_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        let (db, keys) = keys(dir.path()).await;
        let t0 = 1_700_000_000;
        let g = claimed(&keys, "o", "k", t0).await;
        let err = g
            .finish("x".into(), Err(Problem::invalid("frequency", "too high")))
            .await
            .unwrap_err();
        assert_eq!(err.status, 422);
        let g = claimed(&keys, "o", "k", t0 + 1).await;
        // The same database after a restart: a new process id.
        let restarted = Keys::new(db.clone(), Duration::from_secs(900));
        let taken = claimed(&restarted, "o", "k", t0 + 2).await;
        let headers = answer().headers_json();
        let a = answer();
        assert!(
            !db.record_key(&g.key_answer("x", &a, &headers))
                .await
                .unwrap(),
            "the old holder lost the key"
        );
        std::mem::forget(g);
        assert_eq!(
            status(
                restarted
                    .begin_at("o", "k".into(), Endpoint::Jobs, t0 + 3)
                    .await
            ),
            409
        );
        // Past the stale time, the same process takes its own leaked key over.
        std::mem::forget(taken);
        let _again = claimed(&restarted, "o", "k", t0 + 2 + 900).await;
    }

    #[test]
    fn keys_must_be_one_header_of_1_to_255_visible_ascii_characters() {
        let with = |values: &[&[u8]]| {
            let mut h = HeaderMap::new();
            for v in values {
                h.append(KEY_HEADER, HeaderValue::from_bytes(v).unwrap());
            }
            key_of(&h)
        };
        assert_eq!(with(&[]).unwrap(), None);
        assert_eq!(
            with(&[b"abc-123_\"x\""]).unwrap().as_deref(),
            Some("abc-123_\"x\"")
        );
        assert!(with(&[&[b'k'; 255]]).unwrap().is_some());
        for bad in [
            &b""[..],
            &[b'k'; 256],
            b"a b",
            b"tab\there",
            "ключ".as_bytes(),
        ] {
            let p = with(&[bad]).unwrap_err();
            assert_eq!(
                (p.status, p.field.as_deref()),
                (400, Some("Idempotency-Key")),
                "{bad:?}"
            );
        }
        assert_eq!(with(&[b"a", b"b"]).unwrap_err().status, 400);
    }

    #[test]
    fn fingerprints_cover_endpoint_query_content_type_and_body_but_not_the_form_boundary() {
        let h = |ct: &str| {
            let mut h = HeaderMap::new();
            h.insert(header::CONTENT_TYPE, HeaderValue::from_str(ct).unwrap());
            h
        };
        let raw = |ep, q, ct: &str, chunks: &[&[u8]]| {
            let mut f = Fingerprint::new(ep, q, &h(ct));
            for c in chunks {
                f.update(c);
            }
            f.hex()
        };
        let base = raw(Endpoint::Jobs, None, "application/json", &[b"{\"a\":1}"]);
        assert_eq!(
            base,
            raw(
                Endpoint::Jobs,
                None,
                "application/json",
                &[b"{\"a\"", b":1}"]
            )
        );
        for other in [
            raw(Endpoint::Clouds, None, "application/json", &[b"{\"a\":1}"]),
            raw(
                Endpoint::Jobs,
                Some("format=ply"),
                "application/json",
                &[b"{\"a\":1}"],
            ),
            raw(Endpoint::Jobs, None, "text/plain", &[b"{\"a\":1}"]),
            raw(Endpoint::Jobs, None, "application/json", &[b"{\"a\":2}"]),
        ] {
            assert_ne!(base, other);
        }
        let form = |boundary: &str, parts: &[(&str, &[u8])]| {
            let mut f = Fingerprint::new(
                Endpoint::Jobs,
                None,
                &h(&format!("multipart/form-data; boundary={boundary}")),
            );
            for (name, content) in parts {
                f.begin_part(name);
                f.update(content);
            }
            f.hex()
        };
        let a = form("x1", &[("file", b"1 2 3"), ("params", b"{}")]);
        assert_eq!(a, form("y2", &[("file", b"1 2 3"), ("params", b"{}")]));
        assert_ne!(a, form("x1", &[("file", b"1 2 3"), ("params", b"{ }")]));
        assert_ne!(a, form("x1", &[("file", b"1 2 3params"), ("", b"{}")]));
        assert_ne!(a, form("x1", &[("params", b"{}"), ("file", b"1 2 3")]));
        // A content given by its hash (a stored cloud's) is the same as its bytes.
        let sha = |b: &[u8]| hex::encode(Sha256::digest(b));
        let mut hashed = Fingerprint::new(Endpoint::Clouds, None, &h("application/octet-stream"));
        hashed.content_sha256(&sha(b"1 2 3"), 5);
        assert_eq!(
            hashed.hex(),
            raw(
                Endpoint::Clouds,
                None,
                "application/octet-stream",
                &[b"1 2", b" 3"]
            )
        );
        let mut f = Fingerprint::new(Endpoint::Jobs, None, &h("multipart/form-data; boundary=z"));
        f.begin_part("file");
        f.content_sha256(&sha(b"1 2 3"), 5);
        f.begin_part("params");
        f.update(b"{}");
        assert_eq!((f.hex(), f.bytes), (a, 7));
    }
}
