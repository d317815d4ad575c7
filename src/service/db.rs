//! The SQLite database (through sqlx; schema in `migrations/`): clouds, jobs, their events
//! and artifacts, idempotency keys, webhook deliveries and their attempts, and each owner's
//! last turn at the workers (`owner_turns`). All SQL of the service lives here.
//!
//! Durability: WAL journal with `synchronous = FULL`, so a transaction that returned is on
//! disk; the HTTP layer answers only after its transaction returned.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{FromRow, SqlitePool};

pub fn now() -> String {
    time::OffsetDateTime::now_utc()
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_default()
}

#[derive(Debug, Clone)]
pub struct Db {
    pool: SqlitePool,
}

#[derive(Debug, Clone, FromRow)]
pub struct CloudRow {
    pub id: String,
    /// [`super::auth::Owner`]: who uploaded it; nobody else sees it.
    pub owner: String,
    pub sha256: String,
    pub format: String,
    pub points: i64,
    pub bbox: String,
    pub bytes: i64,
    pub created_at: String,
    /// `points` (the file's vertices are the cloud) or `mesh` (its surface was sampled).
    pub source: String,
    /// For a mesh: faces, vertices, area, sampling and the file's SHA-256, as JSON.
    pub mesh: Option<String>,
}

#[derive(Debug, Clone, FromRow)]
pub struct JobRow {
    pub id: String,
    /// [`super::auth::Owner`]: who created it; nobody else sees it.
    pub owner: String,
    pub seq: i64,
    pub cloud_id: String,
    pub init_job_id: Option<String>,
    pub request: String,
    pub params: String,
    pub state: String,
    pub cancel_requested: i64,
    pub progress: Option<String>,
    pub error: Option<String>,
    pub result: Option<String>,
    pub attempts: i64,
    pub resumed_from_epoch: Option<i64>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub version: i64,
    /// Where its terminal state is POSTed (see [`super::webhooks`]); checked at creation.
    pub callback_url: Option<String>,
}

impl JobRow {
    pub fn is_finished(&self) -> bool {
        matches!(self.state.as_str(), "succeeded" | "failed" | "cancelled")
    }
}

#[derive(Debug, Clone, FromRow)]
pub struct EventRow {
    pub seq: i64,
    pub kind: String,
    pub data: String,
}

#[derive(Debug, Clone, FromRow)]
pub struct ArtifactRow {
    pub name: String,
    pub path: String,
    pub sha256: String,
    pub bytes: i64,
    pub content_type: String,
}

/// A row of `webhook_deliveries` (see `migrations/0005_webhook_deliveries.sql`); times are
/// unix milliseconds.
#[derive(Debug, Clone, FromRow)]
pub struct DeliveryRow {
    pub id: String,
    pub job_id: String,
    pub owner: String,
    pub url: String,
    pub event: String,
    pub body: String,
    pub state: String,
    pub created_at: i64,
    pub next_attempt_at: Option<i64>,
    pub lease_until: Option<i64>,
    pub attempts: i64,
    pub finished_at: Option<i64>,
}

/// A row of `webhook_attempts`.
#[derive(Debug, Clone, FromRow)]
pub struct AttemptRow {
    pub delivery_id: String,
    pub n: i64,
    pub started_at: i64,
    pub duration_ms: i64,
    pub status_code: Option<i64>,
    pub error: Option<String>,
}

/// How an attempt ends a delivery, or when the next one is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeliveryNext {
    Delivered,
    Failed,
    RetryAt(i64),
}

/// Unix milliseconds now.
pub fn now_ms() -> i64 {
    (time::OffsetDateTime::now_utc().unix_timestamp_nanos() / 1_000_000) as i64
}

/// What [`Db::insert_job`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobInsert {
    Inserted,
    /// `capacity` jobs are queued already: nothing inserted.
    QueueFull,
    /// The owner has its `max_queued_per_owner` jobs queued or running: nothing inserted.
    OwnerFull,
    /// The request no longer holds its idempotency key: nothing inserted.
    KeyLost,
}

