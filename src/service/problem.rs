//! Every error the API returns, as RFC 9457 problem details (`application/problem+json`).
//!
//! This is the one place where typed errors of the other modules become HTTP answers; each
//! kind has a stable `type`, a path of this service (`/problems/<kind>`) whose page says what
//! went wrong and how to fix it ([`super::problem_types`]); clients may match on it.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::io::read::ReadError;

#[derive(Debug, Clone, Serialize)]
pub struct Problem {
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limit: Option<String>,
    #[serde(skip)]
    pub retry_after_s: Option<u64>,
}

pub type ApiResult<T> = Result<T, Problem>;

impl Problem {
    pub fn new(status: StatusCode, kind: &str, detail: impl Into<String>) -> Problem {
        Problem {
            kind: super::problem_types::uri(kind),
            title: status.canonical_reason().unwrap_or("Error").to_string(),
            status: status.as_u16(),
            detail: detail.into(),
            field: None,
            limit: None,
            retry_after_s: None,
        }
    }

    pub fn with_field(mut self, field: impl Into<String>) -> Problem {
        self.field = Some(field.into());
        self
    }

    pub fn with_limit(mut self, limit: impl Into<String>) -> Problem {
        self.limit = Some(limit.into());
        self
    }

    pub fn bad_request(detail: impl Into<String>) -> Problem {
        Problem::new(StatusCode::BAD_REQUEST, "malformed-request", detail)
    }

    pub fn not_found(what: &str, id: &str) -> Problem {
        Problem::new(
            StatusCode::NOT_FOUND,
            "not-found",
            format!("no {what} with id {id:?}"),
        )
    }

    pub fn conflict(kind: &str, detail: impl Into<String>) -> Problem {
        Problem::new(StatusCode::CONFLICT, kind, detail)
    }

    /// 422 for a parameter; the detail always names the field.
    pub fn invalid(field: &str, detail: impl Into<String>) -> Problem {
        let detail = detail.into();
        let detail = if detail.contains(field) {
            detail
        } else {
            format!("{field}: {detail}")
        };
        Problem::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid-parameter",
            detail,
        )
        .with_field(field)
    }

    pub fn too_large(limit: &str, detail: impl Into<String>) -> Problem {
        Problem::new(StatusCode::PAYLOAD_TOO_LARGE, "too-large", detail).with_limit(limit)
    }

    pub fn unsupported_media(detail: impl Into<String>) -> Problem {
        Problem::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported-media-type",
            detail,
        )
    }

    pub fn queue_full(retry_after_s: u64) -> Problem {
        let mut p = Problem::new(
            StatusCode::TOO_MANY_REQUESTS,
            "queue-full",
            "the job queue is full; try again later",
        )
        .with_limit("queue_capacity");
        p.retry_after_s = Some(retry_after_s);
        p
    }

    pub fn unavailable(detail: impl Into<String>) -> Problem {
        Problem::new(StatusCode::SERVICE_UNAVAILABLE, "unavailable", detail)
    }

    /// A failure of ours (database, disk), never caused by the request's content.
    pub fn internal(detail: impl std::fmt::Display) -> Problem {
        tracing::error!(error = %detail, "internal error");
        Problem::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "the server failed to complete the request; it has been logged",
        )
    }

    /// An unreadable or invalid cloud: 422 with the reader's own kind and position.
    pub fn unreadable_cloud(e: &ReadError) -> Problem {
        Problem::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            &format!("unreadable-cloud/{}", e.kind()),
            e.to_string(),
        )
    }
}

