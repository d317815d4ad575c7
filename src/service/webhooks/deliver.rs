//! The delivery loop: a tokio task that takes due deliveries from the database, POSTs each
//! (at most [`super::CONCURRENCY`] at once), records the attempt and schedules the next one.
//! It sleeps until the next delivery is due, a job stores a new one, or a few seconds pass.

use std::sync::Arc;
use std::time::{Duration, Instant};

use rand::Rng;
use tokio::sync::Semaphore;

use super::{ssrf, Webhooks, MAX_DELAY, RETRY_WINDOW};
use crate::service::db::{now_ms, AttemptRow, DeliveryNext, DeliveryRow};

/// The longest sleep between two looks at the database.
const IDLE: Duration = Duration::from_secs(5);
/// Deliveries taken per look.
const BATCH: i64 = 32;

/// The delay before retry `n` (the wait after attempt `n`, n ≥ 1): `base · 2^(n−1)`, at most
/// [`MAX_DELAY`] (or `base` when that is longer), times `factor` (the jitter, in [0.75, 1.25]).
pub fn retry_delay(base: Duration, n: i64, factor: f64) -> Duration {
    let doublings = (n - 1).clamp(0, 30) as i32;
    let cap = MAX_DELAY.max(base).as_secs_f64();
    Duration::from_secs_f64((base.as_secs_f64() * 2f64.powi(doublings)).min(cap) * factor)
}

/// What follows attempt `n` of a delivery created at `created_at` (ms) that ended at `now`
/// (ms) with `status` (`None`: no answer).
pub fn next_step(
    status: Option<u16>,
    n: i64,
    created_at: i64,
    now: i64,
    base: Duration,
    factor: f64,
) -> DeliveryNext {
    match status {
        Some(s) if (200..300).contains(&s) => return DeliveryNext::Delivered,
        Some(410) => return DeliveryNext::Failed,
        _ => {}
    }
    let at = now + retry_delay(base, n, factor).as_millis() as i64;
    if at > created_at + RETRY_WINDOW.as_millis() as i64 {
        DeliveryNext::Failed
    } else {
        DeliveryNext::RetryAt(at)
    }
}

/// Runs forever.
pub async fn run(hooks: Arc<Webhooks>) {
    let slots = Arc::new(Semaphore::new(super::CONCURRENCY));
    // An attempt holds its row for its time-out and a margin; after a crash, the row is due
    // again when that has passed.
    let lease = hooks.settings.timeout + Duration::from_secs(30);
    // Leases an earlier process of this node left are void: its attempts died with it.
    if let Err(e) = hooks.db.release_delivery_leases(&hooks.settings.node).await {
        tracing::warn!(error = %e, "cannot release webhook delivery leases");
    }
    loop {
        let now = now_ms();
        let free = slots.available_permits() as i64;
        if free > 0 {
            match hooks
                .db
                .claim_due_deliveries(
                    now,
                    now + lease.as_millis() as i64,
                    free.min(BATCH),
                    &hooks.settings.node,
                )
                .await
            {
                Ok(due) => {
                    for d in due {
                        let permit = slots.clone().acquire_owned().await.expect("never closed");
                        let hooks = hooks.clone();
                        tokio::spawn(async move {
                            attempt(&hooks, d).await;
                            drop(permit);
                            hooks.wake.notify_one();
                        });
                    }
                }
                Err(e) => {
                    tracing::warn!(error = %e, "cannot read due webhook deliveries; trying again in a second");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    continue;
                }
            }
        }
        let wait = match hooks.db.next_delivery_due().await {
            Ok(Some(t)) => Duration::from_millis((t - now_ms()).max(0) as u64).min(IDLE),
            _ => IDLE,
        };
        if wait.is_zero() && slots.available_permits() == 0 {
            // Every slot is busy: a finished attempt wakes the loop.
            hooks.wake.notified().await;
        } else if !wait.is_zero() {
            let _ = tokio::time::timeout(wait, hooks.wake.notified()).await;
        } else {
            tokio::task::yield_now().await;
        }
    }
}

/// One attempt at a delivery, recorded with what follows from it.
async fn attempt(hooks: &Webhooks, d: DeliveryRow) {
    let n = d.attempts + 1;
    let started_at = now_ms();
    let clock = Instant::now();
    let outcome = post(hooks, &d).await;
    let duration_ms = clock.elapsed().as_millis() as i64;
    let (status, error) = match outcome {
        Ok(s) => (Some(s), None),
        Err(e) => (None, Some(e)),
    };
    let factor = rand::thread_rng().gen_range(0.75..=1.25);
    let next = next_step(
        status,
        n,
        d.created_at,
        now_ms(),
        hooks.settings.retry_base,
        factor,
    );
    tracing::info!(delivery = %d.id, job = %d.job_id, attempt = n, status = ?status, error = error.as_deref().unwrap_or(""), duration_ms, next = ?next, "webhook attempt");
    let row = AttemptRow {
        delivery_id: d.id.clone(),
        n,
        started_at,
        duration_ms,
        status_code: status.map(i64::from),
        error,
    };
    // The row stays leased if this fails; the lease's end makes it due again.
    if let Err(e) = hooks.db.record_attempt(&row, next).await {
        tracing::warn!(delivery = %d.id, error = %e, "cannot record a webhook attempt");
    }
}