/// What one owner stores ([`Db::owner_storage`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OwnerStorage {
    pub clouds: i64,
    /// The sum of its clouds' `bytes` (each upload's size; a blob shared with another owner
    /// counts for each).
    pub cloud_bytes: i64,
    /// The sum of its jobs' artifact rows' `bytes` (meshes, reports, snapshots).
    pub artifact_bytes: i64,
}

impl OwnerStorage {
    pub fn total(&self) -> i64 {
        self.cloud_bytes + self.artifact_bytes
    }
}

/// A row of `idempotency_keys` (see `migrations/0004_idempotency_keys.sql`).
#[derive(Debug, Clone, FromRow)]
pub struct KeyRow {
    pub owner: String,
    pub key: String,
    pub endpoint: String,
    pub state: String,
    pub holder: String,
    pub process: String,
    pub created_at: i64,
    pub fingerprint: Option<String>,
    pub status: Option<i64>,
    pub headers: Option<String>,
    pub body: Option<Vec<u8>>,
}

/// A request's claim of an idempotency key.
#[derive(Debug, Clone, Copy)]
pub struct KeyClaim<'a> {
    pub owner: &'a str,
    pub key: &'a str,
    pub endpoint: &'a str,
    pub holder: &'a str,
    pub process: &'a str,
    pub created_at: i64,
}

/// The answer recorded under an idempotency key by the request that holds it.
#[derive(Debug, Clone, Copy)]
pub struct KeyAnswer<'a> {
    pub owner: &'a str,
    pub key: &'a str,
    pub holder: &'a str,
    pub fingerprint: &'a str,
    pub status: i64,
    /// JSON `[[name, value], …]`.
    pub headers: &'a str,
    pub body: &'a [u8],
}

