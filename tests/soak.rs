//! The soak: many clients upload, create jobs, poll with `ETag`, follow event streams,
//! cancel and delete, while the real server is killed (SIGKILL) and restarted several times.
//! Then it waits for every accepted job to finish and checks that nothing accepted was lost:
//! every upload that got `201`/`200` is there with the same hash, every job that got `202`
//! has reached a terminal state, every listed artifact downloads whole (size and hash as
//! listed, each `.glb` through the Khronos validator), event ids have no gaps, no `5xx` was
//! ever answered, and the blob store holds no file without a row.
//!
//! `--backend sqlite` (the default: SQLite and the data folder), `postgres` (a database on a
//! PostgreSQL server of its own, blobs in the data folder) or `postgres-s3` (PostgreSQL and a
//! prefix on a moto S3 server), started as the test suites start them (`tests/common`); the
//! final check lists and reads the bucket on S3 (`data_folder_problems`).
//!
//! It is a test binary without the test harness, so `cargo test --release` runs it at a
//! small size (a few seconds, a few hundred requests, 2 restarts); a longer run:
//!
//! ```sh
//! cargo test --release --test soak -- --clients 8 --duration-s 300 --requests 1000000 --restarts 10
//! cargo test --release --test soak -- --backend postgres-s3 --duration-s 60 --requests 1000000
//! ```
//!
//! Loopback only (the server listens on 127.0.0.1, port chosen by the OS); it stops by
//! itself at the duration or the request budget, whichever comes first. It prints the
//! figures as one JSON object and exits non-zero when an invariant failed.

mod common;

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

use common::backend::{self, Backend};
use common::{cloud_xyz, data_folder_problems, sha_hex, Server};
use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use rand::{Rng, SeedableRng};
use reqwest::{header, Client, StatusCode};
use serde_json::{json, Value};

#[derive(Debug, Clone)]
struct Args {
    clients: usize,
    duration: Duration,
    requests: u64,
    restarts: usize,
    seed: u64,
    /// `--backend sqlite|postgres|postgres-s3`: the database and blob store the server runs
    /// on (the test suites' own PostgreSQL and moto servers, `tests/common`).
    backend: Backend,
}

impl Args {
    /// `None` when the arguments are a test-name filter for other tests (`cargo test NAME`).
    fn parse() -> Option<Args> {
        let mut a = Args {
            clients: 4,
            duration: Duration::from_secs(8),
            requests: 600,
            restarts: 2,
            seed: 1,
            backend: Backend::Sqlite,
        };
        let argv: Vec<String> = std::env::args().skip(1).collect();
        let mut i = 0;
        let mut filtered_out = false;
        while i < argv.len() {
            let val = || argv.get(i + 1).cloned().unwrap_or_default();
            match argv[i].as_str() {
                "--clients" => a.clients = val().parse().expect("--clients N"),
                "--duration-s" => {
                    a.duration = Duration::from_secs_f64(val().parse().expect("--duration-s S"))
                }
                "--requests" => a.requests = val().parse().expect("--requests N"),
                "--restarts" => a.restarts = val().parse().expect("--restarts N"),
                "--seed" => a.seed = val().parse().expect("--seed N"),
                "--backend" => {
                    a.backend = match val().as_str() {
                        "sqlite" => Backend::Sqlite,
                        "postgres" => Backend::Postgres,
                        "postgres-s3" => Backend::PostgresS3,
                        other => panic!("--backend sqlite|postgres|postgres-s3, not {other:?}"),
                    }
                }
                // The harness flags cargo may pass along; nothing to do with them.
                f if f.starts_with('-') => {
                    i += 1;
                    continue;
                }
                name => {
                    filtered_out |= !"soak".contains(name);
                    i += 1;
                    continue;
                }
            }
            i += 2;
        }
        (!filtered_out).then_some(a)
    }
}

/// What the clients saw, and what they were promised.
#[derive(Default)]
struct Book {
    by_status: BTreeMap<String, u64>,
    /// Uploads answered 201/200: id → sha256.
    clouds: HashMap<String, String>,
    /// Clouds deleted (204), or whose delete got no answer (either may be true).
    clouds_gone: HashSet<String>,
    /// Jobs answered 202.
    jobs: HashSet<String>,
    /// Jobs deleted (204), or whose delete got no answer.
    jobs_gone: HashSet<String>,
    /// Event-stream reads, events read, and streams whose ids were not consecutive.
    sse_streams: u64,
    sse_events: u64,
    violations: Vec<String>,
}

