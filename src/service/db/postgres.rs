//! The cluster mode's backend (issue 11): PostgreSQL at `--database-url
//! postgres://…`; schema in `migrations/postgres/` (the same tables, columns and constraints
//! as `migrations/sqlite/` after its last migration; integers are `BIGINT`, times the same
//! RFC 3339 text or unix numbers, the recorded answer's body `BYTEA`).
//!
//! Writing transactions take one transaction-scoped advisory lock ([`WRITER_LOCK`]) before
//! their first statement, so they run one at a time, exactly as SQLite's `BEGIN IMMEDIATE`
//! ones do: the counts, the `MAX + 1` sequence numbers and the fair-turn claim give the same
//! answers on both backends; the queue's claim alone takes rows `FOR UPDATE SKIP LOCKED`
//! (`queue.rs`), so workers on many nodes claim at once.
//!
//! Nodes hear each other through `NOTIFY`, sent on commit only: `cssm_queued` when a job is
//! queued, `cssm_events` with `<job id>:<seq>` for every stored job event. Each node has one
//! listening connection ([`listen`]), which is also its presence.

use std::str::FromStr;
use std::time::Duration;

use sqlx::postgres::{PgConnectOptions, PgDatabaseError, PgPoolOptions};
use sqlx::{Pool, Postgres};

use super::sql::{Dialect, Sql};
use super::{Channels, Hear, Heard};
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

impl Sql<Postgres> {
    /// [`super::Db::lock_cloud_blob`]: a transaction holding the advisory lock whose key is
    /// the first 8 bytes of SHA-256(`cssm-cloud-blob:` + address) (apart from
    /// [`WRITER_LOCK`], and the same on every node).
    pub async fn lock_cloud_blob(
        &self,
        address: &str,
    ) -> Result<sqlx::Transaction<'static, Postgres>, sqlx::Error> {
        use sha2::Digest;
        let digest = sha2::Sha256::digest(format!("cssm-cloud-blob:{address}"));
        let key = i64::from_be_bytes(digest[..8].try_into().expect("8 bytes"));
        let mut tx = self.pool.begin().await?;
        sqlx::query("SELECT pg_advisory_xact_lock($1)")
            .bind(key)
            .execute(&mut *tx)
            .await?;
        Ok(tx)
    }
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

    const NOTIFY_EVENT: Option<&'static str> = Some("SELECT pg_notify('cssm_events', $1)");
}

/// The channel `NOTIFY` wakes dispatchers on when a job is queued.
pub const QUEUED_CHANNEL: &str = "cssm_queued";

/// The channel every stored job event is announced on, as `<job id>:<seq>`
/// ([`Dialect::NOTIFY_EVENT`]).
pub const EVENTS_CHANNEL: &str = "cssm_events";

/// The node's presence on the database and its one listener: one connection named
/// `cssm-node/<node>` (what [`Dialect::LEASE_OWNER_GONE`] looks for) that `LISTEN`s on the
/// channels `channels` names ([`QUEUED_CHANNEL`] for a node that runs jobs,
/// [`EVENTS_CHANNEL`] for one that serves the API) and tells `hear` what it hears. A
/// connection that was lost is made again and listens again before `hear` gets
/// [`Heard::Reconnected`] (notifications sent meanwhile are lost: the listener re-reads
/// what they were about). Returns once the connection listens, so that the node is present
/// before it claims anything and hears every event stored after.
pub async fn listen(
    pool: &Pool<Postgres>,
    node: &str,
    channels: Channels,
    hear: Hear,
) -> Result<(), sqlx::Error> {
    let opts = (*pool.connect_options())
        .clone()
        .application_name(&format!("cssm-node/{node}"));
    let own = PgPoolOptions::new()
        .max_connections(1)
        .acquire_timeout(Duration::from_secs(5))
        .connect_lazy_with(opts);
    let names: Vec<&'static str> = [
        (channels.queued, QUEUED_CHANNEL),
        (channels.events, EVENTS_CHANNEL),
    ]
    .into_iter()
    .filter_map(|(on, name)| on.then_some(name))
    .collect();
    let mut listener = subscribe(&own, &names).await?;
    tokio::spawn(async move {
        loop {
            match listener.try_recv().await {
                Ok(Some(n)) => {
                    if let Some(heard) = heard(n.channel(), n.payload()) {
                        hear(heard);
                    }
                }
                Ok(None) => {
                    // sqlx made the connection again and listens again before it says so.
                    tracing::warn!("the database connection of LISTEN was lost; listening again");
                    hear(Heard::Reconnected);
                }
                Err(e) => {
                    tracing::warn!(error = %e, "LISTEN cannot reconnect yet; retrying");
                    // A new listener on the same (one-connection) pool: it listens again
                    // before the re-reads start, so nothing falls between them.
                    drop(listener);
                    listener = loop {
                        tokio::time::sleep(Duration::from_millis(500)).await;
                        match subscribe(&own, &names).await {
                            Ok(l) => break l,
                            Err(e) => {
                                tracing::warn!(error = %e, "LISTEN cannot reconnect yet; retrying")
                            }
                        }
                    };
                    hear(Heard::Reconnected);
                }
            }
        }
    });
    Ok(())
}

/// A listener on `own`'s connection, listening on `channels`.
async fn subscribe(
    own: &Pool<Postgres>,
    channels: &[&str],
) -> Result<sqlx::postgres::PgListener, sqlx::Error> {
    let mut listener = sqlx::postgres::PgListener::connect_with(own).await?;
    listener.listen_all(channels.iter().copied()).await?;
    Ok(listener)
}

/// What a notification on `channel` with `payload` says; `None` for one this node does not
/// know (a payload it cannot read).
fn heard<'a>(channel: &str, payload: &'a str) -> Option<Heard<'a>> {
    match channel {
        QUEUED_CHANNEL => Some(Heard::Queued),
        EVENTS_CHANNEL => {
            let (job, seq) = payload.rsplit_once(':')?;
            Some(Heard::Event {
                job,
                seq: seq.parse().ok()?,
            })
        }
        _ => None,
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notifications_name_the_job_and_the_event_id() {
        assert!(matches!(heard(QUEUED_CHANNEL, ""), Some(Heard::Queued)));
        match heard(EVENTS_CHANNEL, "4f2c-9a:17") {
            Some(Heard::Event { job, seq }) => assert_eq!((job, seq), ("4f2c-9a", 17)),
            _ => panic!("not an event"),
        }
        assert!(heard(EVENTS_CHANNEL, "no-seq").is_none());
        assert!(heard(EVENTS_CHANNEL, "job:x").is_none());
        assert!(heard("other", "a:1").is_none());
    }
}
