//! `--blob-store` on the real server with a real S3-compatible store (moto in server mode,
//! `tools/s3/`) and PostgreSQL: a job resumes on another machine (a fresh data folder) from
//! the checkpoint it left in S3, a large cloud goes up in parts and a job reads it back,
//! `/readyz` checks the store and its outage answers `503`s, the start-up sweep leaves young
//! objects alone, a job waits out an outage of the store and succeeds, a missing bucket, an
//! upload and a delete of the same bytes on two nodes, a local blob folder apart from the
//! data folder, and refused settings. The service suite's flows on S3 are in
//! `tests/service.rs` (`on_all_backends!`).

mod common;

use std::time::{Duration, Instant};

use common::backend::{self, Backend};
use common::*;
use reqwest::{header, StatusCode};
use serde_json::{json, Value};

/// The blob store URL of a data folder on the S3 backend.
fn store_of(data: &std::path::Path) -> String {
    backend::blob_store(data).expect("an S3 blob store").0
}

/// kill -9 the server running a job, then a server on another data folder (another machine:
/// the same PostgreSQL and S3, nothing local in common) finishes the job from the checkpoint
/// the first one wrote to S3.
#[tokio::test(flavor = "multi_thread")]
async fn a_job_resumes_on_another_machine_from_its_checkpoint_in_s3() {
    backend::run(Backend::PostgresS3, async {
        let a = tempfile::tempdir().unwrap();
        let mut s = Server::start(a.path(), &[]);
        let c = client();
        let (st, cloud) = upload(&c, &s, IGEA).await;
        assert_eq!(st, StatusCode::CREATED, "{cloud}");
        let r = create_job(
            &c,
            &s,
            json!({"cloud_id": cloud["id"], "frequency": 24, "epochs": 80, "refine_iterations": 2}),
        )
        .await;
        let id = r.json::<Value>().await.unwrap()["id"]
            .as_str()
            .unwrap()
            .to_string();
        // The coarse stage runs the first 60 epochs and writes no checkpoint; from 61 on.
        wait_job(&c, &s, &id, |j| {
            j["progress"]["epoch"].as_u64().unwrap_or(0) >= 62
        })
        .await;
        s.kill9();
        let store = store_of(a.path());
        let keys = common::s3::shared().keys(&store);
        assert!(
            keys.contains(&format!("jobs/{id}/checkpoint.bin")),
            "the checkpoint is in S3: {keys:?}"
        );
        assert!(
            files_under(&a.path().join("jobs")).is_empty(),
            "and nothing of the job on the first machine"
        );

        let b = tempfile::tempdir().unwrap();
        backend::share(a.path(), b.path());
        let s = Server::start(b.path(), &[]);
        let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
        assert_eq!(j["state"], "succeeded", "{j}");
        assert!(j["resumed_from_epoch"].as_u64().unwrap() >= 61, "{j}");
        assert_eq!(j["attempts"], 2);
        assert_valid_glb(&c, &s, &id, b.path(), "resumed-elsewhere.glb").await;
        assert!(files_under(&b.path().join("jobs")).is_empty());
        assert!(files_under(&b.path().join("clouds")).is_empty());
        assert!(!common::s3::shared()
            .keys(&store)
            .contains(&format!("jobs/{id}/checkpoint.bin")));
    })
    .await
}

