//! `Idempotency-Key` on `POST /v1/clouds` and `POST /v1/jobs`, on the real server over a
//! real socket: retries get the first answer and never a second job, a different request
//! under a used key is `422`, a key still in progress is `409`, keys are per owner, a failed
//! request or a crash does not pin its key, malformed keys are `400`.

mod common;

use common::*;
use reqwest::{header, Client, StatusCode};
use serde_json::{json, Value};
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

const KEY: &str = "Idempotency-Key";

/// Status, headers and raw body bytes of an answer.
async fn send(req: reqwest::RequestBuilder) -> (StatusCode, header::HeaderMap, Vec<u8>) {
    let r = req.send().await.unwrap();
    let (status, headers) = (r.status(), r.headers().clone());
    (status, headers, r.bytes().await.unwrap().to_vec())
}

fn json_of(body: &[u8]) -> Value {
    serde_json::from_slice(body)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(body)))
}

fn post_job(c: &Client, s: &Server, key: &str, body: &Value) -> reqwest::RequestBuilder {
    c.post(s.url("/v1/jobs")).header(KEY, key).json(body)
}

fn post_cloud(c: &Client, s: &Server, key: &str, bytes: Vec<u8>) -> reqwest::RequestBuilder {
    c.post(s.url("/v1/clouds"))
        .header(KEY, key)
        .header(header::CONTENT_TYPE, "application/octet-stream")
        .body(bytes)
}

/// The problem in an answer, checked to be problem+json with this status.
fn problem(got: &(StatusCode, header::HeaderMap, Vec<u8>), want: StatusCode) -> Value {
    let body = json_of(&got.2);
    assert_problem(got.0, &got.1, &body, want);
    body
}

async fn job_count(c: &Client, s: &Server) -> usize {
    let list: Value = get_json(c, s, "/v1/jobs?limit=100").await;
    list["items"].as_array().unwrap().len()
}

async fn small_cloud(c: &Client, s: &Server, seed: u64) -> String {
    let (st, _, cloud) = upload_bytes(c, s, cloud_xyz(600, seed)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    cloud["id"].as_str().unwrap().to_string()
}

/// Opens a raw connection and sends the head of a keyed upload of `len` bytes with
/// `Expect: 100-continue`; returns once the server has asked for the body, which it does only
/// after it has claimed the key.
async fn start_upload(s: &Server, key: &str, len: usize) -> TcpStream {
    let mut conn = TcpStream::connect(addr(s)).await.unwrap();
    let head = format!(
        "POST /v1/clouds HTTP/1.1\r\nHost: x\r\nContent-Type: application/octet-stream\r\n\
         Content-Length: {len}\r\n{KEY}: {key}\r\nExpect: 100-continue\r\n\r\n"
    );
    conn.write_all(head.as_bytes()).await.unwrap();
    let cont = read_response(&mut conn).await;
    assert_eq!(
        cont.0, 100,
        "the server reads the body (after claiming the key)"
    );
    conn
}

on_both_backends!(the_same_key_twice_on_post_jobs_gives_one_job_and_the_same_answer);
async fn the_same_key_twice_on_post_jobs_gives_one_job_and_the_same_answer() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = Server::start(dir.path(), &["--workers", "1"]);
    let c = client();
    let cloud = small_cloud(&c, &s, 1).await;
    let body = json!({"cloud_id": cloud, "frequency": 2, "epochs": 1, "refine_iterations": 0});

    let first = send(post_job(&c, &s, "job-key-1", &body)).await;
    assert_eq!(
        first.0,
        StatusCode::ACCEPTED,
        "{}",
        String::from_utf8_lossy(&first.2)
    );
    assert!(first.1.get("idempotent-replayed").is_none());
    let job = json_of(&first.2)["id"].as_str().unwrap().to_string();
    assert_eq!(first.1[header::LOCATION], format!("/v1/jobs/{job}"));

    // Retried at once, while queued or running: the same answer, byte for byte.
    let again = send(post_job(&c, &s, "job-key-1", &body)).await;
    assert_eq!(again.0, StatusCode::ACCEPTED);
    assert_eq!(again.2, first.2, "the same body");
    assert_eq!(again.1[header::LOCATION], first.1[header::LOCATION]);
    assert_eq!(again.1[header::CONTENT_TYPE], "application/json");
    assert_eq!(again.1["idempotent-replayed"], "true");
    assert_eq!(job_count(&c, &s).await, 1);

    // Retried after the job has finished, and after a kill -9 and restart: still the first
    // answer (the job as it was queued), still one job.
    let done = wait_state(&c, &s, &job, &["succeeded"]).await;
    assert_eq!(done["state"], "succeeded");
    let later = send(post_job(&c, &s, "job-key-1", &body)).await;
    assert_eq!((later.0, &later.2), (StatusCode::ACCEPTED, &first.2));
    assert_eq!(json_of(&later.2)["state"], "queued");
    s.kill9();
    let s = Server::start(&s.data, &[]);
    let after = send(post_job(&c, &s, "job-key-1", &body)).await;
    assert_eq!((after.0, &after.2), (StatusCode::ACCEPTED, &first.2));
    assert_eq!(after.1[header::LOCATION], first.1[header::LOCATION]);
    assert_eq!(job_count(&c, &s).await, 1);

    // Without a key, the same body is a new job each time.
    assert_eq!(
        create_job(&c, &s, body.clone()).await.status(),
        StatusCode::ACCEPTED
    );
    assert_eq!(job_count(&c, &s).await, 2);
}

