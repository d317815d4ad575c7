//! The reconstruction service (SPEC §7): REST over HTTP/1.1 (axum on tokio), jobs on a rayon
//! pool ([`jobs`]), state in SQLite or PostgreSQL through sqlx ([`db`], one boundary over
//! both; schemas in `migrations/sqlite/` and `migrations/postgres/`), blobs in the data folder
//! ([`store`]), live progress over server-sent events ([`hub`]; from other nodes through
//! [`relay`]), errors as problem+json
//! ([`problem`]), and a web page over that API ([`web`]).
//!
//! What a caller may rely on: an upload that got its `201` and a job that got its `202` are in
//! the database and on disk before the answer is sent; a request retried with the same
//! `Idempotency-Key` gets the first answer, never a second job ([`idempotency`]); finished
//! jobs older than `--job-retention` are pruned ([`retention`]); each owner (API key) has
//! its own limits on jobs, stored bytes and request rate, and workers take owners' jobs in
//! turn ([`tenancy`], [`ratelimit`]); a job with a `callback_url` is
//! POSTed there, signed, once it ends, and retried until delivered ([`webhooks`]; the delivery
//! is stored with the terminal state); a job left running by a crash resumes
//! from its last epoch checkpoint at the next start; SIGTERM/SIGINT stop accepting requests,
//! send running jobs back to the queue with their checkpoints, and exit 0.

// `Problem` (the error of every handler) carries several strings; it is built once per failed
// request, so boxing it would only add noise.
#![allow(clippy::result_large_err)]

pub mod api;
pub mod auth;
pub mod blobs;
pub mod config;
pub mod db;
pub mod http;
pub mod hub;
pub mod idempotency;
pub mod jobs;
pub mod limits;
pub mod problem;
pub mod problem_types;
pub mod ratelimit;
pub mod relay;
pub mod retention;
pub mod store;
pub mod tenancy;
pub mod upload;
pub mod web;
pub mod webhooks;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use axum::extract::{DefaultBodyLimit, Request};
use axum::http::{header, HeaderName, HeaderValue, Method, StatusCode};
use axum::middleware::from_fn_with_state;
use axum::routing::{get, post};
use axum::Router;
use tokio::sync::{watch, Semaphore};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::sensitive_headers::SetSensitiveRequestHeadersLayer;
use tower_http::trace::TraceLayer;

pub use config::ServeArgs;
use problem::Problem;

/// Shared by every handler.
#[derive(Clone)]
pub struct AppState {
    pub jobs: Arc<jobs::Jobs>,
    pub config: Arc<ServeArgs>,
    pub shutdown: watch::Receiver<bool>,
    shutting_down: Arc<AtomicBool>,
    /// The API keys' digests; empty: the service is open.
    pub keys: Arc<auth::ApiKeys>,
    /// One permit per upload being read (`--max-concurrent-uploads`).
    pub uploads: Arc<Semaphore>,
    /// `Idempotency-Key`s of `POST /v1/clouds` and `POST /v1/jobs`.
    pub idempotency: Arc<idempotency::Keys>,
    /// `callback_url` checks, secrets and the delivery loop.
    pub webhooks: Arc<webhooks::Webhooks>,
    /// Each owner's token bucket (`--rate-limit-per-s`); `None`: no rate limit.
    pub rate: Option<Arc<ratelimit::RateLimiter>>,
}

impl AppState {
    pub fn is_shutting_down(&self) -> bool {
        self.shutting_down.load(Ordering::SeqCst)
    }
}

const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");

/// What a `--role worker` node serves: health, readiness and metrics; everything else is
/// `404` (the API is the `api` nodes').
pub fn worker_router(state: AppState) -> Router {
    Router::new()
        .route("/healthz", get(api::healthz))
        .route("/readyz", get(api::readyz))
        .route("/metrics", get(api::metrics))
        .fallback(|req: Request| async move { Problem::new(StatusCode::NOT_FOUND, "not-found", format!("no route for {} {} on a worker node (--role worker serves /healthz, /readyz and /metrics)", req.method(), req.uri().path())) })
        .with_state(state)
        .layer(axum::middleware::map_response(problem::problemize))
}

