//! Which database a test's server runs on. [`crate::on_both_backends!`] turns an
//! `async fn NAME()` into two tests, `NAME::sqlite` and `NAME::postgres`, that run it with
//! the embedded default and with a fresh database on the process's PostgreSQL server
//! ([`super::postgres::shared`]).
//!
//! A data folder's database is chosen when a server first starts on it (inside the test's
//! backend) and kept for it: every later start on the same folder, and every look at its
//! rows ([`open_db`], [`execute`]), goes to the same database.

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

/// The `--database-url` for a server on `data`: `None` for SQLite in the folder; on
/// PostgreSQL the folder's database, created on its first start.
pub fn database_url(data: &Path) -> Option<String> {
    let mut dbs = databases().lock().unwrap();
    if let Some(url) = dbs.get(data) {
        return Some(url.clone());
    }
    match current() {
        Backend::Sqlite => None,
        Backend::Postgres => {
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