impl IntoResponse for Problem {
    fn into_response(self) -> Response {
        let status = StatusCode::from_u16(self.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let body = serde_json::to_vec(&self).unwrap_or_default();
        let mut resp = (status, body).into_response();
        resp.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if let Some(s) = self.retry_after_s {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        resp
    }
}

/// The safety net behind every route: an error answer that is not problem+json yet (an
/// extractor's plain-text rejection, say) becomes one, with the original text as its detail.
pub async fn problemize(resp: Response) -> Response {
    let status = resp.status();
    // A JSON error body is deliberate (problem+json, or `/readyz`'s 503 with its checks);
    // only the plain-text rejections of extractors and fallbacks need rewriting.
    let is_json = resp.headers().get(header::CONTENT_TYPE).is_some_and(|v| {
        v.as_bytes().starts_with(b"application/problem+json")
            || v.as_bytes().starts_with(b"application/json")
    });
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return resp;
    }
    let (parts, body) = resp.into_parts();
    let bytes = axum::body::to_bytes(body, 64 * 1024)
        .await
        .unwrap_or_default();
    let text = String::from_utf8_lossy(&bytes).trim().to_string();
    let kind = match status {
        StatusCode::BAD_REQUEST => "malformed-request",
        StatusCode::NOT_FOUND => "not-found",
        StatusCode::METHOD_NOT_ALLOWED => "method-not-allowed",
        StatusCode::PAYLOAD_TOO_LARGE => "too-large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported-media-type",
        StatusCode::UNPROCESSABLE_ENTITY => "invalid-parameter",
        s if s.is_server_error() => "internal",
        _ => "error",
    };
    let detail = if text.is_empty() {
        status.canonical_reason().unwrap_or("error").to_string()
    } else {
        text
    };
    let mut out = Problem::new(status, kind, detail).into_response();
    for (name, value) in parts.headers.iter() {
        if name != header::CONTENT_TYPE && name != header::CONTENT_LENGTH {
            out.headers_mut().insert(name.clone(), value.clone());
        }
    }
    out
}

/// What a failed write says about the data folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StorageFault {
    /// No space left, quota exceeded, or the file-size limit reached (ENOSPC, EDQUOT, EFBIG):
    /// `507`, and the same request may succeed once space returns.
    Full,
    /// The folder cannot be written at all (EROFS, EACCES, EPERM) or is missing (ENOENT):
    /// `503` until an operator fixes it.
    Unavailable,
}

impl StorageFault {
    /// The fault an I/O error means, or `None` for any other failure (a bug, a bad disk).
    pub fn of_io(e: &std::io::Error) -> Option<StorageFault> {
        use std::io::ErrorKind::*;
        match e.kind() {
            StorageFull | QuotaExceeded | FileTooLarge => Some(StorageFault::Full),
            // NotConnected: a remote blob store that cannot be reached (super::blobs::s3).
            ReadOnlyFilesystem | PermissionDenied | NotFound | NotConnected => {
                Some(StorageFault::Unavailable)
            }
            _ => None,
        }
    }

    /// The fault a database error means (whichever backend runs; see
    /// [`super::db::fault`]), or `None` for any other failure.
    pub fn of_sqlx(e: &sqlx::Error) -> Option<StorageFault> {
        super::db::fault(e)
    }

    /// The problem `type` kind and HTTP status of this fault.
    pub fn kind_and_status(self) -> (&'static str, StatusCode) {
        match self {
            StorageFault::Full => ("insufficient-storage", StatusCode::INSUFFICIENT_STORAGE),
            StorageFault::Unavailable => ("storage-unavailable", StatusCode::SERVICE_UNAVAILABLE),
        }
    }

    fn problem(self, what: &str, cause: &dyn std::fmt::Display) -> Problem {
        tracing::warn!(error = %cause, fault = ?self, "{what} failed: the data folder cannot take the write");
        let (kind, status) = self.kind_and_status();
        let detail = match self {
            StorageFault::Full => "the server's data folder is out of space; try again later",
            StorageFault::Unavailable => {
                "the server's data folder cannot be written; try again later"
            }
        };
        Problem::new(status, kind, detail)
    }
}

impl From<sqlx::Error> for Problem {
    fn from(e: sqlx::Error) -> Problem {
        match StorageFault::of_sqlx(&e) {
            // A database server (PostgreSQL) that is full, down or unreachable, or a pool
            // without a free connection in time: not the data folder's fault.
            Some(f) if super::db::is_server_fault(&e) => {
                tracing::warn!(error = %e, fault = ?f, "database failed: it cannot take the request now");
                let (kind, status) = f.kind_and_status();
                let detail = match f {
                    StorageFault::Full => "the server's database is out of space; try again later",
                    StorageFault::Unavailable => {
                        "the server's database cannot take the request now; try again later"
                    }
                };
                Problem::new(status, kind, detail)
            }
            Some(f) => f.problem("database", &e),
            None => Problem::internal(format!("database: {e}")),
        }
    }
}

impl From<std::io::Error> for Problem {
    fn from(e: std::io::Error) -> Problem {
        match StorageFault::of_io(&e) {
            Some(f) => f.problem("storage", &e),
            None => Problem::internal(format!("storage: {e}")),
        }
    }
}