/// A cloud of about 13 MB goes to S3 as a multipart upload (its ETag says how many parts), a
/// job reads it back and its artifacts are served whole and by range.
#[tokio::test(flavor = "multi_thread")]
async fn a_large_cloud_goes_to_s3_in_parts_and_a_job_reads_it_back() {
    backend::run(Backend::PostgresS3, async {
        let dir = tempfile::tempdir().unwrap();
        let s = Server::start(dir.path(), &[]);
        let c = client();
        let bytes = cloud_xyz(500_000, 7);
        assert!(bytes.len() > 8 * 1024 * 1024 + 1, "{} bytes", bytes.len());
        let sha = sha_hex(&bytes);
        let (st, _, cloud) = upload_bytes(&c, &s, bytes.clone()).await;
        assert_eq!(st, StatusCode::CREATED, "{cloud}");
        assert_eq!(cloud["sha256"], sha);
        let etag = common::s3::shared()
            .etag(&store_of(dir.path()), &format!("clouds/{sha}"))
            .expect("the cloud is in S3");
        let parts: usize = etag
            .rsplit_once('-')
            .and_then(|(_, n)| n.parse().ok())
            .unwrap_or_else(|| panic!("not a multipart ETag: {etag}"));
        assert_eq!(parts, bytes.len().div_ceil(8 * 1024 * 1024), "{etag}");

        let id = queue_job(
            &c,
            &s,
            json!({"cloud_id": cloud["id"], "frequency": 4, "epochs": 2, "refine_iterations": 1}),
        )
        .await;
        let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
        assert_eq!(j["state"], "succeeded", "{j}");
        assert_valid_glb(&c, &s, &id, dir.path(), "large.glb").await;
        let ply = get_bytes(&c, &s, &format!("/v1/jobs/{id}/mesh.ply")).await;
        let part = c
            .get(s.url(&format!("/v1/jobs/{id}/mesh.ply")))
            .header(header::RANGE, "bytes=100-")
            .send()
            .await
            .unwrap();
        assert_eq!(part.status(), StatusCode::PARTIAL_CONTENT);
        assert_eq!(
            part.headers()[header::CONTENT_RANGE],
            format!("bytes 100-{}/{}", ply.len() - 1, ply.len())
        );
        assert_eq!(&part.bytes().await.unwrap()[..], &ply[100..]);
        assert!(files_under(&dir.path().join("tmp")).is_empty());
    })
    .await
}

async fn ready(c: &reqwest::Client, s: &Server) -> (StatusCode, Value) {
    let (st, _, body) = send_json(c.get(s.url("/readyz"))).await;
    (st, body)
}

