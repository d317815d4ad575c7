//! Webhooks: a job created with a `callback_url` is POSTed to it, as `GET /v1/jobs/{id}`
//! shows it, when it reaches a terminal state (`succeeded`, `failed`, `cancelled`), signed the
//! Standard Webhooks way ([`sign`]) with its owner's secret.
//!
//! ```text
//! POST /v1/jobs {callback_url} ─check: URL, secret, ssrf─▶ jobs.callback_url
//! job ends ─▶ Db::finish_job: state + terminal event + webhook_deliveries row (one transaction)
//!          ─▶ deliver loop (tokio): due rows ─POST (timeout, no redirects, guarded DNS)─▶ receiver
//!                ◀── webhook_attempts row; delivered (2xx) │ failed (410, or 24 h over) │ retry later
//! GET /v1/jobs/{id}/deliveries ◀── the rows, owner-scoped like the job
//! ```
//!
//! What a caller may rely on:
//! - A delivery is stored in the transaction that records the job's terminal state, so a job
//!   that finished is never without its webhook, across kill -9 too; an attempt cut off by a
//!   crash is retried after its lease, or at once when its node starts again (on SQLite, the
//!   one node; on PostgreSQL, a node with the same `--node-id`: a node never ends another
//!   node's leases, whose attempts may be in flight).
//! - Every attempt of a delivery sends the same body and the same `webhook-id`; the
//!   `webhook-timestamp` and `webhook-signature` are those of the attempt.
//! - `2xx` is delivered. Anything else (another status, a time-out, a refused or unreachable
//!   address) is retried after `base · 2^(n−1)` (capped at [`MAX_DELAY`]) times a random factor
//!   in [0.75, 1.25], while the retry falls within [`RETRY_WINDOW`] of the delivery's creation;
//!   then the delivery is `failed`. `410 Gone` fails it at once (the receiver asked to stop).
//! - Callback hosts that resolve to internal addresses are refused at creation and at every
//!   attempt ([`ssrf`]) unless `--allow-private-callbacks`; redirects are not followed.

pub mod deliver;
pub mod sign;
pub mod ssrf;

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use axum::http::StatusCode;
use serde_json::{json, Value};
use tokio::sync::Notify;

use super::auth::Owner;
use super::db::{AttemptRow, Db, DeliveryRow};
use super::problem::Problem;
use sign::SigningKey;

/// Longest `callback_url`, in bytes.
pub const MAX_URL_BYTES: usize = 2048;
/// Retries stop this long after the delivery was stored.
pub const RETRY_WINDOW: Duration = Duration::from_secs(24 * 3600);
/// The longest wait between two attempts.
pub const MAX_DELAY: Duration = Duration::from_secs(3600);
/// Attempts in flight at once.
pub const CONCURRENCY: usize = 16;

/// The delivery settings (`cssm serve` flags).
#[derive(Debug, Clone)]
pub struct Settings {
    /// Per attempt: connect, send, and the receiver's status line.
    pub timeout: Duration,
    /// The first retry's delay; it doubles per attempt.
    pub retry_base: Duration,
    pub allow_private: bool,
    /// This node's id: the attempts it has in flight hold their rows in its name.
    pub node: String,
}

/// Webhook signing keys: the server's default (`--webhook-secret`) and per API key (owner).
#[derive(Debug, Clone, Default)]
pub struct Secrets {
    pub default: Option<SigningKey>,
    pub by_owner: HashMap<String, SigningKey>,
}

impl Secrets {
    /// The owner's own secret, else the default.
    pub fn of(&self, owner: &str) -> Option<&SigningKey> {
        self.by_owner.get(owner).or(self.default.as_ref())
    }
}

/// The webhook side of the service: creation checks, the delivery loop, the listing.
pub struct Webhooks {
    pub db: Db,
    pub settings: Settings,
    pub secrets: Secrets,
    /// Woken when a job has stored a delivery.
    pub wake: Arc<Notify>,
    client: reqwest::Client,
}

/// A `callback-url` problem (`422`, `field: callback_url`).
fn bad_url(kind: &str, detail: impl Into<String>) -> Problem {
    Problem::new(StatusCode::UNPROCESSABLE_ENTITY, kind, detail).with_field("callback_url")
}

