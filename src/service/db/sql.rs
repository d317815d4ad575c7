//! Every statement and transaction of the service, written once for both backends: generic
//! over sqlx's driver ([`Dialect`] is what a backend adds: how it opens a writing
//! transaction, how it pings, and the one statement whose SQL must differ). Placeholders are
//! `$1`, `$2`, … (PostgreSQL's form, which SQLite takes too); everything else is SQL both
//! understand (`RETURNING`, `ON CONFLICT … DO …`, row values in `IN`).
//!
//! Every transaction that reads before it writes (a count before an insert, a `MAX + 1`,
//! the claim) is a *writing transaction* ([`Dialect::begin_write`]): it excludes every other
//! writing transaction until it ends, as SQLite's `BEGIN IMMEDIATE` does (one writer at a
//! time), so the two backends give the same answers under concurrency. A single statement
//! that reads before it writes runs alone where the backend already serializes statements
//! (SQLite, exactly as before), and in a writing transaction elsewhere.

use std::collections::{HashMap, HashSet};
use std::future::Future;

use sqlx::{ColumnIndex, Database, Decode, Encode, Executor, IntoArguments, Pool, Type};

use super::{
    now, now_ms, ArtifactRow, AttemptRow, CloudRow, DeliveryNext, DeliveryRow, EventRow, JobInsert,
    JobRow, KeyAnswer, KeyClaim, KeyRow, OwnerStorage,
};
use crate::service::store::JobFiles;

/// What a backend brings to the shared SQL.
pub trait Dialect: Database {
    /// Starts a transaction that excludes every other writing transaction until it commits
    /// or rolls back (see the module's documentation).
    fn begin_write(
        pool: &Pool<Self>,
    ) -> impl Future<Output = Result<sqlx::Transaction<'static, Self>, sqlx::Error>> + Send;

    /// Whether the database answers and takes writes.
    fn ping(pool: &Pool<Self>) -> impl Future<Output = bool> + Send;

    /// Whether a single statement already excludes every other writer (SQLite: one write
    /// lock for the whole database). Then a statement that reads before it writes (a
    /// `MAX + 1`, a pick of due rows) runs alone, as it always did; otherwise (PostgreSQL)
    /// inside a writing transaction.
    const STATEMENTS_EXCLUDE_WRITERS: bool;

    /// Rows a statement changed.
    fn rows_affected(done: &Self::QueryResult) -> u64;

    /// [`Sql::prune_finished_jobs`]: deletes up to `$2` finished jobs whose end (or creation)
    /// is before `$1` (RFC 3339, compared as instants, not as text) and that no queued or
    /// running job starts from, oldest first; `RETURNING id`.
    const PRUNE_FINISHED_JOBS: &'static str;

    /// Starts a transaction whose rows are taken with [`Dialect::FOR_UPDATE`] /
    /// [`Dialect::SKIP_LOCKED`]: a plain one where the backend locks rows (PostgreSQL), a
    /// writing transaction where it has no row locks (SQLite: its one write lock).
    fn begin_locking(
        pool: &Pool<Self>,
    ) -> impl Future<Output = Result<sqlx::Transaction<'static, Self>, sqlx::Error>> + Send;

    /// ` FOR UPDATE` where the backend locks rows, else empty.
    const FOR_UPDATE: &'static str;

    /// ` FOR UPDATE SKIP LOCKED` where the backend locks rows, else empty.
    const SKIP_LOCKED: &'static str;

    /// Whether only one node (process) ever uses the database (SQLite: a file of one
    /// machine). Then a job found running at start-up was the previous process's, and no
    /// lease can end while its holder lives on.
    const SINGLE_NODE: bool;

    /// A condition on a `jobs` row (named `jobs`) that holds when its lease owner's node is
    /// gone (no session of it on the database server), `1 = 0` where the backend cannot
    /// tell.
    const LEASE_OWNER_GONE: &'static str;

    /// Now, in unix milliseconds, by the database's clock (leases are set and compared by
    /// one clock, whatever the nodes' clocks say).
    const NOW_MS: &'static str;

    /// A statement that wakes the other nodes' dispatchers when it commits (PostgreSQL's
    /// `NOTIFY`), or `None`.
    const NOTIFY_QUEUED: Option<&'static str>;

