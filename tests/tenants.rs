//! Many tenants, one service (issue 13), on the real server with two API keys: workers take
//! the keys' jobs in turn (also across a kill -9), each key's own limit on queued and running
//! jobs (`429`), on stored bytes (`403`) and on its request rate (`429` with `Retry-After`
//! and the `RateLimit` fields), `GET /v1/usage`, the anonymous owner without keys, and
//! settings that refuse to start.

mod common;

use std::time::{Duration, Instant};

use common::*;
use reqwest::{header, Client, StatusCode};
use serde_json::{json, Value};

const ALICE: &str = "alice-key-7f3a9c2e41d8b6";
const BOB: &str = "bob-key-05e1c7aa93f24d";

type Got = (StatusCode, header::HeaderMap, Value);

/// The server with the two keys and `extra` settings, its data in `dir`.
fn keyed(dir: &std::path::Path, extra: &[&str]) -> Server {
    let keys = format!("{ALICE},{BOB}");
    let mut args = vec!["--api-keys", keys.as_str()];
    args.extend_from_slice(extra);
    Server::start(dir, &args)
}

async fn cloud_as(c: &Client, s: &Server, key: &str, bytes: Vec<u8>) -> String {
    let (st, _, body) = upload_as(c, s, key, bytes).await;
    assert!(
        st == StatusCode::CREATED || st == StatusCode::OK,
        "{st} {body}"
    );
    body["id"].as_str().unwrap().to_string()
}

async fn job_as(c: &Client, s: &Server, key: &str, body: Value) -> Got {
    send_json(c.post(s.url("/v1/jobs")).bearer_auth(key).json(&body)).await
}

async fn queue_as(c: &Client, s: &Server, key: &str, body: Value) -> String {
    let (st, _, j) = job_as(c, s, key, body).await;
    assert_eq!(st, StatusCode::ACCEPTED, "{j}");
    j["id"].as_str().unwrap().to_string()
}

async fn get_as(c: &Client, s: &Server, key: &str, path: &str) -> Value {
    let (st, _, body) = send_json(c.get(s.url(path)).bearer_auth(key)).await;
    assert_eq!(st, StatusCode::OK, "{path}: {body}");
    body
}

/// Polls `key`'s job until it is in one of `want` (at most 120 s).
async fn wait_as(c: &Client, s: &Server, key: &str, job: &str, want: &[&str]) -> Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let j = get_as(c, s, key, &format!("/v1/jobs/{job}")).await;
        if want.contains(&j["state"].as_str().unwrap_or("")) {
            return j;
        }
        assert!(
            Instant::now() < deadline,
            "job {job} stuck in {}",
            j["state"]
        );
        tokio::time::sleep(Duration::from_millis(40)).await;
    }
}

async fn cancel_as(c: &Client, s: &Server, key: &str, job: &str) {
    let (st, _, body) = send_json(
        c.post(s.url(&format!("/v1/jobs/{job}/cancel")))
            .bearer_auth(key),
    )
    .await;
    assert_eq!(st, StatusCode::ACCEPTED, "{body}");
}

fn started_at(j: &Value) -> time::OffsetDateTime {
    let t = j["timings"]["started_at"].as_str().expect("started");
    time::OffsetDateTime::parse(t, &time::format_description::well_known::Rfc3339).unwrap()
}

/// A job that runs for minutes (it is cancelled), and one that takes milliseconds.
fn long(cloud: &str) -> Value {
    json!({"cloud_id": cloud, "frequency": 16, "epochs": 500})
}
fn quick(cloud: &str) -> Value {
    json!({"cloud_id": cloud, "frequency": 2, "epochs": 1, "refine_iterations": 0, "conformal_map": false})
}

