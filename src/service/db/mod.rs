//! The storage boundary: every row the service keeps (clouds, jobs, their events and
//! artifacts, idempotency keys, webhook deliveries and their attempts, each owner's last turn
//! at the workers in `owner_turns`), behind one handle, [`Db`], whichever database holds
//! them. All SQL of the service lives in this module.
//!
//! - [`sql`]: every statement and transaction, written once for both backends (sqlx, generic
//!   over the driver; placeholders `$1`, `$2`, … which both drivers take).
//! - [`sqlite`]: the embedded default, `<data-dir>/cssm.sqlite` (WAL, `synchronous = FULL`,
//!   so a transaction that returned is on disk); schema in `migrations/sqlite/`.
//! - [`postgres`]: `--database-url postgres://…`, the database of cluster mode (issue 11);
//!   schema in `migrations/postgres/`; the nodes' `LISTEN` / `NOTIFY`.
//!
//! - [`queue`]: the job queue: claims with leases, the heartbeat, the fenced writes of a
//!   running attempt ([`Fence`]), the rescuer.
//!
//! Callers (`api`, `jobs`, `idempotency`, `tenancy`, `retention`, `webhooks`) call
//! `db.method(…)` and never learn which backend runs; each backend applies its own migrations
//! when it is opened. The HTTP layer answers only after its transaction returned.

mod postgres;
mod queue;
mod sql;
mod sqlite;

use std::path::Path;

use sqlx::FromRow;

use sql::Sql;

pub fn now() -> String {
    time::OffsetDateTime::now_utc()
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_default()
}

/// Where the rows live: `--database-url` / `CSSM_DATABASE_URL`. Its `Debug` never shows a
/// PostgreSQL URL (it may carry a password).
#[derive(Clone, PartialEq, Eq)]
pub enum DatabaseUrl {
    /// `sqlite://PATH` (`sqlite:PATH`, and sqlx's `?mode=…` options, work too).
    Sqlite(String),
    /// `postgres://…` or `postgresql://…` (libpq's URL form, as sqlx reads it).
    Postgres(String),
}

impl std::str::FromStr for DatabaseUrl {
    type Err = String;
    fn from_str(s: &str) -> Result<DatabaseUrl, String> {
        let lower = s.trim().to_ascii_lowercase();
        if lower.starts_with("sqlite:") {
            Ok(DatabaseUrl::Sqlite(s.trim().to_string()))
        } else if lower.starts_with("postgres://") || lower.starts_with("postgresql://") {
            Ok(DatabaseUrl::Postgres(s.trim().to_string()))
        } else {
            Err("expected sqlite://PATH or postgres://USER@HOST:PORT/DATABASE".into())
        }
    }
}

impl std::fmt::Debug for DatabaseUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DatabaseUrl::Sqlite(url) => write!(f, "{url}"),
            DatabaseUrl::Postgres(_) => f.write_str("postgres://[redacted]"),
        }
    }
}

/// What a node's listener hears ([`Db::listen`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard<'a> {
    /// A job was queued (or returned to the queue).
    Queued,
    /// Event `seq` of `job` was stored, by any node (it names the row; the data is read
    /// from the table).
    Event { job: &'a str, seq: i64 },
    /// The listener lost its connection and listens again: what was announced meanwhile
    /// is not heard, so whatever depends on it reads the table again.
    Reconnected,
}

/// Who hears the listener: called on its task for each notification, so it must not
/// block (it may spawn).
pub type Hear = std::sync::Arc<dyn Fn(Heard<'_>) + Send + Sync>;

/// The channels a node listens on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Channels {
    /// Jobs queued (a node that runs jobs).
    pub queued: bool,
    /// Job events stored (a node that serves the API: its SSE followers).
    pub events: bool,
}

/// The handle on the database: cheap to clone (a pool inside), the same methods whichever
/// backend runs.
#[derive(Debug, Clone)]
pub struct Db(Backend);

#[derive(Debug, Clone)]
enum Backend {
    Sqlite(Sql<sqlx::Sqlite>),
    Postgres(Sql<sqlx::Postgres>),
}