/// The whole HTTP surface.
pub fn router(state: AppState) -> Router {
    let uploads = Router::new()
        .route("/v1/clouds", post(api::upload_cloud))
        .route("/v1/jobs", post(api::create_job).get(api::list_jobs))
        .layer(DefaultBodyLimit::disable())
        .route_layer(from_fn_with_state(state.clone(), limits::upload_slot));
    // Everything under /v1 needs a key when keys are configured; health and metrics do not.
    let v1 = Router::new()
        .merge(uploads)
        .route(
            "/v1/clouds/{id}",
            get(api::get_cloud).delete(api::delete_cloud),
        )
        .route("/v1/jobs/{id}", get(api::get_job).delete(api::delete_job))
        .route("/v1/jobs/{id}/cancel", post(api::cancel_job))
        .route("/v1/jobs/{id}/events", get(api::job_events))
        .route("/v1/jobs/{id}/deliveries", get(api::job_deliveries))
        .route("/v1/jobs/{id}/snapshots/{file}", get(api::snapshot))
        .route("/v1/jobs/{id}/{name}", get(api::artifact))
        .route("/v1/usage", get(tenancy::usage))
        // Inside the key check: the rate limit is the caller's owner's.
        .route_layer(from_fn_with_state(state.clone(), ratelimit::limit))
        .route_layer(from_fn_with_state(state.clone(), auth::require_key));
    let cors = cors_layer(state.config.cors_origins.as_deref());
    Router::new()
        .merge(v1)
        .route("/healthz", get(api::healthz))
        .route("/readyz", get(api::readyz))
        .route("/metrics", get(api::metrics))
        .route("/problems/", get(problem_types::index))
        .route("/problems/{*kind}", get(problem_types::show))
        .route("/", get(web::index))
        .route("/app/{*file}", get(web::file))
        .fallback(|req: Request| async move { Problem::new(StatusCode::NOT_FOUND, "not-found", format!("no route for {} {}", req.method(), req.uri().path())) })
        .method_not_allowed_fallback(|req: Request| async move { Problem::new(StatusCode::METHOD_NOT_ALLOWED, "method-not-allowed", format!("{} is not allowed on {}", req.method(), req.uri().path())) })
        .with_state(state.clone())
        .layer(axum::middleware::map_response(problem::problemize))
        .layer(CatchPanicLayer::custom(|_| {
            axum::response::IntoResponse::into_response(Problem::internal("a handler panicked"))
        }))
        .layer(from_fn_with_state(state.clone(), limits::body_deadline))
        .layer(from_fn_with_state(state, limits::request_shape))
        .layer(tower::util::option_layer(cors))
        .layer(
            TraceLayer::new_for_http().make_span_with(|req: &Request| {
                let id = req.headers().get(&REQUEST_ID).and_then(|v| v.to_str().ok()).unwrap_or("-");
                tracing::info_span!("request", request_id = %id, method = %req.method(), path = %req.uri().path())
            })
            .on_response(tower_http::trace::DefaultOnResponse::new().level(tracing::Level::INFO))
            .on_failure(tower_http::trace::DefaultOnFailure::new().level(tracing::Level::WARN)),
        )
        .layer(SetSensitiveRequestHeadersLayer::new([header::AUTHORIZATION]))
        .layer(PropagateRequestIdLayer::new(REQUEST_ID))
        .layer(SetRequestIdLayer::new(REQUEST_ID, MakeRequestUuid))
}

/// `--cors-origins`: exact origins or `*`; `None` (no CORS headers at all) when unset.
/// Preflight requests are answered here, before the key check, as browsers send them
/// without credentials.
fn cors_layer(origins: Option<&str>) -> Option<CorsLayer> {
    let origins = origins?.trim();
    if origins.is_empty() {
        return None;
    }
    let allow = if origins == "*" {
        AllowOrigin::any()
    } else {
        AllowOrigin::list(
            origins
                .split(',')
                .map(str::trim)
                .filter(|o| !o.is_empty())
                .filter_map(|o| HeaderValue::from_str(o).ok()),
        )
    };
    Some(
        CorsLayer::new()
            .allow_origin(allow)
            .allow_methods([Method::GET, Method::POST, Method::DELETE, Method::OPTIONS])
            .allow_headers([
                header::AUTHORIZATION,
                header::CONTENT_TYPE,
                HeaderName::from_static("last-event-id"),
                header::IF_NONE_MATCH,
                idempotency::KEY_HEADER,
            ])
            .expose_headers([
                header::ETAG,
                header::LOCATION,
                header::RETRY_AFTER,
                header::CONTENT_DISPOSITION,
                REQUEST_ID,
                idempotency::REPLAYED_HEADER,
                ratelimit::RATELIMIT,
                ratelimit::RATELIMIT_POLICY,
            ])
            .max_age(Duration::from_secs(600)),
    )
}

