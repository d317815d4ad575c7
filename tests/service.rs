//! The service as a user meets it: the real `cssm` binary as a child process on a real
//! socket, a real HTTP client (reqwest), a real SSE client (eventsource-stream) and the
//! Khronos glTF Validator on the meshes it serves.

mod common;

use common::*;
use reqwest::{header, StatusCode};
use serde_json::{json, Value};

on_all_backends!(the_whole_flow_on_igea_upload_job_events_download);
async fn the_whole_flow_on_igea_upload_job_events_download() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    assert_eq!(
        c.get(s.url("/healthz")).send().await.unwrap().status(),
        StatusCode::OK
    );
    assert_eq!(
        c.get(s.url("/readyz")).send().await.unwrap().status(),
        StatusCode::OK
    );

    let (st, cloud) = upload(&c, &s, IGEA).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    assert_eq!(cloud["points"], 50_000);
    assert_eq!(cloud["format"], "ply");
    let (st2, again) = upload(&c, &s, IGEA).await;
    assert_eq!(st2, StatusCode::OK);
    assert_eq!(
        again["id"], cloud["id"],
        "the same bytes give the same cloud"
    );
    let got: Value = c
        .get(s.url(&format!("/v1/clouds/{}", cloud["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(got["sha256"], cloud["sha256"]);

    let r = create_job(&c, &s, json!({"cloud_id": cloud["id"], "frequency": 6, "epochs": 3, "snapshot_every": 1, "refine_iterations": 3})).await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let loc = r.headers()[header::LOCATION].to_str().unwrap().to_string();
    let job: Value = r.json().await.unwrap();
    let id = job["id"].as_str().unwrap().to_string();
    assert_eq!(loc, format!("/v1/jobs/{id}"));

    let events = read_events(&c, &s, &id, None, usize::MAX).await;
    let ids: Vec<i64> = events.iter().map(|e| e.0.parse().unwrap()).collect();
    assert_eq!(
        ids,
        (1..=ids.len() as i64).collect::<Vec<_>>(),
        "event ids are 1, 2, 3, … without gaps"
    );
    let states: Vec<&str> = events
        .iter()
        .filter(|e| e.1 == "state")
        .map(|e| e.2["state"].as_str().unwrap())
        .collect();
    assert_eq!(states, ["queued", "running", "succeeded"]);
    assert!(events.iter().filter(|e| e.1 == "progress").count() >= 3);
    assert_eq!(events.iter().filter(|e| e.1 == "snapshot").count(), 3);
    let last = events.last().unwrap();
    assert_eq!(last.2["result"]["closed"], true);

    // Poll with ETag: unchanged ⇒ 304.
    let r = c.get(s.url(&loc)).send().await.unwrap();
    let etag = r.headers()[header::ETAG].to_str().unwrap().to_string();
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["state"], "succeeded");
    let r = c
        .get(s.url(&loc))
        .header(header::IF_NONE_MATCH, &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_MODIFIED);

    // Artifacts.
    let glb = c
        .get(s.url(&format!("/v1/jobs/{id}/mesh.glb")))
        .send()
        .await
        .unwrap();
    assert_eq!(glb.status(), StatusCode::OK);
    assert_eq!(glb.headers()[header::CONTENT_TYPE], "model/gltf-binary");
    let glb_etag = glb.headers()[header::ETAG].to_str().unwrap().to_string();
    let bytes = glb.bytes().await.unwrap();
    let path = dir.path().join("downloaded.glb");
    std::fs::write(&path, &bytes).unwrap();
    cssm::gltf_validator::assert_valid(&path);
    let part = c
        .get(s.url(&format!("/v1/jobs/{id}/mesh.glb")))
        .header(header::RANGE, "bytes=4-11")
        .send()
        .await
        .unwrap();
    assert_eq!(part.status(), StatusCode::PARTIAL_CONTENT);
    assert_eq!(
        part.headers()[header::CONTENT_RANGE],
        format!("bytes 4-11/{}", bytes.len())
    );
    assert_eq!(&part.bytes().await.unwrap()[..], &bytes[4..12]);
    let r = c
        .get(s.url(&format!("/v1/jobs/{id}/mesh.glb")))
        .header(header::IF_NONE_MATCH, &glb_etag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_MODIFIED);
    let r = c
        .get(s.url(&format!("/v1/jobs/{id}/mesh.glb")))
        .header(header::RANGE, "bytes=999999999-")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::RANGE_NOT_SATISFIABLE);
    for (name, ct) in [
        ("mesh.ply", "application/x-ply"),
        ("mesh.obj", "model/obj"),
        ("report.json", "application/json"),
        ("report.svg", "image/svg+xml"),
    ] {
        let r = c
            .get(s.url(&format!("/v1/jobs/{id}/{name}")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{name}");
        assert_eq!(r.headers()[header::CONTENT_TYPE], ct, "{name}");
    }
    let report: Value = get_json(&c, &s, &format!("/v1/jobs/{id}/report.json")).await;
    for key in [
        "params",
        "paper",
        "distortion",
        "angles",
        "fit",
        "topology",
        "timing",
    ] {
        assert!(report.get(key).is_some(), "report lacks {key}");
    }
    let snap = c
        .get(s.url(&format!("/v1/jobs/{id}/snapshots/2.glb")))
        .send()
        .await
        .unwrap();
    assert_eq!(snap.status(), StatusCode::OK);
    let spath = dir.path().join("snap.glb");
    std::fs::write(&spath, snap.bytes().await.unwrap()).unwrap();
    cssm::gltf_validator::assert_valid(&spath);

    let metrics = metrics(&c, &s).await;
    assert!(
        metrics.contains("cssm_jobs{state=\"succeeded\"} 1"),
        "{metrics}"
    );
    assert!(metrics.contains("cssm_queue_depth 0"));

    // Where the blobs are: in the data folder, or (cluster mode) all in S3 and none here.
    let sha = cloud["sha256"].as_str().unwrap();
    let stored = |key: &str| match backend::blob_store(dir.path()) {
        Some((url, _)) => common::s3::shared().keys(&url).contains(&key.to_string()),
        None => dir.path().join(key).is_file(),
    };
    for key in [
        format!("clouds/{sha}"),
        format!("jobs/{id}/mesh.glb"),
        format!("jobs/{id}/snapshots/2.glb"),
        format!("jobs/{id}/weights.bin"),
    ] {
        assert!(stored(&key), "{key} is stored");
    }
    assert!(
        !stored(&format!("jobs/{id}/checkpoint.bin")),
        "a finished job's checkpoint is gone"
    );
    if backend::blobs_remote(dir.path()) {
        assert!(files_under(&dir.path().join("clouds")).is_empty());
        assert!(files_under(&dir.path().join("jobs")).is_empty());
    }

    // The cloud cannot go while... it is free now: delete it, then the job.
    let r = c
        .delete(s.url(&format!("/v1/jobs/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    assert_eq!(
        c.get(s.url(&loc)).send().await.unwrap().status(),
        StatusCode::NOT_FOUND
    );
    let r = c
        .delete(s.url(&format!("/v1/clouds/{}", cloud["id"].as_str().unwrap())))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    assert!(
        !stored(&format!("clouds/{sha}")),
        "the cloud's blob is gone"
    );
    assert!(
        !stored(&format!("jobs/{id}/mesh.glb")),
        "the job's blobs are gone"
    );
}

on_all_backends!(one_shot_multipart_upload_and_job_and_resuming_events_with_last_event_id);
async fn one_shot_multipart_upload_and_job_and_resuming_events_with_last_event_id() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    let id = queue_one_shot(
        &c,
        &s,
        std::fs::read(IGEA).unwrap(),
        "igea-50k.ply",
        json!({"frequency": 4, "epochs": 4, "refine_iterations": 2}),
    )
    .await;

    // Read a few events, drop the connection, resume after the last one seen.
    let first = read_events(&c, &s, &id, None, 3).await;
    assert_eq!(first.len(), 3);
    let rest = read_events(&c, &s, &id, Some(&first[2].0), usize::MAX).await;
    let all: Vec<i64> = first
        .iter()
        .chain(&rest)
        .map(|e| e.0.parse().unwrap())
        .collect();
    assert_eq!(
        all,
        (1..=all.len() as i64).collect::<Vec<_>>(),
        "nothing lost, nothing repeated"
    );
    assert_eq!(rest.last().unwrap().2["state"], "succeeded");

    // Many clients following one finished job all get the whole stream.
    let mut tasks = Vec::new();
    for _ in 0..20 {
        let (c, url) = (c.clone(), s.url(&format!("/v1/jobs/{id}/events")));
        tasks.push(tokio::spawn(async move {
            let body = c.get(url).send().await.unwrap().text().await.unwrap();
            body.matches("\nid: ").count() + body.starts_with("id: ") as usize
        }));
    }
    for t in tasks {
        assert_eq!(t.await.unwrap(), all.len());
    }
}

on_both_backends!(cancel_queue_full_and_pagination);
async fn cancel_queue_full_and_pagination() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &["--workers", "1", "--queue-capacity", "2"]);
    let c = client();
    let (_, cloud) = upload(&c, &s, IGEA).await;
    let long = json!({"cloud_id": cloud["id"], "frequency": 16, "epochs": 500});
    let a = create_job(&c, &s, long.clone())
        .await
        .json::<Value>()
        .await
        .unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    wait_state(&c, &s, &a, &["running"]).await;
    let b = create_job(&c, &s, long.clone())
        .await
        .json::<Value>()
        .await
        .unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let d = create_job(&c, &s, long.clone())
        .await
        .json::<Value>()
        .await
        .unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    // Two queued: the queue is full.
    let r = create_job(&c, &s, long.clone()).await;
    let (st, h) = (r.status(), r.headers().clone());
    let body: Value = r.json().await.unwrap();
    assert_problem(st, &h, &body, StatusCode::TOO_MANY_REQUESTS);
    assert!(h.get(header::RETRY_AFTER).is_some());

    // Newest first, two per page.
    let p1: Value = get_json(&c, &s, "/v1/jobs?limit=2").await;
    let ids: Vec<&str> = p1["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, [d.as_str(), b.as_str()]);
    let cursor = p1["next_cursor"].as_str().unwrap();
    let p2: Value = get_json(&c, &s, &format!("/v1/jobs?limit=2&cursor={cursor}")).await;
    assert_eq!(p2["items"][0]["id"], a.as_str());
    assert!(p2["next_cursor"].is_null());
    let queued: Value = get_json(&c, &s, "/v1/jobs?state=queued").await;
    assert_eq!(queued["items"].as_array().unwrap().len(), 2);

    // Cancel a queued job (at once) and the running one (at its next check).
    for id in [&b, &d, &a] {
        let r = c
            .post(s.url(&format!("/v1/jobs/{id}/cancel")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::ACCEPTED);
    }
    for id in [&a, &b, &d] {
        assert_eq!(
            wait_state(&c, &s, id, &["cancelled"]).await["state"],
            "cancelled"
        );
    }
    let r = c
        .post(s.url(&format!("/v1/jobs/{a}/cancel")))
        .send()
        .await
        .unwrap();
    let (st, h) = (r.status(), r.headers().clone());
    assert_problem(st, &h, &r.json().await.unwrap(), StatusCode::CONFLICT);
    let events = read_events(&c, &s, &a, None, usize::MAX).await;
    assert_eq!(events.last().unwrap().2["state"], "cancelled");
}

on_both_backends!(bad_requests_get_a_4xx_problem_naming_what_is_wrong);
async fn bad_requests_get_a_4xx_problem_naming_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(
        dir.path(),
        &["--max-upload-bytes", "700000", "--max-frequency", "32"],
    );
    let c = client();
    let (_, cloud) = upload(&c, &s, IGEA).await;
    let cid = cloud["id"].as_str().unwrap();
    let big = vec![b'1'; 800_000];
    let truncated = std::fs::read("tests/fixtures/read/truncated-vertices.ply").unwrap();
    let cases: Vec<(reqwest::RequestBuilder, StatusCode, &str)> = vec![
        (
            c.post(s.url("/v1/clouds"))
                .header(header::CONTENT_TYPE, "text/html")
                .body("<p>"),
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "octet-stream",
        ),
        (
            c.post(s.url("/v1/clouds"))
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body(big),
            StatusCode::PAYLOAD_TOO_LARGE,
            "limit",
        ),
        (
            c.post(s.url("/v1/clouds"))
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body(truncated),
            StatusCode::UNPROCESSABLE_ENTITY,
            "vertex",
        ),
        (
            c.post(s.url("/v1/clouds"))
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body("1 2 3\n4 5 6\n"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "distinct",
        ),
        (
            c.post(s.url("/v1/clouds?format=stl"))
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body("x"),
            StatusCode::UNPROCESSABLE_ENTITY,
            "format",
        ),
        (
            c.post(s.url("/v1/clouds"))
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body(""),
            StatusCode::UNPROCESSABLE_ENTITY,
            "empty",
        ),
        (
            c.post(s.url("/v1/jobs"))
                .header(header::CONTENT_TYPE, "application/json")
                .body("{not json"),
            StatusCode::BAD_REQUEST,
            "JSON",
        ),
        (
            c.post(s.url("/v1/jobs"))
                .header(header::CONTENT_TYPE, "text/plain")
                .body("{}"),
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "application/json",
        ),
        (
            c.post(s.url("/v1/jobs"))
                .json(&json!({"cloud_id": cid, "colour": "red"})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "colour",
        ),
        (
            c.post(s.url("/v1/jobs"))
                .json(&json!({"cloud_id": cid, "frequency": 40})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "limit",
        ),
        (
            c.post(s.url("/v1/jobs"))
                .json(&json!({"cloud_id": cid, "frequency": 8, "target_vertices": 100})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "not both",
        ),
        (
            c.post(s.url("/v1/jobs"))
                .json(&json!({"cloud_id": cid, "alpha": [2.0, 0.1]})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "alpha",
        ),
        (
            c.post(s.url("/v1/jobs"))
                .json(&json!({"cloud_id": cid, "epochs": -3})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "epochs",
        ),
        (
            c.post(s.url("/v1/jobs")).json(&json!({"cloud_id": "nope"})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "cloud",
        ),
        (
            c.post(s.url("/v1/jobs")).json(&json!({})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "cloud_id",
        ),
        (
            c.post(s.url("/v1/jobs"))
                .json(&json!({"cloud_id": cid, "init_job_id": "nope"})),
            StatusCode::UNPROCESSABLE_ENTITY,
            "init_job_id",
        ),
        (c.get(s.url("/v1/jobs/nope")), StatusCode::NOT_FOUND, "nope"),
        (
            c.get(s.url("/v1/clouds/nope")),
            StatusCode::NOT_FOUND,
            "nope",
        ),
        (
            c.get(s.url("/v1/jobs/nope/events")),
            StatusCode::NOT_FOUND,
            "nope",
        ),
        (
            c.get(s.url("/v1/jobs/nope/mesh.glb")),
            StatusCode::NOT_FOUND,
            "nope",
        ),
        (
            c.get(s.url("/v1/jobs?limit=0")),
            StatusCode::UNPROCESSABLE_ENTITY,
            "limit",
        ),
        (
            c.get(s.url("/v1/jobs?cursor=abc")),
            StatusCode::UNPROCESSABLE_ENTITY,
            "cursor",
        ),
        (
            c.get(s.url("/v1/jobs?state=done")),
            StatusCode::UNPROCESSABLE_ENTITY,
            "state",
        ),
        (c.get(s.url("/v1/nothing")), StatusCode::NOT_FOUND, "route"),
        (
            c.put(s.url("/v1/jobs")),
            StatusCode::METHOD_NOT_ALLOWED,
            "PUT",
        ),
    ];
    for (req, want, needle) in cases {
        let r = req.send().await.unwrap();
        let (st, h) = (r.status(), r.headers().clone());
        let body: Value = r
            .json()
            .await
            .unwrap_or_else(|e| panic!("{want}: body is not JSON: {e}"));
        assert_problem(st, &h, &body, want);
        assert!(
            body["detail"].as_str().unwrap().contains(needle),
            "{want}: {body} should mention {needle:?}"
        );
    }
    // Nothing accepted was lost on the way: the good cloud is still there.
    assert_eq!(
        c.get(s.url(&format!("/v1/clouds/{cid}")))
            .send()
            .await
            .unwrap()
            .status(),
        StatusCode::OK
    );
}

on_all_backends!(a_job_survives_kill_9_and_resumes_from_its_checkpoint);
async fn a_job_survives_kill_9_and_resumes_from_its_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = Server::start(dir.path(), &[]);
    let c = client();
    let (_, cloud) = upload(&c, &s, IGEA).await;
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
    // Wait until a checkpoint is surely written: the default's coarse stage runs the first
    // 60 of the 80 epochs and writes none; the job's own dome checkpoints from epoch 61 on.
    wait_job(&c, &s, &id, |j| {
        j["progress"]["epoch"].as_u64().unwrap_or(0) >= 62
    })
    .await;
    s.kill9();
    let s = Server::start(&s.data, &[]);
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert!(j["resumed_from_epoch"].as_u64().unwrap() >= 61, "{j}");
    assert_eq!(j["attempts"], 2);
    let events = read_events(&c, &s, &id, None, usize::MAX).await;
    assert!(events.iter().any(|e| e.1 == "resumed"));
    let states: Vec<&str> = events
        .iter()
        .filter(|e| e.1 == "state")
        .map(|e| e.2["state"].as_str().unwrap())
        .collect();
    assert_eq!(
        states,
        ["queued", "running", "queued", "running", "succeeded"]
    );
    assert_valid_glb(&c, &s, &id, dir.path(), "after-crash.glb").await;
}

on_all_backends!(sigterm_stops_cleanly_and_the_running_job_resumes_after_restart);
async fn sigterm_stops_cleanly_and_the_running_job_resumes_after_restart() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = Server::start(dir.path(), &[]);
    let c = client();
    let (_, cloud) = upload(&c, &s, IGEA).await;
    let r = create_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 10, "epochs": 40, "refine_iterations": 1}),
    )
    .await;
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    wait_state(&c, &s, &id, &["running"]).await;
    let status = s.terminate();
    assert!(status.success(), "exit status {status}");
    let s = Server::start(&s.data, &[]);
    let j: Value = get_json(&c, &s, &format!("/v1/jobs/{id}")).await;
    assert!(
        matches!(
            j["state"].as_str().unwrap(),
            "queued" | "running" | "succeeded"
        ),
        "{j}"
    );
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
}

/// The vertices and triangles of an OBJ file with triangular faces, read here on its own
/// (not through the crate's reader) to check what the service records.
fn obj_triangles(text: &str) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let mut v = Vec::new();
    let mut f = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it.take(3).map(|x| x.parse().unwrap()).collect();
                v.push([c[0], c[1], c[2]]);
            }
            Some("f") => {
                let c: Vec<usize> = it
                    .map(|x| x.split('/').next().unwrap().parse::<usize>().unwrap() - 1)
                    .collect();
                assert_eq!(c.len(), 3, "a triangle: {line}");
                f.push([c[0], c[1], c[2]]);
            }
            _ => {}
        }
    }
    (v, f)
}

on_all_backends!(a_mesh_upload_is_sampled_by_area_and_the_result_is_measured_against_its_surface);
async fn a_mesh_upload_is_sampled_by_area_and_the_result_is_measured_against_its_surface() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    let path = "../shared/data/spot.obj";
    let bytes = std::fs::read(path).unwrap();
    let (v, f) = obj_triangles(std::str::from_utf8(&bytes).unwrap());
    let area: f64 = f
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|k| v[k]);
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let x = [
                u[1] * w[2] - u[2] * w[1],
                u[2] * w[0] - u[0] * w[2],
                u[0] * w[1] - u[1] * w[0],
            ];
            0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
        })
        .sum();
    let post = |query: &str| {
        c.post(s.url(&format!("/v1/clouds{query}")))
            .header(header::CONTENT_TYPE, "application/octet-stream")
            .body(bytes.clone())
            .send()
    };
    let r = post("?sample_points=20000&seed=5").await.unwrap();
    assert_eq!(r.status(), StatusCode::CREATED);
    let cloud: Value = r.json().await.unwrap();
    assert_eq!(cloud["source"], "mesh", "{cloud}");
    assert_eq!(cloud["points"], 20000, "{cloud}");
    let mesh = &cloud["mesh"];
    assert_eq!(mesh["faces"], f.len(), "{mesh}");
    assert_eq!(mesh["vertices"], v.len(), "{mesh}");
    assert_eq!(mesh["sample_points"], 20000);
    assert_eq!(mesh["seed"], 5);
    assert_eq!(mesh["file_sha256"], sha_hex(&bytes));
    let recorded = mesh["area"].as_f64().unwrap();
    assert!(
        (recorded - area).abs() < 1e-9 * area,
        "{recorded} vs {area}"
    );
    // The samples fill the mesh's box (its vertices' box, to the sampling's gaps) and no more.
    let lo: Vec<f64> = (0..3)
        .map(|a| v.iter().map(|p| p[a]).fold(f64::INFINITY, f64::min))
        .collect();
    let hi: Vec<f64> = (0..3)
        .map(|a| v.iter().map(|p| p[a]).fold(f64::NEG_INFINITY, f64::max))
        .collect();
    let diag = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
    for a in 0..3 {
        let (got_lo, got_hi) = (
            cloud["bbox"]["min"][a].as_f64().unwrap(),
            cloud["bbox"]["max"][a].as_f64().unwrap(),
        );
        assert!(
            got_lo >= lo[a] - 1e-9 && got_lo - lo[a] < 0.02 * diag,
            "{a}: {got_lo} vs {}",
            lo[a]
        );
        assert!(
            got_hi <= hi[a] + 1e-9 && hi[a] - got_hi < 0.02 * diag,
            "{a}: {got_hi} vs {}",
            hi[a]
        );
    }

    // The same file sampled the same way is the same cloud; another seed is another cloud.
    let again: Value = post("?sample_points=20000&seed=5")
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(again["id"], cloud["id"]);
    let r = post("?sample_points=20000&seed=6").await.unwrap();
    assert_eq!(r.status(), StatusCode::CREATED);
    let other: Value = r.json().await.unwrap();
    assert_ne!(other["id"], cloud["id"]);
    assert_ne!(other["sha256"], cloud["sha256"]);

    // A cloud of points stays as it is.
    let (st, points) = upload(&c, &s, "../shared/data/spot-50k.ply").await;
    assert_eq!(st, StatusCode::CREATED, "{points}");
    assert_eq!(points["source"], "points");
    assert!(points["mesh"].is_null());
    assert_eq!(points["points"], 50_000);

    for bad in ["?sample_points=0", "?sample_points=lots", "?seed=-1"] {
        let r = post(bad).await.unwrap();
        let (st, h) = (r.status(), r.headers().clone());
        let body: Value = r.json().await.unwrap();
        assert_problem(st, &h, &body, StatusCode::UNPROCESSABLE_ENTITY);
        let field = if bad.contains("seed") {
            "seed"
        } else {
            "sample_points"
        };
        assert!(body["detail"].as_str().unwrap().contains(field), "{body}");
    }

    let id = queue_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 8, "epochs": 10}),
    )
    .await;
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let fit = &j["result"]["input_surface"];
    // Spot at f = 8 (642 vertices): within about 1% of the diagonal of its own surface.
    let mean = fit["mesh_to_surface"]["mean_rel"].as_f64().unwrap();
    assert!(mean > 0.0 && mean < 0.01, "{fit}");
    for side in ["mesh_to_surface", "surface_to_mesh"] {
        let (m, p, x) = (
            fit[side]["mean_rel"].as_f64().unwrap(),
            fit[side]["p99_rel"].as_f64().unwrap(),
            fit[side]["max_rel"].as_f64().unwrap(),
        );
        assert!(m <= p && p <= x && x < 0.1, "{side}: {fit}");
    }
    let report: Value = get_json(&c, &s, &format!("/v1/jobs/{id}/report.json")).await;
    assert_eq!(&report["input"]["surface_fit"], fit);
    assert_eq!(report["input"]["mesh"]["faces"], f.len());
    assert_valid_glb(&c, &s, &id, dir.path(), "spot.glb").await;
}

