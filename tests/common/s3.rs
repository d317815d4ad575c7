//! The S3-compatible store of the tests' cluster-mode backend: moto in server mode
//! (`tools/s3/server.sh`, pinned in `tools/s3/requirements.txt`), one server per test process
//! on its own port ([`shared`]), stopped by a watchdog once the process has exited, or one of a
//! test's own ([`OwnS3`]). Each data folder gets a prefix of its own in one bucket
//! ([`S3Server::fresh_store`]).

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
pub const BUCKET: &str = "cssm-tests";

pub struct S3Server {
    pub port: u16,
}

/// The process's moto server, started on first use, with [`BUCKET`] made.
pub fn shared() -> &'static S3Server {
    static S3: OnceLock<S3Server> = OnceLock::new();
    S3.get_or_init(|| {
        let (s3, child) = S3Server::spawn(super::postgres::free_port());
        // The watchdog kills it once this process is gone, however it ends.
        let script = format!(
            "(while kill -0 {me} 2>/dev/null; do sleep 1; done; kill {moto}) >/dev/null 2>&1 &",
            me = std::process::id(),
            moto = child.id(),
        );
        Command::new("sh")
            .args(["-c", &script])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .expect("start the watchdog");
        s3
    })
}

/// A moto server of a test's own (one it stops and starts again), killed when dropped.
pub struct OwnS3 {
    pub server: S3Server,
    child: Child,
}

impl OwnS3 {
    pub fn start(port: u16) -> OwnS3 {
        let (server, child) = S3Server::spawn(port);
        OwnS3 { server, child }
    }
}

impl Drop for OwnS3 {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl S3Server {
    /// Starts moto on `port` (server.sh execs moto_server: the child is the server) and
    /// makes [`BUCKET`].
    fn spawn(port: u16) -> (S3Server, Child) {
        let child = Command::new(Path::new(ROOT).join("tools/s3/server.sh"))
            .arg(port.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start tools/s3/server.sh");
        // The first start makes the virtual environment (pip): allow for it.
        let deadline = Instant::now() + Duration::from_secs(300);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(Instant::now() < deadline, "moto did not start on {port}");
            std::thread::sleep(Duration::from_millis(100));
        }
        let s3 = S3Server { port };
        // moto takes unsigned requests: a plain PUT makes the bucket.
        let out = Command::new("curl")
            .args([
                "-sS",
                "-f",
                "-X",
                "PUT",
                &format!("{}/{BUCKET}", s3.endpoint()),
            ])
            .output()
            .expect("run curl");
        assert!(
            out.status.success(),
            "cannot make the bucket: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        (s3, child)
    }

    pub fn endpoint(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    /// A `--blob-store` no other folder uses.
    pub fn fresh_store(&self) -> String {
        format!("s3://{BUCKET}/{}", uuid::Uuid::new_v4())
    }

    /// The server's `AWS_*` variables for this store.
    pub fn env(&self) -> Vec<(String, String)> {
        [
            ("AWS_ENDPOINT_URL", self.endpoint()),
            ("AWS_ACCESS_KEY_ID", "test".to_string()),
            ("AWS_SECRET_ACCESS_KEY", "test".to_string()),
            ("AWS_REGION", "us-east-1".to_string()),
            ("AWS_ALLOW_HTTP", "true".to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
    }

    /// The keys under a `--blob-store` URL's prefix (ListObjectsV2, unsigned), relative to it.
    pub fn keys(&self, store: &str) -> Vec<String> {
        let prefix = store
            .strip_prefix(&format!("s3://{BUCKET}/"))
            .expect("a store of the test bucket");
        let out = Command::new("curl")
            .args([
                "-sS",
                "-f",
                &format!(
                    "{}/{BUCKET}?list-type=2&max-keys=1000&prefix={prefix}/",
                    self.endpoint()
                ),
            ])
            .output()
            .expect("run curl");
        assert!(out.status.success());
        let xml = String::from_utf8_lossy(&out.stdout);
        let mut keys: Vec<String> = xml
            .split("<Key>")
            .skip(1)
            .filter_map(|k| k.split("</Key>").next())
            .map(|k| k.trim_start_matches(&format!("{prefix}/")).to_string())
            .collect();
        keys.sort();
        keys
    }
}

impl S3Server {
    /// The ETag S3 gives the object `key` under a `--blob-store` URL's prefix (a multipart
    /// upload's ends in `-<parts>`), or `None` when there is no such object.
    pub fn etag(&self, store: &str, key: &str) -> Option<String> {
        let prefix = store
            .strip_prefix(&format!("s3://{BUCKET}/"))
            .expect("a store of the test bucket");
        let out = Command::new("curl")
            .args([
                "-sS",
                "-f",
                "-I",
                &format!("{}/{BUCKET}/{prefix}/{key}", self.endpoint()),
            ])
            .output()
            .expect("run curl");
        if !out.status.success() {
            return None;
        }
        String::from_utf8_lossy(&out.stdout).lines().find_map(|l| {
            let (name, value) = l.split_once(':')?;
            name.eq_ignore_ascii_case("etag")
                .then(|| value.trim().trim_matches('"').to_string())
        })
    }
}
