//! The cluster mode's real services, started the way its tests start them (issue 11,
//! item 8): PostgreSQL from Debian's package in a temporary folder on its own port
//! (`tests/common/postgres.rs`; `tools/postgres/ensure.sh` installs the package when it is
//! missing), and moto's S3-compatible server, pinned in `tools/s3/requirements.txt`, checked
//! for what the blob store will rely on (multipart uploads, ranged reads, `If-None-Match: *`
//! and `If-Match` writes). And `cssm serve --database-url` itself: which URLs it takes, and
//! what it answers while its PostgreSQL is down, and TLS to a PostgreSQL that takes nothing
//! else.

mod common;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::postgres::{free_port, Postgres};
use common::*;
use reqwest::StatusCode;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// moto's S3-compatible server on a free port, killed when dropped.
struct S3 {
    child: Child,
    port: u16,
}

impl S3 {
    fn start() -> S3 {
        let port = free_port();
        let child = Command::new(Path::new(ROOT).join("tools/s3/server.sh"))
            .arg(port.to_string())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start tools/s3/server.sh");
        let s3 = S3 { child, port };
        // The first start makes the virtual environment (pip): allow for it.
        let deadline = Instant::now() + Duration::from_secs(300);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(Instant::now() < deadline, "moto did not start on {port}");
            std::thread::sleep(Duration::from_millis(100));
        }
        s3
    }

    fn endpoint(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }
}