on_both_backends!(one_worker_takes_the_keys_jobs_in_turn);
async fn one_worker_takes_the_keys_jobs_in_turn() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed(
        dir.path(),
        &["--workers", "1", "--max-queued-per-owner", "32"],
    );
    let c = client();
    let igea = cloud_as(&c, &s, ALICE, std::fs::read(IGEA).unwrap()).await;
    let a_small = cloud_as(&c, &s, ALICE, cloud_xyz(400, 1)).await;
    let b_small = cloud_as(&c, &s, BOB, cloud_xyz(400, 2)).await;
    // Alice's first job holds the one worker while she queues 19 more and Bob queues one.
    let first = queue_as(&c, &s, ALICE, long(&igea)).await;
    wait_as(&c, &s, ALICE, &first, &["running"]).await;
    let mut alice = Vec::new();
    for _ in 0..19 {
        alice.push(queue_as(&c, &s, ALICE, quick(&a_small)).await);
    }
    let bob = queue_as(&c, &s, BOB, quick(&b_small)).await;
    cancel_as(&c, &s, ALICE, &first).await;
    let bob_job = wait_as(&c, &s, BOB, &bob, &["succeeded"]).await;
    let mut alice_jobs = Vec::new();
    for id in &alice {
        alice_jobs.push(wait_as(&c, &s, ALICE, id, &["succeeded"]).await);
    }
    // First come, first served would run all 19 of Alice's before Bob's: his job is the
    // next to start after her running one, before her second.
    let bob_start = started_at(&bob_job);
    for (i, j) in alice_jobs.iter().enumerate() {
        assert!(
            bob_start < started_at(j),
            "Alice's job {} of 20 started at {} before Bob's single job ({bob_start})",
            i + 2,
            started_at(j)
        );
    }
    // Within one key, oldest first.
    let starts: Vec<_> = alice_jobs.iter().map(started_at).collect();
    assert!(starts.windows(2).all(|w| w[0] < w[1]), "{starts:?}");
}

on_both_backends!(the_turn_is_durable_across_a_kill_and_restart);
async fn the_turn_is_durable_across_a_kill_and_restart() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = keyed(dir.path(), &["--workers", "1"]);
    let c = client();
    let igea = std::fs::read(IGEA).unwrap();
    let a_cloud = cloud_as(&c, &s, ALICE, igea.clone()).await;
    let b_cloud = cloud_as(&c, &s, BOB, igea).await;
    let a1 = queue_as(&c, &s, ALICE, long(&a_cloud)).await;
    wait_as(&c, &s, ALICE, &a1, &["running"]).await;
    let a2 = queue_as(&c, &s, ALICE, long(&a_cloud)).await;
    let b1 = queue_as(&c, &s, BOB, long(&b_cloud)).await;
    // Alice had the last turn when the server died. After the restart her interrupted job is
    // the oldest queued one, but the turn is Bob's, and the database remembers that.
    s.kill9();
    let s = keyed(dir.path(), &["--workers", "1"]);
    let b = wait_as(&c, &s, BOB, &b1, &["running"]).await;
    assert_eq!(b["attempts"], 1);
    for id in [&a1, &a2] {
        assert_eq!(
            get_as(&c, &s, ALICE, &format!("/v1/jobs/{id}")).await["state"],
            "queued"
        );
    }
    for (key, id) in [(ALICE, &a1), (ALICE, &a2), (BOB, &b1)] {
        cancel_as(&c, &s, key, id).await;
    }
}