/// Checks the settings that clap cannot: time-outs and limits in range, CORS origins that
/// are origins.
fn check_settings(args: &ServeArgs) -> anyhow::Result<()> {
    for (name, v) in [
        ("--header-read-timeout-s", args.header_read_timeout_s),
        ("--body-idle-timeout-s", args.body_idle_timeout_s),
        ("--body-timeout-s", args.body_timeout_s),
        ("--webhook-timeout-s", args.webhook_timeout_s),
        ("--webhook-retry-base-s", args.webhook_retry_base_s),
    ] {
        if !(v.is_finite() && v > 0.0 && v <= 86_400.0) {
            anyhow::bail!("{name} must be a number of seconds in (0, 86400], not {v}");
        }
    }
    if !(args.rate_limit_per_s.is_finite() && (0.0..=1e6).contains(&args.rate_limit_per_s)) {
        anyhow::bail!(
            "--rate-limit-per-s must be a number of requests per second in [0, 1000000] (0: no rate limit), not {}",
            args.rate_limit_per_s
        );
    }
    if args.rate_limit_per_s > 0.0 && args.rate_limit_burst == 0 {
        anyhow::bail!("--rate-limit-burst must be at least 1 when --rate-limit-per-s is set");
    }
    let lease_ok = |v: f64| v.is_finite() && (0.05..=86_400.0).contains(&v);
    if !lease_ok(args.lease_seconds)
        || !lease_ok(args.heartbeat_seconds)
        || args.heartbeat_seconds >= args.lease_seconds
    {
        anyhow::bail!(
            "--heartbeat-seconds ({}) must be less than --lease-seconds ({}), both in [0.05, 86400]",
            args.heartbeat_seconds,
            args.lease_seconds
        );
    }
    if let Some(id) = &args.node_id {
        let ok = !id.is_empty()
            && id.len() <= 40
            && id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
        if !ok {
            anyhow::bail!("--node-id: {id:?} must be 1 to 40 letters, digits, '.', '_' or '-'");
        }
    }
    let on_postgres = matches!(args.database_url, Some(db::DatabaseUrl::Postgres(_)));
    if args.role != config::Role::All && !on_postgres {
        anyhow::bail!(
            "--role {}: SQLite is one node's database, so one process serves the API and runs the jobs (--role all); \
             split roles across processes with a PostgreSQL --database-url",
            args.role.name()
        );
    }
    if args.max_concurrent_uploads == 0 {
        anyhow::bail!("--max-concurrent-uploads must be at least 1");
    }
    if args.max_uri_bytes < 256 || args.max_header_bytes < 1024 || args.max_headers < 8 {
        anyhow::bail!(
            "--max-uri-bytes (≥ 256), --max-header-bytes (≥ 1024) and --max-headers (≥ 8) are too small"
        );
    }
    if let Some(list) = args.cors_origins.as_deref().map(str::trim) {
        if list != "*" {
            for o in list.split(',').map(str::trim).filter(|o| !o.is_empty()) {
                let ok = (o.starts_with("http://") || o.starts_with("https://"))
                    && !o.ends_with('/')
                    && HeaderValue::from_str(o).is_ok();
                if !ok {
                    anyhow::bail!(
                        "--cors-origins: {o:?} is not an origin like https://app.example.com (scheme and host, no path)"
                    );
                }
            }
        }
    }
    Ok(())
}