on_both_backends!(concurrent_retries_of_one_job_creation_make_exactly_one_job);
/// A client that times out and retries, many times at once: every answer is the one job's
/// `202` or a `409` while the first is in progress, and there is exactly one job.
async fn concurrent_retries_of_one_job_creation_make_exactly_one_job() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--workers", "1"]);
    let c = client();
    let cloud = small_cloud(&c, &s, 2).await;
    let body = json!({"cloud_id": cloud, "frequency": 2, "epochs": 1, "refine_iterations": 0});
    let mut tasks = Vec::new();
    for _ in 0..16 {
        let req = post_job(&c, &s, "retried-key", &body);
        tasks.push(tokio::spawn(send(req)));
    }
    let mut accepted = Vec::new();
    for t in tasks {
        let got = t.await.unwrap();
        match got.0 {
            StatusCode::ACCEPTED => accepted.push(got.2),
            StatusCode::CONFLICT => {
                assert_eq!(
                    problem(&got, StatusCode::CONFLICT)["type"],
                    "/problems/idempotency-key-in-use"
                );
            }
            other => panic!("{other}: {}", String::from_utf8_lossy(&got.2)),
        }
    }
    assert!(!accepted.is_empty());
    assert!(
        accepted.iter().all(|b| b == &accepted[0]),
        "every 202 is the same answer"
    );
    let last = send(post_job(&c, &s, "retried-key", &body)).await;
    assert_eq!((last.0, &last.2), (StatusCode::ACCEPTED, &accepted[0]));
    assert_eq!(job_count(&c, &s).await, 1);
}

