//! A real PostgreSQL server for the tests: Debian's `postgresql` package
//! (`tools/postgres/ensure.sh` installs it when missing, as root), a fresh cluster made by
//! `initdb` in a temporary folder and started by `pg_ctl` on a free port. As root (CI), the
//! server runs as the `postgres` user the package makes, since PostgreSQL refuses to run as
//! root.
//!
//! [`shared`] is the one server of a test process (started on first use); each test takes a
//! fresh database on it ([`Postgres::create_database`]). A watchdog process stops it and
//! removes its folder once the test process has exited, however it exits. A test that stops
//! or restarts its server starts one of its own ([`Postgres::start`]), stopped when dropped.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

pub fn free_port() -> u16 {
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

/// `chown postgres:postgres` (with `-R` when `recursive`): as root the server runs as the
/// `postgres` user, which must own its folder and files.
fn give_to_postgres(paths: &[&Path], recursive: bool) {
    let st = Command::new("chown")
        .args(recursive.then_some("-R"))
        .arg("postgres:postgres")
        .args(paths)
        .status()
        .unwrap();
    assert!(st.success(), "chown {paths:?}");
}

pub struct Postgres {
    bin: PathBuf,
    dir: tempfile::TempDir,
    pub port: u16,
    as_postgres: bool,
    databases: AtomicUsize,
}

/// The test process's own server, started on first use and stopped after the process ends.
pub fn shared() -> &'static Postgres {
    static PG: OnceLock<Postgres> = OnceLock::new();
    PG.get_or_init(|| {
        let pg = Postgres::start();
        pg.stop_after_this_process();
        pg
    })
}

