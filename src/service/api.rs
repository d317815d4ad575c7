//! The HTTP handlers of `/v1` (contract: `openapi.yaml`).

use std::convert::Infallible;
use std::time::Duration;

use axum::body::Body;
use axum::extract::{Multipart, Path, Query, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use serde_json::{json, Value};
use tokio::sync::broadcast::error::RecvError;
use tokio_stream::wrappers::ReceiverStream;

use super::auth::Owner;
use super::db::{now, JobInsert, JobRow};
use super::hub::{JobEvent, Live};
use super::idempotency::{fingerprint_request, Answer, Begin, Endpoint, Fingerprint, Guard};
use super::problem::{ApiResult, Problem};
use super::upload::{parse_format, parse_sampling, store_cloud, CloudView, Sampling};
use super::{AppState, ServeArgs};
use crate::engine::params::{Overrides, Params, Preset, ReconstructError};
use crate::engine::train::{Mapping, Method};

// ---------------------------------------------------------------- clouds

/// The owner's cloud with this id, or `None`: another owner's cloud is as absent as an id
/// that never existed.
async fn owned_cloud(
    state: &AppState,
    owner: &Owner,
    id: &str,
) -> ApiResult<Option<super::db::CloudRow>> {
    Ok(state
        .jobs
        .db
        .cloud(id)
        .await?
        .filter(|c| c.owner == owner.0))
}

/// The owner's job with this id, or `None` (see [`owned_cloud`]).
async fn owned_job(state: &AppState, owner: &Owner, id: &str) -> ApiResult<Option<JobRow>> {
    Ok(state.jobs.db.job(id).await?.filter(|j| j.owner == owner.0))
}

/// The owner's cloud with this id, or a 404 problem.
async fn find_cloud(state: &AppState, owner: &Owner, id: &str) -> ApiResult<super::db::CloudRow> {
    owned_cloud(state, owner, id)
        .await?
        .ok_or_else(|| Problem::not_found("cloud", id))
}

/// The owner's job with this id, or a 404 problem.
async fn find_job(state: &AppState, owner: &Owner, id: &str) -> ApiResult<JobRow> {
    owned_job(state, owner, id)
        .await?
        .ok_or_else(|| Problem::not_found("job", id))
}

#[derive(Deserialize)]
pub struct FormatQuery {
    format: Option<String>,
    /// For a file with faces: how many samples and the seed ([`parse_sampling`]).
    sample_points: Option<String>,
    seed: Option<String>,
}

impl FormatQuery {
    fn sampling(&self, state: &AppState) -> ApiResult<Sampling> {
        parse_sampling(
            self.sample_points.as_deref(),
            self.seed.as_deref(),
            state.config.max_points,
        )
    }
}

fn is_multipart(headers: &HeaderMap) -> bool {
    content_type(headers).starts_with("multipart/form-data")
}

fn content_type(headers: &HeaderMap) -> String {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// The media type without its parameters: `application/json; charset=utf-8` is
/// `application/json`, and `application/jsonx` is not.
fn essence(ct: &str) -> &str {
    ct.split(';').next().unwrap_or("").trim()
}

async fn multipart(req: Request, state: &AppState) -> ApiResult<Multipart> {
    use axum::extract::FromRequest;
    Multipart::from_request(req, state)
        .await
        .map_err(|e| Problem::bad_request(format!("malformed multipart request: {e}")))
}

/// Reads the request's `Idempotency-Key` and claims it, or finds its answer; a refusal
/// (`400`, `409`, `422`) is answered after a bounded drain of the body.
async fn begin_keyed(
    state: &AppState,
    owner: &Owner,
    req: Request,
    endpoint: Endpoint,
) -> ApiResult<(Begin, Request)> {
    match state
        .idempotency
        .begin(owner, req.headers(), endpoint)
        .await
    {
        Ok(b) => Ok((b, req)),
        Err(p) => {
            super::limits::drain(req.into_body()).await;
            Err(p)
        }
    }
}

fn upload_too_large(limit: u64) -> Problem {
    Problem::too_large(
        "max_upload_bytes",
        format!("the upload exceeds the limit of {limit} bytes"),
    )
}

/// `POST /v1/clouds`: the body is the file, or a multipart form with a `file` field; with an
/// `Idempotency-Key`, a retry gets the first answer ([`super::idempotency`]).
pub async fn upload_cloud(
    State(state): State<AppState>,
    owner: Owner,
    Query(q): Query<FormatQuery>,
    req: Request,
) -> ApiResult<Response> {
    let format = parse_format(q.format.as_deref())?;
    let sampling = q.sampling(&state)?;
    let endpoint = Endpoint::Clouds;
    let (begin, req) = begin_keyed(&state, &owner, req, endpoint).await?;
    match begin {
        Begin::Unkeyed => Ok(receive_cloud(&state, &owner, (format, sampling), req, None)
            .await?
            .into_response()),
        Begin::Answered(recorded) => {
            let mut limit = state.config.max_upload_bytes;
            if is_multipart(req.headers()) {
                limit += JSON_BODY_LIMIT as u64;
            }
            let fp = fingerprint_request(endpoint, req, limit, upload_too_large(limit)).await?;
            recorded.replay(&fp)
        }
        Begin::Claimed(guard) => {
            let mut fp = Fingerprint::of(endpoint, &req);
            let result =
                receive_cloud(&state, &owner, (format, sampling), req, Some(&mut fp)).await;
            guard.finish(fp.hex(), result).await
        }
    }
}

/// Stores the cloud a request carries. With `fp` (a keyed request) the whole body goes into
/// the fingerprint (the cloud by the hash the upload computes): a form's parts besides
/// `file` are read too.
async fn receive_cloud(
    state: &AppState,
    owner: &Owner,
    (format, sampling): (Option<crate::io::read::Format>, Sampling),
    req: Request,
    mut fp: Option<&mut Fingerprint>,
) -> ApiResult<Answer> {
    let headers = req.headers().clone();
    let (row, new) = if is_multipart(&headers) {
        let mut mp = multipart(req, state).await?;
        let mut found = None;
        while let Some(field) = mp
            .next_field()
            .await
            .map_err(|e| Problem::bad_request(format!("malformed multipart body: {e}")))?
        {
            let is_file = field.name() == Some("file") && found.is_none();
            match fp.as_deref_mut() {
                None if is_file => {
                    found = Some(store_cloud(state, owner, field, format, sampling).await?);
                    break;
                }
                None => {}
                Some(fp) => {
                    fp.begin_part(field.name().unwrap_or(""));
                    if is_file {
                        let stored = store_cloud(state, owner, field, format, sampling).await?;
                        fp.content_sha256(&stored.0.sha256, stored.0.bytes as u64);
                        found = Some(stored);
                    } else {
                        let limit = state.config.max_upload_bytes + JSON_BODY_LIMIT as u64;
                        hash_field(field, fp, limit).await?;
                    }
                }
            }
        }
        found.ok_or_else(|| Problem::invalid("file", "the multipart form has no `file` field"))?
    } else {
        let ct = content_type(&headers);
        // curl's --data-binary labels the body application/x-www-form-urlencoded unless told
        // otherwise; the bytes are the file either way, so accept that too.
        if !matches!(
            essence(&ct),
            "" | "application/octet-stream" | "application/x-www-form-urlencoded"
        ) {
            return Err(Problem::unsupported_media(format!(
                "send the file as application/octet-stream or multipart/form-data, not {ct:?}"
            )));
        }
        let stored = store_cloud(
            state,
            owner,
            req.into_body().into_data_stream(),
            format,
            sampling,
        )
        .await?;
        if let Some(fp) = fp {
            // The upload's own SHA-256 of the body: the fingerprint needs no second pass.
            fp.content_sha256(&stored.0.sha256, stored.0.bytes as u64);
        }
        stored
    };
    let status = if new {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok(Answer::json(
        status,
        format!("/v1/clouds/{}", row.id),
        &json!(CloudView::from(&row)),
    ))
}

/// Feeds a form field that is not stored to the fingerprint, held to `limit` bytes of the
/// whole request.
async fn hash_field(
    mut field: axum::extract::multipart::Field<'_>,
    fp: &mut Fingerprint,
    limit: u64,
) -> ApiResult<()> {
    while let Some(chunk) = field
        .chunk()
        .await
        .map_err(|e| Problem::bad_request(format!("malformed multipart body: {e}")))?
    {
        fp.update(&chunk);
        if fp.bytes > limit {
            return Err(upload_too_large(limit));
        }
    }
    Ok(())
}

pub async fn get_cloud(
    State(state): State<AppState>,
    owner: Owner,
    Path(id): Path<String>,
) -> ApiResult<Json<Value>> {
    let row = find_cloud(&state, &owner, &id).await?;
    Ok(Json(json!(CloudView::from(&row))))
}

pub async fn delete_cloud(
    State(state): State<AppState>,
    owner: Owner,
    Path(id): Path<String>,
) -> ApiResult<StatusCode> {
    let row = find_cloud(&state, &owner, &id).await?;
    match super::upload::delete_cloud(&state, &row).await? {
        None => Err(Problem::not_found("cloud", &id)),
        Some(false) => Err(Problem::conflict(
            "cloud-in-use",
            "a queued or running job uses this cloud",
        )),
        Some(true) => Ok(StatusCode::NO_CONTENT),
    }
}

// ---------------------------------------------------------------- jobs

/// Largest JSON job body, and largest `params` field of a one-shot form.
const JSON_BODY_LIMIT: usize = 1 << 20;

/// The body of `POST /v1/jobs` (unknown fields are an error).
#[derive(Debug, Deserialize, serde::Serialize, Default)]
#[serde(deny_unknown_fields)]
pub struct JobRequest {
    pub cloud_id: Option<String>,
    pub method: Option<Method>,
    pub frequency: Option<u32>,
    pub target_vertices: Option<usize>,
    pub epochs: Option<u32>,
    pub alpha: Option<[f64; 2]>,
    pub sigma: Option<[f64; 2]>,
    pub mapping: Option<Mapping>,
    pub seed: Option<u64>,
    pub preset: Option<Preset>,
    pub init_job_id: Option<String>,
    pub snapshot_every: Option<u32>,
    pub cutoff: Option<f64>,
    pub refine_iterations: Option<u32>,
    /// The mesh's own conformal sphere map (default true).
    pub conformal_map: Option<bool>,
    /// The coarse-to-fine stage (default: the preset's).
    pub coarse_to_fine: Option<bool>,
    /// The remeshing stage (default off while it is work in progress).
    pub remesh: Option<bool>,
    /// Where the job is POSTed when it ends ([`super::webhooks`]).
    pub callback_url: Option<String>,
}

/// Parses the job body; a value of the wrong type names its field (via serde_path_to_error).
fn parse_job_request(bytes: &[u8]) -> ApiResult<JobRequest> {
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let field = clip(e.path().to_string());
        let inner = e.into_inner();
        let category = inner.classify();
        // serde quotes an unknown key or variant whole: a megabyte-long key must not come
        // back as a megabyte-long detail.
        let inner = clip(inner.to_string());
        match category {
            serde_json::error::Category::Data if field == "." => Problem::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid-parameter",
                format!("invalid job parameters: {inner}"),
            ),
            serde_json::error::Category::Data => {
                Problem::invalid(&field, format!("{field}: {inner}"))
            }
            // `1e309`: valid JSON grammar, but no f64 holds it; name the field.
            serde_json::error::Category::Syntax
                if field != "." && inner.to_string().starts_with("number out of range") =>
            {
                Problem::invalid(&field, format!("{field}: {inner}"))
            }
            _ => Problem::bad_request(format!("the body is not valid JSON: {inner}")),
        }
    })
}

