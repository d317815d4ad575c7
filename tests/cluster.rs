//! Cluster mode's queue with real processes (issue 11): two `cssm serve --role api` nodes and
//! two `--role worker` nodes on real ports, one real PostgreSQL (tests/common/postgres.rs)
//! and one shared data folder, or (the kill -9 test again) S3 (moto, tests/common/s3.rs) with
//! a data folder of each node's own. Short leases (3 s, heartbeat 0.5 s) so that the kills below
//! resolve in seconds: kill -9 of the worker running a job, SIGSTOP past the lease and
//! SIGCONT, SIGTERM, and a PostgreSQL restart mid-job. Event streams across nodes: a
//! follower on an API node sees a worker's events live, in order, without a gap, and
//! followers of an API node killed with -9 resume on the other with `Last-Event-ID` and miss
//! nothing, and a node whose listening connection is cut listens again and misses nothing.

mod common;

use std::path::Path;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::postgres::{self, Postgres};
use common::*;
use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use reqwest::{Client, StatusCode};
use serde_json::{json, Value};

const LEASE_S: &str = "3";
const HEARTBEAT_S: &str = "0.5";

struct Cluster {
    apis: Vec<Server>,
    workers: Vec<Server>,
    url: String,
}

/// Where a cluster keeps its blobs.
enum Blobs<'a> {
    /// One data folder all nodes share (the blobs in it).
    SharedFolder(&'a Path),
    /// `--blob-store s3://…` (moto) with its `AWS_*` variables, and a data folder of each
    /// node's own under the given one.
    S3 {
        data: &'a Path,
        store: String,
        env: Vec<(String, String)>,
    },
}

impl Cluster {
    /// Two API nodes and two workers (one job at a time each) on database `url` and the
    /// data folder `data`.
    fn start(data: &Path, url: &str, lease_s: &str) -> Cluster {
        Cluster::start_on(Blobs::SharedFolder(data), url, lease_s)
    }

    /// [`Cluster::start`] with the blobs where `blobs` says.
    fn start_on(blobs: Blobs, url: &str, lease_s: &str) -> Cluster {
        let node = |role: &str, i: usize| {
            let (data, mut extra, env) = match &blobs {
                Blobs::SharedFolder(data) => (data.to_path_buf(), vec![], vec![]),
                Blobs::S3 { data, store, env } => (
                    data.join(format!("{role}-{i}")),
                    vec!["--blob-store".to_string(), store.clone()],
                    env.clone(),
                ),
            };
            let env: Vec<(&str, &str)> =
                env.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
            extra.extend(
                [
                    "--database-url",
                    url,
                    "--role",
                    role,
                    "--node-id",
                    &format!("{role}-{i}"),
                    "--workers",
                    "1",
                    "--lease-seconds",
                    lease_s,
                    "--heartbeat-seconds",
                    HEARTBEAT_S,
                    "--progress-interval-s",
                    "0.1",
                ]
                .map(String::from),
            );
            let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
            Server::start_env(&data, &extra, &env)
        };
        Cluster {
            apis: vec![node("api", 0), node("api", 1)],
            workers: vec![node("worker", 0), node("worker", 1)],
            url: url.to_string(),
        }
    }

    /// The index of the worker whose log says it started attempt `attempt` of `job`.
    fn runner(&self, job: &str, attempt: u64) -> Option<usize> {
        let needle = format!("attempt={attempt}");
        self.workers.iter().position(|w| {
            w.log_text()
                .lines()
                .any(|l| l.contains("job started") && l.contains(job) && l.contains(&needle))
        })
    }
}

/// A job long enough to checkpoint a few times (no coarse stage: the job's own dome from
/// epoch 1, so a checkpoint every epoch) and short enough to end within seconds.
fn job_body(cloud: &Value) -> Value {
    json!({"cloud_id": cloud["id"], "frequency": 12, "epochs": 20, "coarse_to_fine": false, "refine_iterations": 2})
}

async fn upload_and_queue(c: &Client, api: &Server) -> String {
    let (st, cloud) = upload(c, api, IGEA).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    queue_job(c, api, job_body(&cloud)).await
}