/// See [`Db::lock_cloud_blob`]; ends with [`BlobLock::release`] (or, dropped, when its
/// connection rolls back).
pub struct BlobLock(Option<sqlx::Transaction<'static, sqlx::Postgres>>);

impl BlobLock {
    pub async fn release(self) -> Result<(), sqlx::Error> {
        match self.0 {
            Some(tx) => tx.commit().await,
            None => Ok(()),
        }
    }
}

/// Calls the same method of whichever backend runs.
macro_rules! on_backend {
    ($db:ident.$method:ident($($arg:expr),*)) => {
        match &$db.0 {
            Backend::Sqlite(s) => s.$method($($arg),*).await,
            Backend::Postgres(s) => s.$method($($arg),*).await,
        }
    };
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

/// A row of `webhook_deliveries` (see `migrations/sqlite/0005_webhook_deliveries.sql`); times are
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

/// The running attempt a write belongs to: the job, the attempt number its claim gave it
/// (`jobs.attempts`) and the node holding its lease. Every write of a running attempt is
/// fenced by it (see [`queue`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fence {
    pub job: String,
    pub attempt: i64,
    pub node: String,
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

/// A row of `idempotency_keys` (see `migrations/sqlite/0004_idempotency_keys.sql`).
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

/// A key no row can have: PostgreSQL's `text` cannot hold a NUL character (it refuses the
/// query), and no id or name the service makes contains one, so such a lookup (an id from a
/// path, `%00` in it) finds nothing, on either backend, without asking the database.
fn unstorable(s: &str) -> bool {
    s.contains('\0')
}

impl Db {
    /// Opens (creating if needed) the SQLite database at `path` and applies its migrations:
    /// the default, `<data-dir>/cssm.sqlite`.
    pub async fn open(path: &Path) -> Result<Db, sqlx::Error> {
        Ok(Db(Backend::Sqlite(sqlite::open_path(path).await?)))
    }

    /// Opens the database `url` names and applies that backend's migrations.
    pub async fn connect(url: &DatabaseUrl) -> Result<Db, sqlx::Error> {
        Ok(Db(match url {
            DatabaseUrl::Sqlite(url) => Backend::Sqlite(sqlite::open_url(url).await?),
            DatabaseUrl::Postgres(url) => Backend::Postgres(postgres::open(url).await?),
        }))
    }

    /// `sqlite` or `postgres`.
    pub fn backend(&self) -> &'static str {
        match &self.0 {
            Backend::Sqlite(_) => "sqlite",
            Backend::Postgres(_) => "postgres",
        }
    }

    /// Whether the database answers (within 5 s) and, for PostgreSQL, takes writes (a
    /// primary, not a standby in recovery).
    pub async fn ping(&self) -> bool {
        let ping = async { on_backend!(self.ping()) };
        tokio::time::timeout(std::time::Duration::from_secs(5), ping)
            .await
            .unwrap_or(false)
    }

    // ---- clouds ----

    pub async fn cloud(&self, id: &str) -> Result<Option<CloudRow>, sqlx::Error> {
        if unstorable(id) {
            return Ok(None);
        }
        on_backend!(self.cloud(id))
    }

    /// The owner's cloud with these bytes, if they uploaded them before.
    pub async fn cloud_by_sha(
        &self,
        owner: &str,
        sha: &str,
    ) -> Result<Option<CloudRow>, sqlx::Error> {
        on_backend!(self.cloud_by_sha(owner, sha))
    }

    /// Whether any owner's cloud still uses the blob with this hash.
    pub async fn blob_in_use(&self, sha: &str) -> Result<bool, sqlx::Error> {
        on_backend!(self.blob_in_use(sha))
    }

    /// The cluster-wide lock of one cloud blob (its content address), held until
    /// [`BlobLock::release`]: an upload holds it from putting the blob to inserting its row,
    /// a delete from removing the row to removing the blob, so that a delete on one node
    /// never removes the blob under a row another node is inserting. On SQLite (one node)
    /// the node's own clouds lock ([`super::blobs::Blobs::lock_clouds`]) is the whole lock and
    /// this holds nothing; on PostgreSQL it is a transaction-scoped advisory lock, on a
    /// connection of its own, taken after the node's lock (always in that order).
    pub async fn lock_cloud_blob(&self, address: &str) -> Result<BlobLock, sqlx::Error> {
        match &self.0 {
            Backend::Sqlite(_) => Ok(BlobLock(None)),
            Backend::Postgres(s) => Ok(BlobLock(Some(s.lock_cloud_blob(address).await?))),
        }
    }

    /// Inserts a cloud unless its owner has one with the same hash; returns the row that is
    /// stored and whether it was created now.
    pub async fn insert_cloud(&self, row: &CloudRow) -> Result<(CloudRow, bool), sqlx::Error> {
        on_backend!(self.insert_cloud(row))
    }

    /// Deletes a cloud unless an unfinished job uses it: `Ok(None)` when unknown,
    /// `Ok(Some(false))` when in use. One writing transaction (see [`sql`]), so no job can
    /// start using it between the check and the delete.
    pub async fn delete_cloud(&self, id: &str) -> Result<Option<bool>, sqlx::Error> {
        if unstorable(id) {
            return Ok(None);
        }
        on_backend!(self.delete_cloud(id))
    }

    // ---- jobs ----

    pub async fn job(&self, id: &str) -> Result<Option<JobRow>, sqlx::Error> {
        if unstorable(id) {
            return Ok(None);
        }
        on_backend!(self.job(id))
    }

    pub async fn count_state(&self, state: &str) -> Result<i64, sqlx::Error> {
        on_backend!(self.count_state(state))
    }

    pub async fn counts_by_state(&self) -> Result<Vec<(String, i64)>, sqlx::Error> {
        on_backend!(self.counts_by_state())
    }

    /// Inserts a queued job with its first `state` event, unless its owner has `owner_limit`
    /// jobs queued or running, or `capacity` jobs are already queued (the owner's limit is
    /// checked first: it is the one the caller can do something about). One writing
    /// transaction, so the checks and the insert cannot race. With `key`, the answer is
    /// recorded under its idempotency key in the same transaction, so that a job exists
    /// exactly when its key's answer does; if the request no longer holds the key (another
    /// request took it over), nothing is inserted.
    pub async fn insert_job(
        &self,
        row: &JobRow,
        capacity: usize,
        owner_limit: Option<u64>,
        first_event: &str,
        key: Option<&KeyAnswer<'_>>,
    ) -> Result<JobInsert, sqlx::Error> {
        on_backend!(self.insert_job(row, capacity, owner_limit, first_event, key))
    }

    /// The owner's jobs, newest first; `before` is the `seq` cursor of the previous page.
    pub async fn list_jobs(
        &self,
        owner: &str,
        state: Option<&str>,
        before: Option<i64>,
        limit: i64,
    ) -> Result<Vec<JobRow>, sqlx::Error> {
        on_backend!(self.list_jobs(owner, state, before, limit))
    }

    /// Takes the next queued job and marks it running, leased to `node` for `lease_ms` by
    /// the database's clock (its attempt is the row's `attempts`). Fair across owners: the turn goes to the owner
    /// with queued jobs whose last claim is oldest (one never served first; ties to the
    /// owner whose oldest queued job is oldest), and within that owner to its oldest queued
    /// job. The turn is read from and written to `owner_turns` in the claim's own
    /// transaction, so it is durable: a restart continues the rotation where it stood. On
    /// PostgreSQL the row is taken `FOR UPDATE SKIP LOCKED`: nodes claiming at once get
    /// different jobs (one whose owner's jobs are all being claimed takes the oldest other).
    pub async fn claim_next(
        &self,
        node: &str,
        lease_ms: i64,
    ) -> Result<Option<JobRow>, sqlx::Error> {
        on_backend!(self.claim_next(node, lease_ms))
    }

    /// At start-up: the jobs a stopped process left running go back to the queue, each with
    /// `event` as its `state` event (in the same transaction); their ids and events' ids.
    /// SQLite (one node): every running job. PostgreSQL: those whose lease ended, whose
    /// owner is gone (no session on the server) or is `node` itself (a restart with the same
    /// `--node-id`); other nodes' live leases stay theirs.
    pub async fn requeue_at_start(
        &self,
        node: &str,
        event: &str,
    ) -> Result<Vec<(String, i64)>, sqlx::Error> {
        on_backend!(self.requeue_at_start(node, event))
    }

    /// The rescuer, on any node, as often as it likes (idempotent: one statement picks): the
    /// running jobs whose lease ended, or whose owner's node is gone, go back to the queue
    /// with `event`. Nothing on SQLite, where the one node holds every lease while it runs.
    pub async fn rescue_expired(&self, event: &str) -> Result<Vec<(String, i64)>, sqlx::Error> {
        on_backend!(self.rescue_expired(event))
    }

    /// Extends the attempt's lease to `lease_ms` from now (the database's clock):
    /// `Some(cancel requested)` while it holds it, `None` once it has lost it.
    pub async fn heartbeat(&self, f: &Fence, lease_ms: i64) -> Result<Option<bool>, sqlx::Error> {
        on_backend!(self.heartbeat(f, lease_ms))
    }

    /// The attempt's progress; `false`: it no longer holds the job (nothing written).
    pub async fn set_progress(&self, f: &Fence, progress: &str) -> Result<bool, sqlx::Error> {
        on_backend!(self.set_progress(f, progress))
    }

    /// The epoch the attempt resumed from; `false`: it no longer holds the job.
    pub async fn set_resumed(&self, f: &Fence, epoch: i64) -> Result<bool, sqlx::Error> {
        on_backend!(self.set_resumed(f, epoch))
    }

    /// Appends an event of the attempt; `None`: it no longer holds the job (nothing
    /// appended).
    pub async fn append_attempt_event(
        &self,
        f: &Fence,
        kind: &str,
        data: &str,
    ) -> Result<Option<i64>, sqlx::Error> {
        on_backend!(self.append_attempt_event(f, kind, data))
    }

    /// Lists an artifact of the attempt (a snapshot); `false`: it no longer holds the job.
    pub async fn insert_attempt_artifact(
        &self,
        f: &Fence,
        a: &ArtifactRow,
    ) -> Result<bool, sqlx::Error> {
        on_backend!(self.insert_attempt_artifact(f, a))
    }

    /// Runs `work` (putting an attempt's blobs at their keys) while the attempt's row is
    /// locked and still its own, so that no rescue or later attempt comes in between;
    /// `None` (and `work` not run) when the attempt no longer holds the job.
    pub async fn with_attempt_locked<T, W: std::future::Future<Output = T>>(
        &self,
        f: &Fence,
        work: impl FnOnce() -> W,
    ) -> Result<Option<T>, sqlx::Error> {
        on_backend!(self.with_attempt_locked(f, work))
    }

    /// Gives the attempt's job back to the queue (a shutdown: it resumes from its
    /// checkpoint, on any node), its lease cleared, with `event`; `None` when the attempt no
    /// longer held it.
    pub async fn hand_back(&self, f: &Fence, event: &str) -> Result<Option<i64>, sqlx::Error> {
        on_backend!(self.hand_back(f, event))
    }

    /// Ends the attempt's job as [`Db::finish_job`] does from `running`, only while the
    /// attempt holds it; `None` when it does not (nothing written).
    pub async fn finish_attempt(
        &self,
        f: &Fence,
        to: &str,
        error: Option<&str>,
        result: Option<&str>,
        artifacts: &[ArtifactRow],
        event: &str,
    ) -> Result<Option<i64>, sqlx::Error> {
        let fence = Some((f.attempt, f.node.as_str()));
        on_backend!(self.finish_job(&f.job, "running", to, error, result, artifacts, event, fence))
    }

    /// Makes the node present on the database and starts its one listener, which tells
    /// `hear` when any node queues a job or stores a job event (the channels `channels`
    /// names; PostgreSQL: one `LISTEN` connection named after the node, see
    /// [`Db::rescue_expired`]); returns once it listens. Nothing on SQLite (one process: it
    /// wakes its own dispatcher and publishes its own events).
    pub async fn listen(
        &self,
        node: &str,
        channels: Channels,
        hear: Hear,
    ) -> Result<(), sqlx::Error> {
        match &self.0 {
            Backend::Sqlite(_) => Ok(()),
            Backend::Postgres(s) => postgres::listen(&s.pool, node, channels, hear).await,
        }
    }

    /// Whether only one node may use this database (SQLite).
    pub fn single_node(&self) -> bool {
        matches!(self.0, Backend::Sqlite(_))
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
        on_backend!(self.transition(id, from, to, error, result))
    }

    pub async fn request_cancel(&self, id: &str) -> Result<(), sqlx::Error> {
        on_backend!(self.request_cancel(id))
    }

    pub async fn delete_job(&self, id: &str) -> Result<bool, sqlx::Error> {
        if unstorable(id) {
            return Ok(false);
        }
        on_backend!(self.delete_job(id))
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
        on_backend!(self.prune_finished_jobs(before, limit))
    }

    // ---- per-owner usage (see super::tenancy) ----

    /// The owner's jobs by state (only states it has jobs in).
    pub async fn owner_jobs_by_state(
        &self,
        owner: &str,
    ) -> Result<Vec<(String, i64)>, sqlx::Error> {
        on_backend!(self.owner_jobs_by_state(owner))
    }

    /// What the owner stores: its clouds (how many, and their upload bytes) and the bytes of
    /// its jobs' listed artifacts.
    pub async fn owner_storage(&self, owner: &str) -> Result<OwnerStorage, sqlx::Error> {
        on_backend!(self.owner_storage(owner))
    }

    /// The progress of the owner's running jobs (JSON), for a `Retry-After` from their ETA.
    pub async fn owner_running_progress(&self, owner: &str) -> Result<Vec<String>, sqlx::Error> {
        on_backend!(self.owner_running_progress(owner))
    }

    // ---- idempotency keys (see super::idempotency) ----

    /// Claims a key that no row holds yet; `false` when one does.
    pub async fn claim_key(&self, c: &KeyClaim<'_>) -> Result<bool, sqlx::Error> {
        on_backend!(self.claim_key(c))
    }

    pub async fn idempotency_key(
        &self,
        owner: &str,
        key: &str,
    ) -> Result<Option<KeyRow>, sqlx::Error> {
        on_backend!(self.idempotency_key(owner, key))
    }

    /// Claims a key whose row is abandoned or expired, if that row still has the holder
    /// `old_holder` (so that of two requests taking it over, one wins).
    pub async fn reclaim_key(
        &self,
        c: &KeyClaim<'_>,
        old_holder: &str,
    ) -> Result<bool, sqlx::Error> {
        on_backend!(self.reclaim_key(c, old_holder))
    }

    /// Records the answer under a key the request holds; `false` when it no longer does.
    pub async fn record_key(&self, answer: &KeyAnswer<'_>) -> Result<bool, sqlx::Error> {
        on_backend!(self.record_key(answer))
    }

    /// Gives up a key the request holds and has not answered under.
    pub async fn release_key(
        &self,
        owner: &str,
        key: &str,
        holder: &str,
    ) -> Result<(), sqlx::Error> {
        on_backend!(self.release_key(owner, key, holder))
    }

    /// Deletes up to `limit` keys claimed at or before `before` (unix seconds); returns how
    /// many.
    pub async fn prune_keys(&self, before: i64, limit: i64) -> Result<u64, sqlx::Error> {
        on_backend!(self.prune_keys(before, limit))
    }

    // ---- events ----

    pub async fn events_after(
        &self,
        job_id: &str,
        after: i64,
    ) -> Result<Vec<EventRow>, sqlx::Error> {
        if unstorable(job_id) {
            return Ok(Vec::new());
        }
        on_backend!(self.events_after(job_id, after))
    }

    // ---- artifacts ----

    pub async fn artifact(
        &self,
        job_id: &str,
        name: &str,
    ) -> Result<Option<ArtifactRow>, sqlx::Error> {
        if unstorable(job_id) || unstorable(name) {
            return Ok(None);
        }
        on_backend!(self.artifact(job_id, name))
    }

    pub async fn artifacts(&self, job_id: &str) -> Result<Vec<ArtifactRow>, sqlx::Error> {
        if unstorable(job_id) {
            return Ok(Vec::new());
        }
        on_backend!(self.artifacts(job_id))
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
        on_backend!(self.finish_job(id, from, to, error, result, artifacts, event, None))
    }

    // ---- webhook deliveries (see super::webhooks) ----

    /// Takes up to `limit` pending deliveries due at `now` that no attempt holds, and holds
    /// them for `node` until `lease_until` (an attempt a crash cut off is retried after that).
    pub async fn claim_due_deliveries(
        &self,
        now: i64,
        lease_until: i64,
        limit: i64,
        node: &str,
    ) -> Result<Vec<DeliveryRow>, sqlx::Error> {
        on_backend!(self.claim_due_deliveries(now, lease_until, limit, node))
    }

    /// At start-up: the leases of attempts that a stopped process had in flight end now. On
    /// SQLite that process was this one's predecessor, so every lease ends; on a shared
    /// database only `node`'s (a node restarted with the same `--node-id`): other nodes'
    /// attempts may be in flight, and a stopped node's leases end by themselves.
    pub async fn release_delivery_leases(&self, node: &str) -> Result<u64, sqlx::Error> {
        on_backend!(self.release_delivery_leases(node))
    }

    /// When the next pending delivery is due (or its lease ends), if any is pending.
    pub async fn next_delivery_due(&self) -> Result<Option<i64>, sqlx::Error> {
        on_backend!(self.next_delivery_due())
    }

    /// Records an attempt and what follows from it, in one transaction.
    pub async fn record_attempt(
        &self,
        attempt: &AttemptRow,
        next: DeliveryNext,
    ) -> Result<(), sqlx::Error> {
        on_backend!(self.record_attempt(attempt, next))
    }

    /// A job's deliveries, oldest first, with their attempts in order.
    pub async fn deliveries(
        &self,
        job_id: &str,
    ) -> Result<Vec<(DeliveryRow, Vec<AttemptRow>)>, sqlx::Error> {
        if unstorable(job_id) {
            return Ok(Vec::new());
        }
        on_backend!(self.deliveries(job_id))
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
        on_backend!(self.files_in_use())
    }
}

/// What a database error means for the client when the database cannot take the write (a
/// full disk, a read-only or unreachable database), or `None` for any other failure.
pub fn fault(e: &sqlx::Error) -> Option<super::problem::StorageFault> {
    use super::problem::StorageFault;
    match e {
        sqlx::Error::Io(io) => StorageFault::of_io(io).or_else(|| connection_fault(io)),
        sqlx::Error::Database(db) => {
            if let Some(e) = db.try_downcast_ref::<sqlx::sqlite::SqliteError>() {
                sqlite::fault(e)
            } else if let Some(e) = db.try_downcast_ref::<sqlx::postgres::PgDatabaseError>() {
                postgres::fault(e)
            } else {
                None
            }
        }
        // The pool found no connection that works in time (a database that went away).
        sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed => Some(StorageFault::Unavailable),
        _ => None,
    }
}

/// Whether a [`fault`] is the database server's (PostgreSQL's errors, a connection that
/// failed, a pool without a free connection in time) rather than the data folder's.
pub fn is_server_fault(e: &sqlx::Error) -> bool {
    match e {
        sqlx::Error::Io(io) => connection_fault(io).is_some(),
        sqlx::Error::Database(db) => db
            .try_downcast_ref::<sqlx::postgres::PgDatabaseError>()
            .is_some(),
        sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed => true,
        _ => false,
    }
}

/// A connection to a database server that failed or broke (PostgreSQL restarting, a network
/// between): the database cannot take the write now.
fn connection_fault(e: &std::io::Error) -> Option<super::problem::StorageFault> {
    use std::io::ErrorKind::*;
    matches!(
        e.kind(),
        ConnectionRefused
            | ConnectionReset
            | ConnectionAborted
            | NotConnected
            | BrokenPipe
            | TimedOut
            | UnexpectedEof
            | HostUnreachable
            | NetworkUnreachable
            | NetworkDown
    )
    .then_some(super::problem::StorageFault::Unavailable)
}