on_both_backends!(the_same_key_with_another_request_is_422_and_a_failed_request_frees_its_key);
async fn the_same_key_with_another_request_is_422_and_a_failed_request_frees_its_key() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--workers", "1"]);
    let c = client();
    let cloud = small_cloud(&c, &s, 3).await;
    let body = json!({"cloud_id": cloud, "frequency": 2, "epochs": 1, "refine_iterations": 0});
    assert_eq!(
        send(post_job(&c, &s, "k-422", &body)).await.0,
        StatusCode::ACCEPTED
    );

    let other = json!({"cloud_id": cloud, "frequency": 3, "epochs": 1, "refine_iterations": 0});
    let text = body.to_string();
    let cases = [
        post_job(&c, &s, "k-422", &other),
        // The same JSON value, other bytes.
        c.post(s.url("/v1/jobs"))
            .header(KEY, "k-422")
            .header(header::CONTENT_TYPE, "application/json")
            .body(format!(" {text}")),
        // The same bytes, another content type.
        c.post(s.url("/v1/jobs"))
            .header(KEY, "k-422")
            .header(header::CONTENT_TYPE, "application/json; charset=utf-8")
            .body(text.clone()),
        // The same bytes and type, another query.
        c.post(s.url("/v1/jobs?format=ply"))
            .header(KEY, "k-422")
            .header(header::CONTENT_TYPE, "application/json")
            .body(text.clone()),
    ];
    for req in cases {
        let p = problem(&send(req).await, StatusCode::UNPROCESSABLE_ENTITY);
        assert_eq!(p["type"], "/problems/idempotency-key-mismatch", "{p}");
        assert_eq!(p["field"], "Idempotency-Key");
    }
    // The key belongs to POST /v1/jobs: an upload under it is refused, naming the endpoint.
    let p = problem(
        &send(post_cloud(&c, &s, "k-422", cloud_xyz(600, 9))).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    );
    assert!(
        p["detail"].as_str().unwrap().contains("POST /v1/jobs"),
        "{p}"
    );
    assert_eq!(job_count(&c, &s).await, 1, "no request above made a job");

    // A request that fails (an unknown cloud, a full queue) does not keep its key: the
    // corrected request under the same key is accepted.
    let bad = json!({"cloud_id": "no-such-cloud", "frequency": 2});
    let p = problem(
        &send(post_job(&c, &s, "k-fixed", &bad)).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    );
    assert_eq!(p["field"], "cloud_id");
    let again = send(post_job(&c, &s, "k-fixed", &body)).await;
    assert_eq!(
        again.0,
        StatusCode::ACCEPTED,
        "{}",
        String::from_utf8_lossy(&again.2)
    );
    assert!(again.1.get("idempotent-replayed").is_none());
    assert_eq!(job_count(&c, &s).await, 2);
    let p = problem(
        &send(post_cloud(&c, &s, "k-cloud", b"1 2 3\n".to_vec())).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    );
    assert!(
        p["type"].as_str().unwrap().contains("unreadable-cloud"),
        "{p}"
    );
    let fixed = send(post_cloud(&c, &s, "k-cloud", cloud_xyz(600, 4))).await;
    assert_eq!(fixed.0, StatusCode::CREATED);

    // Malformed keys: 400 problem+json naming the header, before anything is stored.
    let long = "k".repeat(256);
    let bad_keys: Vec<header::HeaderValue> = vec![
        header::HeaderValue::from_static(""),
        header::HeaderValue::from_str(&long).unwrap(),
        header::HeaderValue::from_static("two words"),
        header::HeaderValue::from_bytes(b"caf\xc3\xa9").unwrap(),
    ];
    for v in bad_keys {
        for req in [
            c.post(s.url("/v1/jobs")).json(&body),
            c.post(s.url("/v1/clouds")).body(cloud_xyz(600, 5)),
        ] {
            let p = problem(
                &send(req.header(KEY, v.clone())).await,
                StatusCode::BAD_REQUEST,
            );
            assert_eq!(p["field"], "Idempotency-Key", "{p}");
        }
    }
    let twice = c
        .post(s.url("/v1/jobs"))
        .header(KEY, "a")
        .header(KEY, "b")
        .json(&body);
    problem(&send(twice).await, StatusCode::BAD_REQUEST);
    assert!(send(post_job(&c, &s, &"k".repeat(255), &body)).await.0 == StatusCode::ACCEPTED);
    assert_eq!(job_count(&c, &s).await, 3);
    let (problems, _) = data_folder_problems(&s.data, false).await;
    assert!(problems.is_empty(), "{problems:?}");
}