/// At most 256 bytes of `s` (on a character boundary), marked when cut.
fn clip(s: String) -> String {
    if s.len() <= 256 {
        return s;
    }
    format!("{}…", &s[..s.floor_char_boundary(256)])
}

/// The body of `POST /v1/jobs` alone → the request and its checked parameters under `config`'s
/// limits, or the problem the service answers (always 4xx). Nothing is looked up: the cloud and
/// the init job are checked afterwards. The fuzz target `job_json` and its regression tests
/// call this.
pub fn job_params(bytes: &[u8], config: &ServeArgs) -> ApiResult<(JobRequest, Params)> {
    let r = parse_job_request(bytes)?;
    let p = resolve(config, &r)?;
    Ok((r, p))
}

/// Resolves a request into engine parameters, enforcing the service's limits.
fn resolve(cfg: &ServeArgs, r: &JobRequest) -> ApiResult<Params> {
    let overrides = Overrides {
        preset: r.preset,
        method: r.method,
        mapping: r.mapping,
        frequency: r.frequency,
        target_vertices: r.target_vertices,
        epochs: r.epochs,
        alpha: r.alpha.map(|[a, b]| (a, b)),
        sigma: r.sigma.map(|[a, b]| (a, b)),
        seed: r.seed,
        cutoff: r.cutoff,
        snapshot_every: r.snapshot_every,
        refine_iterations: r.refine_iterations,
        conformal_map: r.conformal_map,
        coarse_to_fine: r.coarse_to_fine,
        remesh: r.remesh,
    };
    let p = overrides.resolve().map_err(|e| match e {
        ReconstructError::Invalid { field, message } => {
            Problem::invalid(field, format!("{field}: {message}"))
        }
        ReconstructError::Frequency(f) => {
            Problem::invalid("frequency", format!("frequency {f} is outside 1..=128"))
        }
        other => Problem::invalid("params", other.to_string()),
    })?;
    if p.frequency > cfg.max_frequency {
        return Err(Problem::invalid(
            "frequency",
            format!(
                "frequency {} exceeds the limit of {}",
                p.frequency, cfg.max_frequency
            ),
        )
        .with_limit("max_frequency"));
    }
    if p.train.epochs > cfg.max_epochs {
        return Err(Problem::invalid(
            "epochs",
            format!(
                "{} epochs exceed the limit of {}",
                p.train.epochs, cfg.max_epochs
            ),
        )
        .with_limit("max_epochs"));
    }
    Ok(p)
}

