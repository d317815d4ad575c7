//! The reconstruction service (SPEC §7): REST over HTTP/1.1 (axum on tokio), jobs on a rayon
//! pool ([`jobs`]), state in SQLite through sqlx ([`db`], schema in `migrations/`), blobs in the
//! data folder ([`store`]), live progress over server-sent events ([`hub`]), errors as
//! problem+json ([`problem`]).
//!
//! What a caller may rely on: an upload that got its `201` and a job that got its `202` are in
//! the database and on disk before the answer is sent; a job left running by a crash resumes
//! from its last epoch checkpoint at the next start; SIGTERM/SIGINT stop accepting requests,
//! send running jobs back to the queue with their checkpoints, and exit 0.

// `Problem` (the error of every handler) carries several strings; it is built once per failed
// request, so boxing it would only add noise.
#![allow(clippy::result_large_err)]

pub mod api;
pub mod config;
pub mod db;
pub mod hub;
pub mod jobs;
pub mod problem;
pub mod store;
pub mod upload;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use axum::extract::{DefaultBodyLimit, Request};
use axum::http::{HeaderName, StatusCode};
use axum::routing::{get, post};
use axum::Router;
use tokio::sync::watch;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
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
}

impl AppState {
    pub fn is_shutting_down(&self) -> bool {
        self.shutting_down.load(Ordering::SeqCst)
    }
}

const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");

/// The whole HTTP surface.
pub fn router(state: AppState) -> Router {
    let uploads = Router::new()
        .route("/v1/clouds", post(api::upload_cloud))
        .route("/v1/jobs", post(api::create_job).get(api::list_jobs))
        .layer(DefaultBodyLimit::disable());
    Router::new()
        .merge(uploads)
        .route("/v1/clouds/{id}", get(api::get_cloud).delete(api::delete_cloud))
        .route("/v1/jobs/{id}", get(api::get_job).delete(api::delete_job))
        .route("/v1/jobs/{id}/cancel", post(api::cancel_job))
        .route("/v1/jobs/{id}/events", get(api::job_events))
        .route("/v1/jobs/{id}/snapshots/{file}", get(api::snapshot))
        .route("/v1/jobs/{id}/{name}", get(api::artifact))
        .route("/healthz", get(api::healthz))
        .route("/readyz", get(api::readyz))
        .route("/metrics", get(api::metrics))
        .fallback(|req: Request| async move { Problem::new(StatusCode::NOT_FOUND, "not-found", format!("no route for {} {}", req.method(), req.uri().path())) })
        .method_not_allowed_fallback(|req: Request| async move { Problem::new(StatusCode::METHOD_NOT_ALLOWED, "method-not-allowed", format!("{} is not allowed on {}", req.method(), req.uri().path())) })
        .with_state(state)
        .layer(axum::middleware::map_response(problem::problemize))
        .layer(CatchPanicLayer::custom(|_| {
            axum::response::IntoResponse::into_response(Problem::internal("a handler panicked"))
        }))
        .layer(
            TraceLayer::new_for_http().make_span_with(|req: &Request| {
                let id = req.headers().get(&REQUEST_ID).and_then(|v| v.to_str().ok()).unwrap_or("-");
                tracing::info_span!("request", request_id = %id, method = %req.method(), path = %req.uri().path())
            })
            .on_response(tower_http::trace::DefaultOnResponse::new().level(tracing::Level::INFO))
            .on_failure(tower_http::trace::DefaultOnFailure::new().level(tracing::Level::WARN)),
        )
        .layer(PropagateRequestIdLayer::new(REQUEST_ID))
        .layer(SetRequestIdLayer::new(REQUEST_ID, MakeRequestUuid))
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
    store::ignore_file_size_signal();
    let store = store::Store::open(&args.data_dir)
        .map_err(|e| anyhow::anyhow!("cannot use data folder {}: {e}", args.data_dir.display()))?;
    let db = db::Db::open(&store.database_path()).await?;
    let interval = Duration::from_secs_f64(args.progress_interval_s.clamp(0.05, 1.0));
    let jobs = jobs::Jobs::start(db, store, args.workers, interval).await?;
    let (shutdown_tx, shutdown_rx) = watch::channel(false);
    let shutting_down = Arc::new(AtomicBool::new(false));
    let state = AppState {
        jobs: jobs.clone(),
        config: Arc::new(args.clone()),
        shutdown: shutdown_rx,
        shutting_down: shutting_down.clone(),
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
    axum::serve(listener, router(state))
        .with_graceful_shutdown(signal)
        .await?;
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