on_both_backends!(each_key_has_its_own_limit_on_queued_and_running_jobs);
async fn each_key_has_its_own_limit_on_queued_and_running_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let s = keyed(
        dir.path(),
        &[
            "--workers",
            "1",
            "--max-queued-per-owner",
            "2",
            "--queue-capacity",
            "2",
        ],
    );
    let c = client();
    let igea = cloud_as(&c, &s, ALICE, std::fs::read(IGEA).unwrap()).await;
    let a_small = cloud_as(&c, &s, ALICE, cloud_xyz(400, 1)).await;
    let b_small = cloud_as(&c, &s, BOB, cloud_xyz(400, 2)).await;
    let running = queue_as(&c, &s, ALICE, long(&igea)).await;
    wait_as(&c, &s, ALICE, &running, &["running"]).await;
    let queued = queue_as(&c, &s, ALICE, quick(&a_small)).await;
    // Alice has two: one running, one queued. Her third is refused, naming her limit.
    let (st, h, body) = job_as(&c, &s, ALICE, quick(&a_small)).await;
    assert_problem(st, &h, &body, StatusCode::TOO_MANY_REQUESTS);
    assert_eq!(body["type"], "/problems/too-many-jobs");
    assert_eq!(body["limit"], "max_queued_per_owner");
    let retry: u64 = h[header::RETRY_AFTER].to_str().unwrap().parse().unwrap();
    assert!((1..=3600).contains(&retry), "{retry}");
    // Bob is not held back by Alice: his job is queued (one queued each: the queue of 2 is
    // full now, which his next job meets as the server's own limit).
    let b = queue_as(&c, &s, BOB, quick(&b_small)).await;
    let (st, h, body) = job_as(&c, &s, BOB, quick(&b_small)).await;
    assert_problem(st, &h, &body, StatusCode::TOO_MANY_REQUESTS);
    assert_eq!(body["type"], "/problems/queue-full");
    assert_eq!(body["limit"], "queue_capacity");
    // Usage says the same.
    let u = get_as(&c, &s, ALICE, "/v1/usage").await;
    assert_eq!(u["jobs"]["running"], 1);
    assert_eq!(u["jobs"]["queued"], 1);
    assert_eq!(u["active_jobs"], 2);
    assert_eq!(u["limits"]["max_queued_per_owner"], 2);
    assert_eq!(u["limits"]["queue_capacity"], 2);
    let u = get_as(&c, &s, BOB, "/v1/usage").await;
    assert_eq!(
        (u["jobs"]["queued"].clone(), u["active_jobs"].clone()),
        (json!(1), json!(1))
    );
    // A cancelled job frees its place at once.
    cancel_as(&c, &s, ALICE, &queued).await;
    wait_as(&c, &s, ALICE, &queued, &["cancelled"]).await;
    let again = queue_as(&c, &s, ALICE, quick(&a_small)).await;
    cancel_as(&c, &s, ALICE, &running).await;
    wait_as(&c, &s, ALICE, &again, &["succeeded"]).await;
    wait_as(&c, &s, BOB, &b, &["succeeded"]).await;
    let u = get_as(&c, &s, ALICE, "/v1/usage").await;
    assert_eq!(
        u["jobs"],
        json!({"queued": 0, "running": 0, "succeeded": 1, "failed": 0, "cancelled": 2})
    );
}

on_both_backends!(each_key_has_its_own_storage_allowance);
async fn each_key_has_its_own_storage_allowance() {
    let a = cloud_xyz(400, 1);
    let b = cloud_xyz(400, 2);
    let limit = a.len() as u64 + 1000;
    let dir = tempfile::tempdir().unwrap();
    let s = keyed(
        dir.path(),
        &[
            "--workers",
            "1",
            "--max-stored-bytes-per-owner",
            &limit.to_string(),
        ],
    );
    let c = client();
    let (st, _, cloud) = upload_as(&c, &s, ALICE, a.clone()).await;
    assert_eq!(st, StatusCode::CREATED);
    let cloud = cloud["id"].as_str().unwrap().to_string();
    // A second cloud would take Alice over: refused, nothing stored.
    let (st, h, body) = upload_as(&c, &s, ALICE, b.clone()).await;
    assert_problem(st, &h, &body, StatusCode::FORBIDDEN);
    assert_eq!(body["type"], "/problems/storage-quota-exceeded");
    assert_eq!(body["limit"], "max_stored_bytes_per_owner");
    let u = get_as(&c, &s, ALICE, "/v1/usage").await;
    assert_eq!(u["clouds"], 1);
    assert_eq!(
        u["stored_bytes"],
        json!({"clouds": a.len(), "artifacts": 0, "total": a.len()})
    );
    assert_eq!(u["limits"]["max_stored_bytes_per_owner"], limit);
    // The same bytes again store nothing new; Bob has his own allowance.
    let (st, _, _) = upload_as(&c, &s, ALICE, a.clone()).await;
    assert_eq!(st, StatusCode::OK);
    let (st, _, _) = upload_as(&c, &s, BOB, b.clone()).await;
    assert_eq!(st, StatusCode::CREATED);
    // Under the limit a job is accepted; its results count and take Alice over.
    let job = queue_as(&c, &s, ALICE, quick(&cloud)).await;
    let done = wait_as(&c, &s, ALICE, &job, &["succeeded"]).await;
    let mut artifact_bytes = 0;
    for (name, _) in done["artifacts"].as_object().unwrap() {
        let r = c
            .get(s.url(&format!("/v1/jobs/{job}/{name}")))
            .bearer_auth(ALICE)
            .send()
            .await
            .unwrap();
        artifact_bytes += r.bytes().await.unwrap().len();
    }
    assert!(artifact_bytes > 1000, "{artifact_bytes}");
    let u = get_as(&c, &s, ALICE, "/v1/usage").await;
    assert_eq!(
        u["stored_bytes"],
        json!({"clouds": a.len(), "artifacts": artifact_bytes, "total": a.len() + artifact_bytes})
    );
    // Over it: no new job, no one-shot upload (and the form leaves no cloud behind).
    let (st, h, body) = job_as(&c, &s, ALICE, quick(&cloud)).await;
    assert_problem(st, &h, &body, StatusCode::FORBIDDEN);
    assert_eq!(body["limit"], "max_stored_bytes_per_owner");
    let form = reqwest::multipart::Form::new()
        .part(
            "file",
            reqwest::multipart::Part::bytes(cloud_xyz(300, 9)).file_name("c.xyz"),
        )
        .text("params", json!({"frequency": 2, "epochs": 1}).to_string());
    let (st, h, body) =
        send_json(c.post(s.url("/v1/jobs")).bearer_auth(ALICE).multipart(form)).await;
    assert_problem(st, &h, &body, StatusCode::FORBIDDEN);
    assert_eq!(get_as(&c, &s, ALICE, "/v1/usage").await["clouds"], 1);
    // Deleting the job makes room again.
    let (st, _, _) = send_json(
        c.delete(s.url(&format!("/v1/jobs/{job}")))
            .bearer_auth(ALICE),
    )
    .await;
    assert_eq!(st, StatusCode::NO_CONTENT);
    let u = get_as(&c, &s, ALICE, "/v1/usage").await;
    assert_eq!(u["stored_bytes"]["total"], a.len());
    queue_as(&c, &s, ALICE, quick(&cloud)).await;
    // Bob's usage is his alone.
    let u = get_as(&c, &s, BOB, "/v1/usage").await;
    assert_eq!(
        u["stored_bytes"],
        json!({"clouds": b.len(), "artifacts": 0, "total": b.len()})
    );
    assert_eq!(u["active_jobs"], 0);
    assert_ne!(
        u["owner"],
        get_as(&c, &s, ALICE, "/v1/usage").await["owner"]
    );
}