/// The job resource as the API shows it.
async fn job_view(state: &AppState, j: &JobRow) -> ApiResult<Value> {
    let artifacts = state.jobs.db.artifacts(&j.id).await?;
    Ok(job_json(j, &artifacts))
}

/// The job resource of a row and its artifact rows: what `GET /v1/jobs/{id}` answers, and
/// the body of the job's webhook ([`super::db::Db::finish_job`]).
pub fn job_json(j: &JobRow, artifact_rows: &[super::db::ArtifactRow]) -> Value {
    let parse = |s: &Option<String>| {
        s.as_deref()
            .and_then(|t| serde_json::from_str::<Value>(t).ok())
            .unwrap_or(Value::Null)
    };
    let mut artifacts = serde_json::Map::new();
    for a in artifact_rows {
        artifacts.insert(a.name.clone(), json!({"url": format!("/v1/jobs/{}/{}", j.id, a.name), "bytes": a.bytes, "sha256": a.sha256, "content_type": a.content_type}));
    }
    json!({
        "id": j.id,
        "state": j.state,
        "cloud_id": j.cloud_id,
        "init_job_id": j.init_job_id,
        "params": parse(&Some(j.params.clone())),
        "request": parse(&Some(j.request.clone())),
        "progress": parse(&j.progress),
        "error": parse(&j.error),
        "result": parse(&j.result),
        "cancel_requested": j.cancel_requested != 0,
        "attempts": j.attempts,
        "resumed_from_epoch": j.resumed_from_epoch,
        "timings": {"created_at": j.created_at, "started_at": j.started_at, "finished_at": j.finished_at},
        "artifacts": artifacts,
        "links": {
            "self": format!("/v1/jobs/{}", j.id),
            "events": format!("/v1/jobs/{}/events", j.id),
            "cancel": format!("/v1/jobs/{}/cancel", j.id),
            "deliveries": format!("/v1/jobs/{}/deliveries", j.id),
        },
    })
}

/// A keyed request's guard and fingerprint, for the job's transaction to record its answer.
type KeyedJob<'a> = Option<(&'a Guard, String)>;