impl Drop for S3 {
    fn drop(&mut self) {
        // server.sh execs moto_server, so the child is the server itself.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn postgres_starts_in_a_temporary_folder_and_answers_sql() {
    let pg = Postgres::start();
    pg.psql("CREATE TABLE t (id bigint primary key, v text)");
    pg.psql("INSERT INTO t VALUES (1, 'a'), (2, 'b')");
    // The queue's claim: one row locked by one transaction is skipped by the next.
    assert_eq!(
        pg.psql(
            "SELECT count(*) FROM (SELECT id FROM t ORDER BY id FOR UPDATE SKIP LOCKED LIMIT 1) s"
        ),
        "1"
    );
}

#[test]
fn moto_does_multipart_ranged_reads_and_conditional_writes() {
    let s3 = S3::start();
    let out = Command::new(Path::new(ROOT).join("tools/s3/server.sh"))
        .args(["--check", &s3.endpoint()])
        .output()
        .expect("run the check");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `GET path`: status and JSON body.
async fn get(c: &reqwest::Client, s: &Server, path: &str) -> (StatusCode, serde_json::Value) {
    let (st, _, body) = send_json(c.get(s.url(path))).await;
    (st, body)
}

/// `cssm serve` on PostgreSQL (through `CSSM_DATABASE_URL`): `/readyz` checks that
/// database; while the database server is down, readiness says so and requests answer `503`
/// problems, never `500`s; once it is back, the same process serves and runs jobs again.
#[tokio::test(flavor = "multi_thread")]
async fn on_postgres_readyz_checks_the_database_and_while_it_is_down_requests_are_503() {
    let pg = Postgres::start();
    let dir = tempfile::tempdir().unwrap();
    let url = pg.url();
    let s = Server::start_env(
        dir.path(),
        &["--workers", "1"],
        &[("CSSM_DATABASE_URL", url.as_str())],
    );
    assert!(
        !dir.path().join("cssm.sqlite").exists(),
        "no SQLite file beside PostgreSQL"
    );
    let c = client();
    let (st, body) = get(&c, &s, "/readyz").await;
    assert_eq!(st, StatusCode::OK, "{body}");
    assert_eq!(body["database"], true, "{body}");
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(500, 1)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    let cloud = cloud["id"].as_str().unwrap().to_string();

    pg.pg_ctl_stop();
    // Each waits for a connection (the pool's 5 s) before it answers: all at once.
    let job = serde_json::json!({"cloud_id": cloud, "frequency": 2, "epochs": 1});
    let ((st, body), read, create, list) = tokio::join!(
        get(&c, &s, "/readyz"),
        send_json(c.get(s.url(&format!("/v1/clouds/{cloud}")))),
        send_json(c.post(s.url("/v1/jobs")).json(&job)),
        send_json(c.get(s.url("/v1/jobs"))),
    );
    assert_eq!(st, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(body["database"], false, "{body}");
    assert_eq!(body["storage"], true, "{body}");
    for (st, h, body) in [read, create, list] {
        assert_problem(st, &h, &body, StatusCode::SERVICE_UNAVAILABLE);
        assert_eq!(body["type"], "/problems/storage-unavailable", "{body}");
        assert!(
            body["detail"].as_str().unwrap().contains("database"),
            "{body}"
        );
    }

    pg.pg_ctl_start();
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (st, body) = get(&c, &s, "/readyz").await;
        if st == StatusCode::OK {
            break;
        }
        assert!(Instant::now() < deadline, "never ready again: {body}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let (st, body) = get(&c, &s, &format!("/v1/clouds/{cloud}")).await;
    assert_eq!(st, StatusCode::OK, "{body}");
    let id = queue_job(&c, &s, job).await;
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
}

/// `--database-url sqlite://PATH` puts the database there instead of the data folder.
#[tokio::test(flavor = "multi_thread")]
async fn a_sqlite_database_url_puts_the_database_there() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("elsewhere.sqlite");
    let data = dir.path().join("data");
    let url = format!("sqlite://{}", file.display());
    let s = Server::start(&data, &["--database-url", &url]);
    let c = client();
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(500, 2)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    assert!(file.exists());
    assert!(!data.join("cssm.sqlite").exists());
}

/// A database URL of another kind, or one whose server does not answer, stops the server at
/// start-up, and the message never shows the URL's password.
#[test]
fn other_database_urls_and_an_unreachable_database_stop_the_server_at_start_up() {
    for url in ["mysql://cssm@127.0.0.1/cssm", "./data/cssm.sqlite", ""] {
        let e = refused(&["--database-url", url]);
        assert!(e.contains("--database-url"), "{url}: {e}");
    }
    let url = format!("postgres://cssm:hunter2@127.0.0.1:{}/cssm", free_port());
    let e = refused(&["--database-url", &url]);
    assert!(e.contains("cannot open the database"), "{e}");
    assert!(!e.contains("hunter2"), "{e}");
}

/// A PostgreSQL that takes only TLS connections (as managed databases do): the server
/// connects with `sslmode=verify-full` and the server's certificate as `sslrootcert`, and
/// serves; without TLS (`sslmode=disable`), or trusting only the public roots, it refuses to
/// start.
#[tokio::test(flavor = "multi_thread")]
async fn a_postgresql_that_requires_tls_is_reached_with_sslmode_verify_full() {
    let pg = Postgres::start();
    let root = pg.require_tls();
    let plain = pg.url();
    let e = refused(&["--database-url", &format!("{plain}?sslmode=disable")]);
    assert!(e.contains("cannot open the database"), "{e}");
    let wrong_root = format!("{plain}?sslmode=verify-full");
    let e = refused(&["--database-url", &wrong_root]);
    assert!(e.contains("cannot open the database"), "{e}");

    let url = format!("{plain}?sslmode=verify-full&sslrootcert={}", root.display());
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--database-url", &url]);
    let c = client();
    let (st, body) = get(&c, &s, "/readyz").await;
    assert_eq!(st, StatusCode::OK, "{body}");
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(500, 2)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    let job = serde_json::json!({"cloud_id": cloud["id"], "frequency": 2, "epochs": 1});
    let id = queue_job(&c, &s, job).await;
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    // The server's own connections (psql's aside), every one over TLS.
    let theirs = pg.psql(
        "SELECT count(*), count(*) FILTER (WHERE s.ssl) FROM pg_stat_activity a \
         JOIN pg_stat_ssl s USING (pid) WHERE a.usename = 'cssm' AND a.pid <> pg_backend_pid()",
    );
    let (all, tls) = theirs.split_once('|').unwrap();
    assert!(all != "0" && all == tls, "connections | over TLS: {theirs}");
}
