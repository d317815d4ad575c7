//! The embedded default backend: one SQLite file, `<data-dir>/cssm.sqlite` unless
//! `--database-url sqlite://…` names another; schema in `migrations/sqlite/`.
//!
//! Durability: WAL journal with `synchronous = FULL`, so a transaction that returned is on
//! disk. Writing transactions are `BEGIN IMMEDIATE`: they take SQLite's one write lock
//! before their first read.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteError, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{Pool, Sqlite};

use super::sql::{Dialect, Sql};
use crate::service::problem::StorageFault;

/// Opens (creating if needed) the database file at `path`.
pub async fn open_path(path: &Path) -> Result<Sql<Sqlite>, sqlx::Error> {
    open(SqliteConnectOptions::new().filename(path)).await
}

/// Opens (creating if needed) the database a `sqlite:` URL names.
pub async fn open_url(url: &str) -> Result<Sql<Sqlite>, sqlx::Error> {
    open(SqliteConnectOptions::from_str(url)?).await
}

async fn open(opts: SqliteConnectOptions) -> Result<Sql<Sqlite>, sqlx::Error> {
    let opts = opts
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
    sqlx::migrate!("./migrations/sqlite").run(&pool).await?;
    Ok(Sql::new(pool))
}

impl Dialect for Sqlite {
    async fn begin_write(
        pool: &Pool<Sqlite>,
    ) -> Result<sqlx::Transaction<'static, Sqlite>, sqlx::Error> {
        pool.begin_with("BEGIN IMMEDIATE").await
    }

    async fn ping(pool: &Pool<Sqlite>) -> bool {
        sqlx::query("SELECT 1").execute(pool).await.is_ok()
    }

    const STATEMENTS_EXCLUDE_WRITERS: bool = true;

    fn rows_affected(done: &sqlx::sqlite::SqliteQueryResult) -> u64 {
        done.rows_affected()
    }

    const PRUNE_FINISHED_JOBS: &'static str = "DELETE FROM jobs WHERE id IN ( \
             SELECT id FROM jobs AS j \
             WHERE j.state IN ('succeeded', 'failed', 'cancelled') \
               AND julianday(COALESCE(j.finished_at, j.created_at)) < julianday($1) \
               AND NOT EXISTS (SELECT 1 FROM jobs AS n WHERE n.init_job_id = j.id AND n.state IN ('queued', 'running')) \
             ORDER BY j.seq LIMIT $2) \
         RETURNING id";

    async fn begin_locking(
        pool: &Pool<Sqlite>,
    ) -> Result<sqlx::Transaction<'static, Sqlite>, sqlx::Error> {
        pool.begin_with("BEGIN IMMEDIATE").await
    }

    const FOR_UPDATE: &'static str = "";

    const SKIP_LOCKED: &'static str = "";

    const SINGLE_NODE: bool = true;

    const LEASE_OWNER_GONE: &'static str = "1 = 0";

    const NOW_MS: &'static str = "CAST((julianday('now') - 2440587.5) * 86400000.0 AS INTEGER)";

    const NOTIFY_QUEUED: Option<&'static str> = None;

    const NOTIFY_EVENT: Option<&'static str> = None;
}

/// `SQLITE_FULL` (13) is a full disk; `SQLITE_READONLY` (8) and `SQLITE_CANTOPEN` (14) an
/// unwritable folder. Extended codes keep the primary code in their low byte.
pub fn fault(e: &SqliteError) -> Option<StorageFault> {
    use sqlx::error::DatabaseError;
    let code: i64 = e.code()?.parse().ok()?;
    match code & 0xff {
        13 => Some(StorageFault::Full),
        8 | 14 => Some(StorageFault::Unavailable),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::super::Db;
    use super::*;
    use sqlx::SqlitePool;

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
        let mut first = sqlx::migrate!("./migrations/sqlite");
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

    /// The migrations existing databases have applied keep their bytes: sqlx stores each
    /// one's SHA-384 in `_sqlx_migrations` and refuses to start when a file no longer
    /// matches. These are the checksums of `0001`–`0006` as released; a schema change is a
    /// new file.
    #[test]
    fn the_applied_migrations_keep_their_checksums() {
        let released = [
            "60c0862584bb08a7ca9e764454c51f03e6d4ac0e6ae200561a217edebbb32e38b1ca0532971afa7fc0fa92b2bc89c89e",
            "56c7e39d5f9c08b97338c7d8a1cf6ef413df646ef443504a557fc711e8fb5f4f9a1c17a7338411255984870961c6195f",
            "33333d6e9acd7be49c93399769de39b848ff98a4481ba447b0e4c0d2f2050da3864ebe3f5e40db8376164f466f3df25a",
            "69b2500571f25e8258d6d89e43b7d65c0ca0a6a154d16f046a9aa4d79cfac049d2a631d8a3e5f57a4208982271ae374d",
            "f88fc4a0fa2d7cd05cd3349d6d20ca529be3ea1b740775c19866224649dcee7b2a79639465a7bc905e5879038c3810f1",
            "f61d9db738d2cb1dc6fec3957057eacd111b8d6d25a826deaca68515c198099d8499cbfef0f24004839b119f078f6e65",
        ];
        let m = sqlx::migrate!("./migrations/sqlite");
        let got: Vec<String> = m
            .migrations
            .iter()
            .map(|m| hex::encode(&*m.checksum))
            .collect();
        assert_eq!(got[..released.len()], released.map(String::from));
    }
}