/// Checks a job request and queues the job; the answer is the job as queued. With `key`, the
/// answer is recorded under the idempotency key in the job's own transaction.
async fn create_job_from(
    state: &AppState,
    owner: &Owner,
    req: JobRequest,
    key: KeyedJob<'_>,
) -> ApiResult<Answer> {
    if state.is_shutting_down() {
        return Err(Problem::unavailable("the server is shutting down"));
    }
    let cloud_id = req
        .cloud_id
        .clone()
        .ok_or_else(|| Problem::invalid("cloud_id", "cloud_id is required"))?;
    let params = resolve(&state.config, &req)?;
    if owned_cloud(state, owner, &cloud_id).await?.is_none() {
        return Err(Problem::invalid(
            "cloud_id",
            format!("no cloud with id {cloud_id:?}"),
        ));
    }
    if let Some(init) = &req.init_job_id {
        let j = owned_job(state, owner, init)
            .await?
            .ok_or_else(|| Problem::invalid("init_job_id", format!("no job with id {init:?}")))?;
        if j.state != "succeeded" {
            return Err(Problem::conflict(
                "init-job-not-finished",
                format!("job {init} is {}, not succeeded", j.state),
            ));
        }
        let jp: Params = serde_json::from_str(&j.params).map_err(Problem::internal)?;
        if jp.frequency != params.frequency {
            return Err(Problem::invalid(
                "init_job_id",
                format!(
                    "job {init} has frequency {}, this job asks for {}",
                    jp.frequency, params.frequency
                ),
            ));
        }
    }
    let callback_url = match &req.callback_url {
        Some(url) => Some(state.webhooks.check_callback(owner, url).await?),
        None => None,
    };
    super::tenancy::check_job(state, owner).await?;
    let row = JobRow {
        id: uuid::Uuid::now_v7().to_string(),
        owner: owner.0.clone(),
        seq: 0,
        cloud_id,
        init_job_id: req.init_job_id.clone(),
        request: serde_json::to_string(&req).map_err(Problem::internal)?,
        params: serde_json::to_string(&params).map_err(Problem::internal)?,
        state: "queued".into(),
        cancel_requested: 0,
        progress: None,
        error: None,
        result: None,
        attempts: 0,
        resumed_from_epoch: None,
        created_at: now(),
        started_at: None,
        finished_at: None,
        version: 0,
        callback_url,
    };
    // The answer is the job as it is inserted (queued, no artifacts), so that it can be
    // recorded in the same transaction.
    let answer = Answer::json(
        StatusCode::ACCEPTED,
        format!("/v1/jobs/{}", row.id),
        &job_json(&row, &[]),
    );
    let headers = answer.headers_json();
    let key_answer = key
        .as_ref()
        .map(|(guard, fp)| guard.key_answer(fp, &answer, &headers));
    match state
        .jobs
        .db
        .insert_job(
            &row,
            state.config.queue_capacity,
            super::tenancy::max_jobs(state),
            &json!({"state": "queued"}).to_string(),
            key_answer.as_ref(),
        )
        .await?
    {
        JobInsert::Inserted => {}
        JobInsert::QueueFull => return Err(Problem::queue_full(5)),
        JobInsert::OwnerFull => {
            let limit = super::tenancy::max_jobs(state).unwrap_or_default();
            return Err(super::tenancy::too_many_jobs(state, owner, limit).await);
        }
        JobInsert::KeyLost => {
            return Err(Problem::conflict(
                "idempotency-key-in-use",
                "another request with this Idempotency-Key took it over; no job was created",
            )
            .with_field("Idempotency-Key"))
        }
    }
    if let Some((guard, _)) = key {
        guard.mark_recorded();
    }
    state.jobs.poke();
    Ok(answer)
}

/// `POST /v1/jobs`: JSON parameters, or multipart with a `file` and a `params` part; with an
/// `Idempotency-Key`, a retry gets the first answer and never a second job
/// ([`super::idempotency`]).
pub async fn create_job(
    State(state): State<AppState>,
    owner: Owner,
    Query(q): Query<FormatQuery>,
    req: Request,
) -> ApiResult<Response> {
    let endpoint = Endpoint::Jobs;
    let (begin, req) = begin_keyed(&state, &owner, req, endpoint).await?;
    match begin {
        Begin::Unkeyed => Ok(receive_job(&state, &owner, q, req, None)
            .await?
            .into_response()),
        Begin::Answered(recorded) => {
            let (limit, over) = if is_multipart(req.headers()) {
                let limit = state.config.max_upload_bytes + JSON_BODY_LIMIT as u64;
                (limit, upload_too_large(limit))
            } else {
                (JSON_BODY_LIMIT as u64, json_too_large())
            };
            let fp = fingerprint_request(endpoint, req, limit, over).await?;
            recorded.replay(&fp)
        }
        Begin::Claimed(guard) => {
            let mut fp = Fingerprint::of(endpoint, &req);
            let result = receive_job(&state, &owner, q, req, Some((&guard, &mut fp))).await;
            guard.finish(fp.hex(), result).await
        }
    }
}

fn json_too_large() -> Problem {
    Problem::too_large("json_body", "the JSON body exceeds 1 MiB")
}

