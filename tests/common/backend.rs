//! Which database and blob store a test's server runs on. [`crate::on_both_backends!`] turns
//! an `async fn NAME()` into two tests, `NAME::sqlite` and `NAME::postgres`, that run it with
//! the embedded default and with a fresh database on the process's PostgreSQL server
//! ([`super::postgres::shared`]); [`crate::on_all_backends!`] adds `NAME::postgres_s3`, the
//! cluster mode's whole set: PostgreSQL and a fresh prefix on the process's S3 server
//! ([`super::s3::shared`], moto).
//!
//! A data folder's database (and blob store) is chosen when a server first starts on it
//! (inside the test's backend) and kept for it: every later start on the same folder, and
//! every look at its rows ([`open_db`], [`execute`]), goes to the same database; [`share`]
//! gives another folder (another machine's) the same ones.

use std::collections::HashMap;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use cssm::service::db::{DatabaseUrl, Db};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// `<data-dir>/cssm.sqlite`, no `--database-url` (the default).
    Sqlite,
    /// A database of its own on the shared PostgreSQL server, `--database-url postgres://…`.
    Postgres,
    /// PostgreSQL as above and `--blob-store s3://…` on the shared S3 server.
    PostgresS3,
}

tokio::task_local! {
    static BACKEND: Backend;
}

/// Runs a test body with servers on `backend`.
pub async fn run<F: Future<Output = ()>>(backend: Backend, test: F) {
    BACKEND.scope(backend, test).await
}

/// The backend of the running test (SQLite outside [`run`]).
pub fn current() -> Backend {
    BACKEND.try_with(|b| *b).unwrap_or(Backend::Sqlite)
}

fn databases() -> &'static Mutex<HashMap<PathBuf, String>> {
    static DBS: std::sync::OnceLock<Mutex<HashMap<PathBuf, String>>> = std::sync::OnceLock::new();
    DBS.get_or_init(Default::default)
}

fn blob_stores() -> &'static Mutex<HashMap<PathBuf, String>> {
    static STORES: std::sync::OnceLock<Mutex<HashMap<PathBuf, String>>> =
        std::sync::OnceLock::new();
    STORES.get_or_init(Default::default)
}

/// The `--blob-store` for a server on `data` and its `AWS_*` variables: `None` for the data
/// folder; on [`Backend::PostgresS3`] a prefix of the folder's own, made on its first start.
pub fn blob_store(data: &Path) -> Option<(String, Vec<(String, String)>)> {
    let mut stores = blob_stores().lock().unwrap();
    if let Some(url) = stores.get(data) {
        return Some((url.clone(), super::s3::shared().env()));
    }
    match current() {
        Backend::Sqlite | Backend::Postgres => None,
        Backend::PostgresS3 => {
            let s3 = super::s3::shared();
            let url = s3.fresh_store();
            stores.insert(data.to_path_buf(), url.clone());
            Some((url, s3.env()))
        }
    }
}

/// Whether `data`'s blobs are on S3 (its data folder then holds none).
pub fn blobs_remote(data: &Path) -> bool {
    blob_stores().lock().unwrap().contains_key(data)
}

/// Makes a server on `other` use `data`'s database and blob store: another machine of the
/// same cluster, with a data folder of its own.
pub fn share(data: &Path, other: &Path) {
    let db = databases().lock().unwrap().get(data).cloned();
    if let Some(url) = db {
        databases().lock().unwrap().insert(other.to_path_buf(), url);
    }
    let store = blob_stores().lock().unwrap().get(data).cloned();
    if let Some(url) = store {
        blob_stores()
            .lock()
            .unwrap()
            .insert(other.to_path_buf(), url);
    }
}

/// The `--database-url` for a server on `data`: `None` for SQLite in the folder; on
/// PostgreSQL the folder's database, created on its first start.
pub fn database_url(data: &Path) -> Option<String> {
    let mut dbs = databases().lock().unwrap();
    if let Some(url) = dbs.get(data) {
        return Some(url.clone());
    }
    match current() {
        Backend::Sqlite => None,
        Backend::Postgres | Backend::PostgresS3 => {
            let url = super::postgres::shared().create_database();
            dbs.insert(data.to_path_buf(), url.clone());
            Some(url)
        }
    }
}

/// The database of the data folder `data` (a server may be running on it), through the
/// server's own code.
pub async fn open_db(data: &Path) -> Db {
    let known = databases().lock().unwrap().get(data).cloned();
    match known {
        Some(url) => Db::connect(&DatabaseUrl::Postgres(url)).await.unwrap(),
        None => Db::open(&data.join("cssm.sqlite")).await.unwrap(),
    }
}

/// Runs one SQL statement (no parameters) on the data folder's database: for what a test
/// must set that no request can (a job that finished days ago).
pub async fn execute(data: &Path, sql: &str) -> u64 {
    let known = databases().lock().unwrap().get(data).cloned();
    match known {
        Some(url) => {
            let pool = sqlx::PgPool::connect(&url).await.unwrap();
            let done = sqlx::query(sql).execute(&pool).await.unwrap();
            pool.close().await;
            done.rows_affected()
        }
        None => {
            let opts = sqlx::sqlite::SqliteConnectOptions::new()
                .filename(data.join("cssm.sqlite"))
                .busy_timeout(std::time::Duration::from_secs(10));
            let pool = sqlx::SqlitePool::connect_with(opts).await.unwrap();
            let done = sqlx::query(sql).execute(&pool).await.unwrap();
            pool.close().await;
            done.rows_affected()
        }
    }
}

/// Defines `NAME::sqlite` and `NAME::postgres` for each `async fn NAME()` given: the same
/// test against each backend (see the module's documentation).
#[macro_export]
macro_rules! on_both_backends {
    ($($name:ident),+ $(,)?) => {$(
        mod $name {
            #[tokio::test(flavor = "multi_thread")]
            async fn sqlite() {
                $crate::common::backend::run(
                    $crate::common::backend::Backend::Sqlite,
                    super::$name(),
                )
                .await
            }

            #[tokio::test(flavor = "multi_thread")]
            async fn postgres() {
                $crate::common::backend::run(
                    $crate::common::backend::Backend::Postgres,
                    super::$name(),
                )
                .await
            }
        }
    )+};
}

/// Like [`crate::on_both_backends!`], with a third test, `NAME::postgres_s3`: PostgreSQL and
/// the S3 blob store (see the module's documentation).
#[macro_export]
macro_rules! on_all_backends {
    ($($name:ident),+ $(,)?) => {$(
        mod $name {
            #[tokio::test(flavor = "multi_thread")]
            async fn sqlite() {
                $crate::common::backend::run(
                    $crate::common::backend::Backend::Sqlite,
                    super::$name(),
                )
                .await
            }

            #[tokio::test(flavor = "multi_thread")]
            async fn postgres() {
                $crate::common::backend::run(
                    $crate::common::backend::Backend::Postgres,
                    super::$name(),
                )
                .await
            }

            #[tokio::test(flavor = "multi_thread")]
            async fn postgres_s3() {
                $crate::common::backend::run(
                    $crate::common::backend::Backend::PostgresS3,
                    super::$name(),
                )
                .await
            }
        }
    )+};
}
