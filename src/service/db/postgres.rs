//! The cluster mode's backend (issue 11, in progress): PostgreSQL at `--database-url
//! postgres://…`; schema in `migrations/postgres/` (the same tables, columns and constraints
//! as `migrations/sqlite/` after its last migration; integers are `BIGINT`, times the same
//! RFC 3339 text or unix numbers, the recorded answer's body `BYTEA`).
//!
//! Writing transactions take one transaction-scoped advisory lock ([`WRITER_LOCK`]) before
//! their first statement, so they run one at a time, exactly as SQLite's `BEGIN IMMEDIATE`
//! ones do: the counts, the `MAX + 1` sequence numbers and the fair-turn claim give the same
//! answers on both backends. Many workers on one database (the item 3) will claim
//! with `FOR UPDATE SKIP LOCKED` and leases instead; this is the single-node queue on
//! PostgreSQL.

use std::str::FromStr;
use std::time::Duration;

use sqlx::postgres::{PgConnectOptions, PgDatabaseError, PgPoolOptions};
use sqlx::{Pool, Postgres};

use super::sql::{Dialect, Sql};
use crate::service::problem::StorageFault;

/// The advisory lock key of writing transactions (`cssm` and `write` in ASCII).
pub const WRITER_LOCK: i64 = 0x6373_736d_7772_6974;

/// Connects to the database `url` names and applies the migrations (sqlx holds an advisory
/// lock while it does, so nodes starting together migrate once).
pub async fn open(url: &str) -> Result<Sql<Postgres>, sqlx::Error> {
    let opts = PgConnectOptions::from_str(url)?.application_name("cssm");
    let pool = PgPoolOptions::new()
        .max_connections(8)
        // A request waits at most this for a connection (sqlx retries connecting meanwhile):
        // a database that went away answers 503 within it, not after sqlx's 30 s.
        .acquire_timeout(Duration::from_secs(5))
        .connect_with(opts)
        .await?;
    sqlx::migrate!("./migrations/postgres").run(&pool).await?;
    Ok(Sql::new(pool))
}

impl Dialect for Postgres {
    async fn begin_write(
        pool: &Pool<Postgres>,
    ) -> Result<sqlx::Transaction<'static, Postgres>, sqlx::Error> {
        let mut tx = pool.begin().await?;
        sqlx::query("SELECT pg_advisory_xact_lock($1)")
            .bind(WRITER_LOCK)
            .execute(&mut *tx)
            .await?;
        Ok(tx)
    }

    async fn ping(pool: &Pool<Postgres>) -> bool {
        // A standby (in recovery) answers but cannot take a write.
        sqlx::query_scalar::<_, bool>("SELECT NOT pg_is_in_recovery()")
            .fetch_one(pool)
            .await
            .unwrap_or(false)
    }

    const STATEMENTS_EXCLUDE_WRITERS: bool = false;

    fn rows_affected(done: &sqlx::postgres::PgQueryResult) -> u64 {
        done.rows_affected()
    }

    const PRUNE_FINISHED_JOBS: &'static str = "DELETE FROM jobs WHERE id IN ( \
             SELECT id FROM jobs AS j \
             WHERE j.state IN ('succeeded', 'failed', 'cancelled') \
               AND CAST(COALESCE(j.finished_at, j.created_at) AS timestamptz) < CAST($1 AS timestamptz) \
               AND NOT EXISTS (SELECT 1 FROM jobs AS n WHERE n.init_job_id = j.id AND n.state IN ('queued', 'running')) \
             ORDER BY j.seq LIMIT $2) \
         RETURNING id";

    async fn begin_locking(
        pool: &Pool<Postgres>,
    ) -> Result<sqlx::Transaction<'static, Postgres>, sqlx::Error> {
        pool.begin().await
    }

    const FOR_UPDATE: &'static str = " FOR UPDATE";

    const SKIP_LOCKED: &'static str = " FOR UPDATE SKIP LOCKED";

    const SINGLE_NODE: bool = false;

    // A node is there while its presence connection is (see `listen`); the server drops
    // the sessions of a process that died at once (its sockets close).
    const LEASE_OWNER_GONE: &'static str = "NOT EXISTS (SELECT 1 FROM pg_stat_activity AS a \
         WHERE a.application_name = 'cssm-node/' || jobs.lease_owner)";

    const NOW_MS: &'static str = "CAST(EXTRACT(EPOCH FROM clock_timestamp()) * 1000 AS BIGINT)";

    const NOTIFY_QUEUED: Option<&'static str> = Some("SELECT pg_notify('cssm_queued', '')");
}

/// The channel `NOTIFY` wakes dispatchers on when a job is queued.
pub const QUEUED_CHANNEL: &str = "cssm_queued";

/// The node's presence on the database and its wake-up: one connection named
/// `cssm-node/<node>` (what [`Dialect::LEASE_OWNER_GONE`] looks for) that `LISTEN`s on
/// [`QUEUED_CHANNEL`] and wakes `wake` on each notification, and after each reconnection
/// (notifications sent meanwhile are lost: the dispatcher re-reads the queue, as its polling
/// does anyway). Returns once the connection is up, so that the node is present before it
/// claims anything.
pub async fn listen(
    pool: &Pool<Postgres>,
    node: &str,
    wake: std::sync::Arc<tokio::sync::Notify>,
) -> Result<(), sqlx::Error> {
    let opts = (*pool.connect_options())
        .clone()
        .application_name(&format!("cssm-node/{node}"));
    let own = PgPoolOptions::new()
        .max_connections(1)
        .acquire_timeout(Duration::from_secs(5))
        .connect_lazy_with(opts);
    let mut listener = sqlx::postgres::PgListener::connect_with(&own).await?;
    listener.listen(QUEUED_CHANNEL).await?;
    tokio::spawn(async move {
        loop {
            match listener.try_recv().await {
                Ok(Some(_)) => wake.notify_one(),
                Ok(None) => {
                    tracing::warn!("the database connection of LISTEN was lost; reconnecting");
                    wake.notify_one();
                }
                Err(e) => {
                    tracing::warn!(error = %e, "LISTEN cannot reconnect yet; retrying");
                    tokio::time::sleep(Duration::from_millis(500)).await;
                }
            }
        }
    });
    Ok(())
}

/// What a PostgreSQL error (its SQLSTATE) means for the client: `53100` (disk full) is a
/// full disk; the other class 53 errors (out of memory, too many connections), class 08
/// (connection exceptions), the server shutting down or starting (`57P01`–`57P03`) and a
/// read-only transaction on a standby (`25006`) are a database that cannot take the write
/// now.
pub fn fault(e: &PgDatabaseError) -> Option<StorageFault> {
    let code = e.code();
    match code {
        "53100" => Some(StorageFault::Full),
        "57P01" | "57P02" | "57P03" | "25006" => Some(StorageFault::Unavailable),
        _ if code.starts_with("53") || code.starts_with("08") => Some(StorageFault::Unavailable),
        _ => None,
    }
}
