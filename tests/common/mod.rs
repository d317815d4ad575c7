//! What the integration tests share: the real `cssm` binary as a child process on a real
//! socket, a real HTTP client, a real SSE reader, and the problem+json check; the database
//! it runs on ([`backend`]: SQLite in the data folder, or a real PostgreSQL, [`postgres`]).
//!
//! Each test file that uses it says `mod common;`; not every file uses every helper.
#![allow(dead_code)]

pub mod backend;
pub mod blobs;
pub mod postgres;
pub mod s3;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use reqwest::{header, Client, StatusCode};
use serde_json::Value;
use sha2::{Digest, Sha256};

pub const IGEA: &str = "../shared/data/igea-50k.ply";

pub struct Server {
    pub child: Child,
    pub base: String,
    pub data: PathBuf,
    /// Every line the server wrote to stderr (its log) so far.
    pub log: Arc<Mutex<Vec<String>>>,
}

impl Server {
    /// Starts `cssm serve` on a free loopback port with its data in `data`.
    pub fn start(data: &Path, extra: &[&str]) -> Server {
        Server::start_env(data, extra, &[])
    }

    /// Like `start`, with extra environment variables for the server. On the test's
    /// PostgreSQL backend ([`backend`]) the server gets the folder's database with
    /// `--database-url`.
    pub fn start_env(data: &Path, extra: &[&str], env: &[(&str, &str)]) -> Server {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_cssm"));
        cmd.args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
            .arg(data);
        if let Some(url) = backend::database_url(data) {
            cmd.args(["--database-url", &url]);
        }
        if let Some((url, vars)) = backend::blob_store(data) {
            cmd.args(["--blob-store", &url]).envs(vars);
        }
        let mut child = cmd
            .args(extra)
            .env("CSSM_LOG", "info")
            .envs(env.iter().copied())
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stderr(Stdio::piped())
            .spawn()
            .expect("start cssm serve");
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let log = Arc::new(Mutex::new(Vec::new()));
        let lines = log.clone();
        std::thread::spawn(move || {
            let mut sent = false;
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if !sent {
                    if let Some(rest) = line.split("addr=").nth(1) {
                        if line.contains("listening") {
                            let _ =
                                tx.send(rest.split_whitespace().next().unwrap_or("").to_string());
                            sent = true;
                        }
                    }
                }
                if std::env::var_os("CSSM_TEST_LOGS").is_some() {
                    eprintln!("server: {line}");
                }
                lines.lock().unwrap().push(line);
            }
        });
        let addr = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("the server reports its address");
        Server {
            child,
            base: format!("http://{addr}"),
            data: data.to_path_buf(),
            log,
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// The server's log so far, one string.
    pub fn log_text(&self) -> String {
        self.log.lock().unwrap().join("\n")
    }

    pub fn kill9(&mut self) {
        self.child.kill().expect("SIGKILL");
        self.child.wait().unwrap();
    }

    /// Sends SIGTERM and returns at once.
    pub fn sigterm(&self) {
        Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
    }

    /// Sends SIGTERM and waits (at most 40 s) for the process to exit.
    pub fn terminate(&mut self) -> std::process::ExitStatus {
        self.sigterm();
        self.wait_exit()
    }

    /// Waits (at most 40 s) for the process to exit.
    pub fn wait_exit(&mut self) -> std::process::ExitStatus {
        let deadline = Instant::now() + Duration::from_secs(40);
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            assert!(
                Instant::now() < deadline,
                "server did not stop after SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub fn client() -> Client {
    Client::builder()
        .timeout(Duration::from_secs(120))
        .build()
        .unwrap()
}

/// Uploads the file at `path` as a raw body.
pub async fn upload(c: &Client, s: &Server, path: &str) -> (StatusCode, Value) {
    let (status, _, body) = upload_bytes(c, s, std::fs::read(path).unwrap()).await;
    (status, body)
}

/// Uploads `bytes` as a raw body; the answer's status, headers and JSON body.
pub async fn upload_bytes(
    c: &Client,
    s: &Server,
    bytes: Vec<u8>,
) -> (StatusCode, header::HeaderMap, Value) {
    let r = c
        .post(s.url("/v1/clouds"))
        .header(header::CONTENT_TYPE, "application/octet-stream")
        .body(bytes)
        .send()
        .await
        .unwrap();
    let (status, headers) = (r.status(), r.headers().clone());
    (status, headers, r.json().await.unwrap())
}

/// Sends `req`; the answer's status, headers and JSON body (`null` when it is not JSON).
pub async fn send_json(req: reqwest::RequestBuilder) -> (StatusCode, header::HeaderMap, Value) {
    let r = req.send().await.unwrap();
    let (status, headers) = (r.status(), r.headers().clone());
    let bytes = r.bytes().await.unwrap();
    let body = serde_json::from_slice(&bytes).unwrap_or(Value::Null);
    (status, headers, body)
}

/// Uploads `bytes` as a raw body with `key` as the bearer token.
pub async fn upload_as(
    c: &Client,
    s: &Server,
    key: &str,
    bytes: Vec<u8>,
) -> (StatusCode, header::HeaderMap, Value) {
    send_json(
        c.post(s.url("/v1/clouds"))
            .bearer_auth(key)
            .header(header::CONTENT_TYPE, "application/octet-stream")
            .body(bytes),
    )
    .await
}

/// `GET path` as JSON.
pub async fn get_json(c: &Client, s: &Server, path: &str) -> Value {
    c.get(s.url(path))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

/// The text of `/metrics`.
pub async fn metrics(c: &Client, s: &Server) -> String {
    c.get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

pub async fn create_job(c: &Client, s: &Server, body: Value) -> reqwest::Response {
    c.post(s.url("/v1/jobs")).json(&body).send().await.unwrap()
}

/// `POST /v1/jobs` as a one-shot form: the cloud file (named `file_name`) and `params`.
pub async fn create_one_shot(
    c: &Client,
    s: &Server,
    file: Vec<u8>,
    file_name: &str,
    params: Value,
) -> reqwest::Response {
    let form = reqwest::multipart::Form::new()
        .part(
            "file",
            reqwest::multipart::Part::bytes(file).file_name(file_name.to_string()),
        )
        .text("params", params.to_string());
    c.post(s.url("/v1/jobs"))
        .multipart(form)
        .send()
        .await
        .unwrap()
}

/// [`create_one_shot`], which must answer `202`; the job's id.
pub async fn queue_one_shot(
    c: &Client,
    s: &Server,
    file: Vec<u8>,
    file_name: &str,
    params: Value,
) -> String {
    let r = create_one_shot(c, s, file, file_name, params).await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string()
}

/// The body of `GET path`, whatever its status.
pub async fn get_bytes(c: &Client, s: &Server, path: &str) -> Vec<u8> {
    c.get(s.url(path))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap()
        .to_vec()
}

/// Reads the job's event stream from `last_id` to its end (or `max` events).
pub async fn read_events(
    c: &Client,
    s: &Server,
    job: &str,
    last_id: Option<&str>,
    max: usize,
) -> Vec<(String, String, Value)> {
    let mut req = c.get(s.url(&format!("/v1/jobs/{job}/events")));
    if let Some(id) = last_id {
        req = req.header("Last-Event-ID", id);
    }
    let resp = req.send().await.unwrap();
    assert_eq!(resp.status(), StatusCode::OK);
    assert!(resp.headers()[header::CONTENT_TYPE]
        .to_str()
        .unwrap()
        .starts_with("text/event-stream"));
    let mut stream = resp.bytes_stream().eventsource();
    let mut out = Vec::new();
    while let Some(ev) = tokio::time::timeout(Duration::from_secs(120), stream.next())
        .await
        .expect("an event within 120 s")
    {
        let ev = ev.expect("well-formed SSE");
        out.push((
            ev.id.clone(),
            ev.event.clone(),
            serde_json::from_str(&ev.data).unwrap(),
        ));
        if out.len() >= max {
            break;
        }
    }
    out
}

/// Queues a job (asserting `202 Accepted`) and returns its id.
pub async fn queue_job(c: &Client, s: &Server, body: Value) -> String {
    let r = create_job(c, s, body).await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string()
}

/// Downloads the job's `mesh.glb` into `dir/name` and checks it with the Khronos validator.
pub async fn assert_valid_glb(
    c: &Client,
    s: &Server,
    job: &str,
    dir: &Path,
    name: &str,
) -> Vec<String> {
    let bytes = get_bytes(c, s, &format!("/v1/jobs/{job}/mesh.glb")).await;
    let path = dir.join(name);
    std::fs::write(&path, &bytes).unwrap();
    cssm::gltf_validator::assert_valid(&path);
    glb_attributes(&bytes)
}

/// The attribute names of a `.glb`'s first primitive.
pub fn glb_attributes(bytes: &[u8]) -> Vec<String> {
    let doc = gltf::Gltf::from_slice(bytes).unwrap();
    let mesh = doc.meshes().next().unwrap();
    let prim = mesh.primitives().next().unwrap();
    prim.attributes().map(|(s, _)| s.to_string()).collect()
}

/// Polls the job (at most 120 s) until it is in one of the `want` states.
pub async fn wait_state(c: &Client, s: &Server, job: &str, want: &[&str]) -> Value {
    wait_job(c, s, job, |j| {
        want.contains(&j["state"].as_str().unwrap_or(""))
    })
    .await
}

/// Polls the job (at most 120 s) until `done` holds for its JSON, and returns that JSON.
pub async fn wait_job(c: &Client, s: &Server, job: &str, done: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let j: Value = c
            .get(s.url(&format!("/v1/jobs/{job}")))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if done(&j) {
            return j;
        }
        assert!(
            Instant::now() < deadline,
            "job {job} stuck in {}",
            j["state"]
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

pub fn assert_problem(
    status: StatusCode,
    headers: &header::HeaderMap,
    body: &Value,
    want: StatusCode,
) {
    assert_eq!(status, want, "{body}");
    assert_eq!(
        headers[header::CONTENT_TYPE],
        "application/problem+json",
        "{body}"
    );
    for key in ["type", "title", "status", "detail"] {
        assert!(body.get(key).is_some(), "problem lacks {key}: {body}");
    }
    assert_eq!(body["status"], want.as_u16());
}

pub fn sha_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// A small closed cloud (a bumpy ellipsoid) as XYZ text; `seed` makes the bytes distinct.
pub fn cloud_xyz(points: usize, seed: u64) -> Vec<u8> {
    let mut s = String::new();
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..points {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / points as f64;
        let r = (1.0 - y * y).sqrt();
        let t = golden * i as f64 + seed as f64 * 0.001;
        let bump = 1.0 + 0.05 * (3.0 * t).sin() * y;
        s.push_str(&format!(
            "{:.6} {:.6} {:.6}\n",
            2.0 * r * t.cos() * bump,
            y * bump,
            1.5 * r * t.sin() * bump
        ));
    }
    s.into_bytes()
}

/// Every file under `dir`, sorted.
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.map_while(Result::ok) {
            let p = e.path();
            if p.is_dir() {
                out.extend(files_under(&p));
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The data folder's invariants, read with the server's own database code (the server may
/// be running) and, for the blobs, from outside the server ([`blobs::BlobView`]: the folder,
/// or the folder's prefix on the S3 server): every cloud row has its blob with that hash and
/// every cloud blob has a row; every artifact row's blob has the listed size and hash. With
/// `after_start` (right after a start, nothing running yet) also: `tmp/` (where uploads
/// stream, whatever the store) is empty, and no job holds a blob no row names, other than
/// `checkpoint.bin` and snapshots of an unfinished job and `weights.bin` of a succeeded one
/// (on PostgreSQL, blobs younger than an hour may lack rows: the sweep keeps them; on S3 the
/// only other keys allowed are `/readyz`'s young `probes/`). Returns what is wrong, and the
/// listed `.glb` files (on S3 downloaded into `<data>/listed-glbs/`: the data folder holds
/// no blobs then).
pub async fn data_folder_problems(data: &Path, after_start: bool) -> (Vec<String>, Vec<PathBuf>) {
    let mut problems = Vec::new();
    let shared_db = backend::current() != backend::Backend::Sqlite;
    let store = blobs::BlobView::of(data);
    let db = backend::open_db(data).await;
    let (shas, jobs) = db.files_in_use().await.unwrap();
    for sha in &shas {
        match store.read(&format!("clouds/{sha}")).await {
            Ok(bytes) if &sha_hex(&bytes) == sha => {}
            Ok(_) => problems.push(format!("cloud file {sha} is not whole")),
            Err(e) => problems.push(format!("cloud {sha} has a row but no file: {e}")),
        }
    }
    for blob in store.list("clouds/").await {
        let name = blob.key.trim_start_matches("clouds/");
        // On PostgreSQL the start-up sweep keeps files younger than an hour (another node
        // may just have written one, its row just after): a kill between file and row
        // leaves one until a later start.
        let kept = after_start && shared_db && blob.young();
        if !shas.contains(name) && !kept {
            problems.push(format!("cloud file {name} has no row"));
        }
    }
    if after_start {
        for f in files_under(&data.join("tmp")) {
            problems.push(format!("{} was not swept", f.display()));
        }
    }
    let mut glbs = Vec::new();
    let downloads = data.join("listed-glbs");
    for id in jobs.keys() {
        for a in db.artifacts(id).await.unwrap() {
            let bytes = match store.read_artifact(&a.path).await {
                Ok(bytes) if bytes.len() as i64 == a.bytes && sha_hex(&bytes) == a.sha256 => bytes,
                Ok(_) => {
                    problems.push(format!("artifact {id}/{} is not whole", a.name));
                    continue;
                }
                Err(e) => {
                    problems.push(format!(
                        "artifact {id}/{} is listed but missing: {e}",
                        a.name
                    ));
                    continue;
                }
            };
            if a.name.ends_with(".glb") {
                if store.is_remote() {
                    let p = downloads.join(format!("{id}-{}", a.name.replace('/', "-")));
                    std::fs::create_dir_all(&downloads).unwrap();
                    std::fs::write(&p, &bytes).unwrap();
                    glbs.push(p);
                } else {
                    glbs.push(PathBuf::from(&a.path));
                }
            }
        }
    }
    if after_start {
        for blob in store.list("").await {
            let (job_id, rel) = match blob.key.split_once('/') {
                Some(("jobs", rest)) => rest.split_once('/').unwrap_or((rest, "")),
                Some(("clouds", _)) => continue,
                Some(("probes", _)) if store.is_remote() && blob.young() => continue,
                _ => {
                    // The folder's own files (the database, tmp/, listed-glbs/) are no blobs.
                    if store.is_remote() {
                        problems.push(format!("{} is no blob of the service's", blob.key));
                    }
                    continue;
                }
            };
            // The blobs of jobs without a row are not looked at (a deleted job's, removed
            // after its row).
            let Some(job) = jobs.get(job_id) else {
                continue;
            };
            let unfinished = matches!(job.state.as_str(), "queued" | "running");
            let allowed = job.artifacts.contains(rel)
                || (unfinished && (rel == "checkpoint.bin" || rel.starts_with("snapshots/")))
                || (rel == "weights.bin" && job.state == "succeeded");
            let kept = shared_db && blob.young();
            if !allowed && !kept {
                problems.push(format!(
                    "job {job_id} ({}) holds {rel}, which no row names",
                    job.state
                ));
            }
        }
    }
    drop(db);
    (problems, glbs)
}

// ---------------------------------------------------------------- raw sockets

/// The server's `host:port`, for raw connections.
pub fn addr(s: &Server) -> String {
    s.base.trim_start_matches("http://").to_string()
}

/// One raw HTTP response: status, headers (lower-case names), body.
pub type RawResponse = (u16, Vec<(String, String)>, Vec<u8>);

/// The responses in `raw`, in order.
pub fn responses(raw: &[u8]) -> Vec<RawResponse> {
    let mut out = Vec::new();
    let mut rest = raw;
    while let Some(end) = rest.windows(4).position(|w| w == b"\r\n\r\n") {
        let head = String::from_utf8_lossy(&rest[..end]).into_owned();
        let mut lines = head.split("\r\n");
        let status: u16 = lines
            .next()
            .unwrap()
            .split(' ')
            .nth(1)
            .unwrap()
            .parse()
            .unwrap();
        let headers: Vec<(String, String)> = lines
            .filter_map(|l| l.split_once(':'))
            .map(|(n, v)| (n.trim().to_ascii_lowercase(), v.trim().to_string()))
            .collect();
        let len: usize = headers
            .iter()
            .find(|(n, _)| n == "content-length")
            .map(|(_, v)| v.parse().unwrap())
            .unwrap_or(0);
        let body_at = end + 4;
        let body = rest[body_at..(body_at + len).min(rest.len())].to_vec();
        out.push((status, headers, body));
        rest = &rest[(body_at + len).min(rest.len())..];
    }
    out
}

pub fn header_of<'a>(h: &'a [(String, String)], name: &str) -> Option<&'a str> {
    h.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
}

/// Reads one response from a raw connection (its head, then `Content-Length` bytes of
/// body), failing the test after 60 s.
pub async fn read_response(conn: &mut tokio::net::TcpStream) -> RawResponse {
    use tokio::io::AsyncReadExt;
    let mut got = Vec::new();
    let read = tokio::time::timeout(Duration::from_secs(60), async {
        let mut buf = [0u8; 65536];
        loop {
            if let Some(end) = got.windows(4).position(|w| w == b"\r\n\r\n") {
                if let Some(r) = responses(&got).into_iter().next() {
                    let len = header_of(&r.1, "content-length").map_or(0, |v| v.parse().unwrap());
                    if got.len() >= end + 4 + len {
                        return r;
                    }
                }
            }
            let n = conn.read(&mut buf).await.unwrap();
            assert!(
                n > 0,
                "the server closed the connection mid-response: {:?}",
                String::from_utf8_lossy(&got)
            );
            got.extend_from_slice(&buf[..n]);
        }
    })
    .await;
    read.expect("a response within 60 s")
}

/// Runs `cssm serve` with these settings, expecting it to refuse to start; returns stderr.
pub fn refused(args: &[&str]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cssm"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
        .arg(dir.path())
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(!out.status.success(), "started with {args:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}
