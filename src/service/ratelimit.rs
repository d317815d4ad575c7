//! The request rate of each owner on `/v1`: a token bucket per owner (`--rate-limit-per-s`,
//! `--rate-limit-burst`; off unless the rate is set). Every request takes one token; the
//! bucket holds at most `burst` tokens and refills at `rate` per second. A request that finds
//! no token answers `429` (type `rate-limited`, `limit: rate_limit_per_s`) with `Retry-After`,
//! before its handler runs (a refused upload's body is drained as for a `401`).
//!
//! Every `/v1` answer, refused or not, carries the fields of the IETF httpapi
//! ratelimit-headers draft in their structured-field form:
//!
//! ```text
//! RateLimit-Policy: "per-key";q=<burst>;w=<seconds to refill the whole bucket>
//! RateLimit: "per-key";r=<tokens left after this request>;t=<seconds>
//! ```
//!
//! where `t` is the seconds until the bucket is full again, and on a `429` the seconds until
//! the next request is allowed, the same point in time as `Retry-After` (the draft asks for
//! that). The buckets live in memory: a restart fills them. Requests without a valid key get
//! their `401` before this, and take no token. Without API keys there is one owner,
//! `anonymous`, so one bucket for all clients.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::Instant;

use axum::extract::{Request, State};
use axum::http::{HeaderName, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::auth::Owner;
use super::problem::Problem;
use super::AppState;

pub const RATELIMIT: HeaderName = HeaderName::from_static("ratelimit");
pub const RATELIMIT_POLICY: HeaderName = HeaderName::from_static("ratelimit-policy");

/// The policy's name in both fields.
const POLICY: &str = "per-key";

/// One owner's bucket: `tokens` as of `at` (seconds since the limiter started).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Bucket {
    tokens: f64,
    at: f64,
}

/// What one request found in its owner's bucket.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decision {
    pub allowed: bool,
    /// Whole tokens left after this request (the `r` of `RateLimit`).
    pub remaining: u64,
    /// Seconds until the bucket is full again; on a refusal, until the next request is
    /// allowed (the `t` of `RateLimit`, and `Retry-After` then).
    pub reset_s: u64,
}

/// The token bucket's rule: refill for the time since `b.at` (up to `burst`), then take one
/// token if there is one. `now` is in seconds; it never goes back (a `now` before `b.at` is
/// taken as `b.at`).
fn take(b: &mut Bucket, now: f64, rate: f64, burst: f64) -> Decision {
    let now = now.max(b.at);
    b.tokens = (b.tokens + (now - b.at) * rate).min(burst);
    b.at = now;
    // A hair of slack against rounding: 0.999999999 tokens after an exact refill is one.
    const EPS: f64 = 1e-9;
    if b.tokens + EPS >= 1.0 {
        b.tokens = (b.tokens - 1.0).max(0.0);
        Decision {
            allowed: true,
            remaining: (b.tokens + EPS).floor() as u64,
            reset_s: ((burst - b.tokens) / rate - EPS).ceil().max(0.0) as u64,
        }
    } else {
        Decision {
            allowed: false,
            remaining: 0,
            reset_s: ((1.0 - b.tokens) / rate - EPS).ceil().max(1.0) as u64,
        }
    }
}

/// The buckets of every owner that made a request since the start (owners are the
/// configured keys and `anonymous`, so the map stays small).
pub struct RateLimiter {
    rate: f64,
    burst: f64,
    /// The `RateLimit-Policy` value, the same on every answer.
    policy: String,
    started: Instant,
    buckets: Mutex<HashMap<String, Bucket>>,
}

impl RateLimiter {
    /// `None` when the rate is 0 (no rate limit).
    pub fn new(rate_per_s: f64, burst: u32) -> Option<RateLimiter> {
        (rate_per_s > 0.0).then(|| {
            let burst = f64::from(burst.max(1));
            let window = (burst / rate_per_s).ceil().max(1.0) as u64;
            RateLimiter {
                rate: rate_per_s,
                burst,
                policy: format!("\"{POLICY}\";q={};w={window}", burst as u64),
                started: Instant::now(),
                buckets: Mutex::new(HashMap::new()),
            }
        })
    }

    pub fn rate_per_s(&self) -> f64 {
        self.rate
    }

    pub fn burst(&self) -> u64 {
        self.burst as u64
    }

    /// Takes a token from `owner`'s bucket (a new owner starts with a full one).
    pub fn take(&self, owner: &str) -> Decision {
        let now = self.started.elapsed().as_secs_f64();
        let mut buckets = self.buckets.lock().expect("rate-limit buckets");
        let b = buckets.entry(owner.to_string()).or_insert(Bucket {
            tokens: self.burst,
            at: now,
        });
        take(b, now, self.rate, self.burst)
    }

    /// `RateLimit-Policy`: the burst as the quota, and the seconds an empty bucket takes to
    /// fill as the window.
    pub fn policy(&self) -> &str {
        &self.policy
    }

