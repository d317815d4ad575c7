//! Webhooks on the real server: real receivers (axum on 127.0.0.1 in the test) that check the
//! Standard Webhooks signature with their own HMAC, the job's exact `GET` body, retries after
//! a `500` and after a slow receiver's time-out (each attempt in `/deliveries`), the SSRF
//! refusals without `--allow-private-callbacks` (at creation, and again at the attempt after
//! a restart without the flag), a delivery that survives kill -9 while its receiver is down,
//! per-key secrets and another key's `404`, and a second node on PostgreSQL that leaves the
//! first's attempt in flight alone.

mod common;

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::body::Bytes;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode as AxumStatus};
use base64::engine::general_purpose::STANDARD;
use base64::Engine;
use common::*;
use hmac::{Hmac, Mac};
use reqwest::{Client, StatusCode};
use serde_json::{json, Value};
use sha2::Sha256;

/// The signing key's bytes; the server gets them as `whsec_` + base64.
const KEY: &[u8; 32] = b"test-webhook-key-0123456789abcde";
const KEY_B: &[u8; 24] = b"second-owner-key-0123456";

fn secret(key: &[u8]) -> String {
    format!("whsec_{}", STANDARD.encode(key))
}

/// The Standard Webhooks check, written from the specification: HMAC-SHA256 over
/// `{id}.{timestamp}.{body}`, base64, one of the space-separated `v1,` signatures.
fn signature_ok(key: &[u8], headers: &HeaderMap, body: &[u8]) -> bool {
    let h = |n: &str| headers.get(n).and_then(|v| v.to_str().ok()).unwrap_or("");
    let mut mac = Hmac::<Sha256>::new_from_slice(key).unwrap();
    mac.update(format!("{}.{}.", h("webhook-id"), h("webhook-timestamp")).as_bytes());
    mac.update(body);
    let want = format!("v1,{}", STANDARD.encode(mac.finalize().into_bytes()));
    h("webhook-signature").split(' ').any(|s| s == want)
}

/// What a receiver answers, request by request (then `200`).
#[derive(Clone, Copy)]
enum Reply {
    Status(u16),
    /// Waits this long before answering `200`.
    Slow(Duration),
}

struct Hit {
    headers: HeaderMap,
    body: Bytes,
}

#[derive(Clone, Default)]
struct Receiver {
    hits: Arc<Mutex<Vec<Hit>>>,
    script: Arc<Mutex<VecDeque<Reply>>>,
}

async fn receive(State(r): State<Receiver>, headers: HeaderMap, body: Bytes) -> AxumStatus {
    r.hits.lock().unwrap().push(Hit { headers, body });
    let reply = r.script.lock().unwrap().pop_front();
    match reply {
        Some(Reply::Status(s)) => AxumStatus::from_u16(s).unwrap(),
        Some(Reply::Slow(d)) => {
            tokio::time::sleep(d).await;
            AxumStatus::OK
        }
        None => AxumStatus::OK,
    }
}

impl Receiver {
    /// A receiver on `listener`; its URL is `http://127.0.0.1:PORT/hook`.
    fn serve(listener: tokio::net::TcpListener, script: &[Reply]) -> (Receiver, String) {
        let r = Receiver::default();
        r.script.lock().unwrap().extend(script.iter().copied());
        let url = format!("http://{}/hook", listener.local_addr().unwrap());
        let app = axum::Router::new()
            .route("/hook", axum::routing::post(receive))
            .with_state(r.clone());
        tokio::spawn(async move { axum::serve(listener, app).await });
        (r, url)
    }

    async fn start(script: &[Reply]) -> (Receiver, String) {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        Receiver::serve(l, script)
    }

    fn hits(&self) -> Vec<(HeaderMap, Bytes)> {
        self.hits
            .lock()
            .unwrap()
            .iter()
            .map(|h| (h.headers.clone(), h.body.clone()))
            .collect()
    }
}

/// A server that may call the test's receivers, with a short retry base and time-out.
fn server(data: &std::path::Path, extra: &[&str]) -> Server {
    let secret = secret(KEY);
    let mut args = vec![
        "--workers",
        "1",
        "--allow-private-callbacks",
        "--webhook-retry-base-s",
        "1",
        "--webhook-timeout-s",
        "1",
    ];
    args.extend_from_slice(extra);
    Server::start_env(data, &args, &[("CSSM_WEBHOOK_SECRET", secret.as_str())])
}