/// Polls the job on `api` until `done` holds, at most `within`.
async fn wait_for(
    c: &Client,
    api: &Server,
    job: &str,
    within: Duration,
    what: &str,
    done: impl Fn(&Value) -> bool,
) -> Value {
    let deadline = Instant::now() + within;
    loop {
        let j = get_json(c, api, &format!("/v1/jobs/{job}")).await;
        if done(&j) {
            return j;
        }
        assert!(
            Instant::now() < deadline,
            "{what}: not within {within:?}: {j}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn epoch(j: &Value) -> u64 {
    j["progress"]["epoch"].as_u64().unwrap_or(0)
}

fn signal(s: &Server, sig: &str) {
    let st = Command::new("kill")
        .args([sig, &s.child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "kill {sig}");
}

fn counter(metrics: &str, name: &str) -> u64 {
    metrics
        .lines()
        .find_map(|l| l.strip_prefix(name)?.trim().parse().ok())
        .unwrap_or(0)
}

/// The job's `state` events, with the attempt of each `running` one.
async fn states(c: &Client, api: &Server, job: &str) -> Vec<String> {
    read_events(c, api, job, None, usize::MAX)
        .await
        .iter()
        .filter(|e| e.1 == "state")
        .map(|e| match e.2["attempt"].as_u64() {
            Some(a) => format!("{}({a})", e.2["state"].as_str().unwrap()),
            None => e.2["state"].as_str().unwrap().to_string(),
        })
        .collect()
}

/// Every artifact the job lists is served from both API nodes with the bytes its row's
/// hash names.
async fn assert_artifacts_whole(c: &Client, cl: &Cluster, job: &str) {
    let j = get_json(c, &cl.apis[0], &format!("/v1/jobs/{job}")).await;
    let names: Vec<String> = j["artifacts"]
        .as_object()
        .expect("artifacts")
        .keys()
        .cloned()
        .collect();
    assert!(names.iter().any(|n| n == "mesh.glb"), "{j}");
    for api in &cl.apis {
        for name in &names {
            let r = c
                .get(api.url(&format!("/v1/jobs/{job}/{name}")))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), StatusCode::OK, "{name}");
            let etag = r.headers()["etag"]
                .to_str()
                .unwrap()
                .trim_matches('"')
                .to_string();
            let bytes = r.bytes().await.unwrap();
            assert_eq!(sha_hex(&bytes), etag, "{name}: the file is not the row's");
        }
    }
}

/// kill -9 the worker running a job: the other worker resumes it from its checkpoint (the
/// dead node's sessions are gone, so the rescuer does not even wait for the lease) and
/// finishes it within lease + 10 s.
#[tokio::test(flavor = "multi_thread")]
async fn kill_9_of_the_running_worker_and_the_other_finishes_from_the_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres::shared().create_database();
    kill_9_of_the_running_worker(Cluster::start(dir.path(), &url, LEASE_S)).await;
}

/// The same on S3 (moto) with a data folder of each node's own, the cluster the blob store
/// is for: the other worker resumes from the checkpoint the dead one left in S3, and both
/// API nodes serve the artifacts it put there under its locked row.
#[tokio::test(flavor = "multi_thread")]
async fn kill_9_of_the_running_worker_on_s3_with_separate_data_folders() {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres::shared().create_database();
    let s3 = common::s3::shared();
    let store = s3.fresh_store();
    let blobs = Blobs::S3 {
        data: dir.path(),
        store: store.clone(),
        env: s3.env(),
    };
    let cl = Cluster::start_on(blobs, &url, LEASE_S);
    let id = kill_9_of_the_running_worker(cl).await;
    let keys = s3.keys(&store);
    for name in ["mesh.glb", "report.json", "weights.bin"] {
        let key = format!("jobs/{id}/{name}");
        assert!(keys.contains(&key), "{key} not in S3: {keys:?}");
    }
    assert!(
        !keys.contains(&format!("jobs/{id}/checkpoint.bin")),
        "the checkpoint outlived the job: {keys:?}"
    );
    for node in ["api-0", "api-1", "worker-0", "worker-1"] {
        let jobs = std::fs::read_dir(dir.path().join(node).join("jobs")).unwrap();
        assert_eq!(jobs.count(), 0, "{node} keeps job files of its own");
    }
}