/// Polls `/readyz` (at most 30 s) until the server is ready again.
async fn wait_ready(c: &reqwest::Client, s: &Server) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (st, body) = ready(c, s).await;
        if st == StatusCode::OK {
            return;
        }
        assert!(Instant::now() < deadline, "never ready again: {body}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// `/readyz` checks the blob store: while it is down readiness says so and an upload answers
/// a `503` problem (never a `500`); once it is back the same process serves again.
#[tokio::test(flavor = "multi_thread")]
async fn while_the_blob_store_is_down_readyz_and_uploads_answer_503() {
    let port = common::postgres::free_port();
    let s3 = common::s3::OwnS3::start(port);
    let dir = tempfile::tempdir().unwrap();
    let store = s3.server.fresh_store();
    let env = s3.server.env();
    let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    let s = Server::start_env(dir.path(), &["--blob-store", &store], &env);
    let c = client();
    let (st, body) = ready(&c, &s).await;
    assert_eq!(st, StatusCode::OK, "{body}");
    assert_eq!(body["storage"], true, "{body}");
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(500, 1)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");

    drop(s3);
    let (st, body) = ready(&c, &s).await;
    assert_eq!(st, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(body["storage"], false, "{body}");
    assert_eq!(body["database"], true, "{body}");
    let (st, h, body) = upload_bytes(&c, &s, cloud_xyz(500, 2)).await;
    assert_problem(st, &h, &body, StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(body["type"], "/problems/storage-unavailable", "{body}");
    let r = c
        .get(s.url(&format!("/v1/clouds/{}", cloud["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK, "rows are still served");

    // Back (moto keeps nothing across a restart: the bucket is made again).
    let _s3 = common::s3::OwnS3::start(port);
    wait_ready(&c, &s).await;
    let (st, _, again) = upload_bytes(&c, &s, cloud_xyz(500, 2)).await;
    assert_eq!(st, StatusCode::CREATED, "{again}");
}

/// The start-up sweep on S3 removes only objects older than an hour that no row names: an
/// object another node may be writing now (here: one without a row, just made) stays.
#[tokio::test(flavor = "multi_thread")]
async fn the_start_up_sweep_on_s3_leaves_young_objects_alone() {
    backend::run(Backend::PostgresS3, async {
        let dir = tempfile::tempdir().unwrap();
        let mut s = Server::start(dir.path(), &[]);
        let store = store_of(dir.path());
        let s3 = common::s3::shared();
        let prefix = store.strip_prefix("s3://").unwrap();
        for key in ["clouds/0000", "jobs/no-such-job/mesh.glb"] {
            let out = std::process::Command::new("curl")
                .args(["-sS", "-f", "-X", "PUT", "--data-binary", "x"])
                .arg(format!("{}/{prefix}/{key}", s3.endpoint()))
                .output()
                .unwrap();
            assert!(out.status.success());
        }
        s.terminate();
        let s = Server::start(dir.path(), &[]);
        let (st, body) = ready(&client(), &s).await;
        assert_eq!(st, StatusCode::OK, "{body}");
        assert_eq!(
            s3.keys(&store),
            ["clouds/0000", "jobs/no-such-job/mesh.glb"]
        );
    })
    .await
}

/// `--blob-store FOLDER`: blobs in that folder with the data folder's layout, the database
/// and temporary files in the data folder.
#[tokio::test(flavor = "multi_thread")]
async fn a_blob_folder_apart_from_the_data_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (data, blobs) = (dir.path().join("data"), dir.path().join("blobs"));
    let folder = blobs.to_str().unwrap();
    let s = Server::start(&data, &["--blob-store", folder]);
    let c = client();
    let bytes = cloud_xyz(2000, 3);
    let (st, _, cloud) = upload_bytes(&c, &s, bytes.clone()).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    let id = queue_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 4, "epochs": 2}),
    )
    .await;
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert_eq!(
        std::fs::read(blobs.join("clouds").join(sha_hex(&bytes))).unwrap(),
        bytes
    );
    assert!(blobs.join("jobs").join(&id).join("mesh.glb").is_file());
    assert!(data.join("cssm.sqlite").is_file());
    assert!(files_under(&data.join("clouds")).is_empty());
    assert!(files_under(&data.join("jobs")).is_empty());
    assert_valid_glb(&c, &s, &id, dir.path(), "apart.glb").await;
}

/// Blob stores of other kinds and malformed S3 URLs stop the server at start-up.
#[test]
fn other_blob_stores_stop_the_server_at_start_up() {
    for url in [
        "gs://bucket/x",
        "s3://",
        "s3://Bad_Bucket/x",
        "s3://b/../x",
        "",
    ] {
        let e = refused(&["--blob-store", url]);
        assert!(e.contains("--blob-store"), "{url}: {e}");
    }
}

/// A TCP proxy to `upstream` that the test can cut: while cut it closes the connections it
/// has open and every one it accepts (the store is unreachable, as in an outage).
struct CutProxy {
    port: u16,
    up: tokio::sync::watch::Sender<bool>,
}

impl CutProxy {
    async fn start(upstream: u16) -> CutProxy {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = l.local_addr().unwrap().port();
        let (up, watch) = tokio::sync::watch::channel(true);
        tokio::spawn(async move {
            while let Ok((mut inbound, _)) = l.accept().await {
                let mut cut = watch.clone();
                if !*cut.borrow() {
                    continue; // dropped: closed at once
                }
                tokio::spawn(async move {
                    let Ok(mut out) = tokio::net::TcpStream::connect(("127.0.0.1", upstream)).await
                    else {
                        return;
                    };
                    tokio::select! {
                        _ = tokio::io::copy_bidirectional(&mut inbound, &mut out) => {}
                        _ = cut.wait_for(|up| !*up) => {}
                    }
                });
            }
        });
        CutProxy { port, up }
    }

    /// The `AWS_*` variables of `server` with the endpoint through this proxy.
    fn env_for(&self, server: &common::s3::S3Server) -> Vec<(String, String)> {
        let mut env = server.env();
        for (k, v) in env.iter_mut() {
            if k == "AWS_ENDPOINT_URL" {
                *v = format!("http://127.0.0.1:{}", self.port);
            }
        }
        env
    }

    fn set_up(&self, up: bool) {
        self.up.send_replace(up);
    }
}

/// A job accepted before the blob store went down waits for it instead of failing: the cloud
/// cannot be read while the store is cut off, and once it answers again the job reads it and
/// succeeds (its results go to the same store).
#[tokio::test(flavor = "multi_thread")]
async fn a_job_waits_out_a_blob_store_outage_and_succeeds() {
    let s3 = common::s3::OwnS3::start(common::postgres::free_port());
    let proxy = CutProxy::start(s3.server.port).await;
    let dir = tempfile::tempdir().unwrap();
    let store = s3.server.fresh_store();
    let env = proxy.env_for(&s3.server);
    let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    let s = Server::start_env(dir.path(), &["--blob-store", &store], &env);
    let c = client();
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(500, 3)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");

    proxy.set_up(false);
    let job = queue_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 2, "epochs": 1, "refine_iterations": 0}),
    )
    .await;
    wait_state(&c, &s, &job, &["running", "failed"]).await;
    // Several of the job's tries (1 s, 2 s, …) fail while the store is cut off.
    let cut_until = Instant::now() + Duration::from_secs(4);
    while Instant::now() < cut_until {
        let (st, _, j) = send_json(c.get(s.url(&format!("/v1/jobs/{job}")))).await;
        assert_eq!(st, StatusCode::OK);
        assert_eq!(j["state"], "running", "the outage failed the job: {j}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(
        s.log_text().contains("the job waits for its cloud"),
        "the job never tried the store"
    );
    proxy.set_up(true);
    let j = wait_state(&c, &s, &job, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let keys = s3.server.keys(&store);
    assert!(
        keys.iter().any(|k| k.starts_with(&format!("jobs/{job}/"))),
        "no results in the store: {keys:?}"
    );
}

/// At start-up a bucket the store says does not exist stops the server with its name; a store
/// that cannot be reached does not: the node starts, `/readyz` says `"storage": false`, and
/// once the store answers the node is ready, without a restart.
#[tokio::test(flavor = "multi_thread")]
async fn a_missing_bucket_stops_the_server_and_an_unreachable_store_does_not() {
    let s3 = common::s3::OwnS3::start(common::postgres::free_port());
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_cssm"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
        .arg(dir.path())
        .args(["--blob-store", "s3://no-such-bucket/p"])
        .envs(s3.server.env())
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert!(!out.status.success(), "started without its bucket");
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        e.contains("the bucket \"no-such-bucket\" does not exist"),
        "{e}"
    );

    let proxy = CutProxy::start(s3.server.port).await;
    proxy.set_up(false);
    let env = proxy.env_for(&s3.server);
    let env: Vec<(&str, &str)> = env.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    let store = s3.server.fresh_store();
    let s = Server::start_env(dir.path(), &["--blob-store", &store], &env);
    let c = client();
    let (st, body) = ready(&c, &s).await;
    assert_eq!(st, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(body["storage"], false, "{body}");
    proxy.set_up(true);
    wait_ready(&c, &s).await;
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(500, 4)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
}

/// Two nodes on one PostgreSQL and one S3 store, two keys holding the same bytes: while one
/// node uploads Alice's copy, the other deletes Bob's, the blob's last row until Alice's is
/// in. The delete must never remove the blob under Alice's new row (the blob's lock is the
/// cluster's, not a node's). Bob's delete is started later and later across the rounds, so
/// that it falls into every part of Alice's upload.
#[tokio::test(flavor = "multi_thread")]
async fn an_upload_on_one_node_and_a_delete_of_the_same_bytes_on_another_keep_the_blob() {
    backend::run(Backend::PostgresS3, async {
        const ALICE: &str = "alice-key-0123456789abcdef";
        const BOB: &str = "bob-key-0123456789abcdef";
        let keys = [
            "--api-keys",
            "alice-key-0123456789abcdef,bob-key-0123456789abcdef",
        ];
        let dir = tempfile::tempdir().unwrap();
        let (da, db) = (dir.path().join("a"), dir.path().join("b"));
        let a = Server::start(&da, &keys);
        backend::share(&da, &db);
        let b = Server::start(&db, &keys);
        let c = client();
        let up = |s: &Server, key: &'static str, bytes: Vec<u8>| {
            c.post(s.url("/v1/clouds"))
                .bearer_auth(key)
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body(bytes)
                .send()
        };
        for round in 0..60u64 {
            let bytes = cloud_xyz(300, 1000 + round);
            let r = up(&b, BOB, bytes.clone()).await.unwrap();
            assert_eq!(r.status(), StatusCode::CREATED);
            let bob: Value = r.json().await.unwrap();
            let delete = async {
                tokio::time::sleep(Duration::from_micros(500 * (round % 40))).await;
                c.delete(b.url(&format!("/v1/clouds/{}", bob["id"].as_str().unwrap())))
                    .bearer_auth(BOB)
                    .send()
                    .await
                    .unwrap()
            };
            let (alice, gone) = tokio::join!(up(&a, ALICE, bytes), delete);
            assert_eq!(alice.unwrap().status(), StatusCode::CREATED);
            assert_eq!(gone.status(), StatusCode::NO_CONTENT);
        }
        let (problems, _) = data_folder_problems(&da, false).await;
        assert!(problems.is_empty(), "{problems:#?}");
    })
    .await
}