/// Reads a job request (JSON, or the one-shot form whose cloud it stores) and queues the
/// job. With `key`, the whole body goes into the fingerprint (the cloud by the hash the
/// upload computes), and the job's transaction records the answer under the key.
async fn receive_job(
    state: &AppState,
    owner: &Owner,
    q: FormatQuery,
    req: Request,
    key: Option<(&Guard, &mut Fingerprint)>,
) -> ApiResult<Answer> {
    let (guard, mut fp) = match key {
        Some((g, fp)) => (Some(g), Some(fp)),
        None => (None, None),
    };
    let headers = req.headers().clone();
    if is_multipart(&headers) {
        let format = parse_format(q.format.as_deref())?;
        let sampling = q.sampling(state)?;
        let mut mp = multipart(req, state).await?;
        let (mut cloud, mut params) = (None, None);
        // Read the whole form first: a form that is wrong must not leave a stored cloud behind
        // whose id the client never learns.
        let read = async {
            while let Some(mut field) = mp
                .next_field()
                .await
                .map_err(|e| Problem::bad_request(format!("malformed multipart body: {e}")))?
            {
                if let (Some(fp), Some(name)) = (fp.as_deref_mut(), field.name()) {
                    fp.begin_part(name);
                }
                match field.name() {
                    Some("file") => {
                        let stored = store_cloud(state, owner, field, format, sampling).await?;
                        if let Some(fp) = fp.as_deref_mut() {
                            fp.content_sha256(&stored.0.sha256, stored.0.bytes as u64);
                        }
                        cloud = Some(stored);
                    }
                    Some("params") => {
                        // Held to the JSON body's limit: uploads have no body limit, so
                        // `field.bytes()` would buffer whatever the client sends.
                        let mut bytes = Vec::new();
                        while let Some(chunk) = field.chunk().await.map_err(|e| {
                            Problem::bad_request(format!("malformed multipart body: {e}"))
                        })? {
                            if bytes.len() + chunk.len() > JSON_BODY_LIMIT {
                                return Err(Problem::too_large(
                                    "json_body",
                                    "the params field exceeds 1 MiB",
                                ));
                            }
                            if let Some(fp) = fp.as_deref_mut() {
                                fp.update(&chunk);
                            }
                            bytes.extend_from_slice(&chunk);
                        }
                        params = Some(parse_job_request(&bytes)?);
                    }
                    Some(other) => {
                        return Err(Problem::invalid(
                            other,
                            format!("unknown form field {other:?}; expected `file` and `params`"),
                        ))
                    }
                    None => return Err(Problem::bad_request("a form field has no name")),
                }
            }
            Ok(())
        };
        let outcome = match read.await {
            Err(e) => Err(e),
            Ok(()) => match (&cloud, params.take().unwrap_or_default()) {
                (None, _) => Err(Problem::invalid(
                    "file",
                    "the multipart form has no `file` field",
                )),
                (Some(_), r) if r.cloud_id.is_some() => Err(Problem::invalid(
                    "cloud_id",
                    "give either a file or a cloud_id, not both",
                )),
                (Some((row, _)), mut r) => {
                    r.cloud_id = Some(row.id.clone());
                    let keyed = guard.zip(fp.as_deref().map(Fingerprint::hex));
                    create_job_from(state, owner, r, keyed).await
                }
            },
        };
        if outcome.is_err() {
            if let Some((row, true)) = &cloud {
                let _ = super::upload::delete_cloud(state, row).await;
            }
        }
        return outcome;
    }
    let ct = content_type(&headers);
    if essence(&ct) != "application/json" {
        return Err(Problem::unsupported_media(format!(
            "send the job as application/json or multipart/form-data, not {ct:?}"
        )));
    }
    let bytes = axum::body::to_bytes(req.into_body(), JSON_BODY_LIMIT)
        .await
        .map_err(|_| json_too_large())?;
    if let Some(fp) = fp.as_deref_mut() {
        fp.update(&bytes);
    }
    let keyed = guard.zip(fp.as_deref().map(Fingerprint::hex));
    create_job_from(state, owner, parse_job_request(&bytes)?, keyed).await
}

fn job_etag(j: &JobRow) -> String {
    format!("\"{}-{}\"", j.id, j.version)
}

/// A strong `ETag` for content: the quoted SHA-256 of its bytes (the job list, the web page).
pub(crate) fn content_etag(bytes: &[u8]) -> String {
    use sha2::Digest as _;
    format!("\"{}\"", hex::encode(sha2::Sha256::digest(bytes)))
}

/// Whether `If-None-Match` names `etag` (or `*`); weak tags compare by their opaque part.
pub(crate) fn etag_matches(headers: &HeaderMap, etag: &str) -> bool {
    headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .map(|v| {
            v.split(',').any(|t| {
                let t = t.trim();
                t == "*" || t == etag || t.strip_prefix("W/") == Some(etag)
            })
        })
        .unwrap_or(false)
}

pub async fn get_job(
    State(state): State<AppState>,
    owner: Owner,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    let j = find_job(&state, &owner, &id).await?;
    let etag = job_etag(&j);
    let tag = HeaderValue::from_str(&etag).map_err(Problem::internal)?;
    if etag_matches(&headers, &etag) {
        let mut resp = StatusCode::NOT_MODIFIED.into_response();
        resp.headers_mut().insert(header::ETAG, tag);
        return Ok(resp);
    }
    let mut resp = Json(job_view(&state, &j).await?).into_response();
    resp.headers_mut().insert(header::ETAG, tag);
    resp.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    Ok(resp)
}

#[derive(Deserialize)]
pub struct ListQuery {
    state: Option<String>,
    limit: Option<String>,
    cursor: Option<String>,
}