impl Postgres {
    /// Makes a cluster in a temporary folder and starts it on a free port.
    pub fn start() -> Postgres {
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
            give_to_postgres(&[dir.path()], true);
        }
        let pg = Postgres {
            bin,
            dir,
            port: free_port(),
            as_postgres,
            databases: AtomicUsize::new(0),
        };
        let init = pg
            .command("initdb")
            .args(["-A", "trust", "-U", "cssm", "-E", "UTF8", "-D"])
            .arg(pg.data())
            .output()
            .unwrap();
        assert!(
            init.status.success(),
            "initdb: {}",
            String::from_utf8_lossy(&init.stderr)
        );
        pg.pg_ctl_start();
        pg
    }

    fn data(&self) -> PathBuf {
        self.dir.path().join("data")
    }

    /// Starts the server (again) on its port; waits until it takes connections.
    pub fn pg_ctl_start(&self) {
        // fsync off: the tests kill cssm, never the machine, and PostgreSQL's own crash
        // safety is not what they test. Connections: each cssm server pools up to 8.
        let opts = format!(
            "-p {} -k {} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=300",
            self.port,
            self.dir.path().display()
        );
        let start = self
            .command("pg_ctl")
            .arg("-D")
            .arg(self.data())
            .args(["-o", &opts, "-w", "-t", "60", "-l"])
            .arg(self.dir.path().join("server.log"))
            .arg("start")
            .output()
            .unwrap();
        assert!(
            start.status.success(),
            "pg_ctl start: {}{}",
            String::from_utf8_lossy(&start.stdout),
            std::fs::read_to_string(self.dir.path().join("server.log")).unwrap_or_default()
        );
    }

    /// Turns TLS on with a certificate for 127.0.0.1 from a certificate authority of the
    /// test's own (made by `openssl`), refuses every connection without it, and restarts
    /// the server. Returns the authority's certificate, for a client's `sslrootcert`.
    pub fn require_tls(&self) -> PathBuf {
        let data = self.data();
        let (cert, key) = (data.join("server.crt"), data.join("server.key"));
        let ca = self.dir.path().join("ca");
        std::fs::create_dir_all(&ca).unwrap();
        let script = format!(
            "set -e; cd '{ca}'; \
             openssl req -x509 -newkey rsa:2048 -nodes -days 2 -subj /CN=cssm-test-ca -keyout ca.key -out ca.crt; \
             openssl req -newkey rsa:2048 -nodes -subj /CN=127.0.0.1 -keyout '{key}' -out server.csr; \
             printf 'subjectAltName=IP:127.0.0.1\\nbasicConstraints=CA:FALSE\\n' > server.ext; \
             openssl x509 -req -in server.csr -CA ca.crt -CAkey ca.key -CAcreateserial -days 2 -extfile server.ext -out '{cert}'",
            ca = ca.display(),
            key = key.display(),
            cert = cert.display()
        );
        let out = Command::new("sh")
            .args(["-c", &script])
            .output()
            .expect("run openssl");
        assert!(
            out.status.success(),
            "openssl: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // PostgreSQL takes a key only its own user can read.
        std::fs::set_permissions(&key, std::os::unix::fs::PermissionsExt::from_mode(0o600))
            .unwrap();
        if self.as_postgres {
            give_to_postgres(&[&cert, &key], false);
        }
        let hba = data.join("pg_hba.conf");
        let rules = std::fs::read_to_string(&hba).unwrap();
        std::fs::write(&hba, format!("hostnossl all all all reject\n{rules}")).unwrap();
        let conf = data.join("postgresql.conf");
        let mut settings = std::fs::read_to_string(&conf).unwrap();
        settings.push_str("\nssl = on\n");
        std::fs::write(&conf, settings).unwrap();
        self.pg_ctl_stop();
        self.pg_ctl_start();
        ca.join("ca.crt")
    }

    /// Stops the server (fast shutdown: connections are cut, nothing committed is lost).
    pub fn pg_ctl_stop(&self) {
        let st = self
            .command("pg_ctl")
            .arg("-D")
            .arg(self.data())
            .args(["-m", "fast", "-w", "stop"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .unwrap();
        assert!(st.success(), "pg_ctl stop");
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

    /// The URL of database `db` on this server.
    pub fn url_of(&self, db: &str) -> String {
        format!("postgres://cssm@127.0.0.1:{}/{db}", self.port)
    }

    /// The maintenance database's URL.
    pub fn url(&self) -> String {
        self.url_of("postgres")
    }

    /// Runs SQL with psql on the maintenance database; its output.
    pub fn psql(&self, sql: &str) -> String {
        let out = Command::new(self.bin.join("psql"))
            .arg(self.url())
            .args(["-XAtq", "-v", "ON_ERROR_STOP=1", "-c", sql])
            .output()
            .expect("psql");
        assert!(
            out.status.success(),
            "psql {sql}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).trim().to_string()
    }

    /// A new, empty database; its URL.
    pub fn create_database(&self) -> String {
        let n = self.databases.fetch_add(1, Ordering::SeqCst);
        let name = format!("cssm_test_{n}");
        self.psql(&format!("CREATE DATABASE {name}"));
        self.url_of(&name)
    }

    /// Leaves a process behind that waits for this test process to end (however it ends),
    /// then stops the server at once and removes its folder.
    fn stop_after_this_process(&self) {
        let pg_ctl = self.bin.join("pg_ctl");
        let stop = if self.as_postgres {
            format!("runuser -u postgres -- '{}'", pg_ctl.display())
        } else {
            format!("'{}'", pg_ctl.display())
        };
        // The shell puts the watchdog in the background and exits at once, so the watchdog
        // is nobody's child here (no zombie, no wait) and outlives this process.
        let script = format!(
            "(while kill -0 {pid} 2>/dev/null; do sleep 1; done; \
             {stop} -D '{data}' -m immediate stop; rm -rf '{dir}') >/dev/null 2>&1 &",
            pid = std::process::id(),
            data = self.data().display(),
            dir = self.dir.path().display(),
        );
        Command::new("sh")
            .args(["-c", &script])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .expect("start the watchdog");
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        let _ = self
            .command("pg_ctl")
            .arg("-D")
            .arg(self.data())
            .args(["-m", "immediate", "stop"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status();
    }
}