impl Db {
    /// Opens (creating if needed) the database and applies the migrations.
    pub async fn open(path: &Path) -> Result<Db, sqlx::Error> {
        let opts = SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            // SQLite silently falls back to read-only when the folder cannot be written at
            // that moment, and such a connection would stay in the pool, failing every
            // write after the folder is fine again (503s forever). So a new connection
            // must take a write lock or it is not kept, and every connection is replaced
            // after a while: a folder made writable again is written within that time.
            .max_lifetime(Duration::from_secs(15))
            .after_connect(|conn, _| {
                Box::pin(async move {
                    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
                    sqlx::query("ROLLBACK").execute(&mut *conn).await?;
                    Ok(())
                })
            })
            .connect_with(opts)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Db { pool })
    }

    pub async fn ping(&self) -> bool {
        sqlx::query("SELECT 1").execute(&self.pool).await.is_ok()
    }

    // ---- clouds ----

    pub async fn cloud(&self, id: &str) -> Result<Option<CloudRow>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM clouds WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    /// The owner's cloud with these bytes, if they uploaded them before.
    pub async fn cloud_by_sha(
        &self,
        owner: &str,
        sha: &str,
    ) -> Result<Option<CloudRow>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM clouds WHERE owner = ? AND sha256 = ?")
            .bind(owner)
            .bind(sha)
            .fetch_optional(&self.pool)
            .await
    }

    /// Whether any owner's cloud still uses the blob with this hash.
    pub async fn blob_in_use(&self, sha: &str) -> Result<bool, sqlx::Error> {
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM clouds WHERE sha256 = ?")
            .bind(sha)
            .fetch_one(&self.pool)
            .await?;
        Ok(n > 0)
    }

    /// Inserts a cloud unless its owner has one with the same hash; returns the row that is
    /// stored and whether it was created now.
    pub async fn insert_cloud(&self, row: &CloudRow) -> Result<(CloudRow, bool), sqlx::Error> {
        let done = sqlx::query("INSERT INTO clouds (id, owner, sha256, format, points, bbox, bytes, created_at, source, mesh) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (owner, sha256) DO NOTHING")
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
        Ok((stored, done.rows_affected() == 1))
    }

    /// Deletes a cloud unless an unfinished job uses it: `Ok(None)` when unknown,
    /// `Ok(Some(false))` when in use.
    pub async fn delete_cloud(&self, id: &str) -> Result<Option<bool>, sqlx::Error> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let exists: Option<(String,)> = sqlx::query_as("SELECT id FROM clouds WHERE id = ?")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        if exists.is_none() {
            return Ok(None);
        }
        let (busy,): (i64,) = sqlx::query_as(
            "SELECT COUNT(*) FROM jobs WHERE cloud_id = ? AND state IN ('queued', 'running')",
        )
        .bind(id)
        .fetch_one(&mut *tx)
        .await?;
        if busy > 0 {
            return Ok(Some(false));
        }
        sqlx::query("DELETE FROM clouds WHERE id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(Some(true))
    }

    // ---- jobs ----

    pub async fn job(&self, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn count_state(&self, state: &str) -> Result<i64, sqlx::Error> {
        let (n,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM jobs WHERE state = ?")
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

    /// Inserts a queued job with its first `state` event, unless its owner has `owner_limit`
    /// jobs queued or running, or `capacity` jobs are already queued (the owner's limit is
    /// checked first: it is the one the caller can do something about). One transaction, so
    /// the checks and the insert cannot race. With `key`, the
    /// answer is recorded under its idempotency key in the same transaction, so that a job
    /// exists exactly when its key's answer does; if the request no longer holds the key
    /// (another request took it over), nothing is inserted.
    pub async fn insert_job(
        &self,
        row: &JobRow,
        capacity: usize,
        owner_limit: Option<u64>,
        first_event: &str,
        key: Option<&KeyAnswer<'_>>,
    ) -> Result<JobInsert, sqlx::Error> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        if let Some(limit) = owner_limit {
            let (active,): (i64,) = sqlx::query_as(
                "SELECT COUNT(*) FROM jobs WHERE owner = ? AND state IN ('queued', 'running')",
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
            if !put_key_answer(&mut *tx, answer).await? {
                return Ok(JobInsert::KeyLost);
            }
        }
        sqlx::query(
            "INSERT INTO jobs (id, owner, seq, cloud_id, init_job_id, request, params, state, created_at, callback_url) \
             VALUES (?, ?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM jobs), ?, ?, ?, ?, 'queued', ?, ?)",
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
        sqlx::query("INSERT INTO job_events (job_id, seq, kind, data) VALUES (?, 1, 'state', ?)")
            .bind(&row.id)
            .bind(first_event)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(JobInsert::Inserted)
    }

    /// The owner's jobs, newest first; `before` is the `seq` cursor of the previous page.
    pub async fn list_jobs(
        &self,
        owner: &str,
        state: Option<&str>,
        before: Option<i64>,
        limit: i64,
    ) -> Result<Vec<JobRow>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM jobs WHERE owner = ?4 AND (?1 IS NULL OR state = ?1) AND (?2 IS NULL OR seq < ?2) ORDER BY seq DESC LIMIT ?3")
            .bind(state)
            .bind(before)
            .bind(limit)
            .bind(owner)
            .fetch_all(&self.pool)
            .await
    }

    /// Takes the next queued job and marks it running. Fair across owners: the turn goes to
    /// the owner with queued jobs whose last claim is oldest (one never served first; ties to
    /// the owner whose oldest queued job is oldest), and within that owner to its oldest
    /// queued job. The turn is read from and written to `owner_turns` in the claim's own
    /// transaction, so it is durable: a restart continues the rotation where it stood.
    pub async fn claim_next(&self) -> Result<Option<JobRow>, sqlx::Error> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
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
        let job: Option<JobRow> = sqlx::query_as(
            "UPDATE jobs SET state = 'running', started_at = COALESCE(started_at, ?), attempts = attempts + 1, version = version + 1 \
             WHERE id = (SELECT id FROM jobs WHERE state = 'queued' AND owner = ? ORDER BY seq LIMIT 1) RETURNING *",
        )
        .bind(now())
        .bind(&owner)
        .fetch_optional(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO owner_turns (owner, last_claim) VALUES (?1, (SELECT COALESCE(MAX(last_claim), 0) + 1 FROM owner_turns)) \
             ON CONFLICT (owner) DO UPDATE SET last_claim = excluded.last_claim",
        )
        .bind(&owner)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(job)
    }

    /// At start-up: every job left running by a crash goes back to the queue.
    pub async fn requeue_interrupted(&self) -> Result<Vec<String>, sqlx::Error> {
        let rows: Vec<(String,)> = sqlx::query_as("UPDATE jobs SET state = 'queued', version = version + 1 WHERE state = 'running' RETURNING id").fetch_all(&self.pool).await?;
        Ok(rows.into_iter().map(|r| r.0).collect())
    }

    pub async fn set_progress(&self, id: &str, progress: &str) -> Result<(), sqlx::Error> {
        sqlx::query("UPDATE jobs SET progress = ?, version = version + 1 WHERE id = ?")
            .bind(progress)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn set_resumed(&self, id: &str, epoch: i64) -> Result<(), sqlx::Error> {
        sqlx::query("UPDATE jobs SET resumed_from_epoch = ?, version = version + 1 WHERE id = ?")
            .bind(epoch)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// Moves a job to a new state (only from the states listed in `from`); returns whether it moved.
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
            "UPDATE jobs SET state = ?, error = COALESCE(?, error), result = COALESCE(?, result), finished_at = COALESCE(?, finished_at), version = version + 1 \
             WHERE id = ? AND state IN ({from_list})"
        );
        let done = sqlx::query(&sql)
            .bind(to)
            .bind(error)
            .bind(result)
            .bind(finished)
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(done.rows_affected() == 1)
    }

    pub async fn request_cancel(&self, id: &str) -> Result<(), sqlx::Error> {
        sqlx::query("UPDATE jobs SET cancel_requested = 1, version = version + 1 WHERE id = ?")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn delete_job(&self, id: &str) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "DELETE FROM jobs WHERE id = ? AND state IN ('succeeded', 'failed', 'cancelled')",
        )
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    /// Deletes up to `limit` finished jobs that finished before `before` (RFC 3339), with
    /// their events and artifact rows, in one statement (one transaction); returns their ids.
    /// A succeeded job whose weights a queued or running job starts from (`init_job_id`)
    /// stays until that job has finished.
    pub async fn prune_finished_jobs(
        &self,
        before: &str,
        limit: i64,
    ) -> Result<Vec<String>, sqlx::Error> {
        let rows: Vec<(String,)> = sqlx::query_as(
            "DELETE FROM jobs WHERE id IN ( \
                 SELECT id FROM jobs AS j \
                 WHERE j.state IN ('succeeded', 'failed', 'cancelled') \
                   AND julianday(COALESCE(j.finished_at, j.created_at)) < julianday(?1) \
                   AND NOT EXISTS (SELECT 1 FROM jobs AS n WHERE n.init_job_id = j.id AND n.state IN ('queued', 'running')) \
                 ORDER BY j.seq LIMIT ?2) \
             RETURNING id",
        )
        .bind(before)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.into_iter().map(|r| r.0).collect())
    }

    // ---- per-owner usage (see super::tenancy) ----

    /// The owner's jobs by state (only states it has jobs in).
    pub async fn owner_jobs_by_state(
        &self,
        owner: &str,
    ) -> Result<Vec<(String, i64)>, sqlx::Error> {
        sqlx::query_as("SELECT state, COUNT(*) FROM jobs WHERE owner = ? GROUP BY state")
            .bind(owner)
            .fetch_all(&self.pool)
            .await
    }

    /// What the owner stores: its clouds (how many, and their upload bytes) and the bytes of
    /// its jobs' listed artifacts.
    pub async fn owner_storage(&self, owner: &str) -> Result<OwnerStorage, sqlx::Error> {
        let (clouds, cloud_bytes): (i64, i64) =
            sqlx::query_as("SELECT COUNT(*), COALESCE(SUM(bytes), 0) FROM clouds WHERE owner = ?")
                .bind(owner)
                .fetch_one(&self.pool)
                .await?;
        let (artifact_bytes,): (i64,) = sqlx::query_as(
            "SELECT COALESCE(SUM(a.bytes), 0) FROM artifacts AS a JOIN jobs AS j ON j.id = a.job_id WHERE j.owner = ?",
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

    /// The progress of the owner's running jobs (JSON), for a `Retry-After` from their ETA.
    pub async fn owner_running_progress(&self, owner: &str) -> Result<Vec<String>, sqlx::Error> {
        let rows: Vec<(String,)> = sqlx::query_as(
            "SELECT progress FROM jobs WHERE owner = ? AND state = 'running' AND progress IS NOT NULL",
        )
        .bind(owner)
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.into_iter().map(|r| r.0).collect())
    }

    // ---- idempotency keys (see super::idempotency) ----

    /// Claims a key that no row holds yet; `false` when one does.
    pub async fn claim_key(&self, c: &KeyClaim<'_>) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "INSERT INTO idempotency_keys (owner, key, endpoint, state, holder, process, created_at) \
             VALUES (?, ?, ?, 'in_progress', ?, ?, ?) ON CONFLICT (owner, key) DO NOTHING",
        )
        .bind(c.owner)
        .bind(c.key)
        .bind(c.endpoint)
        .bind(c.holder)
        .bind(c.process)
        .bind(c.created_at)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected() == 1)
    }

    pub async fn idempotency_key(
        &self,
        owner: &str,
        key: &str,
    ) -> Result<Option<KeyRow>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM idempotency_keys WHERE owner = ? AND key = ?")
            .bind(owner)
            .bind(key)
            .fetch_optional(&self.pool)
            .await
    }

    /// Claims a key whose row is abandoned or expired, if that row still has the holder
    /// `old_holder` (so that of two requests taking it over, one wins).
    pub async fn reclaim_key(
        &self,
        c: &KeyClaim<'_>,
        old_holder: &str,
    ) -> Result<bool, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE idempotency_keys SET endpoint = ?, state = 'in_progress', holder = ?, process = ?, created_at = ?, \
             fingerprint = NULL, status = NULL, headers = NULL, body = NULL \
             WHERE owner = ? AND key = ? AND holder = ?",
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
        Ok(done.rows_affected() == 1)
    }

    /// Records the answer under a key the request holds; `false` when it no longer does.
    pub async fn record_key(&self, answer: &KeyAnswer<'_>) -> Result<bool, sqlx::Error> {
        put_key_answer(&self.pool, answer).await
    }

    /// Gives up a key the request holds and has not answered under.
    pub async fn release_key(
        &self,
        owner: &str,
        key: &str,
        holder: &str,
    ) -> Result<(), sqlx::Error> {
        sqlx::query(
            "DELETE FROM idempotency_keys WHERE owner = ? AND key = ? AND holder = ? AND state = 'in_progress'",
        )
        .bind(owner)
        .bind(key)
        .bind(holder)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Deletes up to `limit` keys claimed at or before `before` (unix seconds); returns how
    /// many.
    pub async fn prune_keys(&self, before: i64, limit: i64) -> Result<u64, sqlx::Error> {
        let done = sqlx::query(
            "DELETE FROM idempotency_keys WHERE rowid IN \
             (SELECT rowid FROM idempotency_keys WHERE created_at <= ? ORDER BY created_at LIMIT ?)",
        )
        .bind(before)
        .bind(limit)
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected())
    }

    // ---- events ----

    /// Appends an event; returns its id (1, 2, … per job).
    pub async fn append_event(
        &self,
        job_id: &str,
        kind: &str,
        data: &str,
    ) -> Result<i64, sqlx::Error> {
        let (seq,): (i64,) = sqlx::query_as(
            "INSERT INTO job_events (job_id, seq, kind, data) VALUES (?1, (SELECT COALESCE(MAX(seq), 0) + 1 FROM job_events WHERE job_id = ?1), ?2, ?3) RETURNING seq",
        )
        .bind(job_id)
        .bind(kind)
        .bind(data)
        .fetch_one(&self.pool)
        .await?;
        Ok(seq)
    }

    pub async fn events_after(
        &self,
        job_id: &str,
        after: i64,
    ) -> Result<Vec<EventRow>, sqlx::Error> {
        sqlx::query_as(
            "SELECT seq, kind, data FROM job_events WHERE job_id = ? AND seq > ? ORDER BY seq",
        )
        .bind(job_id)
        .bind(after)
        .fetch_all(&self.pool)
        .await
    }

    // ---- artifacts ----

    pub async fn insert_artifact(&self, job_id: &str, a: &ArtifactRow) -> Result<(), sqlx::Error> {
        put_artifact(&self.pool, job_id, a).await?;
        // A new artifact changes the job's view (its artifact list): a new ETag.
        sqlx::query("UPDATE jobs SET version = version + 1 WHERE id = ?")
            .bind(job_id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn artifact(
        &self,
        job_id: &str,
        name: &str,
    ) -> Result<Option<ArtifactRow>, sqlx::Error> {
        sqlx::query_as("SELECT name, path, sha256, bytes, content_type FROM artifacts WHERE job_id = ? AND name = ?").bind(job_id).bind(name).fetch_optional(&self.pool).await
    }

    pub async fn artifacts(&self, job_id: &str) -> Result<Vec<ArtifactRow>, sqlx::Error> {
        sqlx::query_as("SELECT name, path, sha256, bytes, content_type FROM artifacts WHERE job_id = ? ORDER BY name").bind(job_id).fetch_all(&self.pool).await
    }

    // ---- the end of a job, and the start-up sweep ----

    /// Ends a job that is in state `from` (`running`, or `queued` for a cancel) in one
    /// transaction: its artifact rows, its new state and its terminal `state` event
    /// (`event`), so that a job is never finished without them; a job with a `callback_url`
    /// gets its webhook delivery in the same transaction, its body the job as
    /// `GET /v1/jobs/{id}` shows it now (so a crash after this cannot lose the webhook).
    /// Returns the event's id, or `None` when the job was no longer in `from`.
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
    ) -> Result<Option<i64>, sqlx::Error> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let done: Option<JobRow> = sqlx::query_as(
            "UPDATE jobs SET state = ?, error = COALESCE(?, error), result = COALESCE(?, result), finished_at = ?, version = version + 1 \
             WHERE id = ? AND state = ? RETURNING *",
        )
        .bind(to)
        .bind(error)
        .bind(result)
        .bind(now())
        .bind(id)
        .bind(from)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(job) = done else {
            return Ok(None);
        };
        for a in artifacts {
            put_artifact(&mut *tx, id, a).await?;
        }
        if let Some(url) = &job.callback_url {
            let listed: Vec<ArtifactRow> = sqlx::query_as("SELECT name, path, sha256, bytes, content_type FROM artifacts WHERE job_id = ? ORDER BY name")
                .bind(id)
                .fetch_all(&mut *tx)
                .await?;
            let body = super::api::job_json(&job, &listed).to_string();
            let created = now_ms();
            sqlx::query(
                "INSERT INTO webhook_deliveries (id, job_id, owner, url, event, body, state, created_at, next_attempt_at) \
                 VALUES (?, ?, ?, ?, ?, ?, 'pending', ?, ?)",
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
        let (seq,): (i64,) = sqlx::query_as(
            "INSERT INTO job_events (job_id, seq, kind, data) VALUES (?1, (SELECT COALESCE(MAX(seq), 0) + 1 FROM job_events WHERE job_id = ?1), 'state', ?2) RETURNING seq",
        )
        .bind(id)
        .bind(event)
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Some(seq))
    }

    // ---- webhook deliveries (see super::webhooks) ----

    /// Takes up to `limit` pending deliveries due at `now` that no attempt holds, and holds
    /// them until `lease_until` (an attempt a crash cut off is retried after that).
    pub async fn claim_due_deliveries(
        &self,
        now: i64,
        lease_until: i64,
        limit: i64,
    ) -> Result<Vec<DeliveryRow>, sqlx::Error> {
        sqlx::query_as(
            "UPDATE webhook_deliveries SET lease_until = ?2 WHERE id IN ( \
                 SELECT id FROM webhook_deliveries \
                 WHERE state = 'pending' AND next_attempt_at <= ?1 AND (lease_until IS NULL OR lease_until <= ?1) \
                 ORDER BY next_attempt_at LIMIT ?3) \
             RETURNING *",
        )
        .bind(now)
        .bind(lease_until)
        .bind(limit)
        .fetch_all(&self.pool)
        .await
    }

    /// At start-up: the leases of attempts a stopped process had in flight end now.
    pub async fn release_delivery_leases(&self) -> Result<u64, sqlx::Error> {
        let done = sqlx::query(
            "UPDATE webhook_deliveries SET lease_until = NULL WHERE lease_until IS NOT NULL",
        )
        .execute(&self.pool)
        .await?;
        Ok(done.rows_affected())
    }

    /// When the next pending delivery is due (or its lease ends), if any is pending.
    pub async fn next_delivery_due(&self) -> Result<Option<i64>, sqlx::Error> {
        let (t,): (Option<i64>,) = sqlx::query_as(
            "SELECT MIN(MAX(next_attempt_at, COALESCE(lease_until, 0))) FROM webhook_deliveries WHERE state = 'pending'",
        )
        .fetch_one(&self.pool)
        .await?;
        Ok(t)
    }

    /// Records an attempt and what follows from it, in one transaction.
    pub async fn record_attempt(
        &self,
        attempt: &AttemptRow,
        next: DeliveryNext,
    ) -> Result<(), sqlx::Error> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        sqlx::query("INSERT OR REPLACE INTO webhook_attempts (delivery_id, n, started_at, duration_ms, status_code, error) VALUES (?, ?, ?, ?, ?, ?)")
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
            "UPDATE webhook_deliveries SET state = ?, next_attempt_at = ?, finished_at = ?, lease_until = NULL, attempts = ? WHERE id = ?",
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

    /// A job's deliveries, oldest first, with their attempts in order.
    pub async fn deliveries(
        &self,
        job_id: &str,
    ) -> Result<Vec<(DeliveryRow, Vec<AttemptRow>)>, sqlx::Error> {
        let rows: Vec<DeliveryRow> = sqlx::query_as(
            "SELECT * FROM webhook_deliveries WHERE job_id = ? ORDER BY created_at, id",
        )
        .bind(job_id)
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::with_capacity(rows.len());
        for d in rows {
            let attempts =
                sqlx::query_as("SELECT * FROM webhook_attempts WHERE delivery_id = ? ORDER BY n")
                    .bind(&d.id)
                    .fetch_all(&self.pool)
                    .await?;
            out.push((d, attempts));
        }
        Ok(out)
    }

    /// The files the rows name: every cloud's SHA-256, and each job's state and artifact
    /// names (what [`super::store::Store::sweep`] keeps).
    pub async fn files_in_use(
        &self,
    ) -> Result<
        (
            std::collections::HashSet<String>,
            std::collections::HashMap<String, super::store::JobFiles>,
        ),
        sqlx::Error,
    > {
        let shas: Vec<(String,)> = sqlx::query_as("SELECT sha256 FROM clouds")
            .fetch_all(&self.pool)
            .await?;
        let states: Vec<(String, String)> = sqlx::query_as("SELECT id, state FROM jobs")
            .fetch_all(&self.pool)
            .await?;
        let names: Vec<(String, String)> = sqlx::query_as("SELECT job_id, name FROM artifacts")
            .fetch_all(&self.pool)
            .await?;
        let mut jobs: std::collections::HashMap<String, super::store::JobFiles> = states
            .into_iter()
            .map(|(id, state)| {
                (
                    id,
                    super::store::JobFiles {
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
}

/// The one statement that records an answer under an idempotency key, on the pool or inside
/// a transaction; `false` when the request no longer holds the key.
async fn put_key_answer<'e>(
    db: impl sqlx::SqliteExecutor<'e>,
    a: &KeyAnswer<'_>,
) -> Result<bool, sqlx::Error> {
    let done = sqlx::query(
        "UPDATE idempotency_keys SET state = 'done', fingerprint = ?, status = ?, headers = ?, body = ? \
         WHERE owner = ? AND key = ? AND holder = ? AND state = 'in_progress'",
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
    Ok(done.rows_affected() == 1)
}

/// The one statement that stores an artifact row, on the pool or inside a transaction.
async fn put_artifact<'e>(
    db: impl sqlx::SqliteExecutor<'e>,
    job_id: &str,
    a: &ArtifactRow,
) -> Result<(), sqlx::Error> {
    sqlx::query("INSERT OR REPLACE INTO artifacts (job_id, name, path, sha256, bytes, content_type) VALUES (?, ?, ?, ?, ?, ?)")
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A database written before access control (only `0001_init.sql` applied) opens with
    /// its clouds and jobs intact and owned by the anonymous owner, and then takes the same
    /// bytes from a second owner.
    #[tokio::test]
    async fn a_database_from_before_owners_migrates_and_its_rows_become_anonymous() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cssm.sqlite");
        let opts = SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))
            .unwrap()
            .create_if_missing(true);
        let pool = SqlitePool::connect_with(opts).await.unwrap();
        let mut first = sqlx::migrate!("./migrations");
        first.migrations = std::borrow::Cow::Owned(first.migrations[..1].to_vec());
        first.run(&pool).await.unwrap();
        sqlx::query("INSERT INTO clouds (id, sha256, format, points, bbox, bytes, created_at) VALUES ('c1', 'abc', 'ply', 4, '{}', 10, 't')")
            .execute(&pool)
            .await
            .unwrap();
        sqlx::query("INSERT INTO jobs (id, seq, cloud_id, request, params, state, created_at) VALUES ('j1', 1, 'c1', '{}', '{}', 'succeeded', 't')")
            .execute(&pool)
            .await
            .unwrap();
        pool.close().await;

        let db = Db::open(&path).await.unwrap();
        let c = db.cloud("c1").await.unwrap().unwrap();
        assert_eq!((c.owner.as_str(), c.sha256.as_str()), ("anonymous", "abc"));
        let j = db.job("j1").await.unwrap().unwrap();
        assert_eq!(j.owner, "anonymous");
        assert_eq!(
            db.list_jobs("anonymous", None, None, 10)
                .await
                .unwrap()
                .len(),
            1
        );
        assert!(db
            .list_jobs("someone", None, None, 10)
            .await
            .unwrap()
            .is_empty());
        let mut other = c.clone();
        other.id = "c2".into();
        other.owner = "someone".into();
        let (stored, new) = db.insert_cloud(&other).await.unwrap();
        assert!(new && stored.id == "c2");
        assert_eq!(
            db.cloud_by_sha("anonymous", "abc")
                .await
                .unwrap()
                .unwrap()
                .id,
            "c1"
        );
        assert_eq!(db.delete_cloud("c1").await.unwrap(), Some(true));
        assert!(
            db.blob_in_use("abc").await.unwrap(),
            "c2 still uses the blob"
        );
    }
}