/// `GET /v1/jobs`: a page of the owner's jobs, newest first. The `ETag` is the SHA-256 of
/// the page's bytes, so a poller's `If-None-Match` gets `304` until anything on the page
/// changed (a job's progress, state, artifacts, or a job coming or going).
pub async fn list_jobs(
    State(state): State<AppState>,
    owner: Owner,
    Query(q): Query<ListQuery>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    if let Some(s) = &q.state {
        if !matches!(
            s.as_str(),
            "queued" | "running" | "succeeded" | "failed" | "cancelled"
        ) {
            return Err(Problem::invalid("state", format!("unknown state {s:?}")));
        }
    }
    let limit: i64 = match &q.limit {
        None => 20,
        Some(l) => l
            .parse()
            .ok()
            .filter(|n| (1..=100).contains(n))
            .ok_or_else(|| Problem::invalid("limit", "limit must be an integer in 1..=100"))?,
    };
    let before: Option<i64> = match &q.cursor {
        None => None,
        Some(c) => Some(
            c.parse()
                .ok()
                .filter(|n: &i64| *n > 0)
                .ok_or_else(|| Problem::invalid("cursor", "not a cursor this server issued"))?,
        ),
    };
    let rows = state
        .jobs
        .db
        .list_jobs(&owner.0, q.state.as_deref(), before, limit + 1)
        .await?;
    let more = rows.len() as i64 > limit;
    let mut items = Vec::new();
    for j in rows.iter().take(limit as usize) {
        items.push(job_view(&state, j).await?);
    }
    let next = if more {
        rows.get(limit as usize - 1).map(|j| j.seq.to_string())
    } else {
        None
    };
    let body = serde_json::to_vec(&json!({"items": items, "next_cursor": next}))
        .map_err(Problem::internal)?;
    let etag = content_etag(&body);
    let tag = HeaderValue::from_str(&etag).map_err(Problem::internal)?;
    if etag_matches(&headers, &etag) {
        return Ok((StatusCode::NOT_MODIFIED, [(header::ETAG, tag)]).into_response());
    }
    Ok((
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/json"),
            ),
            (header::ETAG, tag),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        ],
        body,
    )
        .into_response())
}

pub async fn cancel_job(
    State(state): State<AppState>,
    owner: Owner,
    Path(id): Path<String>,
) -> ApiResult<Response> {
    let j = find_job(&state, &owner, &id).await?;
    if j.is_finished() {
        return Err(Problem::conflict(
            "job-finished",
            format!("job {id} is already {}", j.state),
        ));
    }
    match state.jobs.cancel(&j).await? {
        None => Err(Problem::conflict(
            "job-finished",
            format!("job {id} has already finished"),
        )),
        Some(_) => {
            let j = find_job(&state, &owner, &id).await?;
            Ok((StatusCode::ACCEPTED, Json(job_view(&state, &j).await?)).into_response())
        }
    }
}

pub async fn delete_job(
    State(state): State<AppState>,
    owner: Owner,
    Path(id): Path<String>,
) -> ApiResult<StatusCode> {
    let j = find_job(&state, &owner, &id).await?;
    if !j.is_finished() {
        return Err(Problem::conflict(
            "job-not-finished",
            format!("job {id} is {}; cancel it first", j.state),
        ));
    }
    if state.jobs.db.delete_job(&id).await? {
        // A failure leaves blobs without rows, which retention's and start-up's sweeps remove.
        let _ = state.jobs.blobs.delete_job(&id).await;
    }
    Ok(StatusCode::NO_CONTENT)
}

// ---------------------------------------------------------------- webhooks

/// `GET /v1/jobs/{id}/deliveries`: the job's webhook deliveries with every attempt.
pub async fn job_deliveries(
    State(state): State<AppState>,
    owner: Owner,
    Path(id): Path<String>,
) -> ApiResult<Json<Value>> {
    find_job(&state, &owner, &id).await?;
    let items: Vec<Value> = state
        .jobs
        .db
        .deliveries(&id)
        .await?
        .iter()
        .map(|(d, attempts)| super::webhooks::delivery_json(d, attempts))
        .collect();
    Ok(Json(json!({"items": items})))
}

// ---------------------------------------------------------------- events

/// `GET /v1/jobs/{id}/events`: everything after `Last-Event-ID`, then live events, ending
/// after the terminal `state` event.
pub async fn job_events(
    State(state): State<AppState>,
    owner: Owner,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    find_job(&state, &owner, &id).await?;
    let last: i64 = match headers.get("last-event-id").and_then(|v| v.to_str().ok()) {
        None => 0,
        Some(v) => v.trim().parse().map_err(|_| {
            Problem::bad_request("Last-Event-ID must be an event id this server sent")
        })?,
    };
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<SseEvent, Infallible>>(64);
    let jobs = state.jobs.clone();
    let mut shutdown = state.shutdown.clone();
    let id = id.clone();
    tokio::spawn(async move {
        follow(&jobs, &id, last, tx, &mut shutdown).await;
        jobs.hub.release_if_unused(&id);
    });
    let sse = Sse::new(ReceiverStream::new(rx)).keep_alive(
        KeepAlive::new()
            .interval(Duration::from_secs(10))
            .text("keep-alive"),
    );
    Ok(sse.into_response())
}

/// How long a follower on a cluster node waits for its job's next event before it reads the
/// table anyway: a safety net under the relay ([`super::relay`]), for an announcement lost
/// in a way the listener could not notice. Not on SQLite, where this process publishes every
/// event it stores.
pub const SAFETY_POLL: Duration = Duration::from_secs(5);

