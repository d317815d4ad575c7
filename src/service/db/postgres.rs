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