on_both_backends!(a_key_in_progress_is_409_and_uploads_are_replayed_after);
/// A slow upload holds its key: another request with the key meanwhile is `409`; once the
/// upload is answered, a retry of the same bytes gets that answer (the cloud stored once), and
/// the one-shot form sent again (a new boundary) is the same request too.
async fn a_key_in_progress_is_409_and_uploads_are_replayed_after() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--workers", "1"]);
    let c = client();
    let bytes = cloud_xyz(2000, 7);
    let mut conn = start_upload(&s, "upload-key", bytes.len()).await;

    let busy = send(post_cloud(&c, &s, "upload-key", bytes.clone())).await;
    let p = problem(&busy, StatusCode::CONFLICT);
    assert_eq!(p["type"], "/problems/idempotency-key-in-use");
    assert_eq!(p["field"], "Idempotency-Key");
    // The key is the owner's, whatever the endpoint: a job under it waits too.
    let busy = send(post_job(&c, &s, "upload-key", &json!({"cloud_id": "x"}))).await;
    problem(&busy, StatusCode::CONFLICT);
    assert_eq!(
        files_under(&dir.path().join("clouds")).len(),
        0,
        "nothing stored yet"
    );

    conn.write_all(&bytes).await.unwrap();
    let first = read_response(&mut conn).await;
    assert_eq!(first.0, 201, "{}", String::from_utf8_lossy(&first.2));
    let cloud = json_of(&first.2);
    let id = cloud["id"].as_str().unwrap();
    assert_eq!(
        header_of(&first.1, "location"),
        Some(format!("/v1/clouds/{id}").as_str())
    );

    let again = send(post_cloud(&c, &s, "upload-key", bytes.clone())).await;
    assert_eq!(
        again.0,
        StatusCode::CREATED,
        "the first answer's status, not 200"
    );
    assert_eq!(again.2, first.2);
    assert_eq!(again.1[header::LOCATION], format!("/v1/clouds/{id}"));
    assert_eq!(again.1["idempotent-replayed"], "true");
    let mut other = bytes.clone();
    other.extend_from_slice(b"0.1 0.2 0.3\n");
    let p = problem(
        &send(post_cloud(&c, &s, "upload-key", other)).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    );
    assert_eq!(p["type"], "/problems/idempotency-key-mismatch");
    assert_eq!(files_under(&dir.path().join("clouds")).len(), 1);

    // The one-shot form: reqwest makes a new boundary for every form.
    let form = || {
        reqwest::multipart::Form::new()
            .part(
                "file",
                reqwest::multipart::Part::bytes(cloud_xyz(800, 8)).file_name("c.xyz"),
            )
            .text(
                "params",
                json!({"frequency": 2, "epochs": 1, "refine_iterations": 0}).to_string(),
            )
    };
    let one = send(
        c.post(s.url("/v1/jobs"))
            .header(KEY, "form-key")
            .multipart(form()),
    )
    .await;
    assert_eq!(
        one.0,
        StatusCode::ACCEPTED,
        "{}",
        String::from_utf8_lossy(&one.2)
    );
    let two = send(
        c.post(s.url("/v1/jobs"))
            .header(KEY, "form-key")
            .multipart(form()),
    )
    .await;
    assert_eq!((two.0, &two.2), (StatusCode::ACCEPTED, &one.2));
    assert_eq!(two.1["idempotent-replayed"], "true");
    let changed = reqwest::multipart::Form::new()
        .part(
            "file",
            reqwest::multipart::Part::bytes(cloud_xyz(800, 8)).file_name("c.xyz"),
        )
        .text("params", json!({"frequency": 3, "epochs": 1}).to_string());
    let p = problem(
        &send(
            c.post(s.url("/v1/jobs"))
                .header(KEY, "form-key")
                .multipart(changed),
        )
        .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    );
    assert_eq!(p["type"], "/problems/idempotency-key-mismatch");
    assert_eq!(job_count(&c, &s).await, 1);
    // A multipart upload to /v1/clouds is replayed the same way, its parts after `file`
    // counted.
    let cform = |extra: &str| {
        reqwest::multipart::Form::new()
            .part(
                "file",
                reqwest::multipart::Part::bytes(cloud_xyz(900, 11)).file_name("c.xyz"),
            )
            .text("note", extra.to_string())
    };
    let a = send(
        c.post(s.url("/v1/clouds"))
            .header(KEY, "cform")
            .multipart(cform("x")),
    )
    .await;
    assert_eq!(a.0, StatusCode::CREATED);
    let b = send(
        c.post(s.url("/v1/clouds"))
            .header(KEY, "cform")
            .multipart(cform("x")),
    )
    .await;
    assert_eq!((b.0, &b.2), (StatusCode::CREATED, &a.2));
    let d = send(
        c.post(s.url("/v1/clouds"))
            .header(KEY, "cform")
            .multipart(cform("y")),
    )
    .await;
    problem(&d, StatusCode::UNPROCESSABLE_ENTITY);
    let (problems, _) = data_folder_problems(&s.data, false).await;
    assert!(problems.is_empty(), "{problems:?}");
}

