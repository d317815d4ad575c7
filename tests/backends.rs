//! The cluster mode's real services, started the way its tests will start them (issue 11,
//! item 8): PostgreSQL from Debian's package in a temporary folder on its own port
//! (`tools/postgres/ensure.sh` installs the package when it is missing), and moto's
//! S3-compatible server, pinned in `tools/s3/requirements.txt`, checked for what the blob store
//! relies on (multipart uploads, ranged reads, `If-None-Match: *` and `If-Match` writes).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// A PostgreSQL server of its own: a fresh cluster in a temporary folder, on a free port,
/// stopped (immediately) when dropped. As root (CI), the server runs as the `postgres` user
/// that Debian's package makes, since PostgreSQL refuses to run as root.
struct Postgres {
    bin: PathBuf,
    dir: tempfile::TempDir,
    port: u16,
    as_postgres: bool,
}

impl Postgres {
    fn start() -> Postgres {
        let out = Command::new(Path::new(ROOT).join("tools/postgres/ensure.sh"))
            .output()
            .expect("run tools/postgres/ensure.sh");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let bin = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
        let dir = tempfile::tempdir().unwrap();
        let as_postgres = is_root();
        if as_postgres {
            let st = Command::new("chown")
                .args(["-R", "postgres:postgres"])
                .arg(dir.path())
                .status()
                .unwrap();
            assert!(st.success());
        }
        let pg = Postgres {
            bin,
            dir,
            port: free_port(),
            as_postgres,
        };
        let data = pg.dir.path().join("data");
        let init = pg
            .command("initdb")
            .args(["-A", "trust", "-U", "cssm", "-E", "UTF8", "-D"])
            .arg(&data)
            .output()
            .unwrap();
        assert!(
            init.status.success(),
            "initdb: {}",
            String::from_utf8_lossy(&init.stderr)
        );
        let opts = format!(
            "-p {} -k {} -c listen_addresses=127.0.0.1 -c fsync=off",
            pg.port,
            pg.dir.path().display()
        );
        let start = pg
            .command("pg_ctl")
            .arg("-D")
            .arg(&data)
            .args(["-o", &opts, "-w", "-t", "60", "-l"])
            .arg(pg.dir.path().join("server.log"))
            .arg("start")
            .output()
            .unwrap();
        assert!(
            start.status.success(),
            "pg_ctl start: {}{}",
            String::from_utf8_lossy(&start.stdout),
            std::fs::read_to_string(pg.dir.path().join("server.log")).unwrap_or_default()
        );
        pg
    }

    fn command(&self, program: &str) -> Command {
        let exe = self.bin.join(program);
        if self.as_postgres {
            let mut c = Command::new("runuser");
            c.args(["-u", "postgres", "--"]).arg(exe);
            c
        } else {
            Command::new(exe)
        }
    }

    fn url(&self) -> String {
        format!("postgres://cssm@127.0.0.1:{}/postgres", self.port)
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        let _ = self
            .command("pg_ctl")
            .arg("-D")
            .arg(self.dir.path().join("data"))
            .args(["-m", "immediate", "stop"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
    }
}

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
    let out = Command::new("psql")
        .arg(pg.url())
        .args([
            "-XAtq",
            "-v",
            "ON_ERROR_STOP=1",
            "-c",
            "CREATE TABLE t (id bigint primary key, v text)",
            "-c",
            "INSERT INTO t VALUES (1, 'a'), (2, 'b')",
            // The queue's claim: one row locked by one transaction is skipped by the next.
            "-c",
            "SELECT count(*) FROM (SELECT id FROM t ORDER BY id FOR UPDATE SKIP LOCKED LIMIT 1) s",
        ])
        .output()
        .expect("psql");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), "1");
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