/// A tiny job on a small cloud of its own (`seed` keeps clouds apart).
async fn tiny_job(c: &Client, s: &Server, seed: u64, callback: &str) -> String {
    let (st, _, cloud) = upload_bytes(c, s, cloud_xyz(400, seed)).await;
    assert!(st.is_success(), "{cloud}");
    queue_job(
        c,
        s,
        json!({"cloud_id": cloud["id"], "frequency": 2, "epochs": 1, "refine_iterations": 0, "callback_url": callback}),
    )
    .await
}

/// Polls the job's deliveries (at most 60 s) until `done` holds for the first one.
async fn wait_delivery(c: &Client, s: &Server, job: &str, done: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let r = c
            .get(s.url(&format!("/v1/jobs/{job}/deliveries")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK);
        let list: Value = r.json().await.unwrap();
        if let Some(d) = list["items"].get(0) {
            if done(d) {
                assert_eq!(list["items"].as_array().unwrap().len(), 1, "{list}");
                return d.clone();
            }
        }
        assert!(Instant::now() < deadline, "delivery of {job} stuck: {list}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn state_is(want: &'static str) -> impl Fn(&Value) -> bool {
    move |d| d["state"] == want
}

fn header_of<'a>(h: &'a HeaderMap, name: &str) -> &'a str {
    h.get(name).and_then(|v| v.to_str().ok()).unwrap_or("")
}