/// Sets up logging once per process.
pub fn init_logging(json: bool) {
    let filter = tracing_subscriber::EnvFilter::try_from_env("CSSM_LOG")
        .unwrap_or_else(|_| "info,sqlx=warn,tower_http=info".into());
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(ansi);
    let _ = if json {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}

/// Runs the service until SIGTERM or SIGINT.
pub async fn serve(args: ServeArgs) -> anyhow::Result<()> {
    init_logging(args.log_json);
    check_settings(&args)?;
    let keys = auth::ApiKeys::load(&args)?;
    let mut secrets = webhooks::Secrets {
        default: None,
        by_owner: keys.webhook_secrets.clone(),
    };
    if let Some(s) = &args.webhook_secret {
        secrets.default = Some(
            webhooks::sign::SigningKey::parse(&s.0)
                .map_err(|e| anyhow::anyhow!("--webhook-secret / CSSM_WEBHOOK_SECRET: {e}"))?,
        );
    }
    if keys.is_empty() {
        if !args.addr.ip().is_loopback() {
            tracing::warn!(addr = %args.addr, "no API keys configured: anyone who can reach this address can use the API (set CSSM_API_KEYS)");
        }
    } else {
        tracing::info!(keys = keys.len(), "API keys required on /v1");
    }
    tracing::info!(
        max_queued_per_owner = args.max_queued_per_owner,
        max_stored_bytes_per_owner = args.max_stored_bytes_per_owner,
        rate_limit_per_s = args.rate_limit_per_s,
        rate_limit_burst = args.rate_limit_burst,
        "limits per owner (0: none)"
    );
    store::ignore_file_size_signal();
    let blobs = blobs::Blobs::open(&args.data_dir, args.blob_store.as_ref()).await?;
    tracing::info!(blob_store = blobs.kind(), "blob store open");
    let db = match &args.database_url {
        None => db::Db::open(&blobs.database_path()).await,
        Some(url) => db::Db::connect(url).await,
    }
    .map_err(|e| anyhow::anyhow!("cannot open the database: {e}"))?;
    tracing::info!(backend = db.backend(), "database open, migrations applied");
    let interval = Duration::from_secs_f64(args.progress_interval_s.clamp(0.05, 1.0));
    // A request holds its key at most for its body's time-out and its processing after.
    let stale = Duration::from_secs_f64(args.body_timeout_s) + Duration::from_secs(300);
    let idempotency = Arc::new(idempotency::Keys::new(db.clone(), stale));
    let node = args
        .node_id
        .clone()
        .unwrap_or_else(|| uuid::Uuid::new_v4().to_string());
    let queue = jobs::QueueSettings {
        node: node.clone(),
        role: args.role.name(),
        runs_jobs: args.role.runs_jobs(),
        serves_api: args.role.serves_api(),
        lease: Duration::from_secs_f64(args.lease_seconds),
        heartbeat: Duration::from_secs_f64(args.heartbeat_seconds),
    };
    tracing::info!(node = %queue.node, role = queue.role, lease_s = args.lease_seconds, heartbeat_s = args.heartbeat_seconds, "queue node");
    let jobs = jobs::Jobs::start(db.clone(), blobs, args.workers, interval, queue).await?;
    idempotency.clone().spawn_pruner();
    if args.allow_private_callbacks {
        tracing::warn!("--allow-private-callbacks: webhooks may call loopback, private and link-local addresses");
    }
    let hooks = Arc::new(webhooks::Webhooks::new(
        db,
        webhooks::Settings {
            timeout: Duration::from_secs_f64(args.webhook_timeout_s),
            retry_base: Duration::from_secs_f64(args.webhook_retry_base_s),
            allow_private: args.allow_private_callbacks,
            node,
        },
        secrets,
        jobs.deliveries_due.clone(),
    )?);
    hooks.spawn();
    if let Some(keep) = args.job_retention {
        tracing::info!(
            retention_s = keep.as_secs(),
            "finished jobs are pruned after the retention"
        );
        retention::spawn(jobs.clone(), keep);
    }
    let (shutdown_tx, shutdown_rx) = watch::channel(false);
    let shutting_down = Arc::new(AtomicBool::new(false));
    let state = AppState {
        jobs: jobs.clone(),
        config: Arc::new(args.clone()),
        shutdown: shutdown_rx,
        shutting_down: shutting_down.clone(),
        keys: Arc::new(keys),
        uploads: Arc::new(Semaphore::new(args.max_concurrent_uploads)),
        idempotency,
        webhooks: hooks,
        rate: ratelimit::RateLimiter::new(args.rate_limit_per_s, args.rate_limit_burst)
            .map(Arc::new),
    };
    let listener = tokio::net::TcpListener::bind(args.addr)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", args.addr))?;
    tracing::info!(addr = %listener.local_addr()?, data_dir = %args.data_dir.display(), workers = args.workers, "cssm service listening");
    let signal = async move {
        shutdown_signal().await;
        tracing::info!("shutting down: no new requests, running jobs go back to the queue");
        shutting_down.store(true, Ordering::SeqCst);
        let _ = shutdown_tx.send(true);
    };
    let app = if args.role.serves_api() {
        router(state)
    } else {
        worker_router(state)
    };
    http::serve_connections(listener, app, &args, signal).await;
    jobs.shutdown(Duration::from_secs(30)).await;
    tracing::info!("stopped");
    Ok(())
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}
