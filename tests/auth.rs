//! Access control on the real server: API keys (flag, variable, file), `401`s, ownership of
//! clouds and jobs between two keys (another key's ids are `404`, never `403`), shared blobs,
//! CORS preflights, and keys that never reach the log.

mod common;

use std::process::Command;

use common::*;
use reqwest::{header, Method, StatusCode};
use serde_json::json;

const ALICE: &str = "alice-key-7f3a9c2e41d8b6";
const BOB: &str = "bob-key-05e1c7aa93f24d";

#[tokio::test(flavor = "multi_thread")]
async fn two_keys_see_only_their_own_clouds_and_jobs() {
    let dir = tempfile::tempdir().unwrap();
    let keys = dir.path().join("keys");
    std::fs::write(
        &keys,
        format!("# the second key lives in a file\n\n{BOB}\n"),
    )
    .unwrap();
    let data = dir.path().join("data");
    let s = Server::start_env(
        &data,
        &["--api-keys-file", keys.to_str().unwrap()],
        &[("CSSM_API_KEYS", ALICE), ("CSSM_LOG", "debug")],
    );
    let c = client();

    // Open: health, readiness, metrics. Closed: everything under /v1.
    for path in ["/healthz", "/readyz", "/metrics"] {
        assert_eq!(
            c.get(s.url(path)).send().await.unwrap().status(),
            StatusCode::OK
        );
    }
    for (req, why) in [
        (c.get(s.url("/v1/jobs")), "no header"),
        (
            c.get(s.url("/v1/jobs")).bearer_auth("wrong-key-0123456789"),
            "unknown key",
        ),
        (
            c.get(s.url("/v1/jobs"))
                .header(header::AUTHORIZATION, ALICE),
            "no scheme",
        ),
        (
            c.get(s.url("/v1/jobs"))
                .header(header::AUTHORIZATION, format!("Basic {ALICE}")),
            "wrong scheme",
        ),
        (
            c.get(s.url("/v1/jobs"))
                .header(header::AUTHORIZATION, "Bearer "),
            "empty key",
        ),
        (
            c.post(s.url("/v1/clouds"))
                .body(std::fs::read(IGEA).unwrap()),
            "an upload without a key",
        ),
        (c.get(s.url("/v1/jobs/nope/events")), "events"),
    ] {
        let (st, h, body) = send_json(req).await;
        assert_problem(st, &h, &body, StatusCode::UNAUTHORIZED);
        assert!(
            h[header::WWW_AUTHENTICATE]
                .to_str()
                .unwrap()
                .starts_with("Bearer"),
            "{why}"
        );
        assert_eq!(body["type"], "/problems/unauthorized", "{why}");
    }
    // The scheme is case-insensitive.
    let (st, _, _) = send_json(
        c.get(s.url("/v1/jobs"))
            .header(header::AUTHORIZATION, format!("bearer {BOB}")),
    )
    .await;
    assert_eq!(st, StatusCode::OK);

    // The same bytes: one cloud each, different ids, one blob.
    let igea = std::fs::read(IGEA).unwrap();
    let (st, _, a_cloud) = upload_as(&c, &s, ALICE, igea.clone()).await;
    assert_eq!(st, StatusCode::CREATED, "{a_cloud}");
    let (st, _, again) = upload_as(&c, &s, ALICE, igea.clone()).await;
    assert_eq!(st, StatusCode::OK);
    assert_eq!(again["id"], a_cloud["id"]);
    let (st, _, b_cloud) = upload_as(&c, &s, BOB, igea.clone()).await;
    assert_eq!(
        st,
        StatusCode::CREATED,
        "another owner's same bytes are a new cloud for them"
    );
    assert_ne!(b_cloud["id"], a_cloud["id"]);
    assert_eq!(b_cloud["sha256"], a_cloud["sha256"]);
    let (a_id, b_id) = (
        a_cloud["id"].as_str().unwrap(),
        b_cloud["id"].as_str().unwrap(),
    );
    let blob = data
        .join("clouds")
        .join(a_cloud["sha256"].as_str().unwrap());
    assert!(blob.exists());

    // Alice's job.
    let (st, _, job) = send_json(
        c.post(s.url("/v1/jobs"))
            .bearer_auth(ALICE)
            .json(&json!({"cloud_id": a_id, "frequency": 3, "epochs": 1, "refine_iterations": 0, "snapshot_every": 1})),
    )
    .await;
    assert_eq!(st, StatusCode::ACCEPTED, "{job}");
    let job = job["id"].as_str().unwrap().to_string();
    // Bob cannot name Alice's cloud in a job, nor her job as a start.
    let (st, h, body) = send_json(
        c.post(s.url("/v1/jobs"))
            .bearer_auth(BOB)
            .json(&json!({"cloud_id": a_id, "frequency": 3, "epochs": 1})),
    )
    .await;
    assert_problem(st, &h, &body, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(body["field"], "cloud_id");
    let (st, h, body) = send_json(
        c.post(s.url("/v1/jobs"))
            .bearer_auth(BOB)
            .json(&json!({"cloud_id": b_id, "frequency": 3, "epochs": 1, "init_job_id": job})),
    )
    .await;
    assert_problem(st, &h, &body, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(body["field"], "init_job_id");

    // Wait for Alice's job to finish (as Alice).
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    loop {
        let (_, _, j) =
            send_json(c.get(s.url(&format!("/v1/jobs/{job}"))).bearer_auth(ALICE)).await;
        if j["state"] == "succeeded" {
            break;
        }
        assert!(std::time::Instant::now() < deadline, "job stuck: {j}");
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }

    // Everything of Alice's is a 404 to Bob, exactly as an id that does not exist.
    let theirs = [
        (Method::GET, format!("/v1/clouds/{a_id}")),
        (Method::DELETE, format!("/v1/clouds/{a_id}")),
        (Method::GET, format!("/v1/jobs/{job}")),
        (Method::DELETE, format!("/v1/jobs/{job}")),
        (Method::POST, format!("/v1/jobs/{job}/cancel")),
        (Method::GET, format!("/v1/jobs/{job}/events")),
        (Method::GET, format!("/v1/jobs/{job}/mesh.glb")),
        (Method::GET, format!("/v1/jobs/{job}/report.json")),
        (Method::GET, format!("/v1/jobs/{job}/snapshots/1.glb")),
    ];
    for (m, path) in &theirs {
        let (st, h, body) = send_json(c.request(m.clone(), s.url(path)).bearer_auth(BOB)).await;
        assert_problem(st, &h, &body, StatusCode::NOT_FOUND);
        let fake = path
            .replace(&job, "01a00000-0000-7000-8000-000000000000")
            .replace(a_id, "01a00000-0000-7000-8000-000000000000");
        let (st2, _, body2) = send_json(c.request(m.clone(), s.url(&fake)).bearer_auth(BOB)).await;
        assert_eq!(st2, st, "{m} {path}");
        assert_eq!(
            body["type"], body2["type"],
            "{m} {path}: same problem as a missing id"
        );
    }
    // Bob's listing is empty; Alice's has her job.
    let (_, _, list) = send_json(c.get(s.url("/v1/jobs")).bearer_auth(BOB)).await;
    assert_eq!(list["items"], json!([]));
    let (_, _, list) = send_json(c.get(s.url("/v1/jobs?state=succeeded")).bearer_auth(ALICE)).await;
    assert_eq!(list["items"][0]["id"], job.as_str());
    // Alice still reaches all of it.
    for (m, path) in &theirs[..1] {
        let (st, _, _) = send_json(c.request(m.clone(), s.url(path)).bearer_auth(ALICE)).await;
        assert_eq!(st, StatusCode::OK);
    }
    let r = c
        .get(s.url(&format!("/v1/jobs/{job}/mesh.glb")))
        .bearer_auth(ALICE)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    // Metrics count, but never name, the jobs.
    let metrics = metrics(&c, &s).await;
    assert!(!metrics.contains(&job) && !metrics.contains(a_id));

    // Bob deletes his cloud: Alice's cloud and the shared blob stay.
    let (st, _, _) = send_json(
        c.delete(s.url(&format!("/v1/clouds/{b_id}")))
            .bearer_auth(BOB),
    )
    .await;
    assert_eq!(st, StatusCode::NO_CONTENT);
    assert!(blob.exists(), "the blob is still Alice's");
    let (st, _, _) = send_json(
        c.get(s.url(&format!("/v1/clouds/{a_id}")))
            .bearer_auth(ALICE),
    )
    .await;
    assert_eq!(st, StatusCode::OK);
    // Alice deletes her job and her cloud: the last owner, so the blob goes.
    let (st, _, _) = send_json(
        c.delete(s.url(&format!("/v1/jobs/{job}")))
            .bearer_auth(ALICE),
    )
    .await;
    assert_eq!(st, StatusCode::NO_CONTENT);
    let (st, _, _) = send_json(
        c.delete(s.url(&format!("/v1/clouds/{a_id}")))
            .bearer_auth(ALICE),
    )
    .await;
    assert_eq!(st, StatusCode::NO_CONTENT);
    assert!(!blob.exists());

    // No key, in any form, reached the log; the owner ids are hashes, not keys.
    let log = s.log_text();
    assert!(log.contains("API keys required"), "{log}");
    for k in [ALICE, BOB, "wrong-key-0123456789"] {
        assert!(!log.contains(k), "a key is in the log");
    }
    let db = std::fs::read(data.join("cssm.sqlite")).unwrap();
    let wal = std::fs::read(data.join("cssm.sqlite-wal")).unwrap_or_default();
    for k in [ALICE, BOB] {
        let k = k.as_bytes();
        assert!(!db.windows(k.len()).any(|w| w == k) && !wal.windows(k.len()).any(|w| w == k));
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn cors_preflight_needs_no_key_and_lists_what_a_front_end_needs() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(
        dir.path(),
        &[
            "--api-keys",
            ALICE,
            "--cors-origins",
            "https://app.example.com, https://lab.example.org",
        ],
    );
    let c = client();
    let r = c
        .request(Method::OPTIONS, s.url("/v1/jobs"))
        .header(header::ORIGIN, "https://app.example.com")
        .header(header::ACCESS_CONTROL_REQUEST_METHOD, "POST")
        .header(
            header::ACCESS_CONTROL_REQUEST_HEADERS,
            "authorization, content-type",
        )
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    let h = r.headers();
    assert_eq!(
        h[header::ACCESS_CONTROL_ALLOW_ORIGIN],
        "https://app.example.com"
    );
    let methods = h[header::ACCESS_CONTROL_ALLOW_METHODS]
        .to_str()
        .unwrap()
        .to_ascii_uppercase();
    for m in ["GET", "POST", "DELETE", "OPTIONS"] {
        assert!(methods.contains(m), "{methods}");
    }
    let allowed = h[header::ACCESS_CONTROL_ALLOW_HEADERS]
        .to_str()
        .unwrap()
        .to_ascii_lowercase();
    for name in [
        "authorization",
        "content-type",
        "last-event-id",
        "if-none-match",
        "idempotency-key",
    ] {
        assert!(allowed.contains(name), "{allowed}");
    }
    // An actual request from the front end: the answer (even a 401) exposes the headers.
    let r = c
        .get(s.url("/v1/jobs"))
        .header(header::ORIGIN, "https://lab.example.org")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    assert_eq!(
        r.headers()[header::ACCESS_CONTROL_ALLOW_ORIGIN],
        "https://lab.example.org"
    );
    let exposed = r.headers()[header::ACCESS_CONTROL_EXPOSE_HEADERS]
        .to_str()
        .unwrap()
        .to_ascii_lowercase();
    for name in [
        "etag",
        "location",
        "retry-after",
        "content-disposition",
        "x-request-id",
        "idempotent-replayed",
    ] {
        assert!(exposed.contains(name), "{exposed}");
    }
    // Another origin gets no CORS grant.
    let r = c
        .request(Method::OPTIONS, s.url("/v1/jobs"))
        .header(header::ORIGIN, "https://evil.example.net")
        .header(header::ACCESS_CONTROL_REQUEST_METHOD, "POST")
        .send()
        .await
        .unwrap();
    assert!(r
        .headers()
        .get(header::ACCESS_CONTROL_ALLOW_ORIGIN)
        .is_none());
    drop(s);

    // Without the setting: no CORS headers at all.
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let r = c
        .get(s.url("/v1/jobs"))
        .header(header::ORIGIN, "https://app.example.com")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK, "no keys: open");
    assert!(r
        .headers()
        .get(header::ACCESS_CONTROL_ALLOW_ORIGIN)
        .is_none());
}

/// Runs `cssm serve` with these settings, expecting it to refuse to start; returns stderr.
fn refused(args: &[&str], env: &[(&str, &str)]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cssm"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
        .arg(dir.path())
        .args(args)
        .envs(env.iter().copied())
        .output()
        .unwrap();
    assert!(!out.status.success(), "started with {args:?} {env:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn blank_keys_and_bad_settings_stop_the_server_at_start_up_without_echoing_keys() {
    let e = refused(
        &["--api-keys", "first-key-0123456789,,third-key-0123456789"],
        &[],
    );
    assert!(e.contains("key 2") && e.contains("empty"), "{e}");
    assert!(!e.contains("first-key") && !e.contains("third-key"), "{e}");
    let e = refused(&[], &[("CSSM_API_KEYS", "first-key-0123456789, ")]);
    assert!(e.contains("key 2"), "{e}");
    let e = refused(&[], &[("CSSM_API_KEYS", "")]);
    assert!(e.contains("CSSM_API_KEYS"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("keys");
    std::fs::write(&file, "# only comments\n\n").unwrap();
    let e = refused(&["--api-keys-file", file.to_str().unwrap()], &[]);
    assert!(e.contains("no key"), "{e}");
    let e = refused(&["--api-keys-file", "/nonexistent/keys"], &[]);
    assert!(e.contains("cannot read"), "{e}");
    let e = refused(&["--cors-origins", "app.example.com/"], &[]);
    assert!(e.contains("--cors-origins"), "{e}");
    let e = refused(&["--body-timeout-s", "0"], &[]);
    assert!(e.contains("--body-timeout-s"), "{e}");
    // `--help` shows that the variable exists, never its value.
    let out = Command::new(env!("CARGO_BIN_EXE_cssm"))
        .args(["serve", "--help"])
        .env("CSSM_API_KEYS", "secret-in-env-0123456789")
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(
        help.contains("CSSM_API_KEYS") && !help.contains("secret-in-env"),
        "{help}"
    );
}