on_both_backends!(a_finished_job_is_posted_signed_with_its_exact_get_body);
async fn a_finished_job_is_posted_signed_with_its_exact_get_body() {
    let (recv, url) = Receiver::start(&[]).await;
    let dir = tempfile::tempdir().unwrap();
    let s = server(dir.path(), &[]);
    let c = client();
    let job = tiny_job(&c, &s, 1, &url).await;
    let d = wait_delivery(&c, &s, &job, state_is("delivered")).await;
    assert_eq!(d["event"], "job.succeeded");
    assert_eq!(d["url"], url.as_str());
    assert!(
        d["next_attempt_at"].is_null() && d["finished_at"].is_string(),
        "{d}"
    );
    let attempts = d["attempts"].as_array().unwrap();
    assert_eq!(attempts.len(), 1, "{d}");
    assert_eq!(attempts[0]["status_code"], 200);
    assert!(attempts[0]["error"].is_null());

    let hits = recv.hits();
    assert_eq!(hits.len(), 1);
    let (h, body) = &hits[0];
    assert!(
        signature_ok(KEY, h, body),
        "signature does not verify: {h:?}"
    );
    assert!(!signature_ok(KEY_B, h, body), "another key must not verify");
    assert_eq!(header_of(h, "webhook-id"), d["id"].as_str().unwrap());
    let ts: i64 = header_of(h, "webhook-timestamp").parse().unwrap();
    let now = time::OffsetDateTime::now_utc().unix_timestamp();
    assert!(
        (now - ts).abs() < 120,
        "timestamp {ts} is not about now ({now})"
    );
    assert_eq!(header_of(h, "content-type"), "application/json");
    assert!(header_of(h, "user-agent").starts_with("cssm-webhooks/"));
    // The body is the job exactly as GET /v1/jobs/{id} answers it now.
    let got = get_bytes(&c, &s, &format!("/v1/jobs/{job}")).await;
    assert_eq!(&body[..], &got[..], "webhook body and GET body differ");
    let j: Value = serde_json::from_slice(body).unwrap();
    assert_eq!(j["state"], "succeeded");
    assert_eq!(j["request"]["callback_url"], url.as_str());
    assert_eq!(
        j["links"]["deliveries"],
        format!("/v1/jobs/{job}/deliveries")
    );

    // The one-shot form takes callback_url in its params, like every job parameter.
    let form_job = queue_one_shot(
        &c,
        &s,
        cloud_xyz(400, 2),
        "c.xyz",
        json!({"frequency": 2, "epochs": 1, "refine_iterations": 0, "callback_url": url}),
    )
    .await;
    wait_delivery(&c, &s, &form_job, state_is("delivered")).await;
    let hits = recv.hits();
    assert_eq!(hits.len(), 2);
    assert!(signature_ok(KEY, &hits[1].0, &hits[1].1));
    let j: Value = serde_json::from_slice(&hits[1].1).unwrap();
    assert_eq!(j["id"], form_job.as_str());
    assert_ne!(
        header_of(&hits[1].0, "webhook-id"),
        header_of(&hits[0].0, "webhook-id")
    );

    // A job without callback_url has no deliveries; an unknown job is 404.
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(400, 3)).await;
    assert!(st.is_success());
    let plain = queue_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 2, "epochs": 1, "refine_iterations": 0}),
    )
    .await;
    let list = get_json(&c, &s, &format!("/v1/jobs/{plain}/deliveries")).await;
    assert_eq!(list, json!({"items": []}));
    let r = c
        .get(s.url("/v1/jobs/nope/deliveries"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    // Deleting a delivered job takes its deliveries with it.
    let r = c
        .delete(s.url(&format!("/v1/jobs/{job}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    let r = c
        .get(s.url(&format!("/v1/jobs/{job}/deliveries")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
}

on_both_backends!(a_cancelled_job_is_posted_too);
/// A queued job that is cancelled is posted too (`job.cancelled`), with its cancelled state.
async fn a_cancelled_job_is_posted_too() {
    let (recv, url) = Receiver::start(&[]).await;
    let dir = tempfile::tempdir().unwrap();
    let s = server(dir.path(), &[]);
    let c = client();
    let (_, _, cloud) = upload_bytes(&c, &s, cloud_xyz(2000, 61)).await;
    // The only worker is busy with a long job, so the next one stays queued.
    let long = queue_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 16, "epochs": 1000}),
    )
    .await;
    wait_state(&c, &s, &long, &["running"]).await;
    let queued = tiny_job(&c, &s, 62, &url).await;
    let r = c
        .post(s.url(&format!("/v1/jobs/{queued}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let d = wait_delivery(&c, &s, &queued, state_is("delivered")).await;
    assert_eq!(d["event"], "job.cancelled");
    let hits = recv.hits();
    assert_eq!(hits.len(), 1);
    assert!(signature_ok(KEY, &hits[0].0, &hits[0].1));
    let j: Value = serde_json::from_slice(&hits[0].1).unwrap();
    assert_eq!(
        (j["id"].as_str(), j["state"].as_str()),
        (Some(queued.as_str()), Some("cancelled"))
    );
    let r = c
        .post(s.url(&format!("/v1/jobs/{long}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::ACCEPTED);
}

on_both_backends!(a_500_is_retried_with_the_same_id_and_every_attempt_is_listed);
async fn a_500_is_retried_with_the_same_id_and_every_attempt_is_listed() {
    let (recv, url) = Receiver::start(&[Reply::Status(500), Reply::Status(503)]).await;
    let dir = tempfile::tempdir().unwrap();
    let s = server(dir.path(), &[]);
    let c = client();
    let job = tiny_job(&c, &s, 11, &url).await;
    // Between the attempts the delivery is pending, with the failed attempt and a next try.
    let pending = wait_delivery(&c, &s, &job, |d| {
        d["attempts"].as_array().is_some_and(|a| a.len() == 1)
    })
    .await;
    if pending["state"] == "pending" {
        assert!(pending["next_attempt_at"].is_string(), "{pending}");
    }
    assert_eq!(pending["attempts"][0]["status_code"], 500);
    let d = wait_delivery(&c, &s, &job, state_is("delivered")).await;
    let codes: Vec<&Value> = d["attempts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| &a["status_code"])
        .collect();
    assert_eq!(codes, [&json!(500), &json!(503), &json!(200)], "{d}");
    let ns: Vec<i64> = d["attempts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["n"].as_i64().unwrap())
        .collect();
    assert_eq!(ns, [1, 2, 3]);
    // Backoff: the second wait (base 1 s doubled, jitter ≥ 0.75) is at least 1.5 s.
    let at = |i: usize| {
        time::OffsetDateTime::parse(
            d["attempts"][i]["at"].as_str().unwrap(),
            &time::format_description::well_known::Rfc3339,
        )
        .unwrap()
    };
    assert!((at(1) - at(0)).as_seconds_f64() >= 0.7, "{d}");
    assert!((at(2) - at(1)).as_seconds_f64() >= 1.4, "{d}");
    let hits = recv.hits();
    assert_eq!(hits.len(), 3);
    let id = header_of(&hits[0].0, "webhook-id").to_string();
    for (h, body) in &hits {
        assert_eq!(header_of(h, "webhook-id"), id, "one id across retries");
        assert!(signature_ok(KEY, h, body));
        assert_eq!(body, &hits[0].1, "the same body on every attempt");
    }
}

on_both_backends!(a_slow_receiver_times_out_and_is_retried);
async fn a_slow_receiver_times_out_and_is_retried() {
    let (recv, url) = Receiver::start(&[Reply::Slow(Duration::from_secs(4))]).await;
    let dir = tempfile::tempdir().unwrap();
    let s = server(dir.path(), &[]);
    let c = client();
    let job = tiny_job(&c, &s, 21, &url).await;
    let d = wait_delivery(&c, &s, &job, state_is("delivered")).await;
    let a = d["attempts"].as_array().unwrap();
    assert_eq!(a.len(), 2, "{d}");
    assert!(a[0]["status_code"].is_null(), "{d}");
    assert!(a[0]["error"].as_str().unwrap().contains("timed out"), "{d}");
    let ms = a[0]["duration_ms"].as_i64().unwrap();
    assert!(
        (900..3500).contains(&ms),
        "the 1 s time-out cut it off: {ms} ms"
    );
    assert_eq!(a[1]["status_code"], 200);
    assert_eq!(recv.hits().len(), 2);
}

on_both_backends!(callbacks_to_internal_addresses_and_malformed_urls_are_refused);
async fn callbacks_to_internal_addresses_and_malformed_urls_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let secret = secret(KEY);
    // No --allow-private-callbacks here.
    let s = Server::start_env(dir.path(), &[], &[("CSSM_WEBHOOK_SECRET", secret.as_str())]);
    let c = client();
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(400, 31)).await;
    assert!(st.is_success());
    let job_with = |url: &str| json!({"cloud_id": cloud["id"], "frequency": 2, "epochs": 1, "callback_url": url});
    for (url, kind) in [
        ("http://127.0.0.1:9/hook", "callback-url-forbidden"),
        ("http://localhost:9/hook", "callback-url-forbidden"),
        ("http://[::1]:9/hook", "callback-url-forbidden"),
        ("http://[::ffff:127.0.0.1]/hook", "callback-url-forbidden"),
        ("https://10.1.2.3/hook", "callback-url-forbidden"),
        (
            "http://169.254.169.254/latest/meta-data",
            "callback-url-forbidden",
        ),
        ("http://0.0.0.0:8080/", "callback-url-forbidden"),
        ("not a url", "callback-url"),
        ("/relative/path", "callback-url"),
        ("ftp://example.com/hook", "callback-url"),
        ("http://user:pw@example.com/hook", "callback-url"),
        ("http://example.com/hook#frag", "callback-url"),
    ] {
        let r = create_job(&c, &s, job_with(url)).await;
        let (status, headers) = (r.status(), r.headers().clone());
        let body: Value = r.json().await.unwrap();
        assert_problem(status, &headers, &body, StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(body["type"], format!("/problems/{kind}"), "{url}: {body}");
        assert_eq!(body["field"], "callback_url", "{url}");
    }
    let long = format!("https://example.com/{}", "a".repeat(3000));
    let r = create_job(&c, &s, job_with(&long)).await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    // The one-shot form is checked the same way (and keeps no cloud).
    let r = create_one_shot(
        &c,
        &s,
        cloud_xyz(400, 32),
        "c.xyz",
        json!({"callback_url": "http://localhost/x"}),
    )
    .await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["type"], "/problems/callback-url-forbidden");
    let jobs = get_json(&c, &s, "/v1/jobs").await;
    assert_eq!(jobs["items"], json!([]), "no job was created");
    drop(s);

    // Without any secret, callback_url is refused: webhooks are never sent unsigned.
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--allow-private-callbacks"]);
    let (_, _, cloud) = upload_bytes(&c, &s, cloud_xyz(400, 33)).await;
    let r = create_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "callback_url": "http://127.0.0.1:9/hook"}),
    )
    .await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["type"], "/problems/webhook-secret-missing");
    assert_eq!(body["field"], "callback_url");
}

on_both_backends!(a_pending_delivery_survives_kill_9_and_the_address_is_checked_again_per_attempt);
/// The receiver is down when the job ends; the server is killed with the delivery pending
/// and restarted; the delivery goes out once the receiver is back, with the same id. Then a
/// restart without `--allow-private-callbacks` refuses the same address at the attempt.
async fn a_pending_delivery_survives_kill_9_and_the_address_is_checked_again_per_attempt() {
    // A port with nobody listening: bind, note it, close.
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let url = format!("http://127.0.0.1:{port}/hook");
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let mut s = server(&data, &[]);
    let c = client();
    let job = tiny_job(&c, &s, 41, &url).await;
    wait_state(&c, &s, &job, &["succeeded"]).await;
    let first = wait_delivery(&c, &s, &job, |d| {
        d["attempts"].as_array().is_some_and(|a| !a.is_empty())
    })
    .await;
    assert_eq!(first["state"], "pending", "{first}");
    let err = first["attempts"][0]["error"].as_str().unwrap();
    assert!(err.contains("connect"), "{err}");
    assert!(first["attempts"][0]["status_code"].is_null());
    s.kill9();

    let listener = tokio::net::TcpListener::bind(("127.0.0.1", port))
        .await
        .unwrap();
    let (recv, same) = Receiver::serve(listener, &[]);
    assert_eq!(same, url);
    let mut s = server(&data, &[]);
    let d = wait_delivery(&c, &s, &job, state_is("delivered")).await;
    assert_eq!(d["id"], first["id"]);
    let hits = recv.hits();
    assert_eq!(hits.len(), 1);
    assert_eq!(
        header_of(&hits[0].0, "webhook-id"),
        first["id"].as_str().unwrap()
    );
    assert!(signature_ok(KEY, &hits[0].0, &hits[0].1));
    let a = d["attempts"].as_array().unwrap();
    assert!(
        a.len() >= 2 && a.last().unwrap()["status_code"] == 200,
        "{d}"
    );
    let j: Value = serde_json::from_slice(&hits[0].1).unwrap();
    assert_eq!(j["state"], "succeeded");

    // A second job whose receiver is down; the server restarts without the flag: the
    // attempt refuses the loopback address instead of calling it.
    let down = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let job2 = tiny_job(&c, &s, 42, &format!("http://127.0.0.1:{down}/hook")).await;
    wait_delivery(&c, &s, &job2, |d| {
        d["attempts"].as_array().is_some_and(|a| !a.is_empty())
    })
    .await;
    s.kill9();
    let secret = secret(KEY);
    let s = Server::start_env(
        &data,
        &["--webhook-retry-base-s", "1"],
        &[("CSSM_WEBHOOK_SECRET", secret.as_str())],
    );
    let d = wait_delivery(&c, &s, &job2, |d| {
        d["attempts"].as_array().is_some_and(|a| {
            a.iter().any(|a| {
                a["error"]
                    .as_str()
                    .is_some_and(|e| e.starts_with("refused"))
            })
        })
    })
    .await;
    let last = d["attempts"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(
        last["error"], "refused: 127.0.0.1 is a loopback address",
        "{d}"
    );
}

on_both_backends!(secrets_are_per_key_and_deliveries_are_the_owners_alone);
async fn secrets_are_per_key_and_deliveries_are_the_owners_alone() {
    const ALICE: &str = "alice-webhook-key-7f3a9c2e";
    const BOB: &str = "bob-webhook-key-05e1c7aa";
    const CAROL: &str = "carol-webhook-key-9b2d44f1";
    let (recv, url) = Receiver::start(&[]).await;
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys");
    std::fs::write(
        &keys,
        format!(
            "# alice and bob sign with their own secrets, carol has none\n{ALICE} webhook_secret={}\n{BOB}\twebhook_secret={}\n{CAROL}\n",
            secret(KEY),
            secret(KEY_B)
        ),
    )
    .unwrap();
    let data = dir.path().join("data");
    let s = Server::start(
        &data,
        &[
            "--api-keys-file",
            keys.to_str().unwrap(),
            "--allow-private-callbacks",
        ],
    );
    let c = client();
    let mut jobs = Vec::new();
    for (key, seed) in [(ALICE, 51), (BOB, 52)] {
        let r = c
            .post(s.url("/v1/clouds"))
            .bearer_auth(key)
            .body(cloud_xyz(400, seed))
            .send()
            .await
            .unwrap();
        let cloud: Value = r.json().await.unwrap();
        let r = c
            .post(s.url("/v1/jobs"))
            .bearer_auth(key)
            .json(&json!({"cloud_id": cloud["id"], "frequency": 2, "epochs": 1, "refine_iterations": 0, "callback_url": url}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::ACCEPTED);
        jobs.push(
            r.json::<Value>().await.unwrap()["id"]
                .as_str()
                .unwrap()
                .to_string(),
        );
    }
    let deadline = Instant::now() + Duration::from_secs(60);
    while recv.hits().len() < 2 {
        assert!(Instant::now() < deadline, "both webhooks arrive");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    for (h, body) in recv.hits() {
        let j: Value = serde_json::from_slice(&body).unwrap();
        let key: &[u8] = if j["id"] == jobs[0].as_str() {
            KEY
        } else {
            KEY_B
        };
        assert!(
            signature_ok(key, &h, &body),
            "each owner's own secret signs"
        );
    }
    let deliveries = |key: &'static str, job: String| {
        c.get(s.url(&format!("/v1/jobs/{job}/deliveries")))
            .bearer_auth(key)
            .send()
    };
    let r = deliveries(ALICE, jobs[0].clone()).await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let own: Value = r.json().await.unwrap();
    assert_eq!(own["items"].as_array().unwrap().len(), 1);
    for (key, job) in [(BOB, &jobs[0]), (CAROL, &jobs[0]), (ALICE, &jobs[1])] {
        let r = deliveries(key, job.clone()).await.unwrap();
        let (status, headers) = (r.status(), r.headers().clone());
        let body: Value = r.json().await.unwrap();
        assert_problem(status, &headers, &body, StatusCode::NOT_FOUND);
        assert_eq!(body["type"], "/problems/not-found");
    }
    let r = c
        .get(s.url(&format!("/v1/jobs/{}/deliveries", jobs[0])))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    // Carol has no secret and there is no default: her callback_url is refused.
    let r = c
        .post(s.url("/v1/clouds"))
        .bearer_auth(CAROL)
        .body(cloud_xyz(400, 53))
        .send()
        .await
        .unwrap();
    let cloud: Value = r.json().await.unwrap();
    let r = c
        .post(s.url("/v1/jobs"))
        .bearer_auth(CAROL)
        .json(&json!({"cloud_id": cloud["id"], "callback_url": url}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["type"], "/problems/webhook-secret-missing");
    // Secrets never reach the log.
    let log = s.log_text();
    assert!(!log.contains(&secret(KEY)[6..]) && !log.contains(&secret(KEY_B)[6..]));
}

/// On a shared database a node that starts ends its own delivery leases only: while one
/// node's attempt waits on a slow receiver, a second node starting on the same database
/// must not take the delivery and post it again.
#[tokio::test(flavor = "multi_thread")]
async fn a_node_starting_on_postgresql_does_not_repeat_another_nodes_attempt_in_flight() {
    backend::run(backend::Backend::Postgres, async {
        let (recv, url) = Receiver::start(&[Reply::Slow(Duration::from_secs(6))]).await;
        let dir = tempfile::tempdir().unwrap();
        let (first, second) = (dir.path().join("a"), dir.path().join("b"));
        let secret = secret(KEY);
        let node = |data: &std::path::Path| {
            let args = [
                "--workers",
                "1",
                "--allow-private-callbacks",
                "--webhook-timeout-s",
                "10",
            ];
            Server::start_env(data, &args, &[("CSSM_WEBHOOK_SECRET", secret.as_str())])
        };
        let a = node(&first);
        let c = client();
        let job = tiny_job(&c, &a, 51, &url).await;
        // The attempt is in flight once the receiver holds it.
        let deadline = Instant::now() + Duration::from_secs(60);
        while recv.hits().is_empty() {
            assert!(Instant::now() < deadline, "no attempt reached the receiver");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        backend::share(&first, &second);
        let b = node(&second);
        let d = wait_delivery(&c, &b, &job, state_is("delivered")).await;
        // Long enough for the second node's loop to have looked at least once more.
        tokio::time::sleep(Duration::from_secs(2)).await;
        assert_eq!(recv.hits().len(), 1, "posted twice: {d}");
        assert_eq!(d["attempts"].as_array().unwrap().len(), 1, "{d}");
        drop((a, b));
    })
    .await
}