struct Shared {
    base: RwLock<String>,
    stop: AtomicBool,
    sent: AtomicU64,
    book: Mutex<Book>,
}

impl Shared {
    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base.read().unwrap())
    }

    /// Counts an answer; a 5xx is a violation.
    fn count(&self, what: &str, st: Option<StatusCode>) {
        let mut b = self.book.lock().unwrap();
        let key = match st {
            Some(s) => s.as_u16().to_string(),
            None => "no_answer".into(),
        };
        *b.by_status.entry(key).or_default() += 1;
        if let Some(s) = st {
            if s.is_server_error() {
                b.violations.push(format!("{what} answered {s}"));
            }
        }
    }

    fn violation(&self, v: String) {
        self.book.lock().unwrap().violations.push(v);
    }
}

/// One client: a random walk over the API until told to stop.
async fn client_loop(sh: Arc<Shared>, c: Client, seed: u64, budget: u64) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut my_clouds: Vec<String> = Vec::new();
    let mut my_jobs: Vec<String> = Vec::new();
    let mut etags: HashMap<String, String> = HashMap::new();
    let mut n = 0u64;
    while !sh.stop.load(Ordering::Relaxed) {
        if sh.sent.fetch_add(1, Ordering::Relaxed) >= budget {
            break;
        }
        n += 1;
        let roll: u32 = rng.gen_range(0..100);
        let pick = |v: &Vec<String>, r: &mut rand::rngs::StdRng| {
            (!v.is_empty()).then(|| v[r.gen_range(0..v.len())].clone())
        };
        if my_clouds.is_empty() || roll < 12 {
            // Upload a new cloud (now and then the same bytes again: 200).
            let bytes = if roll.is_multiple_of(5) {
                cloud_xyz(400, seed * 1_000_000)
            } else {
                cloud_xyz(rng.gen_range(300..2500), seed * 1_000_000 + n)
            };
            let sha = sha_hex(&bytes);
            let r = c
                .post(sh.url("/v1/clouds"))
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body(bytes)
                .send()
                .await;
            match r {
                Ok(r) => {
                    let st = r.status();
                    sh.count("upload", Some(st));
                    if let Ok(v) = r.json::<Value>().await {
                        if st == StatusCode::CREATED || st == StatusCode::OK {
                            let id = v["id"].as_str().unwrap_or_default().to_string();
                            if v["sha256"] != sha.as_str() {
                                sh.violation(format!("upload {id}: sha {} != {sha}", v["sha256"]));
                            }
                            sh.book.lock().unwrap().clouds.insert(id.clone(), sha);
                            if !my_clouds.contains(&id) {
                                my_clouds.push(id);
                            }
                        }
                    }
                }
                Err(_) => {
                    sh.count("upload", None);
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            }
        } else if roll < 35 {
            // A tiny job: finishes in milliseconds.
            let cloud = pick(&my_clouds, &mut rng).unwrap();
            let body = json!({
                "cloud_id": cloud,
                "frequency": rng.gen_range(2..=4),
                "epochs": rng.gen_range(1..=3),
                "refine_iterations": rng.gen_range(0..=2),
                "snapshot_every": rng.gen_range(0..=1),
                "seed": n,
            });
            match c.post(sh.url("/v1/jobs")).json(&body).send().await {
                Ok(r) => {
                    let st = r.status();
                    sh.count("create job", Some(st));
                    if st == StatusCode::ACCEPTED {
                        if let Ok(v) = r.json::<Value>().await {
                            let id = v["id"].as_str().unwrap_or_default().to_string();
                            sh.book.lock().unwrap().jobs.insert(id.clone());
                            my_jobs.push(id);
                        }
                    }
                }
                Err(_) => {
                    sh.count("create job", None);
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            }
        } else if roll < 60 {
            // Poll with ETag: 304 when unchanged.
            let Some(job) = pick(&my_jobs, &mut rng) else {
                continue;
            };
            let mut req = c.get(sh.url(&format!("/v1/jobs/{job}")));
            if let Some(t) = etags.get(&job) {
                req = req.header(header::IF_NONE_MATCH, t);
            }
            match req.send().await {
                Ok(r) => {
                    let st = r.status();
                    sh.count("poll", Some(st));
                    if let Some(t) = r.headers().get(header::ETAG).and_then(|v| v.to_str().ok()) {
                        etags.insert(job.clone(), t.to_string());
                    }
                    if st == StatusCode::NOT_FOUND {
                        sh.violation(format!("job {job} answered 404 before it was deleted"));
                    }
                }
                Err(_) => sh.count("poll", None),
            }
        } else if roll < 75 {
            // Follow the event stream from a random point, for a short while.
            let Some(job) = pick(&my_jobs, &mut rng) else {
                continue;
            };
            let from: u64 = rng.gen_range(0..4);
            let mut req = c.get(sh.url(&format!("/v1/jobs/{job}/events")));
            if from > 0 {
                req = req.header("Last-Event-ID", from.to_string());
            }
            match req.send().await {
                Ok(r) => {
                    let st = r.status();
                    sh.count("events", Some(st));
                    if st == StatusCode::OK {
                        let mut stream = r.bytes_stream().eventsource();
                        let mut expect = from + 1;
                        let until = Instant::now() + Duration::from_secs(2);
                        let mut events = 0;
                        while let Ok(Some(Ok(ev))) =
                            tokio::time::timeout_at(until.into(), stream.next()).await
                        {
                            events += 1;
                            if ev.id != expect.to_string() {
                                sh.violation(format!(
                                    "job {job}: event id {} where {expect} was due",
                                    ev.id
                                ));
                                break;
                            }
                            expect += 1;
                        }
                        let mut b = sh.book.lock().unwrap();
                        b.sse_streams += 1;
                        b.sse_events += events;
                    }
                }
                Err(_) => sh.count("events", None),
            }
        } else if roll < 83 {
            let Some(job) = pick(&my_jobs, &mut rng) else {
                continue;
            };
            let r = c
                .post(sh.url(&format!("/v1/jobs/{job}/cancel")))
                .send()
                .await;
            sh.count("cancel", r.as_ref().ok().map(|r| r.status()));
        } else if roll < 90 {
            // Delete a job (409 while it runs); a delete without an answer may have happened.
            let Some(job) = pick(&my_jobs, &mut rng) else {
                continue;
            };
            let r = c.delete(sh.url(&format!("/v1/jobs/{job}"))).send().await;
            let st = r.as_ref().ok().map(|r| r.status());
            sh.count("delete job", st);
            if matches!(st, None | Some(StatusCode::NO_CONTENT)) {
                sh.book.lock().unwrap().jobs_gone.insert(job.clone());
                my_jobs.retain(|j| *j != job);
            }
        } else if roll < 94 {
            let Some(cloud) = pick(&my_clouds, &mut rng) else {
                continue;
            };
            let r = c
                .delete(sh.url(&format!("/v1/clouds/{cloud}")))
                .send()
                .await;
            let st = r.as_ref().ok().map(|r| r.status());
            sh.count("delete cloud", st);
            if matches!(st, None | Some(StatusCode::NO_CONTENT)) {
                sh.book.lock().unwrap().clouds_gone.insert(cloud.clone());
                my_clouds.retain(|j| *j != cloud);
            }
        } else {
            // Download an artifact of a finished job and check it against its listing.
            let Some(job) = pick(&my_jobs, &mut rng) else {
                continue;
            };
            let Ok(r) = c.get(sh.url(&format!("/v1/jobs/{job}"))).send().await else {
                sh.count("poll", None);
                continue;
            };
            sh.count("poll", Some(r.status()));
            let Ok(v) = r.json::<Value>().await else {
                continue;
            };
            let Some((name, a)) = v["artifacts"].as_object().and_then(|m| m.iter().next()) else {
                continue;
            };
            match c.get(sh.url(a["url"].as_str().unwrap_or(""))).send().await {
                Ok(r) => {
                    let st = r.status();
                    sh.count("download", Some(st));
                    if st == StatusCode::OK {
                        if let Ok(bytes) = r.bytes().await {
                            if sha_hex(&bytes) != a["sha256"].as_str().unwrap_or("") {
                                sh.violation(format!(
                                    "{job}/{name}: downloaded bytes differ from the listing"
                                ));
                            }
                        }
                    }
                }
                Err(_) => sh.count("download", None),
            }
        }
    }
}

/// Waits for a job to be terminal; `None` when it is gone or not terminal by the deadline.
async fn final_state(
    c: &Client,
    sh: &Shared,
    id: &str,
    deadline: Instant,
) -> Result<Value, String> {
    loop {
        match c.get(sh.url(&format!("/v1/jobs/{id}"))).send().await {
            Ok(r) if r.status() == StatusCode::NOT_FOUND => return Err("404".into()),
            Ok(r) => {
                let v: Value = r.json().await.map_err(|e| e.to_string())?;
                if matches!(
                    v["state"].as_str(),
                    Some("succeeded" | "failed" | "cancelled")
                ) {
                    return Ok(v);
                }
                if Instant::now() > deadline {
                    return Err(format!("still {}", v["state"]));
                }
            }
            Err(e) if Instant::now() > deadline => return Err(e.to_string()),
            Err(_) => {}
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let Some(args) = Args::parse() else {
        return;
    };
    // The servers' first start inside the backend's scope picks the data folder's database
    // and blob store; the killer thread's restarts find them by folder.
    backend::run(args.backend, soak(args)).await
}

async fn soak(args: Args) {
    let began = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    // One anonymous owner: its own job limit off, so that the 256 places of the queue are
    // what the clients contend for, as before there were limits per key.
    let server_args = [
        "--workers",
        "2",
        "--queue-capacity",
        "256",
        "--max-queued-per-owner",
        "0",
    ];
    let server = Arc::new(Mutex::new(Server::start(&data, &server_args)));
    let sh = Arc::new(Shared {
        base: RwLock::new(server.lock().unwrap().base.clone()),
        stop: AtomicBool::new(false),
        sent: AtomicU64::new(0),
        book: Mutex::new(Book::default()),
    });
    let c = Client::builder()
        .timeout(Duration::from_secs(30))
        .build()
        .unwrap();

    // The killer: kill -9 and restart at evenly spaced points of the run (by time or by
    // requests, whichever comes first).
    let killer = {
        let (sh, server, data, args) = (sh.clone(), server.clone(), data.clone(), args.clone());
        std::thread::spawn(move || {
            let mut restarts = 0;
            while restarts < args.restarts && !sh.stop.load(Ordering::Relaxed) {
                let due = (restarts + 1) as f64 / (args.restarts + 1) as f64;
                let t = began.elapsed().as_secs_f64() / args.duration.as_secs_f64();
                let r = sh.sent.load(Ordering::Relaxed) as f64 / args.requests as f64;
                if t.max(r) >= due {
                    let mut s = server.lock().unwrap();
                    s.kill9();
                    *s = Server::start(&data, &server_args);
                    *sh.base.write().unwrap() = s.base.clone();
                    restarts += 1;
                } else {
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
            restarts
        })
    };
    let clients: Vec<_> = (0..args.clients)
        .map(|i| {
            tokio::spawn(client_loop(
                sh.clone(),
                c.clone(),
                args.seed * 1000 + i as u64,
                args.requests,
            ))
        })
        .collect();
    let stopper = {
        let sh = sh.clone();
        let d = args.duration;
        tokio::spawn(async move {
            tokio::time::sleep_until((began + d).into()).await;
            sh.stop.store(true, Ordering::Relaxed);
        })
    };
    for cl in clients {
        cl.await.unwrap();
    }
    sh.stop.store(true, Ordering::Relaxed);
    stopper.abort();
    let restarts = killer.join().unwrap();
    let load_s = began.elapsed().as_secs_f64();

    // ---- the invariants
    let book = std::mem::take(&mut *sh.book.lock().unwrap());
    let mut violations = book.violations.clone();
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut final_states: BTreeMap<String, u64> = BTreeMap::new();
    let (mut lost_jobs, mut lost_clouds, mut lost_artifacts) = (0u64, 0u64, 0u64);
    let mut glbs: Vec<PathBuf> = Vec::new();
    let downloads = dir.path().join("downloads");
    std::fs::create_dir_all(&downloads).unwrap();
    for id in &book.jobs {
        if book.jobs_gone.contains(id) {
            continue;
        }
        let j = match final_state(&c, &sh, id, deadline).await {
            Ok(j) => j,
            Err(why) => {
                lost_jobs += 1;
                violations.push(format!("accepted job {id} never finished: {why}"));
                continue;
            }
        };
        let state = j["state"].as_str().unwrap().to_string();
        *final_states.entry(state.clone()).or_default() += 1;
        // Its event stream, whole: ids 1..n, the last one its terminal state.
        let r = c
            .get(sh.url(&format!("/v1/jobs/{id}/events")))
            .send()
            .await
            .unwrap();
        let mut stream = r.bytes_stream().eventsource();
        let (mut n, mut last) = (0u64, Value::Null);
        while let Ok(Some(Ok(ev))) =
            tokio::time::timeout(Duration::from_secs(10), stream.next()).await
        {
            n += 1;
            if ev.id != n.to_string() {
                violations.push(format!("job {id}: event id {} where {n} was due", ev.id));
                break;
            }
            last = serde_json::from_str(&ev.data).unwrap_or(Value::Null);
        }
        if last["state"] != state.as_str() {
            violations.push(format!(
                "job {id} is {state} but its last event says {last}"
            ));
        }
        if state == "succeeded" {
            for name in [
                "mesh.glb",
                "mesh.ply",
                "mesh.obj",
                "report.json",
                "report.svg",
            ] {
                let Some(a) = j["artifacts"].get(name) else {
                    lost_artifacts += 1;
                    violations.push(format!("succeeded job {id} lists no {name}"));
                    continue;
                };
                let r = c
                    .get(sh.url(a["url"].as_str().unwrap()))
                    .send()
                    .await
                    .unwrap();
                let bytes = r.bytes().await.unwrap();
                if bytes.len() as u64 != a["bytes"].as_u64().unwrap_or(0)
                    || sha_hex(&bytes) != a["sha256"].as_str().unwrap_or("")
                {
                    lost_artifacts += 1;
                    violations.push(format!("{id}/{name} is not whole"));
                } else if name == "mesh.glb" {
                    let p = downloads.join(format!("{id}.glb"));
                    std::fs::write(&p, &bytes).unwrap();
                    glbs.push(p);
                }
            }
        }
    }
    for (id, sha) in &book.clouds {
        if book.clouds_gone.contains(id) {
            continue;
        }
        match c.get(sh.url(&format!("/v1/clouds/{id}"))).send().await {
            Ok(r) if r.status() == StatusCode::OK => {
                let v: Value = r.json().await.unwrap();
                if v["sha256"] != sha.as_str() {
                    lost_clouds += 1;
                    violations.push(format!("cloud {id} changed its sha256"));
                }
            }
            other => {
                lost_clouds += 1;
                violations.push(format!(
                    "accepted cloud {id} is gone: {:?}",
                    other.map(|r| r.status())
                ));
            }
        }
    }
    // One last kill -9, then the blob store (the data folder, or the bucket's prefix) must
    // hold nothing that no row names.
    {
        let mut s = server.lock().unwrap();
        s.kill9();
        *s = Server::start(&data, &server_args);
    }
    let (disk, listed_glbs) = data_folder_problems(&data, true).await;
    violations.extend(disk);
    // The snapshots too (on disk), and the downloaded meshes.
    glbs.extend(listed_glbs);
    let invalid_glbs = match cssm::gltf_validator::validate_all(&glbs) {
        Ok(reports) => reports
            .iter()
            .filter(|(p, r)| {
                let bad = r["numErrors"] != 0;
                if bad {
                    violations.push(format!("{} fails the glTF validator: {r}", p.display()));
                }
                bad
            })
            .count(),
        Err(e) => {
            violations.push(e);
            glbs.len()
        }
    };
    drop(server);

    let server_errors: u64 = book
        .by_status
        .iter()
        .filter(|(k, _)| k.starts_with('5'))
        .map(|(_, n)| n)
        .sum();
    let figures = json!({
        "backend": format!("{:?}", args.backend),
        "blobs_in_s3": backend::blobs_remote(&data),
        "clients": args.clients,
        "load_s": (load_s * 10.0).round() / 10.0,
        "total_s": (began.elapsed().as_secs_f64() * 10.0).round() / 10.0,
        "requests": book.by_status.values().sum::<u64>(),
        "requests_by_status": book.by_status,
        "restarts": restarts,
        "uploads_accepted": book.clouds.len(),
        "clouds_deleted": book.clouds_gone.len(),
        "jobs_accepted": book.jobs.len(),
        "jobs_deleted": book.jobs_gone.len(),
        "jobs_by_final_state": final_states,
        "sse_streams": book.sse_streams,
        "sse_events": book.sse_events,
        "glb_validated": glbs.len(),
        "glb_invalid": invalid_glbs,
        "lost": {"clouds": lost_clouds, "jobs": lost_jobs, "artifacts": lost_artifacts},
        "server_errors_5xx": server_errors,
        "violations": &violations,
    });
    println!("{}", serde_json::to_string_pretty(&figures).unwrap());
    let ok = violations.is_empty()
        && restarts == args.restarts
        && !book.jobs.is_empty()
        && !book.clouds.is_empty();
    if !ok {
        eprintln!(
            "soak: FAILED (see violations; restarts {restarts} of {})",
            args.restarts
        );
        std::process::exit(1);
    }
    eprintln!("soak: ok");
}