/// POSTs the delivery's body; the receiver's status, or why there was none.
async fn post(hooks: &Webhooks, d: &DeliveryRow) -> Result<u16, String> {
    let key = hooks.secrets.of(&d.owner).ok_or_else(|| {
        "no webhook secret is configured for this job's API key any more; not sent".to_string()
    })?;
    let url = reqwest::Url::parse(&d.url).map_err(|e| format!("invalid URL: {e}"))?;
    // The guarded resolver checks names; an IP literal is not resolved, so check it here.
    if let Some(host) = url.host_str() {
        if let Ok(ip) = host.trim_matches(['[', ']']).parse::<std::net::IpAddr>() {
            let port = url.port_or_known_default().unwrap_or(80);
            ssrf::check(
                host,
                &[std::net::SocketAddr::new(ip, port)],
                hooks.settings.allow_private,
            )
            .map_err(|r| format!("refused: {r}"))?;
        }
    }
    let timestamp = time::OffsetDateTime::now_utc().unix_timestamp();
    let signature = key.sign(&d.id, timestamp, d.body.as_bytes());
    let sent = hooks
        .client
        .post(url)
        .header(reqwest::header::CONTENT_TYPE, "application/json")
        .header("webhook-id", &d.id)
        .header("webhook-timestamp", timestamp.to_string())
        .header("webhook-signature", signature)
        .body(d.body.clone())
        .send()
        .await;
    match sent {
        Ok(resp) => Ok(resp.status().as_u16()),
        Err(e) => Err(describe(&e, hooks.settings.timeout)),
    }
}

/// A failed request in words: a time-out, a refused address (the guarded resolver's
/// message), or the innermost cause.
fn describe(e: &reqwest::Error, timeout: Duration) -> String {
    if e.is_timeout() {
        return format!("timed out after {} s", timeout.as_secs_f64());
    }
    let mut source: Option<&dyn std::error::Error> = std::error::Error::source(e);
    let mut innermost = None;
    while let Some(s) = source {
        if let Some(r) = s.downcast_ref::<ssrf::Refused>() {
            return format!("refused: {r}");
        }
        innermost = Some(s);
        source = s.source();
    }
    let what = if e.is_connect() {
        "cannot connect"
    } else {
        "request failed"
    };
    match innermost {
        Some(s) => format!("{what}: {s}"),
        None => format!("{what}: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_double_from_the_base_up_to_the_cap_with_jitter() {
        let base = Duration::from_secs(30);
        let secs = |n, f| retry_delay(base, n, f).as_secs_f64();
        assert_eq!(secs(1, 1.0), 30.0);
        assert_eq!(secs(2, 1.0), 60.0);
        assert_eq!(secs(5, 1.0), 480.0);
        assert_eq!(secs(8, 1.0), 3600.0, "capped at an hour");
        assert_eq!(secs(60, 1.0), 3600.0);
        assert_eq!(secs(1, 0.75), 22.5);
        assert_eq!(secs(8, 1.25), 4500.0);
    }

    #[test]
    fn two_hundreds_deliver_gone_fails_and_retries_stop_after_a_day() {
        let base = Duration::from_secs(30);
        let t0 = 1_000_000;
        assert_eq!(
            next_step(Some(204), 1, t0, t0, base, 1.0),
            DeliveryNext::Delivered
        );
        assert_eq!(
            next_step(Some(410), 1, t0, t0, base, 1.0),
            DeliveryNext::Failed
        );
        assert_eq!(
            next_step(Some(500), 1, t0, t0, base, 1.0),
            DeliveryNext::RetryAt(t0 + 30_000)
        );
        assert_eq!(
            next_step(Some(302), 2, t0, t0, base, 1.0),
            DeliveryNext::RetryAt(t0 + 60_000)
        );
        assert_eq!(
            next_step(None, 3, t0, t0 + 5, base, 1.0),
            DeliveryNext::RetryAt(t0 + 5 + 120_000)
        );
        let day = RETRY_WINDOW.as_millis() as i64;
        assert_eq!(
            next_step(None, 30, t0, t0 + day - 1000, base, 1.0),
            DeliveryNext::Failed
        );
        // The whole schedule at 30 s: about 30 attempts within the day, then failed.
        let (mut now, mut n) = (t0, 1);
        while let DeliveryNext::RetryAt(t) = next_step(None, n, t0, now, base, 1.0) {
            now = t;
            n += 1;
        }
        assert!((25..=35).contains(&n), "{n} attempts");
        assert!(now <= t0 + day);
    }
}