/// Sends a job's events after `last` to `tx` until the terminal one, the client leaving, or
/// the server shutting down: the stored ones first, then what the hub hands on; whenever
/// the hub cannot vouch that nothing fell between (an id gap, a lag, [`Live::Reread`], a
/// closed channel, [`SAFETY_POLL`] without anything), the table again. So the client gets
/// every event once, in id order, whichever node stored it, across a restart of the
/// database too (the stream stays open and waits for it).
async fn follow(
    jobs: &super::jobs::Jobs,
    id: &str,
    last: i64,
    tx: tokio::sync::mpsc::Sender<Result<SseEvent, Infallible>>,
    shutdown: &mut tokio::sync::watch::Receiver<bool>,
) {
    let mut live = jobs.hub.subscribe(id);
    let mut sent = last;
    let to_sse = |seq: i64, kind: &str, data: &str| {
        SseEvent::default()
            .id(seq.to_string())
            .event(kind)
            .data(data)
    };
    let poll = !jobs.db.single_node();
    // Backlog from the database, then live; on a gap or lag, back to the database.
    let mut from_db = true;
    loop {
        if from_db {
            // A database that cannot be read now (a restart, a fail-over) keeps the stream
            // open: it is read again until it answers, the client leaves or the server stops.
            let mut backoff = Duration::from_millis(250);
            let rows = loop {
                match jobs.db.events_after(id, sent).await {
                    Ok(r) => break r,
                    Err(e) => {
                        tracing::warn!(job = %id, error = %e, retry_in_s = backoff.as_secs_f64(), "cannot read the job's events; the stream waits");
                        tokio::select! {
                            _ = tokio::time::sleep(backoff) => {}
                            _ = tx.closed() => return,
                            _ = shutdown.changed() => return,
                        }
                        backoff = (backoff * 2).min(Duration::from_secs(5));
                    }
                }
            };
            for ev in rows.into_iter().map(JobEvent::from) {
                let terminal = ev.is_terminal();
                if tx
                    .send(Ok(to_sse(ev.seq, &ev.kind, &ev.data)))
                    .await
                    .is_err()
                {
                    return;
                }
                sent = ev.seq;
                if terminal {
                    return;
                }
            }
            from_db = false;
        }
        tokio::select! {
            ev = live.recv() => match ev {
                Ok(Live::Event(ev)) => {
                    if ev.seq <= sent {
                        continue;
                    }
                    if ev.seq > sent + 1 {
                        from_db = true; // a gap: read it from the database
                        continue;
                    }
                    let terminal = ev.is_terminal();
                    if tx.send(Ok(to_sse(ev.seq, &ev.kind, &ev.data))).await.is_err() {
                        return;
                    }
                    sent = ev.seq;
                    if terminal {
                        return;
                    }
                }
                Ok(Live::Reread) | Err(RecvError::Lagged(_)) => from_db = true,
                Err(RecvError::Closed) => {
                    // The job finished (its channel closed): the rest is in the database.
                    from_db = true;
                    live = jobs.hub.subscribe(id);
                }
            },
            // An async block, so that on SQLite (`poll` false) no timer is even made.
            _ = async { tokio::time::sleep(SAFETY_POLL).await }, if poll => from_db = true,
            _ = shutdown.changed() => return,
        }
    }
}

// ---------------------------------------------------------------- artifacts

/// Parses a single `bytes=a-b` range against a length; `Err` for unsatisfiable.
fn parse_range(h: &str, len: u64) -> Option<Result<(u64, u64), ()>> {
    let spec = h.trim().strip_prefix("bytes=")?;
    if spec.contains(',') {
        return None; // multiple ranges: serve the whole file
    }
    let (a, b) = spec.split_once('-')?;
    let r = match (a.trim(), b.trim()) {
        ("", "") => return Some(Err(())),
        ("", n) => {
            let n: u64 = n.parse().ok()?;
            if n == 0 || len == 0 {
                return Some(Err(()));
            }
            (len.saturating_sub(n), len - 1)
        }
        (s, "") => {
            let s: u64 = s.parse().ok()?;
            if s >= len {
                return Some(Err(()));
            }
            (s, len - 1)
        }
        (s, e) => {
            let (s, e): (u64, u64) = (s.parse().ok()?, e.parse().ok()?);
            if s > e || s >= len {
                return Some(Err(()));
            }
            (s, e.min(len - 1))
        }
    };
    Some(Ok(r))
}

pub async fn artifact(
    State(state): State<AppState>,
    owner: Owner,
    Path((id, name)): Path<(String, String)>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    serve_artifact(&state, &owner, &id, &name, &headers).await
}

pub async fn snapshot(
    State(state): State<AppState>,
    owner: Owner,
    Path((id, file)): Path<(String, String)>,
    headers: HeaderMap,
) -> ApiResult<Response> {
    serve_artifact(&state, &owner, &id, &format!("snapshots/{file}"), &headers).await
}

/// The artifacts a succeeded job has (besides its snapshots; `dome.glb` only where it ran
/// the remeshing stage): asked for before the job ends, they are a 409, not a 404.
const ARTIFACT_NAMES: [&str; 6] = [
    "mesh.glb",
    "dome.glb",
    "mesh.ply",
    "mesh.obj",
    "report.json",
    "report.svg",
];

async fn serve_artifact(
    state: &AppState,
    owner: &Owner,
    id: &str,
    name: &str,
    headers: &HeaderMap,
) -> ApiResult<Response> {
    let j = find_job(state, owner, id).await?;
    let a = match state.jobs.db.artifact(id, name).await? {
        Some(a) => a,
        None if !j.is_finished() && ARTIFACT_NAMES.contains(&name) => {
            return Err(Problem::conflict(
                "job-not-finished",
                format!(
                    "job {id} is {}; {name} exists once it has succeeded",
                    j.state
                ),
            ))
        }
        None => return Err(Problem::not_found("artifact", &format!("{id}/{name}"))),
    };
    let etag = format!("\"{}\"", a.sha256);
    let mut base = HeaderMap::new();
    base.insert(
        header::ETAG,
        HeaderValue::from_str(&etag).map_err(Problem::internal)?,
    );
    base.insert(header::ACCEPT_RANGES, HeaderValue::from_static("bytes"));
    base.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_str(&a.content_type).map_err(Problem::internal)?,
    );
    if etag_matches(headers, &etag) {
        return Ok((StatusCode::NOT_MODIFIED, base).into_response());
    }
    let len = a.bytes as u64;
    let range = headers
        .get(header::RANGE)
        .and_then(|v| v.to_str().ok())
        .and_then(|h| parse_range(h, len));
    let key = super::blobs::job_key(id, &a.name);
    match range {
        Some(Err(())) => {
            let mut resp = Problem::new(
                StatusCode::RANGE_NOT_SATISFIABLE,
                "range-not-satisfiable",
                format!("the artifact has {len} bytes"),
            )
            .into_response();
            resp.headers_mut().insert(
                header::CONTENT_RANGE,
                HeaderValue::from_str(&format!("bytes */{len}")).map_err(Problem::internal)?,
            );
            Ok(resp)
        }
        Some(Ok((s, e))) => {
            // Only the range is read (a ranged GET on S3).
            let buf = state.jobs.blobs.get_range(&key, s, e).await?;
            base.insert(
                header::CONTENT_RANGE,
                HeaderValue::from_str(&format!("bytes {s}-{e}/{len}"))
                    .map_err(Problem::internal)?,
            );
            Ok((StatusCode::PARTIAL_CONTENT, base, buf).into_response())
        }
        None => {
            let stream = state.jobs.blobs.get_stream(&key).await?;
            base.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
            let body = Body::from_stream(stream);
            Ok((StatusCode::OK, base, body).into_response())
        }
    }
}