on_both_backends!(each_key_has_its_own_request_rate);
async fn each_key_has_its_own_request_rate() {
    // One request per 1000 s after a burst of 3: the fourth must wait 1000 s.
    let dir = tempfile::tempdir().unwrap();
    let s = keyed(
        dir.path(),
        &["--rate-limit-per-s", "0.001", "--rate-limit-burst", "3"],
    );
    let c = client();
    let policy = "\"per-key\";q=3;w=3000";
    for (r, t) in [(2, 1000), (1, 2000), (0, 3000)] {
        let (st, h, body) = send_json(c.get(s.url("/v1/usage")).bearer_auth(ALICE)).await;
        assert_eq!(st, StatusCode::OK, "{body}");
        assert_eq!(h["ratelimit-policy"], policy);
        // `t`: seconds until the bucket is full again, (3 − r) / 0.001.
        assert_eq!(h["ratelimit"], format!("\"per-key\";r={r};t={t}").as_str());
        assert_eq!(body["rate_limit"], json!({"remaining": r, "reset_s": t}));
        assert_eq!(
            body["limits"]["rate_limit"],
            json!({"per_second": 0.001, "burst": 3, "policy": policy})
        );
    }
    // Out of tokens: any route, uploads too (their body is read, so the client gets the
    // answer), before anything else is looked at.
    for req in [
        c.get(s.url("/v1/usage")).bearer_auth(ALICE),
        c.get(s.url("/v1/jobs/no-such-job")).bearer_auth(ALICE),
        c.post(s.url("/v1/clouds"))
            .bearer_auth(ALICE)
            .header(header::CONTENT_TYPE, "application/octet-stream")
            .body(cloud_xyz(2000, 3)),
    ] {
        let (st, h, body) = send_json(req).await;
        assert_problem(st, &h, &body, StatusCode::TOO_MANY_REQUESTS);
        assert_eq!(body["type"], "/problems/rate-limited");
        assert_eq!(body["limit"], "rate_limit_per_s");
        assert_eq!(h[header::RETRY_AFTER], "1000");
        assert_eq!(h["ratelimit"], "\"per-key\";r=0;t=1000");
        assert_eq!(h["ratelimit-policy"], policy);
    }
    // Bob's bucket is his own, and requests without a valid key take from nobody's.
    for _ in 0..5 {
        let (st, h, _) = send_json(
            c.get(s.url("/v1/usage"))
                .bearer_auth("not-a-key-0123456789"),
        )
        .await;
        assert_eq!(st, StatusCode::UNAUTHORIZED);
        assert!(h.get("ratelimit").is_none());
    }
    let (st, h, _) = send_json(c.get(s.url("/v1/jobs")).bearer_auth(BOB)).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(h["ratelimit"], "\"per-key\";r=2;t=1000");
    // Outside /v1 nothing is limited.
    let r = c.get(s.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.headers().get("ratelimit").is_none());
}