/// `remesh: true` gives the job a mesh of its own connectivity at exactly `target_vertices`,
/// a `remesh` block in `report.json`, and its trained dome as `dome.glb` (the dome's vertex
/// count, valid glTF); a job without it has no `dome.glb`, and a value of the wrong type is a
/// 422 naming the field.
#[tokio::test(flavor = "multi_thread")]
async fn remesh_gives_the_mesh_its_own_connectivity_and_keeps_the_dome() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    let (_, cloud) = upload(&c, &s, IGEA).await;
    let remeshed = queue_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "target_vertices": 700, "remesh": true}),
    )
    .await;
    let plain = queue_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 6, "epochs": 2, "preset": "paper"}),
    )
    .await;
    let j = wait_state(&c, &s, &remeshed, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert_eq!(
        j["params"]["remesh"]["target_vertices"], 700,
        "{}",
        j["params"]
    );
    assert!(
        j["artifacts"].get("dome.glb").is_some(),
        "{}",
        j["artifacts"]
    );
    let count = |bytes: &[u8]| {
        let doc = gltf::Gltf::from_slice(bytes).unwrap();
        let prim = doc.meshes().next().unwrap().primitives().next().unwrap();
        prim.get(&gltf::Semantic::Positions).unwrap().count()
    };
    let mesh = get_bytes(&c, &s, &format!("/v1/jobs/{remeshed}/mesh.glb")).await;
    assert_eq!(count(&mesh), 700);
    let dome = get_bytes(&c, &s, &format!("/v1/jobs/{remeshed}/dome.glb")).await;
    // 700 vertices need the f = 9 dome (812 vertices).
    assert_eq!(count(&dome), 812);
    let path = dir.path().join("dome.glb");
    std::fs::write(&path, &dome).unwrap();
    cssm::gltf_validator::assert_valid(&path);
    assert_valid_glb(&c, &s, &remeshed, dir.path(), "remeshed.glb").await;
    let report: Value = serde_json::from_slice(
        &get_bytes(&c, &s, &format!("/v1/jobs/{remeshed}/report.json")).await,
    )
    .unwrap();
    assert_eq!(report["remesh"]["vertices"], 700, "{}", report["remesh"]);
    assert_eq!(report["topology"]["vertices"], 700);

    let j = wait_state(&c, &s, &plain, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert!(j["params"].get("remesh").is_none(), "{}", j["params"]);
    let r = c
        .get(format!("{}/v1/jobs/{plain}/dome.glb", s.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    let r = create_job(&c, &s, json!({"cloud_id": cloud["id"], "remesh": "yes"})).await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let body: Value = r.json().await.unwrap();
    assert!(
        body["detail"].as_str().unwrap().contains("remesh"),
        "{body}"
    );
}

/// `coarse_to_fine` turns the default's coarse stage off, or adds it to the paper's schedule;
/// a job's `params` say which ran, and a value of the wrong type is a 422 naming the field.
#[tokio::test(flavor = "multi_thread")]
async fn coarse_to_fine_can_be_turned_off_and_on_per_job() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    let (_, cloud) = upload(&c, &s, IGEA).await;
    let base =
        json!({"cloud_id": cloud["id"], "frequency": 8, "epochs": 8, "refine_iterations": 1});
    let with = |extra: Value| {
        let mut body = base.clone();
        body.as_object_mut()
            .unwrap()
            .extend(extra.as_object().unwrap().clone());
        body
    };
    let default = queue_job(&c, &s, base.clone()).await;
    let off = queue_job(&c, &s, with(json!({"coarse_to_fine": false}))).await;
    let paper_on = queue_job(
        &c,
        &s,
        with(json!({"preset": "paper", "coarse_to_fine": true})),
    )
    .await;
    // The stage of an 8-epoch f = 8 job: its first 6 epochs at f = 4.
    let stage = json!({"frequency": 4, "epochs": 6});
    for (id, want) in [
        (default, Some(&stage)),
        (off, None),
        (paper_on, Some(&stage)),
    ] {
        let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
        assert_eq!(j["state"], "succeeded", "{j}");
        match want {
            Some(w) => assert_eq!(&j["params"]["coarse"], w, "{}", j["params"]),
            None => assert!(j["params"].get("coarse").is_none(), "{}", j["params"]),
        }
    }
    let r = create_job(&c, &s, with(json!({"coarse_to_fine": "no"}))).await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let body: Value = r.json().await.unwrap();
    assert!(
        body["detail"].as_str().unwrap().contains("coarse_to_fine"),
        "{body}"
    );
}