// ---------------------------------------------------------------- health and metrics

pub async fn healthz() -> Json<Value> {
    Json(json!({"status": "ok"}))
}

pub async fn readyz(State(state): State<AppState>) -> Response {
    let db = state.jobs.db.ping().await;
    let workers = state.jobs.is_alive();
    let storage = state.jobs.storage_writable().await;
    let body = Json(
        json!({"database": db, "workers": workers, "storage": storage, "shutting_down": state.is_shutting_down()}),
    );
    let ok = db && workers && storage && !state.is_shutting_down();
    (
        if ok {
            StatusCode::OK
        } else {
            StatusCode::SERVICE_UNAVAILABLE
        },
        body,
    )
        .into_response()
}

pub async fn metrics(State(state): State<AppState>) -> ApiResult<Response> {
    use std::fmt::Write as _;
    use std::sync::atomic::Ordering;
    let counts = state.jobs.db.counts_by_state().await?;
    let mut s = String::new();
    let _ = writeln!(s, "# HELP cssm_jobs Jobs by state.\n# TYPE cssm_jobs gauge");
    for st in ["queued", "running", "succeeded", "failed", "cancelled"] {
        let n = counts
            .iter()
            .find(|(k, _)| k == st)
            .map(|(_, n)| *n)
            .unwrap_or(0);
        let _ = writeln!(s, "cssm_jobs{{state=\"{st}\"}} {n}");
    }
    let queued = counts
        .iter()
        .find(|(k, _)| k == "queued")
        .map(|(_, n)| *n)
        .unwrap_or(0);
    let _ = writeln!(s, "# HELP cssm_queue_depth Jobs waiting for a worker.\n# TYPE cssm_queue_depth gauge\ncssm_queue_depth {queued}");
    let q = &state.jobs.queue;
    let _ = writeln!(s, "# HELP cssm_node_info This process in the cluster: its id (the lease owner of the jobs it runs) and role.\n# TYPE cssm_node_info gauge\ncssm_node_info{{node_id=\"{}\",role=\"{}\"}} 1", q.node, q.role);
    let c = &state.jobs.counters;
    let _ = writeln!(s, "# HELP cssm_lease_rescues_total Jobs this node's rescuer returned to the queue (a lease that ended, a node gone).\n# TYPE cssm_lease_rescues_total counter\ncssm_lease_rescues_total {}", c.lease_rescues.load(Ordering::Relaxed));
    let _ = writeln!(s, "# HELP cssm_heartbeat_failures_total Heartbeats of this node that could not reach the database.\n# TYPE cssm_heartbeat_failures_total counter\ncssm_heartbeat_failures_total {}", c.heartbeat_failures.load(Ordering::Relaxed));
    let _ = writeln!(s, "# HELP cssm_leases_lost_total Attempts of this node that lost their lease (a heartbeat or a fenced write matched nothing): stopped, their results discarded.\n# TYPE cssm_leases_lost_total counter\ncssm_leases_lost_total {}", c.leases_lost.load(Ordering::Relaxed));
    let uploads = state.config.max_concurrent_uploads - state.uploads.available_permits();
    let _ = writeln!(s, "# HELP cssm_uploads_in_progress Uploads being read now (at most --max-concurrent-uploads).\n# TYPE cssm_uploads_in_progress gauge\ncssm_uploads_in_progress {uploads}");
    let _ = writeln!(s, "# HELP cssm_points_processed_total Points presented to the network (points × epochs) by finished jobs.\n# TYPE cssm_points_processed_total counter\ncssm_points_processed_total {}", c.points_processed.load(Ordering::Relaxed));
    let _ = writeln!(s, "# HELP cssm_job_duration_seconds Wall time of finished jobs since this process started.\n# TYPE cssm_job_duration_seconds histogram");
    for (i, ub) in super::jobs::DURATION_BUCKETS.iter().enumerate() {
        let le = if ub.is_infinite() {
            "+Inf".to_string()
        } else {
            ub.to_string()
        };
        let _ = writeln!(
            s,
            "cssm_job_duration_seconds_bucket{{le=\"{le}\"}} {}",
            c.duration_buckets[i].load(Ordering::Relaxed)
        );
    }
    let _ = writeln!(
        s,
        "cssm_job_duration_seconds_sum {}",
        c.duration_ms_sum.load(Ordering::Relaxed) as f64 / 1000.0
    );
    let _ = writeln!(
        s,
        "cssm_job_duration_seconds_count {}",
        c.jobs_finished.load(Ordering::Relaxed)
    );
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], s).into_response())
}