/// Kills the worker running a fresh job and checks the other finishes it; returns its id.
async fn kill_9_of_the_running_worker(mut cl: Cluster) -> String {
    let c = client();
    let id = upload_and_queue(&c, &cl.apis[0]).await;
    wait_for(
        &c,
        &cl.apis[1],
        &id,
        Duration::from_secs(60),
        "a checkpoint",
        |j| j["state"] == "running" && epoch(j) >= 3,
    )
    .await;
    let a = cl.runner(&id, 1).expect("a worker runs it");
    cl.workers[a].kill9();
    let killed = Instant::now();
    let j = wait_for(
        &c,
        &cl.apis[1],
        &id,
        Duration::from_secs(3 + 10),
        "the other worker finishes it",
        |j| j["state"] == "succeeded" || j["state"] == "failed",
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert!(j["resumed_from_epoch"].as_u64().unwrap() > 0, "{j}");
    assert_eq!(j["attempts"], 2, "{j}");
    assert_eq!(cl.runner(&id, 2), Some(1 - a));
    eprintln!("killed → succeeded in {:?}", killed.elapsed());
    assert_eq!(
        states(&c, &cl.apis[0], &id).await,
        ["queued", "running(1)", "queued", "running(2)", "succeeded"]
    );
    let mut total = 0;
    for s in [&cl.apis[0], &cl.apis[1], &cl.workers[1 - a]] {
        total += counter(&metrics(&c, s).await, "cssm_lease_rescues_total");
    }
    assert_eq!(total, 1, "one node rescued it, once");
    assert_artifacts_whole(&c, &cl, &id).await;
    id
}

/// SIGSTOP the worker running a job past its lease: the job is rescued and the other worker
/// runs it; SIGCONT: the paused attempt finds its lease lost and stops, and nothing it wrote
/// afterwards shows. The job succeeds once, with the replacing attempt's artifacts.
#[tokio::test(flavor = "multi_thread")]
async fn a_worker_paused_past_its_lease_has_its_late_result_discarded() {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres::shared().create_database();
    let cl = Cluster::start(dir.path(), &url, LEASE_S);
    let c = client();
    let id = upload_and_queue(&c, &cl.apis[0]).await;
    wait_for(
        &c,
        &cl.apis[0],
        &id,
        Duration::from_secs(60),
        "a checkpoint",
        |j| j["state"] == "running" && epoch(j) >= 3,
    )
    .await;
    let a = cl.runner(&id, 1).expect("a worker runs it");
    signal(&cl.workers[a], "-STOP");
    let j = wait_for(
        &c,
        &cl.apis[1],
        &id,
        Duration::from_secs(3 + 10),
        "another attempt after the lease",
        |j| j["attempts"] == 2 && j["state"] != "queued",
    )
    .await;
    // The API can show the second attempt running a moment before its worker's log says so.
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while cl.runner(&id, 2).is_none() && std::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(cl.runner(&id, 2), Some(1 - a), "{j}");
    signal(&cl.workers[a], "-CONT");
    let paused = &cl.workers[a];
    let deadline = Instant::now() + Duration::from_secs(10);
    while counter(&metrics(&c, paused).await, "cssm_leases_lost_total") == 0 {
        assert!(
            Instant::now() < deadline,
            "the paused worker never noticed: {}",
            paused.log_text()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let j = wait_for(
        &c,
        &cl.apis[1],
        &id,
        Duration::from_secs(20),
        "the replacing attempt finishes",
        |j| j["state"] == "succeeded" || j["state"] == "failed",
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert_eq!(j["attempts"], 2, "{j}");
    // The paused attempt has stopped (its worker is free again) and wrote nothing more.
    let deadline = Instant::now() + Duration::from_secs(10);
    while !paused
        .log_text()
        .contains("discarded the result of an attempt that lost its lease")
    {
        assert!(Instant::now() < deadline, "{}", paused.log_text());
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let again = get_json(&c, &cl.apis[0], &format!("/v1/jobs/{id}")).await;
    assert_eq!(
        again["version"], j["version"],
        "written after the end: {again}"
    );
    assert_eq!(
        states(&c, &cl.apis[0], &id).await,
        ["queued", "running(1)", "queued", "running(2)", "succeeded"]
    );
    let events = read_events(&c, &cl.apis[0], &id, None, usize::MAX).await;
    assert_eq!(events.last().unwrap().1, "state", "nothing after the end");
    assert_artifacts_whole(&c, &cl, &id).await;
}

/// SIGTERM on the worker running a job hands it back at once: the other worker runs it
/// long before the (here 30 s) lease would have ended, and finishes it from the checkpoint.
#[tokio::test(flavor = "multi_thread")]
async fn sigterm_on_a_worker_hands_its_job_to_the_other_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres::shared().create_database();
    let mut cl = Cluster::start(dir.path(), &url, "30");
    let c = client();
    let id = upload_and_queue(&c, &cl.apis[0]).await;
    wait_for(
        &c,
        &cl.apis[0],
        &id,
        Duration::from_secs(60),
        "a checkpoint",
        |j| j["state"] == "running" && epoch(j) >= 3,
    )
    .await;
    let a = cl.runner(&id, 1).expect("a worker runs it");
    cl.workers[a].sigterm();
    wait_for(
        &c,
        &cl.apis[1],
        &id,
        Duration::from_secs(5),
        "the other worker takes it",
        |j| j["attempts"] == 2 && j["state"] == "running",
    )
    .await;
    assert!(cl.workers[a].wait_exit().success());
    let j = wait_state(&c, &cl.apis[1], &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert!(j["resumed_from_epoch"].as_u64().unwrap() > 0, "{j}");
    assert_eq!(cl.runner(&id, 2), Some(1 - a));
}

/// PostgreSQL restarts while a job runs and another waits: both succeed, the API nodes
/// answer again once it is back, and a follower of the running job on the other API node
/// keeps its stream through the restart and gets every event once.
#[tokio::test(flavor = "multi_thread")]
async fn a_postgresql_restart_mid_job_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let pg = Postgres::start();
    let url = pg.create_database();
    let cl = Cluster::start(dir.path(), &url, LEASE_S);
    let c = client();
    let (st, cloud) = upload(&c, &cl.apis[0], IGEA).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    let mut body = job_body(&cloud);
    let first = queue_job(&c, &cl.apis[0], body.clone()).await;
    body["seed"] = json!(2);
    let second = queue_job(&c, &cl.apis[1], body.clone()).await;
    wait_for(
        &c,
        &cl.apis[0],
        &first,
        Duration::from_secs(60),
        "a checkpoint",
        |j| j["state"] == "running" && epoch(j) >= 3,
    )
    .await;
    let (seen, follower) = spawn_follower(&c, &cl.apis[1], &first, None);
    let deadline = Instant::now() + Duration::from_secs(10);
    while seen.lock().unwrap().is_empty() {
        assert!(Instant::now() < deadline, "the follower got nothing");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    pg.pg_ctl_stop();
    let r = c
        .get(cl.apis[0].url(&format!("/v1/jobs/{first}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
    // Down for longer than a follower's safety poll, so that its node reads the table (and
    // fails) while the database is away.
    tokio::time::sleep(cssm::service::api::SAFETY_POLL + Duration::from_secs(1)).await;
    pg.pg_ctl_start();
    for id in [&first, &second] {
        let deadline = Instant::now() + Duration::from_secs(90);
        let j = loop {
            let r = c
                .get(cl.apis[1].url(&format!("/v1/jobs/{id}")))
                .send()
                .await
                .unwrap();
            if r.status() == StatusCode::OK {
                let j: Value = r.json().await.unwrap();
                if j["state"] == "succeeded" || j["state"] == "failed" {
                    break j;
                }
            }
            assert!(Instant::now() < deadline, "job {id} did not end");
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        assert_eq!(j["state"], "succeeded", "{j}");
        assert_artifacts_whole(&c, &cl, id).await;
    }
    let ended = tokio::time::timeout(Duration::from_secs(30), follower)
        .await
        .expect("the follower's stream did not end")
        .unwrap();
    assert!(ended, "the stream broke during the restart");
    let stored = table(&c, &cl.apis[1], &first).await;
    assert_every_event_once(&seen.lock().unwrap(), 0, &stored, "follower");
    drop(cl);
    let _ = &pg;
}

/// A split role on SQLite is refused at start-up: SQLite is one node's.
#[test]
fn split_roles_on_sqlite_are_refused() {
    for role in ["api", "worker"] {
        let err = refused(&["--role", role]);
        assert!(err.contains("SQLite is one node's database"), "{err}");
    }
    let err = refused(&["--lease-seconds", "1", "--heartbeat-seconds", "2"]);
    assert!(err.contains("--heartbeat-seconds"), "{err}");
    let err = refused(&["--node-id", "no spaces"]);
    assert!(err.contains("--node-id"), "{err}");
}

/// A worker serves health, readiness and metrics (with its role and id), and nothing of
/// the API; an API node's metrics carry its role too.
#[tokio::test(flavor = "multi_thread")]
async fn a_worker_serves_only_health_and_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres::shared().create_database();
    let cl = Cluster::start(dir.path(), &url, LEASE_S);
    let c = client();
    let w = &cl.workers[0];
    assert_eq!(
        c.get(w.url("/healthz")).send().await.unwrap().status(),
        StatusCode::OK
    );
    assert_eq!(
        c.get(w.url("/readyz")).send().await.unwrap().status(),
        StatusCode::OK
    );
    let m = metrics(&c, w).await;
    assert!(
        m.contains("cssm_node_info{node_id=\"worker-0\",role=\"worker\"} 1"),
        "{m}"
    );
    for name in [
        "cssm_queue_depth",
        "cssm_lease_rescues_total",
        "cssm_heartbeat_failures_total",
        "cssm_leases_lost_total",
    ] {
        assert!(m.contains(name), "{name}: {m}");
    }
    let r = c.get(w.url("/v1/jobs")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let m = metrics(&c, &cl.apis[1]).await;
    assert!(
        m.contains("cssm_node_info{node_id=\"api-1\",role=\"api\"} 1"),
        "{m}"
    );
    assert_eq!(
        c.get(cl.apis[1].url("/readyz"))
            .send()
            .await
            .unwrap()
            .status(),
        StatusCode::OK
    );
    let _ = &cl.url;
}

/// One event as a follower received it.
#[derive(Debug, Clone)]
struct Got {
    seq: u64,
    kind: String,
    data: Value,
    at: Instant,
}

impl Got {
    fn is_terminal(&self) -> bool {
        self.kind == "state"
            && matches!(
                self.data["state"].as_str(),
                Some("succeeded" | "failed" | "cancelled")
            )
    }
}

/// What one follower has received so far (shared with the task that reads its stream).
type Seen = Arc<Mutex<Vec<Got>>>;

/// Reads `job`'s event stream on `api` from `last` (sent as `Last-Event-ID`) as a browser
/// would, pushing each event into `seen` as it arrives, until the stream ends or breaks.
/// Returns whether it ended after the terminal event.
async fn follow(c: Client, api: String, job: String, last: Option<u64>, seen: Seen) -> bool {
    let mut req = c.get(format!("{api}/v1/jobs/{job}/events"));
    if let Some(id) = last {
        req = req.header("Last-Event-ID", id.to_string());
    }
    let Ok(resp) = req.send().await else {
        return false;
    };
    assert_eq!(resp.status(), StatusCode::OK);
    let mut stream = resp.bytes_stream().eventsource();
    while let Some(ev) = stream.next().await {
        let Ok(ev) = ev else {
            return false; // the node went away mid-stream
        };
        let got = Got {
            seq: ev.id.parse().expect("numeric event ids"),
            kind: ev.event.clone(),
            data: serde_json::from_str(&ev.data).expect("JSON data"),
            at: Instant::now(),
        };
        let terminal = got.is_terminal();
        seen.lock().unwrap().push(got);
        if terminal {
            return true;
        }
    }
    false
}

/// Starts [`follow`] on a task of its own.
fn spawn_follower(
    c: &Client,
    api: &Server,
    job: &str,
    last: Option<u64>,
) -> (Seen, tokio::task::JoinHandle<bool>) {
    let seen = Seen::default();
    let task = tokio::spawn(follow(
        c.clone(),
        api.base.clone(),
        job.to_string(),
        last,
        seen.clone(),
    ));
    (seen, task)
}

/// The job's whole stream as stored, read after its end.
async fn table(c: &Client, api: &Server, job: &str) -> Vec<(u64, String, Value)> {
    read_events(c, api, job, None, usize::MAX)
        .await
        .into_iter()
        .map(|(id, kind, data)| (id.parse().unwrap(), kind, data))
        .collect()
}

/// `got` is exactly the stored events after `last`, in order, ending with the terminal one.
fn assert_every_event_once(got: &[Got], last: u64, stored: &[(u64, String, Value)], who: &str) {
    let ids: Vec<u64> = got.iter().map(|g| g.seq).collect();
    let want: Vec<u64> = stored.iter().map(|e| e.0).filter(|&s| s > last).collect();
    assert_eq!(
        ids, want,
        "{who}: not every event after {last} once, in order"
    );
    for (g, e) in got.iter().zip(stored.iter().filter(|e| e.0 > last)) {
        assert_eq!((&g.kind, &g.data), (&e.1, &e.2), "{who}: event {}", g.seq);
    }
    assert!(
        got.last().is_some_and(Got::is_terminal),
        "{who}: it does not end with the terminal event"
    );
}

/// Waits until `done` holds for every follower's events, at most `within`.
async fn wait_followers(
    seen: &[Seen],
    within: Duration,
    what: &str,
    done: impl Fn(&[Got]) -> bool,
) {
    let deadline = Instant::now() + within;
    while !seen.iter().all(|s| done(&s.lock().unwrap())) {
        assert!(Instant::now() < deadline, "{what}: not within {within:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn progress_epoch(got: &[Got]) -> u64 {
    got.iter()
        .filter(|g| g.kind == "progress")
        .filter_map(|g| g.data["epoch"].as_u64())
        .max()
        .unwrap_or(0)
}

/// A follower on an API node of a job that a worker (another process) runs gets the job's
/// events live, in order, each once, from its `Last-Event-ID` to the terminal state: the
/// worker's announcement (`NOTIFY`) makes the follower's node read the rows from the table.
/// Live, not by the follower's safety poll (5 s without anything): once it caught up with the
/// stored events, none of the progress events that follow (every 0.1 s) comes more than
/// 2.5 s after the previous one.
#[tokio::test(flavor = "multi_thread")]
async fn a_follower_on_another_api_node_sees_the_workers_events_live_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres::shared().create_database();
    let cl = Cluster::start(dir.path(), &url, LEASE_S);
    let c = client();
    let id = upload_and_queue(&c, &cl.apis[1]).await;
    // From the start on the node that queued it, and on the other.
    let (from_start, a) = spawn_follower(&c, &cl.apis[0], &id, None);
    let (on_queuing_node, b) = spawn_follower(&c, &cl.apis[1], &id, None);
    wait_for(
        &c,
        &cl.apis[0],
        &id,
        Duration::from_secs(60),
        "a few epochs",
        |j| j["state"] == "running" && epoch(j) >= 2,
    )
    .await;
    // Mid-run, from a `Last-Event-ID`: the stored events first, then live ones.
    let (mid_run, m) = spawn_follower(&c, &cl.apis[0], &id, Some(2));
    for task in [a, b, m] {
        assert!(task.await.unwrap(), "a stream broke");
    }
    let stored = table(&c, &cl.apis[0], &id).await;
    assert_eq!(stored.last().unwrap().2["state"], "succeeded", "{stored:?}");
    for (seen, last, who) in [
        (&from_start, 0, "api-0 from the start"),
        (&on_queuing_node, 0, "api-1 from the start"),
        (&mid_run, 2, "api-0 from Last-Event-ID 2"),
    ] {
        assert_every_event_once(&seen.lock().unwrap(), last, &stored, who);
    }
    let mid_run = mid_run.lock().unwrap().clone();
    let last_progress = mid_run
        .iter()
        .rposition(|g| g.kind == "progress")
        .expect("progress after the join");
    let gaps: Vec<Duration> = mid_run[..=last_progress]
        .windows(2)
        .map(|w| w[1].at - w[0].at)
        .collect();
    let worst = gaps.iter().max().copied().unwrap_or_default();
    eprintln!(
        "{} events from Last-Event-ID 2, the longest wait {worst:?}",
        mid_run.len()
    );
    assert!(
        worst < Duration::from_millis(2500),
        "an event came {worst:?} after the previous one: not live ({} events)",
        mid_run.len()
    );
}

/// kill -9 of the API node several clients follow a job on, mid-job: each reconnects to the
/// other node with the id of the last event it got as `Last-Event-ID`, and what it got from
/// the two nodes together is every stored event exactly once, in order, ending with the
/// terminal one.
#[tokio::test(flavor = "multi_thread")]
async fn followers_of_a_killed_api_node_resume_on_the_other_and_miss_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let url = postgres::shared().create_database();
    let mut cl = Cluster::start(dir.path(), &url, LEASE_S);
    let c = client();
    let id = upload_and_queue(&c, &cl.apis[1]).await;
    let starts = [None, None, Some(1), Some(2)];
    let followers: Vec<(Seen, tokio::task::JoinHandle<bool>)> = starts
        .iter()
        .map(|&last| spawn_follower(&c, &cl.apis[0], &id, last))
        .collect();
    let seen: Vec<Seen> = followers.iter().map(|f| f.0.clone()).collect();
    wait_followers(
        &seen,
        Duration::from_secs(60),
        "epoch 3 at every follower",
        |g| progress_epoch(g) >= 3,
    )
    .await;
    cl.apis[0].kill9();
    let j = get_json(&c, &cl.apis[1], &format!("/v1/jobs/{id}")).await;
    assert_eq!(j["state"], "running", "the job ended before the kill: {j}");
    let mut resumed = Vec::new();
    for ((seen, task), start) in followers.into_iter().zip(starts) {
        assert!(
            !task.await.unwrap(),
            "a stream of the killed node ended cleanly"
        );
        let last = seen.lock().unwrap().last().map(|g| g.seq).or(start);
        resumed.push((seen, start, spawn_follower(&c, &cl.apis[1], &id, last)));
    }
    let stored_after = |seen: &Seen| seen.lock().unwrap().clone();
    let mut all = Vec::new();
    for (before, start, (after, task)) in resumed {
        assert!(task.await.unwrap(), "a resumed stream broke");
        let mut got = stored_after(&before);
        assert!(!got.is_empty() && !got.last().unwrap().is_terminal());
        got.extend(stored_after(&after));
        all.push((got, start.unwrap_or(0)));
    }
    let stored = table(&c, &cl.apis[1], &id).await;
    assert_eq!(stored.last().unwrap().2["state"], "succeeded", "{stored:?}");
    for (i, (got, start)) in all.iter().enumerate() {
        assert_every_event_once(got, *start, &stored, &format!("follower {i}"));
    }
}

/// The listening connection of the API node a client follows a job on is cut mid-job
/// (`pg_terminate_backend`): the node makes it again, listens again, its followers re-read
/// the table, and the client still gets every event once, in order, live (no wait as long
/// as the safety poll's).
#[tokio::test(flavor = "multi_thread")]
async fn a_cut_listener_connection_listens_again_and_its_followers_miss_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let pg = postgres::shared();
    let url = pg.create_database();
    let db = url.rsplit('/').next().unwrap();
    let cl = Cluster::start(dir.path(), &url, LEASE_S);
    let c = client();
    let id = upload_and_queue(&c, &cl.apis[1]).await;
    let (seen, task) = spawn_follower(&c, &cl.apis[0], &id, None);
    wait_followers(
        std::slice::from_ref(&seen),
        Duration::from_secs(60),
        "epoch 3",
        |g| progress_epoch(g) >= 3,
    )
    .await;
    let cut = pg.psql(&format!(
        "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity \
         WHERE datname = '{db}' AND application_name = 'cssm-node/api-0'"
    ));
    assert_eq!(cut, "1", "api-0 has one listening connection");
    assert!(task.await.unwrap(), "the stream broke");
    assert!(
        cl.apis[0].log_text().contains("listening again"),
        "{}",
        cl.apis[0].log_text()
    );
    let stored = table(&c, &cl.apis[0], &id).await;
    let got = seen.lock().unwrap().clone();
    assert_every_event_once(&got, 0, &stored, "the follower on api-0");
    let last_progress = got.iter().rposition(|g| g.kind == "progress").unwrap();
    let first_progress = got.iter().position(|g| g.kind == "progress").unwrap();
    let worst = got[first_progress..=last_progress]
        .windows(2)
        .map(|w| w[1].at - w[0].at)
        .max()
        .unwrap_or_default();
    assert!(worst < Duration::from_millis(2500), "a wait of {worst:?}");
}
