//! The job queue's statements (issue 11, items 2 and 3), written once for both backends as
//! the rest of [`super::sql`]: the claim, the lease and its heartbeat, the writes a running
//! attempt makes (each fenced, see [`Fence`]), handing a job back, and the rescuer.
//!
//! A claim stamps the job with the claiming node (`lease_owner`) and the end of its lease
//! (`lease_expires_at`, unix milliseconds); `attempts` counts the claims. Every write of a
//! running attempt is conditioned on `state = 'running' AND attempts = <its attempt> AND
//! lease_owner = <its node>`: a write that matches no row means the attempt lost its lease
//! (the rescuer gave the job to the queue, another attempt has it now, or it was cancelled),
//! and the caller drops the attempt. On PostgreSQL claims take rows with
//! `FOR UPDATE SKIP LOCKED`, so workers on many nodes claim different jobs at once; on SQLite
//! the claim is one writing transaction, as before.

use sqlx::{ColumnIndex, Decode, Encode, Executor, IntoArguments, Type};

use super::sql::{Dialect, Sql};
use super::{now, ArtifactRow, Fence, JobRow};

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
    pub async fn claim_next(
        &self,
        node: &str,
        lease_ms: i64,
    ) -> Result<Option<JobRow>, sqlx::Error> {
        let mut tx = B::begin_locking(&self.pool).await?;
        let owner: Option<(String,)> = sqlx::query_as(
            "SELECT j.owner FROM jobs AS j LEFT JOIN owner_turns AS t ON t.owner = j.owner \
             WHERE j.state = 'queued' GROUP BY j.owner \
             ORDER BY MAX(t.last_claim) IS NOT NULL, MAX(t.last_claim), MIN(j.seq) LIMIT 1",
        )
        .fetch_optional(&mut *tx)
        .await?;
        let Some((owner,)) = owner else {
            return Ok(None);
        };
        let set = format!(
            "UPDATE jobs SET state = 'running', started_at = COALESCE(started_at, $1), attempts = attempts + 1, \
             version = version + 1, lease_owner = $2, lease_expires_at = {} + $3 ",
            B::NOW_MS
        );
        let mut job: Option<JobRow> = sqlx::query_as(&format!(
            "{set}WHERE id = (SELECT id FROM jobs WHERE state = 'queued' AND owner = $4 ORDER BY seq LIMIT 1{}) RETURNING *",
            B::SKIP_LOCKED
        ))
        .bind(now())
        .bind(node)
        .bind(lease_ms)
        .bind(&owner)
        .fetch_optional(&mut *tx)
        .await?;
        if job.is_none() && !B::SKIP_LOCKED.is_empty() {
            // Other nodes are claiming that owner's queued jobs right now: the oldest queued
            // job nobody holds.
            job = sqlx::query_as(&format!(
                "{set}WHERE id = (SELECT id FROM jobs WHERE state = 'queued' ORDER BY seq LIMIT 1{}) RETURNING *",
                B::SKIP_LOCKED
            ))
            .bind(now())
            .bind(node)
            .bind(lease_ms)
            .fetch_optional(&mut *tx)
            .await?;
        }
        if let Some(j) = &job {
            sqlx::query(
                "INSERT INTO owner_turns (owner, last_claim) VALUES ($1, (SELECT COALESCE(MAX(last_claim), 0) + 1 FROM owner_turns)) \
                 ON CONFLICT (owner) DO UPDATE SET last_claim = excluded.last_claim",
            )
            .bind(&j.owner)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(job)
    }

    pub async fn heartbeat(&self, f: &Fence, lease_ms: i64) -> Result<Option<bool>, sqlx::Error> {
        let row: Option<(i64,)> = sqlx::query_as(&format!(
            "UPDATE jobs SET lease_expires_at = {} + $1 \
             WHERE id = $2 AND state = 'running' AND attempts = $3 AND lease_owner = $4 RETURNING cancel_requested",
            B::NOW_MS
        ))
        .bind(lease_ms)
        .bind(&f.job)
        .bind(f.attempt)
        .bind(&f.node)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(|(c,)| c != 0))
    }

    pub async fn set_progress(&self, f: &Fence, progress: &str) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE jobs SET progress = $1, version = version + 1 \
             WHERE id = $2 AND state = 'running' AND attempts = $3 AND lease_owner = $4",
        )
        .bind(progress)
        .bind(&f.job)
        .bind(f.attempt)
        .bind(&f.node)
        .execute(&self.pool)
        .await?;
        Ok(B::rows_affected(&done) == 1)
    }

    pub async fn set_resumed(&self, f: &Fence, epoch: i64) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE jobs SET resumed_from_epoch = $1, version = version + 1 \
             WHERE id = $2 AND state = 'running' AND attempts = $3 AND lease_owner = $4",
        )
        .bind(epoch)
        .bind(&f.job)
        .bind(f.attempt)
        .bind(&f.node)
        .execute(&self.pool)
        .await?;
        Ok(B::rows_affected(&done) == 1)
    }

    pub async fn append_attempt_event(
        &self,
        f: &Fence,
        kind: &str,
        data: &str,
    ) -> Result<Option<i64>, sqlx::Error> {
        let insert = sqlx::query_as(
            "INSERT INTO job_events (job_id, seq, kind, data) \
             SELECT $1, (SELECT COALESCE(MAX(seq), 0) + 1 FROM job_events WHERE job_id = $1), $2, $3 \
             WHERE EXISTS (SELECT 1 FROM jobs WHERE id = $1 AND state = 'running' AND attempts = $4 AND lease_owner = $5) \
             RETURNING seq",
        )
        .bind(&f.job)
        .bind(kind)
        .bind(data)
        .bind(f.attempt)
        .bind(&f.node);
        // Its `MAX(seq) + 1` must be the job's next id, never another event's too; where
        // events are announced, the announcement commits with the row.
        let row: Option<(i64,)> = if B::STATEMENTS_EXCLUDE_WRITERS && B::NOTIFY_EVENT.is_none() {
            insert.fetch_optional(&self.pool).await?
        } else {
            let mut tx = B::begin_write(&self.pool).await?;
            let row = insert.fetch_optional(&mut *tx).await?;
            if let Some((seq,)) = row {
                Self::notify_event(&mut *tx, &f.job, seq).await?;
            }
            tx.commit().await?;
            row
        };
        Ok(row.map(|r| r.0))
    }

    pub async fn insert_attempt_artifact(
        &self,
        f: &Fence,
        a: &ArtifactRow,
    ) -> Result<bool, sqlx::Error> {
        let mut tx = B::begin_write(&self.pool).await?;
        // A new artifact changes the job's view (its artifact list): a new ETag.
        let done = sqlx::query(
            "UPDATE jobs SET version = version + 1 \
             WHERE id = $1 AND state = 'running' AND attempts = $2 AND lease_owner = $3",
        )
        .bind(&f.job)
        .bind(f.attempt)
        .bind(&f.node)
        .execute(&mut *tx)
        .await?;
        if B::rows_affected(&done) != 1 {
            return Ok(false);
        }
        Self::put_artifact(&mut *tx, &f.job, a).await?;
        tx.commit().await?;
        Ok(true)
    }

    /// Runs `work` while the attempt's row is locked and still the attempt's (the lease can
    /// neither be rescued nor taken meanwhile); `None` (and `work` not run) when it is not.
    pub async fn with_attempt_locked<T, W: std::future::Future<Output = T>>(
        &self,
        f: &Fence,
        work: impl FnOnce() -> W,
    ) -> Result<Option<T>, sqlx::Error> {
        let mut tx = B::begin_locking(&self.pool).await?;
        let held: Option<(i64,)> = sqlx::query_as(&format!(
            "SELECT attempts FROM jobs WHERE id = $1 AND state = 'running' AND attempts = $2 AND lease_owner = $3{}",
            B::FOR_UPDATE
        ))
        .bind(&f.job)
        .bind(f.attempt)
        .bind(&f.node)
        .fetch_optional(&mut *tx)
        .await?;
        if held.is_none() {
            return Ok(None);
        }
        let out = work().await;
        // Nothing was written in it: a commit that fails has released the lock all the same.
        let _ = tx.commit().await;
        Ok(Some(out))
    }

    pub async fn hand_back(&self, f: &Fence, event: &str) -> Result<Option<i64>, sqlx::Error> {
        let mut tx = B::begin_write(&self.pool).await?;
        let done = sqlx::query(
            "UPDATE jobs SET state = 'queued', lease_owner = NULL, lease_expires_at = NULL, version = version + 1 \
             WHERE id = $1 AND state = 'running' AND attempts = $2 AND lease_owner = $3",
        )
        .bind(&f.job)
        .bind(f.attempt)
        .bind(&f.node)
        .execute(&mut *tx)
        .await?;
        if B::rows_affected(&done) != 1 {
            return Ok(None);
        }
        let seq = Self::put_event(&mut *tx, &f.job, "state", event).await?;
        if let Some(notify) = B::NOTIFY_QUEUED {
            sqlx::query(notify).execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(Some(seq))
    }

    pub async fn requeue_at_start(
        &self,
        node: &str,
        event: &str,
    ) -> Result<Vec<(String, i64)>, sqlx::Error> {
        if B::SINGLE_NODE {
            // The only node there is was the previous process: all it ran was interrupted.
            return self.requeue("state = 'running'", None, event).await;
        }
        self.requeue(
            &format!(
                "state = 'running' AND (lease_expires_at IS NULL OR lease_expires_at < {} OR lease_owner = $1 OR {})",
                B::NOW_MS,
                B::LEASE_OWNER_GONE
            ),
            Some(node),
            event,
        )
        .await
    }

    pub async fn rescue_expired(&self, event: &str) -> Result<Vec<(String, i64)>, sqlx::Error> {
        if B::SINGLE_NODE {
            return Ok(Vec::new());
        }
        self.requeue(
            &format!(
                "state = 'running' AND (lease_expires_at IS NULL OR lease_expires_at < {} OR {})",
                B::NOW_MS,
                B::LEASE_OWNER_GONE
            ),
            None,
            event,
        )
        .await
    }

    /// Returns the running jobs `condition` picks (`$1`: `node`, when given) to the queue, each with `event` as its next `state` event, in one transaction;
    /// their ids and the events' ids. Rows another transaction holds locked (an attempt
    /// renaming its files into place) are left for the next round.
    async fn requeue(
        &self,
        condition: &str,
        node: Option<&str>,
        event: &str,
    ) -> Result<Vec<(String, i64)>, sqlx::Error> {
        let mut tx = B::begin_write(&self.pool).await?;
        let sql = format!(
            "UPDATE jobs SET state = 'queued', lease_owner = NULL, lease_expires_at = NULL, version = version + 1 \
             WHERE id IN (SELECT id FROM jobs WHERE {condition}{}) RETURNING id",
            B::SKIP_LOCKED
        );
        let mut q = sqlx::query_as(&sql);
        if let Some(node) = node {
            q = q.bind(node);
        }
        let ids: Vec<(String,)> = q.fetch_all(&mut *tx).await?;
        let mut out = Vec::with_capacity(ids.len());
        for (id,) in ids {
            let seq = Self::put_event(&mut *tx, &id, "state", event).await?;
            out.push((id, seq));
        }
        if !out.is_empty() {
            if let Some(notify) = B::NOTIFY_QUEUED {
                sqlx::query(notify).execute(&mut *tx).await?;
            }
        }
        tx.commit().await?;
        Ok(out)
    }
}