    /// `RateLimit` for one decision.
    pub fn state(d: &Decision) -> String {
        format!("\"{POLICY}\";r={};t={}", d.remaining, d.reset_s)
    }

    fn set_headers(&self, resp: &mut Response, d: &Decision) {
        for (name, value) in [
            (RATELIMIT_POLICY, self.policy.clone()),
            (RATELIMIT, RateLimiter::state(d)),
        ] {
            if let Ok(v) = HeaderValue::from_str(&value) {
                resp.headers_mut().insert(name, v);
            }
        }
    }
}

/// The middleware of `/v1`, inside the key check: takes a token for the caller's owner, or
/// answers `429`. The handler finds the [`Decision`] in the request's extensions
/// (`GET /v1/usage` shows it).
pub async fn limit(State(state): State<AppState>, mut req: Request, next: Next) -> Response {
    let Some(limiter) = state.rate.clone() else {
        return next.run(req).await;
    };
    let Some(owner) = req.extensions().get::<Owner>().cloned() else {
        // The key check runs first and always sets an owner; fail closed if it did not.
        return Problem::internal("the rate limit ran without an owner").into_response();
    };
    let d = limiter.take(&owner.0);
    if !d.allowed {
        super::limits::drain(req.into_body()).await;
        let mut p = Problem::new(
            StatusCode::TOO_MANY_REQUESTS,
            "rate-limited",
            format!(
                "this key may make {} requests at once and {} per second on average; retry after {} s",
                limiter.burst(),
                limiter.rate_per_s(),
                d.reset_s
            ),
        )
        .with_limit("rate_limit_per_s");
        p.retry_after_s = Some(d.reset_s);
        let mut resp = p.into_response();
        limiter.set_headers(&mut resp, &d);
        return resp;
    }
    req.extensions_mut().insert(d);
    let mut resp = next.run(req).await;
    limiter.set_headers(&mut resp, &d);
    resp
}

#[cfg(test)]
mod tests {
    use super::*;

    fn full(burst: f64) -> Bucket {
        Bucket {
            tokens: burst,
            at: 0.0,
        }
    }

    #[test]
    fn a_full_bucket_serves_its_burst_then_refuses_until_a_token_returns() {
        // 2 tokens per second, burst 3: three at once, the fourth waits half a second.
        let mut b = full(3.0);
        let got: Vec<_> = (0..4).map(|_| take(&mut b, 0.0, 2.0, 3.0)).collect();
        assert_eq!(
            got.iter()
                .map(|d| (d.allowed, d.remaining))
                .collect::<Vec<_>>(),
            [(true, 2), (true, 1), (true, 0), (false, 0)]
        );
        // Full again after 1.5 s (3 tokens at 2/s): after one taken, 0.5 s; after all, 1.5 s.
        assert_eq!(got[0].reset_s, 1);
        assert_eq!(got[2].reset_s, 2);
        // Refused: the next token is 0.5 s away, which Retry-After rounds up to 1 s.
        assert_eq!(got[3].reset_s, 1);
        // 0.49 s later still nothing; at 0.5 s one request passes, and only one.
        assert!(!take(&mut b, 0.49, 2.0, 3.0).allowed);
        assert!(take(&mut b, 0.5, 2.0, 3.0).allowed);
        assert!(!take(&mut b, 0.5, 2.0, 3.0).allowed);
        // A long pause refills to the burst, never beyond.
        let d = take(&mut b, 1000.0, 2.0, 3.0);
        assert_eq!((d.allowed, d.remaining), (true, 2));
    }

    #[test]
    fn a_slow_rate_gives_a_long_retry_after_and_the_clock_never_goes_back() {
        // One request per 1000 s: Retry-After is the whole 1000 s right after the burst.
        let mut b = full(1.0);
        assert!(take(&mut b, 10.0, 0.001, 1.0).allowed);
        let d = take(&mut b, 10.0, 0.001, 1.0);
        assert_eq!((d.allowed, d.reset_s), (false, 1000));
        let d = take(&mut b, 510.0, 0.001, 1.0);
        assert_eq!((d.allowed, d.reset_s), (false, 500));
        // A time before the last one is taken as the last one: no tokens from nowhere.
        let d = take(&mut b, 0.0, 0.001, 1.0);
        assert_eq!((d.allowed, d.reset_s), (false, 500));
        assert!(take(&mut b, 1010.0, 0.001, 1.0).allowed);
    }

    #[test]
    fn the_fields_are_the_drafts_structured_form() {
        let l = RateLimiter::new(0.5, 30).unwrap();
        assert_eq!(l.policy(), "\"per-key\";q=30;w=60");
        let d = l.take("a");
        assert_eq!(RateLimiter::state(&d), "\"per-key\";r=29;t=2");
        assert!(RateLimiter::new(0.0, 30).is_none());
        // Owners have their own buckets.
        let l = RateLimiter::new(0.001, 1).unwrap();
        assert!(l.take("a").allowed);
        assert!(!l.take("a").allowed);
        assert!(l.take("b").allowed);
    }
}