on_both_backends!(a_crash_or_a_dropped_connection_does_not_pin_the_key);
/// A server killed while a keyed request is in progress does not leave the key blocked: the
/// retry after the restart runs (and stores the cloud once); a client that gives up
/// mid-upload frees the key at once.
async fn a_crash_or_a_dropped_connection_does_not_pin_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = Server::start(dir.path(), &[]);
    let c = client();
    let bytes = cloud_xyz(1500, 12);
    let mut conn = start_upload(&s, "crash-key", bytes.len()).await;
    conn.write_all(&bytes[..100]).await.unwrap();
    s.kill9();
    drop(conn);
    let s = Server::start(&s.data, &[]);
    let got = send(post_cloud(&c, &s, "crash-key", bytes.clone())).await;
    assert_eq!(
        got.0,
        StatusCode::CREATED,
        "{}",
        String::from_utf8_lossy(&got.2)
    );
    assert!(got.1.get("idempotent-replayed").is_none());
    let again = send(post_cloud(&c, &s, "crash-key", bytes.clone())).await;
    assert_eq!((again.0, &again.2), (StatusCode::CREATED, &got.2));

    // The client gives up mid-body (half-close): 400, and the key is free at once.
    let other = cloud_xyz(1500, 13);
    let mut conn = start_upload(&s, "dropped-key", other.len()).await;
    conn.write_all(&other[..100]).await.unwrap();
    conn.shutdown().await.unwrap();
    let cut = read_response(&mut conn).await;
    assert_eq!(cut.0, 400, "{}", String::from_utf8_lossy(&cut.2));
    let got = send(post_cloud(&c, &s, "dropped-key", other.clone())).await;
    assert_eq!(
        got.0,
        StatusCode::CREATED,
        "{}",
        String::from_utf8_lossy(&got.2)
    );
    let (problems, _) = data_folder_problems(&s.data, true).await;
    assert!(problems.is_empty(), "{problems:?}");
}

on_both_backends!(keys_of_two_owners_do_not_collide);
/// With API keys, idempotency keys are per owner: the same key names two requests of two
/// owners, each replayed to its owner only.
async fn keys_of_two_owners_do_not_collide() {
    const ALICE: &str = "alice-key-7f3a9c2e41d8b6";
    const BOB: &str = "bob-key-05e1c7aa93f24d";
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start_env(
        dir.path(),
        &[],
        &[("CSSM_API_KEYS", &format!("{ALICE},{BOB}"))],
    );
    let c = client();
    let cloud_of = |who: &'static str, seed: u64| {
        let c = c.clone();
        let url = s.url("/v1/clouds");
        async move {
            let r = c
                .post(url)
                .bearer_auth(who)
                .body(cloud_xyz(600, seed))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), StatusCode::CREATED);
            r.json::<Value>().await.unwrap()["id"]
                .as_str()
                .unwrap()
                .to_string()
        }
    };
    let (a_cloud, b_cloud) = (cloud_of(ALICE, 21).await, cloud_of(BOB, 22).await);
    let job = |who: &str, cloud: &str| {
        post_job(
            &c,
            &s,
            "shared-key",
            &json!({"cloud_id": cloud, "frequency": 2, "epochs": 1}),
        )
        .bearer_auth(who)
    };
    let a = send(job(ALICE, &a_cloud)).await;
    assert_eq!(a.0, StatusCode::ACCEPTED);
    // Bob sends Alice's very request under the same key: not her answer (her job is not his
    // to see), but his own request, which names a cloud he does not have.
    let p = problem(
        &send(job(BOB, &a_cloud)).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    );
    assert_eq!(p["field"], "cloud_id");
    let b = send(job(BOB, &b_cloud)).await;
    assert_eq!(
        b.0,
        StatusCode::ACCEPTED,
        "{}",
        String::from_utf8_lossy(&b.2)
    );
    assert!(b.1.get("idempotent-replayed").is_none());
    assert_ne!(json_of(&a.2)["id"], json_of(&b.2)["id"]);
    let a2 = send(job(ALICE, &a_cloud)).await;
    let b2 = send(job(BOB, &b_cloud)).await;
    assert_eq!((a2.0, &a2.2), (StatusCode::ACCEPTED, &a.2));
    assert_eq!((b2.0, &b2.2), (StatusCode::ACCEPTED, &b.2));
    for who in [ALICE, BOB] {
        let list: Value = c
            .get(s.url("/v1/jobs"))
            .bearer_auth(who)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(list["items"].as_array().unwrap().len(), 1, "{who}");
    }
    // A key is not checked before the API key: no key, no idempotency.
    let r = c
        .post(s.url("/v1/jobs"))
        .header(KEY, "shared-key")
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
}