impl Webhooks {
    pub fn new(
        db: Db,
        settings: Settings,
        secrets: Secrets,
        wake: Arc<Notify>,
    ) -> anyhow::Result<Webhooks> {
        let client = reqwest::Client::builder()
            .timeout(settings.timeout)
            .connect_timeout(settings.timeout)
            .redirect(reqwest::redirect::Policy::none())
            .no_proxy()
            .user_agent(concat!("cssm-webhooks/", env!("CARGO_PKG_VERSION")))
            .dns_resolver(Arc::new(ssrf::GuardedResolver {
                allow_private: settings.allow_private,
            }))
            .build()?;
        Ok(Webhooks {
            db,
            settings,
            secrets,
            wake,
            client,
        })
    }

    /// Checks a job's `callback_url` when the job is created: an absolute `http` or `https`
    /// URL of at most [`MAX_URL_BYTES`], without user name, password or fragment, whose host
    /// resolves, only to addresses [`ssrf`] allows; and a secret to sign with. Returns the URL
    /// as it will be called (normalized).
    pub async fn check_callback(&self, owner: &Owner, url: &str) -> Result<String, Problem> {
        if url.len() > MAX_URL_BYTES {
            return Err(bad_url(
                "callback-url",
                format!("callback_url is longer than {MAX_URL_BYTES} bytes"),
            ));
        }
        let parsed = reqwest::Url::parse(url).map_err(|e| {
            bad_url(
                "callback-url",
                format!("callback_url is not an absolute URL: {e}"),
            )
        })?;
        if !matches!(parsed.scheme(), "http" | "https") {
            return Err(bad_url(
                "callback-url",
                "callback_url must be an http:// or https:// URL",
            ));
        }
        if !parsed.username().is_empty() || parsed.password().is_some() {
            return Err(bad_url(
                "callback-url",
                "callback_url must not carry a user name or password; the webhook signature authenticates the sender",
            ));
        }
        if parsed.fragment().is_some() {
            return Err(bad_url(
                "callback-url",
                "callback_url must not have a #fragment (it is never sent)",
            ));
        }
        let Some(host) = parsed.host_str() else {
            return Err(bad_url("callback-url", "callback_url has no host"));
        };
        if self.secrets.of(&owner.0).is_none() {
            return Err(bad_url(
                "webhook-secret-missing",
                "this server has no webhook secret for your API key, so it cannot sign webhooks; the operator sets --webhook-secret (CSSM_WEBHOOK_SECRET) or a webhook_secret for the key in the keys file",
            ));
        }
        let port = parsed.port_or_known_default().unwrap_or(80);
        let addrs = ssrf::resolve(host, port).await.map_err(|e| {
            bad_url(
                "callback-url",
                format!("callback_url's host {host} does not resolve: {e}"),
            )
        })?;
        ssrf::check(host, &addrs, self.settings.allow_private).map_err(|r| {
            bad_url(
                "callback-url-forbidden",
                format!("callback_url refused: {r}; callbacks go to public addresses only (the operator may set --allow-private-callbacks)"),
            )
        })?;
        Ok(parsed.to_string())
    }

    /// Starts the delivery loop on the tokio runtime.
    pub fn spawn(self: &Arc<Self>) {
        tokio::spawn(deliver::run(self.clone()));
    }
}

/// RFC 3339 (UTC, milliseconds) of unix milliseconds.
fn rfc3339_ms(ms: i64) -> Value {
    time::OffsetDateTime::from_unix_timestamp_nanos(ms as i128 * 1_000_000)
        .ok()
        .and_then(|t| {
            t.format(&time::format_description::well_known::Rfc3339)
                .ok()
        })
        .map(Value::String)
        .unwrap_or(Value::Null)
}

/// One delivery as `GET /v1/jobs/{id}/deliveries` shows it.
pub fn delivery_json(d: &DeliveryRow, attempts: &[AttemptRow]) -> Value {
    json!({
        "id": d.id,
        "event": d.event,
        "url": d.url,
        "state": d.state,
        "created_at": rfc3339_ms(d.created_at),
        "next_attempt_at": d.next_attempt_at.filter(|_| d.state == "pending").map(rfc3339_ms),
        "finished_at": d.finished_at.map(rfc3339_ms),
        "attempts": attempts.iter().map(|a| json!({
            "n": a.n,
            "at": rfc3339_ms(a.started_at),
            "duration_ms": a.duration_ms,
            "status_code": a.status_code,
            "error": a.error,
        })).collect::<Vec<_>>(),
    })
}