    /// A statement that tells every node's listener, when its transaction commits, that
    /// the event `$1` (`<job id>:<seq>`) is stored (PostgreSQL's `NOTIFY cssm_events`), or
    /// `None` where one process holds the database (it publishes its events itself).
    const NOTIFY_EVENT: Option<&'static str>;
}

/// The queries on one backend's pool.
#[derive(Debug)]
pub struct Sql<B: Database> {
    pub(super) pool: Pool<B>,
}

impl<B: Database> Clone for Sql<B> {
    fn clone(&self) -> Self {
        Sql {
            pool: self.pool.clone(),
        }
    }
}

impl<B: Database> Sql<B> {
    pub fn new(pool: Pool<B>) -> Sql<B> {
        Sql { pool }
    }
}

impl<B> Sql<B>
where
    B: Dialect,
    for<'c> &'c mut B::Connection: Executor<'c, Database = B>,
    for<'q> B::Arguments<'q>: IntoArguments<'q, B>,
    for<'r> &'r str: ColumnIndex<B::Row>,
    usize: ColumnIndex<B::Row>,
    for<'q> &'q str: Encode<'q, B>,
    for<'q> Option<&'q str>: Encode<'q, B>,
    for<'q> String: Encode<'q, B> + Decode<'q, B>,
    for<'q> Option<String>: Encode<'q, B>,
    for<'q> i64: Encode<'q, B> + Decode<'q, B>,
    for<'q> Option<i64>: Encode<'q, B>,
    for<'q> &'q [u8]: Encode<'q, B>,
    for<'q> Vec<u8>: Decode<'q, B>,
    str: Type<B>,
    String: Type<B>,
    i64: Type<B>,
    [u8]: Type<B>,
    Vec<u8>: Type<B>,
{
    pub async fn ping(&self) -> bool {
        B::ping(&self.pool).await
    }

    // ---- clouds ----

    pub async fn cloud(&self, id: &str) -> Result<Option<CloudRow>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM clouds WHERE id = $1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn cloud_by_sha(
        &self,
        owner: &str,
        sha: &str,
    ) -> Result<Option<CloudRow>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM clouds WHERE owner = $1 AND sha256 = $2")
            .bind(owner)
            .bind(sha)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn blob_in_use(&self, sha: &str) -> Result<bool, sqlx::Error> {
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM clouds WHERE sha256 = $1")
            .bind(sha)
            .fetch_one(&self.pool)
            .await?;
        Ok(n > 0)
    }

    pub async fn insert_cloud(&self, row: &CloudRow) -> Result<(CloudRow, bool), sqlx::Error> {
        let done = sqlx::query(
            "INSERT INTO clouds (id, owner, sha256, format, points, bbox, bytes, created_at, source, mesh) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10) ON CONFLICT (owner, sha256) DO NOTHING",
        )
        .bind(&row.id)
        .bind(&row.owner)
        .bind(&row.sha256)
        .bind(&row.format)
        .bind(row.points)
        .bind(&row.bbox)
        .bind(row.bytes)
        .bind(&row.created_at)
        .bind(&row.source)
        .bind(&row.mesh)
        .execute(&self.pool)
        .await?;
        let stored = self
            .cloud_by_sha(&row.owner, &row.sha256)
            .await?
            .ok_or(sqlx::Error::RowNotFound)?;
        Ok((stored, B::rows_affected(&done) == 1))
    }

    pub async fn delete_cloud(&self, id: &str) -> Result<Option<bool>, sqlx::Error> {
        let mut tx = B::begin_write(&self.pool).await?;
        let exists: Option<(String,)> = sqlx::query_as("SELECT id FROM clouds WHERE id = $1")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        if exists.is_none() {
            return Ok(None);
        }
        let (busy,): (i64,) = sqlx::query_as(
            "SELECT COUNT(*) FROM jobs WHERE cloud_id = $1 AND state IN ('queued', 'running')",
        )
        .bind(id)
        .fetch_one(&mut *tx)
        .await?;
        if busy > 0 {
            return Ok(Some(false));
        }
        sqlx::query("DELETE FROM clouds WHERE id = $1")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(Some(true))
    }

    // ---- jobs ----

    pub async fn job(&self, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM jobs WHERE id = $1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn count_state(&self, state: &str) -> Result<i64, sqlx::Error> {
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM jobs WHERE state = $1")
            .bind(state)
            .fetch_one(&self.pool)
            .await?;
        Ok(n)
    }

    pub async fn counts_by_state(&self) -> Result<Vec<(String, i64)>, sqlx::Error> {
        sqlx::query_as("SELECT state, COUNT(*) FROM jobs GROUP BY state")
            .fetch_all(&self.pool)
            .await
    }

    pub async fn insert_job(
        &self,
        row: &JobRow,
        capacity: usize,
        owner_limit: Option<u64>,
        first_event: &str,
        key: Option<&KeyAnswer<'_>>,
    ) -> Result<JobInsert, sqlx::Error> {
        let mut tx = B::begin_write(&self.pool).await?;
        if let Some(limit) = owner_limit {
            let (active,): (i64,) = sqlx::query_as(
                "SELECT COUNT(*) FROM jobs WHERE owner = $1 AND state IN ('queued', 'running')",
            )
            .bind(&row.owner)
            .fetch_one(&mut *tx)
            .await?;
            if active as u64 >= limit {
                return Ok(JobInsert::OwnerFull);
            }
        }
        let (queued,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM jobs WHERE state = 'queued'")
            .fetch_one(&mut *tx)
            .await?;
        if queued as usize >= capacity {
            return Ok(JobInsert::QueueFull);
        }
        if let Some(answer) = key {
            if !Self::put_key_answer(&mut *tx, answer).await? {
                return Ok(JobInsert::KeyLost);
            }
        }
        sqlx::query(
            "INSERT INTO jobs (id, owner, seq, cloud_id, init_job_id, request, params, state, created_at, callback_url) \
             VALUES ($1, $2, (SELECT COALESCE(MAX(seq), 0) + 1 FROM jobs), $3, $4, $5, $6, 'queued', $7, $8)",
        )
        .bind(&row.id)
        .bind(&row.owner)
        .bind(&row.cloud_id)
        .bind(&row.init_job_id)
        .bind(&row.request)
        .bind(&row.params)
        .bind(&row.created_at)
        .bind(&row.callback_url)
        .execute(&mut *tx)
        .await?;
        sqlx::query("INSERT INTO job_events (job_id, seq, kind, data) VALUES ($1, 1, 'state', $2)")
            .bind(&row.id)
            .bind(first_event)
            .execute(&mut *tx)
            .await?;
        Self::notify_event(&mut *tx, &row.id, 1).await?;
        if let Some(notify) = B::NOTIFY_QUEUED {
            sqlx::query(notify).execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(JobInsert::Inserted)
    }

    pub async fn list_jobs(
        &self,
        owner: &str,
        state: Option<&str>,
        before: Option<i64>,
        limit: i64,
    ) -> Result<Vec<JobRow>, sqlx::Error> {
        sqlx::query_as(
            "SELECT * FROM jobs WHERE owner = $4 AND ($1 IS NULL OR state = $1) AND ($2 IS NULL OR seq < $2) \
             ORDER BY seq DESC LIMIT $3",
        )
        .bind(state)
        .bind(before)
        .bind(limit)
        .bind(owner)
        .fetch_all(&self.pool)
        .await
    }

    pub async fn transition(
        &self,
        id: &str,
        from: &[&str],
        to: &str,
        error: Option<&str>,
        result: Option<&str>,
    ) -> Result<bool, sqlx::Error> {
        let finished = matches!(to, "succeeded" | "failed" | "cancelled").then(now);
        let from_list = from
            .iter()
            .map(|s| format!("'{s}'"))
            .collect::<Vec<_>>()
            .join(", ");
        let sql = format!(
            "UPDATE jobs SET state = $1, error = COALESCE($2, error), result = COALESCE($3, result), \
             finished_at = COALESCE($4, finished_at), version = version + 1 \
             WHERE id = $5 AND state IN ({from_list})"
        );
        let done = sqlx::query(&sql)
            .bind(to)
            .bind(error)
            .bind(result)
            .bind(finished)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(B::rows_affected(&done) == 1)
    }

    pub async fn request_cancel(&self, id: &str) -> Result<(), sqlx::Error> {
        sqlx::query("UPDATE jobs SET cancel_requested = 1, version = version + 1 WHERE id = $1")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn delete_job(&self, id: &str) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "DELETE FROM jobs WHERE id = $1 AND state IN ('succeeded', 'failed', 'cancelled')",
        )
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(B::rows_affected(&done) == 1)
    }

    pub async fn prune_finished_jobs(
        &self,
        before: &str,
        limit: i64,
    ) -> Result<Vec<String>, sqlx::Error> {
        // No job may start from one of these between the check and the delete.
        let prune = sqlx::query_as(B::PRUNE_FINISHED_JOBS)
            .bind(before)
            .bind(limit);
        let rows: Vec<(String,)> = if B::STATEMENTS_EXCLUDE_WRITERS {
            prune.fetch_all(&self.pool).await?
        } else {
            let mut tx = B::begin_write(&self.pool).await?;
            let rows = prune.fetch_all(&mut *tx).await?;
            tx.commit().await?;
            rows
        };
        Ok(rows.into_iter().map(|r| r.0).collect())
    }

    // ---- per-owner usage ----

    pub async fn owner_jobs_by_state(
        &self,
        owner: &str,
    ) -> Result<Vec<(String, i64)>, sqlx::Error> {
        sqlx::query_as("SELECT state, COUNT(*) FROM jobs WHERE owner = $1 GROUP BY state")
            .bind(owner)
            .fetch_all(&self.pool)
            .await
    }

    pub async fn owner_storage(&self, owner: &str) -> Result<OwnerStorage, sqlx::Error> {
        // PostgreSQL's SUM of BIGINT is NUMERIC: cast back (a no-op on SQLite).
        let (clouds, cloud_bytes): (i64, i64) = sqlx::query_as(
            "SELECT COUNT(*), CAST(COALESCE(SUM(bytes), 0) AS BIGINT) FROM clouds WHERE owner = $1",
        )
        .bind(owner)
        .fetch_one(&self.pool)
        .await?;
        let (artifact_bytes,): (i64,) = sqlx::query_as(
            "SELECT CAST(COALESCE(SUM(a.bytes), 0) AS BIGINT) FROM artifacts AS a JOIN jobs AS j ON j.id = a.job_id WHERE j.owner = $1",
        )
        .bind(owner)
        .fetch_one(&self.pool)
        .await?;
        Ok(OwnerStorage {
            clouds,
            cloud_bytes,
            artifact_bytes,
        })
    }

    pub async fn owner_running_progress(&self, owner: &str) -> Result<Vec<String>, sqlx::Error> {
        let rows: Vec<(String,)> = sqlx::query_as(
            "SELECT progress FROM jobs WHERE owner = $1 AND state = 'running' AND progress IS NOT NULL",
        )
        .bind(owner)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.into_iter().map(|r| r.0).collect())
    }

    // ---- idempotency keys ----

    pub async fn claim_key(&self, c: &KeyClaim<'_>) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "INSERT INTO idempotency_keys (owner, key, endpoint, state, holder, process, created_at) \
             VALUES ($1, $2, $3, 'in_progress', $4, $5, $6) ON CONFLICT (owner, key) DO NOTHING",
        )
        .bind(c.owner)
        .bind(c.key)
        .bind(c.endpoint)
        .bind(c.holder)
        .bind(c.process)
        .bind(c.created_at)
        .execute(&self.pool)
        .await?;
        Ok(B::rows_affected(&done) == 1)
    }

    pub async fn idempotency_key(
        &self,
        owner: &str,
        key: &str,
    ) -> Result<Option<KeyRow>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM idempotency_keys WHERE owner = $1 AND key = $2")
            .bind(owner)
            .bind(key)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn reclaim_key(
        &self,
        c: &KeyClaim<'_>,
        old_holder: &str,
    ) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE idempotency_keys SET endpoint = $1, state = 'in_progress', holder = $2, process = $3, created_at = $4, \
             fingerprint = NULL, status = NULL, headers = NULL, body = NULL \
             WHERE owner = $5 AND key = $6 AND holder = $7",
        )
        .bind(c.endpoint)
        .bind(c.holder)
        .bind(c.process)
        .bind(c.created_at)
        .bind(c.owner)
        .bind(c.key)
        .bind(old_holder)
        .execute(&self.pool)
        .await?;
        Ok(B::rows_affected(&done) == 1)
    }

    pub async fn record_key(&self, answer: &KeyAnswer<'_>) -> Result<bool, sqlx::Error> {
        Self::put_key_answer(&self.pool, answer).await
    }

    pub async fn release_key(
        &self,
        owner: &str,
        key: &str,
        holder: &str,
    ) -> Result<(), sqlx::Error> {
        sqlx::query(
            "DELETE FROM idempotency_keys WHERE owner = $1 AND key = $2 AND holder = $3 AND state = 'in_progress'",
        )
        .bind(owner)
        .bind(key)
        .bind(holder)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    pub async fn prune_keys(&self, before: i64, limit: i64) -> Result<u64, sqlx::Error> {
        let done = sqlx::query(
            "DELETE FROM idempotency_keys WHERE (owner, key) IN \
             (SELECT owner, key FROM idempotency_keys WHERE created_at <= $1 ORDER BY created_at LIMIT $2)",
        )
        .bind(before)
        .bind(limit)
        .execute(&self.pool)
        .await?;
        Ok(B::rows_affected(&done))
    }

    // ---- events ----

    pub async fn events_after(
        &self,
        job_id: &str,
        after: i64,
    ) -> Result<Vec<EventRow>, sqlx::Error> {
        sqlx::query_as(
            "SELECT seq, kind, data FROM job_events WHERE job_id = $1 AND seq > $2 ORDER BY seq",
        )
        .bind(job_id)
        .bind(after)
        .fetch_all(&self.pool)
        .await
    }

    // ---- artifacts ----

    pub async fn artifact(
        &self,
        job_id: &str,
        name: &str,
    ) -> Result<Option<ArtifactRow>, sqlx::Error> {
        sqlx::query_as(
            "SELECT name, path, sha256, bytes, content_type FROM artifacts WHERE job_id = $1 AND name = $2",
        )
        .bind(job_id)
        .bind(name)
        .fetch_optional(&self.pool)
        .await
    }

    pub async fn artifacts(&self, job_id: &str) -> Result<Vec<ArtifactRow>, sqlx::Error> {
        Self::artifacts_on(&self.pool, job_id).await
    }

    // ---- the end of a job, and the start-up sweep ----

    #[allow(clippy::too_many_arguments)]
    pub async fn finish_job(
        &self,
        id: &str,
        from: &str,
        to: &str,
        error: Option<&str>,
        result: Option<&str>,
        artifacts: &[ArtifactRow],
        event: &str,
        fence: Option<(i64, &str)>,
    ) -> Result<Option<i64>, sqlx::Error> {
        let mut tx = B::begin_write(&self.pool).await?;
        // With a fence, only the attempt that holds the lease may end the job.
        let done: Option<JobRow> = sqlx::query_as(
            "UPDATE jobs SET state = $1, error = COALESCE($2, error), result = COALESCE($3, result), finished_at = $4, version = version + 1, \
             lease_owner = NULL, lease_expires_at = NULL \
             WHERE id = $5 AND state = $6 AND ($7 IS NULL OR (attempts = $7 AND lease_owner = $8)) RETURNING *",
        )
        .bind(to)
        .bind(error)
        .bind(result)
        .bind(now())
        .bind(id)
        .bind(from)
        .bind(fence.map(|f| f.0))
        .bind(fence.map(|f| f.1))
        .fetch_optional(&mut *tx)
        .await?;
        let Some(job) = done else {
            return Ok(None);
        };
        for a in artifacts {
            Self::put_artifact(&mut *tx, id, a).await?;
        }
        if let Some(url) = &job.callback_url {
            let listed = Self::artifacts_on(&mut *tx, id).await?;
            let body = crate::service::api::job_json(&job, &listed).to_string();
            let created = now_ms();
            sqlx::query(
                "INSERT INTO webhook_deliveries (id, job_id, owner, url, event, body, state, created_at, next_attempt_at) \
                 VALUES ($1, $2, $3, $4, $5, $6, 'pending', $7, $8)",
            )
            .bind(format!("msg_{}", uuid::Uuid::now_v7().simple()))
            .bind(id)
            .bind(&job.owner)
            .bind(url)
            .bind(format!("job.{to}"))
            .bind(body)
            .bind(created)
            .bind(created)
            .execute(&mut *tx)
            .await?;
        }
        let seq = Self::put_event(&mut *tx, id, "state", event).await?;
        tx.commit().await?;
        Ok(Some(seq))
    }

    // ---- webhook deliveries ----

    pub async fn claim_due_deliveries(
        &self,
        now: i64,
        lease_until: i64,
        limit: i64,
        node: &str,
    ) -> Result<Vec<DeliveryRow>, sqlx::Error> {
        // The rows it picks are leased before anyone else picks.
        let claim = sqlx::query_as(
            "UPDATE webhook_deliveries SET lease_until = $2, lease_owner = $4 WHERE id IN ( \
                 SELECT id FROM webhook_deliveries \
                 WHERE state = 'pending' AND next_attempt_at <= $1 AND (lease_until IS NULL OR lease_until <= $1) \
                 ORDER BY next_attempt_at LIMIT $3) \
             RETURNING *",
        )
        .bind(now)
        .bind(lease_until)
        .bind(limit)
        .bind(node);
        if B::STATEMENTS_EXCLUDE_WRITERS {
            return claim.fetch_all(&self.pool).await;
        }
        let mut tx = B::begin_write(&self.pool).await?;
        let rows = claim.fetch_all(&mut *tx).await?;
        tx.commit().await?;
        Ok(rows)
    }

    pub async fn release_delivery_leases(&self, node: &str) -> Result<u64, sqlx::Error> {
        let release = "UPDATE webhook_deliveries SET lease_until = NULL, lease_owner = NULL";
        let done = if B::SINGLE_NODE {
            sqlx::query(&format!("{release} WHERE lease_until IS NOT NULL"))
                .execute(&self.pool)
                .await?
        } else {
            sqlx::query(&format!("{release} WHERE lease_owner = $1"))
                .bind(node)
                .execute(&self.pool)
                .await?
        };
        Ok(B::rows_affected(&done))
    }

    pub async fn next_delivery_due(&self) -> Result<Option<i64>, sqlx::Error> {
        // The later of the next attempt and the lease's end (SQLite's two-argument MAX is
        // PostgreSQL's GREATEST; neither has the other's, so the CASE).
        let (t,): (Option<i64>,) = sqlx::query_as(
            "SELECT MIN(CASE WHEN COALESCE(lease_until, 0) > next_attempt_at THEN lease_until ELSE next_attempt_at END) \
             FROM webhook_deliveries WHERE state = 'pending'",
        )
        .fetch_one(&self.pool)
        .await?;
        Ok(t)
    }

    pub async fn record_attempt(
        &self,
        attempt: &AttemptRow,
        next: DeliveryNext,
    ) -> Result<(), sqlx::Error> {
        let mut tx = B::begin_write(&self.pool).await?;
        sqlx::query(
            "INSERT INTO webhook_attempts (delivery_id, n, started_at, duration_ms, status_code, error) \
             VALUES ($1, $2, $3, $4, $5, $6) \
             ON CONFLICT (delivery_id, n) DO UPDATE SET started_at = excluded.started_at, \
             duration_ms = excluded.duration_ms, status_code = excluded.status_code, error = excluded.error",
        )
        .bind(&attempt.delivery_id)
        .bind(attempt.n)
        .bind(attempt.started_at)
        .bind(attempt.duration_ms)
        .bind(attempt.status_code)
        .bind(&attempt.error)
        .execute(&mut *tx)
        .await?;
        let (state, next_at, finished) = match next {
            DeliveryNext::Delivered => ("delivered", None, Some(now_ms())),
            DeliveryNext::Failed => ("failed", None, Some(now_ms())),
            DeliveryNext::RetryAt(t) => ("pending", Some(t), None),
        };
        sqlx::query(
            "UPDATE webhook_deliveries SET state = $1, next_attempt_at = $2, finished_at = $3, lease_until = NULL, lease_owner = NULL, attempts = $4 \
             WHERE id = $5",
        )
        .bind(state)
        .bind(next_at)
        .bind(finished)
        .bind(attempt.n)
        .bind(&attempt.delivery_id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    pub async fn deliveries(
        &self,
        job_id: &str,
    ) -> Result<Vec<(DeliveryRow, Vec<AttemptRow>)>, sqlx::Error> {
        let rows: Vec<DeliveryRow> = sqlx::query_as(
            "SELECT * FROM webhook_deliveries WHERE job_id = $1 ORDER BY created_at, id",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::with_capacity(rows.len());
        for d in rows {
            let attempts =
                sqlx::query_as("SELECT * FROM webhook_attempts WHERE delivery_id = $1 ORDER BY n")
                    .bind(&d.id)
                    .fetch_all(&self.pool)
                    .await?;
            out.push((d, attempts));
        }
        Ok(out)
    }

    pub async fn files_in_use(
        &self,
    ) -> Result<(HashSet<String>, HashMap<String, JobFiles>), sqlx::Error> {
        let shas: Vec<(String,)> = sqlx::query_as("SELECT sha256 FROM clouds")
            .fetch_all(&self.pool)
            .await?;
        let states: Vec<(String, String)> = sqlx::query_as("SELECT id, state FROM jobs")
            .fetch_all(&self.pool)
            .await?;
        let names: Vec<(String, String)> = sqlx::query_as("SELECT job_id, name FROM artifacts")
            .fetch_all(&self.pool)
            .await?;
        let mut jobs: HashMap<String, JobFiles> = states
            .into_iter()
            .map(|(id, state)| {
                (
                    id,
                    JobFiles {
                        state,
                        ..Default::default()
                    },
                )
            })
            .collect();
        for (job, name) in names {
            if let Some(j) = jobs.get_mut(&job) {
                j.artifacts.insert(name);
            }
        }
        Ok((shas.into_iter().map(|r| r.0).collect(), jobs))
    }

    // ---- statements shared by the pool and transactions ----

    /// Records an answer under an idempotency key; `false` when the request no longer holds
    /// the key.
    async fn put_key_answer<'e>(
        db: impl Executor<'e, Database = B>,
        a: &KeyAnswer<'_>,
    ) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE idempotency_keys SET state = 'done', fingerprint = $1, status = $2, headers = $3, body = $4 \
             WHERE owner = $5 AND key = $6 AND holder = $7 AND state = 'in_progress'",
        )
        .bind(a.fingerprint)
        .bind(a.status)
        .bind(a.headers)
        .bind(a.body)
        .bind(a.owner)
        .bind(a.key)
        .bind(a.holder)
        .execute(db)
        .await?;
        Ok(B::rows_affected(&done) == 1)
    }

    /// Stores (or replaces) an artifact row.
    pub(super) async fn put_artifact<'e>(
        db: impl Executor<'e, Database = B>,
        job_id: &str,
        a: &ArtifactRow,
    ) -> Result<(), sqlx::Error> {
        sqlx::query(
            "INSERT INTO artifacts (job_id, name, path, sha256, bytes, content_type) VALUES ($1, $2, $3, $4, $5, $6) \
             ON CONFLICT (job_id, name) DO UPDATE SET path = excluded.path, sha256 = excluded.sha256, \
             bytes = excluded.bytes, content_type = excluded.content_type",
        )
        .bind(job_id)
        .bind(&a.name)
        .bind(&a.path)
        .bind(&a.sha256)
        .bind(a.bytes)
        .bind(&a.content_type)
        .execute(db)
        .await?;
        Ok(())
    }

    /// A job's artifact rows by name.
    async fn artifacts_on<'e>(
        db: impl Executor<'e, Database = B>,
        job_id: &str,
    ) -> Result<Vec<ArtifactRow>, sqlx::Error> {
        sqlx::query_as(
            "SELECT name, path, sha256, bytes, content_type FROM artifacts WHERE job_id = $1 ORDER BY name",
        )
            .bind(job_id)
            .fetch_all(db)
            .await
    }

    /// Appends an event with the job's next id (inside a writing transaction, which
    /// announces it when it commits: [`Sql::notify_event`]); returns it.
    pub(super) async fn put_event(
        conn: &mut B::Connection,
        job_id: &str,
        kind: &str,
        data: &str,
    ) -> Result<i64, sqlx::Error> {
        let (seq,): (i64,) = sqlx::query_as(
            "INSERT INTO job_events (job_id, seq, kind, data) \
             VALUES ($1, (SELECT COALESCE(MAX(seq), 0) + 1 FROM job_events WHERE job_id = $1), $2, $3) RETURNING seq",
        )
        .bind(job_id)
        .bind(kind)
        .bind(data)
        .fetch_one(&mut *conn)
        .await?;
        Self::notify_event(conn, job_id, seq).await?;
        Ok(seq)
    }

    /// Announces event `seq` of `job_id` to every node's listener when the transaction on
    /// `conn` commits ([`Dialect::NOTIFY_EVENT`]; nothing on SQLite). The payload names the
    /// row, never its data: listeners read the row from the table.
    pub(super) async fn notify_event(
        conn: &mut B::Connection,
        job_id: &str,
        seq: i64,
    ) -> Result<(), sqlx::Error> {
        if let Some(notify) = B::NOTIFY_EVENT {
            sqlx::query(notify)
                .bind(format!("{job_id}:{seq}"))
                .execute(conn)
                .await?;
        }
        Ok(())
    }
}