on_both_backends!(without_keys_everything_is_one_anonymous_owner);
async fn without_keys_everything_is_one_anonymous_owner() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(
        dir.path(),
        &["--workers", "1", "--max-queued-per-owner", "1"],
    );
    let c = client();
    let r = c.get(s.url("/v1/usage")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    // No rate limit by default: no RateLimit fields.
    assert!(r.headers().get("ratelimit").is_none());
    let u: Value = r.json().await.unwrap();
    assert_eq!(
        u,
        json!({
            "owner": "anonymous",
            "jobs": {"queued": 0, "running": 0, "succeeded": 0, "failed": 0, "cancelled": 0},
            "active_jobs": 0,
            "clouds": 0,
            "stored_bytes": {"clouds": 0, "artifacts": 0, "total": 0},
            "limits": {"max_queued_per_owner": 1, "max_stored_bytes_per_owner": null, "queue_capacity": 64, "rate_limit": null},
            "rate_limit": null,
        })
    );
    let igea = std::fs::read(IGEA).unwrap();
    let (_, cloud) = upload(&c, &s, IGEA).await;
    let job = queue_job(&c, &s, long(cloud["id"].as_str().unwrap())).await;
    // The one owner's limit is the whole server's.
    let r = create_job(&c, &s, long(cloud["id"].as_str().unwrap())).await;
    assert_eq!(r.status(), StatusCode::TOO_MANY_REQUESTS);
    assert_eq!(
        r.json::<Value>().await.unwrap()["limit"],
        "max_queued_per_owner"
    );
    let u = get_json(&c, &s, "/v1/usage").await;
    assert_eq!(u["active_jobs"], 1);
    assert_eq!(u["stored_bytes"]["clouds"], igea.len());
    c.post(s.url(&format!("/v1/jobs/{job}/cancel")))
        .send()
        .await
        .unwrap();
    wait_state(&c, &s, &job, &["cancelled"]).await;
    // The defaults: 16 jobs per owner, no storage or rate limit.
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let u = get_json(&c, &s, "/v1/usage").await;
    assert_eq!(
        u["limits"],
        json!({"max_queued_per_owner": 16, "max_stored_bytes_per_owner": null, "queue_capacity": 64, "rate_limit": null})
    );
    // 0 turns the job limit off.
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start_env(dir.path(), &[], &[("CSSM_MAX_QUEUED_PER_OWNER", "0")]);
    assert!(get_json(&c, &s, "/v1/usage").await["limits"]["max_queued_per_owner"].is_null());
}

#[test]
fn bad_limits_stop_the_server_at_start_up() {
    for rate in ["-1", "NaN", "inf", "2000000"] {
        let e = refused(&[&format!("--rate-limit-per-s={rate}")]);
        assert!(e.contains("--rate-limit-per-s"), "{rate}: {e}");
    }
    let e = refused(&["--rate-limit-per-s", "5", "--rate-limit-burst", "0"]);
    assert!(e.contains("--rate-limit-burst"), "{e}");
    for (flag, v) in [
        ("--max-queued-per-owner", "-1"),
        ("--max-queued-per-owner", "many"),
        ("--max-stored-bytes-per-owner", "1GB"),
        ("--rate-limit-burst", "4294967296"),
    ] {
        let e = refused(&[&format!("{flag}={v}")]);
        assert!(e.contains(flag), "{flag} {v}: {e}");
    }
}
