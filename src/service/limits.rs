//! Limits against slow, careless and hostile clients, as middleware in front of the handlers:
//! the size of a request's target and headers (`414`, `431`), request bodies that stall or
//! take too long (`408`), and how many uploads are read at once (`503` with `Retry-After`).
//!
//! The connection-level limits (the time to send the headers, hyper's own header buffer and
//! count) are set where connections are served, in [`super::http`]; the limits here are
//! tighter than those, so that a client over them still gets a problem+json answer.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::{Request, State};
use axum::http::{header, HeaderValue, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use http_body::{Body as _, Frame, SizeHint};
use tokio::time::{Instant, Sleep};

use super::problem::Problem;
use super::AppState;

/// `414` for a long request target, `431` for too many or too large header fields.
pub async fn request_shape(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let cfg = &state.config;
    let target = req
        .uri()
        .path_and_query()
        .map(|pq| pq.as_str().len())
        .unwrap_or(0);
    if target > cfg.max_uri_bytes {
        return Problem::new(
            StatusCode::URI_TOO_LONG,
            "uri-too-long",
            format!(
                "the request target has {target} bytes; the limit is {}",
                cfg.max_uri_bytes
            ),
        )
        .with_limit("max_uri_bytes")
        .into_response();
    }
    let headers = req.headers();
    if headers.len() > cfg.max_headers {
        return Problem::new(
            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            "headers-too-large",
            format!(
                "the request has {} header fields; the limit is {}",
                headers.len(),
                cfg.max_headers
            ),
        )
        .with_limit("max_headers")
        .into_response();
    }
    // As on the wire: `name: value\r\n`.
    let bytes: usize = headers
        .iter()
        .map(|(n, v)| n.as_str().len() + v.len() + 4)
        .sum();
    if bytes > cfg.max_header_bytes {
        return Problem::new(
            StatusCode::REQUEST_HEADER_FIELDS_TOO_LARGE,
            "headers-too-large",
            format!(
                "the header fields have {bytes} bytes; the limit is {}",
                cfg.max_header_bytes
            ),
        )
        .with_limit("max_header_bytes")
        .into_response();
    }
    next.run(req).await
}

/// Gives the request body an idle and a total time-out. A body that runs into either ends in
/// an error for the handler, and whatever the handler answers then, the client gets `408`
/// (and the connection closes, since the rest of the body was never read).
///
/// Any answer sent before the request body was read to its end (an early `413`, `415`,
/// `422`, …) says `Connection: close`: the server will not read the rest, so a client must
/// not send its next request on this connection.
pub async fn body_deadline(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let cfg = &state.config;
    if req.body().size_hint().exact() == Some(0) {
        return next.run(req).await;
    }
    let fired = Arc::new(AtomicBool::new(false));
    let finished = Arc::new(AtomicBool::new(false));
    let idle = Duration::from_secs_f64(cfg.body_idle_timeout_s);
    let total = Duration::from_secs_f64(cfg.body_timeout_s);
    let req = req.map(|inner| {
        Body::new(TimedBody {
            inner,
            idle,
            idle_sleep: Box::pin(tokio::time::sleep(idle)),
            total_sleep: Box::pin(tokio::time::sleep(total)),
            fired: fired.clone(),
            finished: finished.clone(),
        })
    });
    let mut resp = next.run(req).await;
    if !fired.load(Ordering::SeqCst) {
        if !finished.load(Ordering::SeqCst) {
            resp.headers_mut()
                .insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        return resp;
    }
    let mut out = Problem::new(
        StatusCode::REQUEST_TIMEOUT,
        "request-timeout",
        format!(
            "the request body stalled for {} s or took longer than {} s",
            cfg.body_idle_timeout_s, cfg.body_timeout_s
        ),
    )
    .with_limit("body_timeout_s")
    .into_response();
    out.headers_mut()
        .insert(header::CONNECTION, HeaderValue::from_static("close"));
    out
}

/// The error a timed-out body yields to its reader.
#[derive(Debug, thiserror::Error)]
#[error("the request body timed out")]
pub struct BodyTimedOut;

struct TimedBody {
    inner: Body,
    idle: Duration,
    idle_sleep: Pin<Box<Sleep>>,
    total_sleep: Pin<Box<Sleep>>,
    fired: Arc<AtomicBool>,
    /// Read to its end.
    finished: Arc<AtomicBool>,
}

impl http_body::Body for TimedBody {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::Error>>> {
        let this = self.get_mut();
        if let Poll::Ready(frame) = Pin::new(&mut this.inner).poll_frame(cx) {
            this.idle_sleep.as_mut().reset(Instant::now() + this.idle);
            if frame.is_none() || this.inner.is_end_stream() {
                this.finished.store(true, Ordering::SeqCst);
            }
            return Poll::Ready(frame);
        }
        let idle = this.idle_sleep.as_mut().poll(cx).is_ready();
        let total = this.total_sleep.as_mut().poll(cx).is_ready();
        if idle || total {
            this.fired.store(true, Ordering::SeqCst);
            return Poll::Ready(Some(Err(axum::Error::new(BodyTimedOut))));
        }
        Poll::Pending
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// Whether a request carries a cloud file: every `POST /v1/clouds`, and `POST /v1/jobs` as a
/// multipart form.
fn is_upload(req: &Request) -> bool {
    req.method() == Method::POST
        && (req.uri().path() == "/v1/clouds"
            || req
                .headers()
                .get(header::CONTENT_TYPE)
                .and_then(|v| v.to_str().ok())
                .is_some_and(|ct| ct.to_ascii_lowercase().starts_with("multipart/")))
}

/// Holds one of `--max-concurrent-uploads` slots while an upload is read and stored; with
/// none free, `503` with `Retry-After` at once (the body is not read).
pub async fn upload_slot(State(state): State<AppState>, req: Request, next: Next) -> Response {
    if !is_upload(&req) {
        return next.run(req).await;
    }
    let Ok(_slot) = state.uploads.clone().try_acquire_owned() else {
        let mut p = Problem::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "too-many-uploads",
            format!(
                "{} uploads are in progress, the most this server reads at once; try again shortly",
                state.config.max_concurrent_uploads
            ),
        )
        .with_limit("max_concurrent_uploads");
        p.retry_after_s = Some(2);
        let mut resp = p.into_response();
        resp.headers_mut()
            .insert(header::CONNECTION, HeaderValue::from_static("close"));
        return resp;
    };
    next.run(req).await
}

/// How much of a refused request's body [`drain`] reads (and drops) before the answer, and
/// for how long.
const DRAIN_BYTES: usize = 4 << 20;
const DRAIN_TIME: Duration = Duration::from_secs(5);

/// Reads and drops up to 4 MiB of a refused request's body, for at most 5 s, before its
/// answer (a `401`, an idempotency-key refusal): a client that is still sending an upload
/// would otherwise get a broken pipe instead of the answer. Beyond either bound the answer
/// goes out and the connection closes.
pub async fn drain(body: Body) {
    let _ = tokio::time::timeout(DRAIN_TIME, axum::body::to_bytes(body, DRAIN_BYTES)).await;
}
