//! The server against careless and hostile clients, over a real socket: lying and broken
//! framing (raw `TcpStream`), slow clients, oversized targets and headers, too many uploads at
//! once, numbers that overflow, wrong encodings, degenerate clouds, odd ids and queries.
//! Whatever comes in, the answer is a 4xx (problem+json wherever a response can be framed),
//! never a 5xx, a panic or a hang, and the server keeps serving.

mod common;

use std::time::Duration;

use common::*;
use reqwest::{header, StatusCode};
use serde_json::{json, Value};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Longest a raw exchange may take before the test fails (the server hangs).
const GUARD: Duration = Duration::from_secs(60);

/// Writes `data` (ignoring a peer that closes early), optionally half-closes, and reads
/// until the server closes the connection.
async fn exchange(s: &Server, data: &[u8], half_close: bool) -> Vec<u8> {
    let mut conn = TcpStream::connect(addr(s)).await.unwrap();
    let _ = conn.write_all(data).await;
    if half_close {
        let _ = conn.shutdown().await;
    }
    let mut out = Vec::new();
    let read = tokio::time::timeout(GUARD, async {
        let mut buf = [0u8; 65536];
        loop {
            match conn.read(&mut buf).await {
                Ok(0) | Err(_) => break,
                Ok(n) => out.extend_from_slice(&buf[..n]),
            }
        }
    })
    .await;
    assert!(read.is_ok(), "the server neither answered nor closed");
    out
}

/// A raw response that is a problem+json with this status; returns its body.
fn raw_problem(r: &RawResponse, want: u16) -> Value {
    assert_eq!(r.0, want, "{}", String::from_utf8_lossy(&r.2));
    assert_eq!(
        header_of(&r.1, "content-type"),
        Some("application/problem+json")
    );
    let v: Value = serde_json::from_slice(&r.2).unwrap();
    assert_eq!(v["status"], want);
    v
}

async fn still_serving(s: &Server) {
    let r = client().get(s.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
}

#[tokio::test(flavor = "multi_thread")]
async fn lying_framing_slow_clients_and_huge_heads_get_a_4xx_or_a_clean_close() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(
        dir.path(),
        &[
            "--header-read-timeout-s",
            "1",
            "--body-idle-timeout-s",
            "1",
            "--max-upload-bytes",
            "700000",
        ],
    );
    let post = |extra: &str, body: &[u8]| {
        let mut v = format!(
            "POST /v1/clouds HTTP/1.1\r\nHost: x\r\nContent-Type: application/octet-stream\r\n{extra}\r\n"
        )
        .into_bytes();
        v.extend_from_slice(body);
        v
    };

    // Headers that never end, and a connection that sends nothing: closed, no answer.
    for data in [
        &b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: "[..],
        &b""[..],
    ] {
        let got = exchange(&s, data, false).await;
        assert!(got.is_empty() || responses(&got).iter().all(|r| r.0 < 500));
    }
    // Content-Length longer than the body, and the client waits: 408, connection closed.
    let got = exchange(&s, &post("Content-Length: 1000\r\n", b"1 2 3\n"), false).await;
    let rs = responses(&got);
    assert_eq!(rs.len(), 1);
    let p = raw_problem(&rs[0], 408);
    assert_eq!(p["limit"], "body_timeout_s");
    assert_eq!(header_of(&rs[0].1, "connection"), Some("close"));
    // … and the client gives up (half-close): 400, the upload was cut short.
    let got = exchange(&s, &post("Content-Length: 1000\r\n", b"1 2 3\n"), true).await;
    let p = raw_problem(&responses(&got)[0], 400);
    assert!(p["detail"].as_str().unwrap().contains("interrupted"), "{p}");
    // Content-Length shorter than the body: the declared bytes are the upload (too few
    // points, 422); the rest is not HTTP (hyper's bare 400) and the connection closes.
    let got = exchange(
        &s,
        &post("Content-Length: 6\r\n", b"1 2 3\n4 5 6\n7 8 9\n"),
        false,
    )
    .await;
    let rs = responses(&got);
    let p = raw_problem(&rs[0], 422);
    assert!(
        p["type"]
            .as_str()
            .unwrap()
            .contains("too_few_distinct_points"),
        "{p}"
    );
    assert!(rs[1..].iter().all(|r| r.0 == 400), "{rs:?}");
    // Framing that cannot be trusted: a bare 400 and a close, never a 5xx.
    for extra in [
        "Content-Length: 5\r\nContent-Length: 7\r\n",
        "Content-Length: 99999999999999999999999\r\n",
        "Content-Length: -1\r\n",
        "Transfer-Encoding: chunked\r\nContent-Length: 5\r\n",
    ] {
        let got = exchange(&s, &post(extra, b"1 2 3\n4 5 6\n"), false).await;
        let rs = responses(&got);
        assert!(
            !rs.is_empty() && rs.iter().all(|r| (400..500).contains(&r.0)),
            "{extra}: {rs:?}"
        );
    }
    // Chunks that do not parse: the upload is interrupted, 400.
    let got = exchange(
        &s,
        &post("Transfer-Encoding: chunked\r\n", b"zz\r\n"),
        false,
    )
    .await;
    raw_problem(&responses(&got)[0], 400);
    // A chunked body over the limit: 413, without reading it all.
    let chunks: Vec<Result<Vec<u8>, std::io::Error>> =
        (0..13).map(|_| Ok(vec![b'1'; 65536])).collect();
    let r = client()
        .post(s.url("/v1/clouds"))
        .header(header::CONTENT_TYPE, "application/octet-stream")
        .body(reqwest::Body::wrap_stream(futures_util::stream::iter(
            chunks,
        )))
        .send()
        .await
        .unwrap();
    let (st, h) = (r.status(), r.headers().clone());
    assert_problem(
        st,
        &h,
        &r.json().await.unwrap(),
        StatusCode::PAYLOAD_TOO_LARGE,
    );
    // A long target and large headers: 414 and 431 as problems; far beyond hyper's buffer a
    // bare 431 (or, if the server closed while we were still writing, nothing).
    let long = format!(
        "GET /v1/jobs/{} HTTP/1.1\r\nHost: x\r\n\r\n",
        "a".repeat(20_000)
    );
    let p = raw_problem(
        &responses(&exchange(&s, long.as_bytes(), false).await)[0],
        414,
    );
    assert_eq!(p["limit"], "max_uri_bytes");
    let big = format!(
        "GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n",
        "a".repeat(40_000)
    );
    let p = raw_problem(
        &responses(&exchange(&s, big.as_bytes(), false).await)[0],
        431,
    );
    assert_eq!(p["limit"], "max_header_bytes");
    let huge = format!(
        "GET /healthz HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n",
        "a".repeat(2 << 20)
    );
    let got = exchange(&s, huge.as_bytes(), false).await;
    assert!(
        responses(&got).iter().all(|r| r.0 == 431),
        "{:?}",
        String::from_utf8_lossy(&got[..got.len().min(200)])
    );
    // Not HTTP at all.
    let got = exchange(
        &s,
        b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03hello\r\n\r\n",
        false,
    )
    .await;
    assert!(responses(&got).iter().all(|r| r.0 == 400));
    still_serving(&s).await;
    assert!(!s.log_text().contains("panicked"), "{}", s.log_text());
}

#[tokio::test(flavor = "multi_thread")]
async fn far_too_many_concurrent_uploads_are_turned_away_with_retry_after() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(
        dir.path(),
        &[
            "--max-concurrent-uploads",
            "2",
            "--body-idle-timeout-s",
            "5",
        ],
    );
    // Ten uploads whose bodies stall after their first bytes, all at once.
    let mut tasks = Vec::new();
    for _ in 0..10 {
        let a = addr(&s);
        tasks.push(tokio::spawn(async move {
            let mut conn = TcpStream::connect(a).await.unwrap();
            conn.write_all(b"POST /v1/clouds HTTP/1.1\r\nHost: x\r\nContent-Type: application/octet-stream\r\nContent-Length: 100000\r\n\r\n1 2 3\n")
                .await
                .unwrap();
            let mut out = Vec::new();
            let _ = tokio::time::timeout(GUARD, conn.read_to_end(&mut out)).await.expect("answered or closed");
            out
        }));
    }
    let mut statuses = Vec::new();
    for t in tasks {
        let raw = t.await.unwrap();
        let rs = responses(&raw);
        assert_eq!(rs.len(), 1, "{}", String::from_utf8_lossy(&raw));
        if rs[0].0 == 503 {
            let p = raw_problem(&rs[0], 503);
            assert_eq!(p["limit"], "max_concurrent_uploads");
            assert!(
                header_of(&rs[0].1, "retry-after")
                    .unwrap()
                    .parse::<u64>()
                    .unwrap()
                    >= 1
            );
        } else {
            raw_problem(&rs[0], 408);
        }
        statuses.push(rs[0].0);
    }
    statuses.sort();
    assert_eq!(statuses, [408, 408, 503, 503, 503, 503, 503, 503, 503, 503]);
    // The slots are free again.
    let c = client();
    let (st, body) = upload(&c, &s, IGEA).await;
    assert_eq!(st, StatusCode::CREATED, "{body}");
    let m = metrics(&c, &s).await;
    assert!(m.contains("cssm_uploads_in_progress 0"), "{m}");
}

on_both_backends!(odd_numbers_encodings_clouds_ids_and_queries_get_a_4xx_problem);
async fn odd_numbers_encodings_clouds_ids_and_queries_get_a_4xx_problem() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    let (_, cloud) = upload(&c, &s, IGEA).await;
    let cid = cloud["id"].as_str().unwrap();
    let raw_json = |body: Vec<u8>| {
        c.post(s.url("/v1/jobs"))
            .header(header::CONTENT_TYPE, "application/json")
            .body(body)
    };
    let with = |rest: &str| format!("{{\"cloud_id\": \"{cid}\", {rest}}}").into_bytes();
    let cases: Vec<(Vec<u8>, StatusCode, Option<&str>)> = vec![
        (
            with("\"frequency\": 1e309"),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("frequency"),
        ),
        (
            with("\"epochs\": 99999999999999999999"),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("epochs"),
        ),
        (
            with("\"seed\": 18446744073709551616"),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("seed"),
        ),
        (
            with("\"target_vertices\": 18446744073709551615"),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("target_vertices"),
        ),
        (
            with("\"alpha\": [\"NaN\", 0.1]"),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("alpha[0]"),
        ),
        (
            with("\"sigma\": [\"inf\", \"-inf\"]"),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("sigma[0]"),
        ),
        (with("\"alpha\": [NaN, 0.1]"), StatusCode::BAD_REQUEST, None),
        (with("\"cutoff\": Infinity"), StatusCode::BAD_REQUEST, None),
        (
            with("\"alpha\": [1e308, 1e-320]"),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("alpha"),
        ),
        // A neighbourhood so narrow that σ² underflows: the measures would be NaN.
        (
            with("\"sigma\": [1e-320, 1e-320]"),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("sigma"),
        ),
        (with("\"cutoff\": -1e-400"), StatusCode::ACCEPTED, None),
        (
            with("\"frequency\": 3.5"),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("frequency"),
        ),
        (
            b"{\"cloud_id\": \"\xff\xfe\"}".to_vec(),
            StatusCode::BAD_REQUEST,
            None,
        ),
        (
            b"\xff\xfe{\x00}\x00".to_vec(),
            StatusCode::BAD_REQUEST,
            None,
        ),
        (b"\xef\xbb\xbf{}".to_vec(), StatusCode::BAD_REQUEST, None),
        (
            b"{\"cloud_id\": \"\\ud800\"}".to_vec(),
            StatusCode::BAD_REQUEST,
            None,
        ),
        (b"[]".to_vec(), StatusCode::UNPROCESSABLE_ENTITY, None),
        (b"".to_vec(), StatusCode::BAD_REQUEST, None),
        // Nesting far deeper than any field takes: refused at the first level, no recursion.
        (
            format!(
                "{{\"cloud_id\": \"{cid}\", \"alpha\": [{}1{}]}}",
                "[".repeat(5000),
                "]".repeat(5000)
            )
            .into_bytes(),
            StatusCode::UNPROCESSABLE_ENTITY,
            Some("alpha[0]"),
        ),
    ];
    for (body, want, field) in cases {
        let shown = String::from_utf8_lossy(&body[..body.len().min(120)]).into_owned();
        let r = raw_json(body).send().await.unwrap();
        let (st, h) = (r.status(), r.headers().clone());
        let v: Value = r.json().await.unwrap();
        if want == StatusCode::ACCEPTED {
            assert_eq!(st, want, "{shown}: {v}");
            let id = v["id"].as_str().unwrap();
            c.post(s.url(&format!("/v1/jobs/{id}/cancel")))
                .send()
                .await
                .unwrap();
            continue;
        }
        assert_problem(st, &h, &v, want);
        if let Some(f) = field {
            assert_eq!(v["field"], f, "{shown}: {v}");
        }
    }

    // Degenerate clouds: named in the problem, and nothing stored.
    let lines = |pts: &[[f64; 3]]| -> String {
        pts.iter()
            .map(|p| format!("{} {} {}\n", p[0], p[1], p[2]))
            .collect()
    };
    let same = lines(&[[1.0, 2.0, 3.0]; 50]);
    let collinear = lines(
        &(0..100)
            .map(|i| [i as f64, 2.0 * i as f64, -(i as f64)])
            .collect::<Vec<_>>(),
    );
    let coplanar = lines(
        &(0..100)
            .map(|i| [(i % 10) as f64, (i / 10) as f64 * 0.5, 1.0])
            .collect::<Vec<_>>(),
    );
    let three = lines(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]);
    let non_finite = "0 0 0\n1 0 0\n0 1 0\n0 0 1\nnan 0 0\n".to_string();
    for (body, kind) in [
        (same, "too_few_distinct_points"),
        (collinear, "collinear"),
        (coplanar, "coplanar"),
        (three, "too_few_distinct_points"),
        (non_finite, "non_finite"),
    ] {
        let r = c
            .post(s.url("/v1/clouds?format=xyz"))
            .body(body)
            .send()
            .await
            .unwrap();
        let (st, h) = (r.status(), r.headers().clone());
        let v: Value = r.json().await.unwrap();
        assert_problem(st, &h, &v, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(v["type"].as_str().unwrap().ends_with(kind), "{v}");
    }
    assert_eq!(
        std::fs::read_dir(s.data.join("clouds")).unwrap().count(),
        1,
        "only Igea is stored"
    );
    // The smallest cloud that is allowed (a tetrahedron) makes a job that finishes.
    let r = c
        .post(s.url("/v1/clouds?format=xyz"))
        .body("0 0 0\n1 0 0\n0 1 0\n0 0 1\n")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::CREATED);
    let tetra: Value = r.json().await.unwrap();
    let id = queue_job(
        &c,
        &s,
        json!({"cloud_id": tetra["id"], "frequency": 3, "epochs": 2}),
    )
    .await;
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");

    // Ids that are not UUIDs, and queries that do not parse.
    for path in [
        "/v1/jobs/%00",
        "/v1/jobs/..%2F..%2Fcssm.sqlite",
        "/v1/clouds/'%20OR%201=1%20--",
        "/v1/jobs/%F0%9F%92%A5/mesh.glb",
        "/v1/jobs/x/snapshots/..%2F..%2Fweights.bin",
    ] {
        let r = c.get(s.url(path)).send().await.unwrap();
        let (st, h) = (r.status(), r.headers().clone());
        let v: Value = r.json().await.unwrap();
        assert_problem(st, &h, &v, StatusCode::NOT_FOUND);
    }
    for (path, want) in [
        ("/v1/jobs?limit=%FF", StatusCode::UNPROCESSABLE_ENTITY),
        ("/v1/jobs?limit=1&limit=2", StatusCode::BAD_REQUEST),
        (
            "/v1/jobs?limit=99999999999999999999999",
            StatusCode::UNPROCESSABLE_ENTITY,
        ),
        ("/v1/jobs?cursor=-5", StatusCode::UNPROCESSABLE_ENTITY),
        ("/v1/jobs?state=%00", StatusCode::UNPROCESSABLE_ENTITY),
        ("/v1/jobs?%", StatusCode::OK),
    ] {
        let r = c.get(s.url(path)).send().await.unwrap();
        let (st, h) = (r.status(), r.headers().clone());
        let v: Value = r.json().await.unwrap();
        if want == StatusCode::OK {
            assert_eq!(st, want, "{path}: {v}");
        } else {
            assert_problem(st, &h, &v, want);
        }
    }
    let r = c
        .post(s.url("/v1/clouds?format=ply&format=obj"))
        .body("x")
        .send()
        .await
        .unwrap();
    assert!(r.status().is_client_error());
    // A one-shot form whose `params` field is far larger than any job: 413 after 1 MiB,
    // not buffered whole. The server answers and closes while the client is still sending,
    // so on a busy machine the client's write can hit the closed socket before it reads the
    // answer (EPIPE): that is the race of any early rejection, and only then is the request
    // sent again (a few times at most); an answer, when one comes, must be the 413.
    let mut attempt = 0;
    let r = loop {
        let form = reqwest::multipart::Form::new()
            .part(
                "params",
                reqwest::multipart::Part::bytes(vec![b' '; 3 << 20]),
            )
            .part(
                "file",
                reqwest::multipart::Part::bytes(std::fs::read(IGEA).unwrap()),
            );
        match c.post(s.url("/v1/jobs")).multipart(form).send().await {
            Ok(r) => break r,
            Err(e) if e.is_request() && attempt < 4 => attempt += 1,
            Err(e) => panic!("no answer to the oversized form: {e:?}"),
        }
    };
    let (st, h) = (r.status(), r.headers().clone());
    let v: Value = r.json().await.unwrap();
    assert_problem(st, &h, &v, StatusCode::PAYLOAD_TOO_LARGE);
    assert_eq!(v["limit"], "json_body");
    // Wrong media types: an image as a cloud, a form as a job.
    for (path, ct) in [
        ("/v1/clouds", "image/png"),
        ("/v1/jobs", "application/x-www-form-urlencoded"),
        ("/v1/jobs", "application/jsonx"),
    ] {
        let r = c
            .post(s.url(path))
            .header(header::CONTENT_TYPE, ct)
            .body("{}")
            .send()
            .await
            .unwrap();
        let (st, h) = (r.status(), r.headers().clone());
        assert_problem(
            st,
            &h,
            &r.json().await.unwrap(),
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
        );
    }
    still_serving(&s).await;
    assert!(!s.log_text().contains("panicked"));
}

#[tokio::test(flavor = "multi_thread")]
async fn a_cloud_that_is_not_genus_zero_still_gives_a_job_whose_report_says_what_it_made() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    // The rocker arm has a through hole (genus 1): a sphere cannot cover it without
    // stretching across the hole, and the fit says how far that lies off the data.
    let (st, cloud) = upload(&c, &s, "../shared/data/rocker-arm-50k.ply").await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    let r = create_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 5, "epochs": 3, "refine_iterations": 5}),
    )
    .await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert_eq!(j["result"]["closed"], true);
    assert_eq!(
        j["result"]["genus"], 0,
        "the mesh is a sphere's, whatever the cloud"
    );
    assert!(j["result"]["self_intersecting_pairs"].is_u64());
    // ... but the result says that the cloud is not a sphere's shape.
    let warnings = j["result"]["warnings"].as_array().expect("result.warnings");
    let genus = warnings
        .iter()
        .find(|w| w["code"] == "genus")
        .unwrap_or_else(|| panic!("no genus warning: {warnings:?}"));
    assert_eq!(
        (genus["value"].as_f64(), genus["threshold"].as_f64()),
        (Some(1.0), Some(0.0))
    );
    assert!(
        genus["message"].as_str().unwrap().contains("genus 1"),
        "{genus}"
    );
    assert_eq!(j["result"]["cloud_genus"], 1);
    // The mesh is a sphere's, so its own conformal sphere map exists and is a bijection.
    assert_eq!(
        j["result"]["conformal_map"]["flipped_triangles"], 0,
        "{}",
        j["result"]
    );
    let attributes = assert_valid_glb(&c, &s, &id, dir.path(), "rocker.glb").await;
    for a in ["_SPHERE", "_SPHERE_CONFORMAL", "_QC_CONFORMAL", "_DISTANCE"] {
        assert!(attributes.iter().any(|x| x == a), "{a}: {attributes:?}");
    }
    let report: Value = c
        .get(s.url(&format!("/v1/jobs/{id}/report.json")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let t = &report["topology"];
    assert_eq!(t["euler_characteristic"], 2);
    assert_eq!(t["genus"], 0);
    assert_eq!(t["closed"], true);
    for k in [
        "folded_edges",
        "self_intersecting_pairs",
        "vertices",
        "faces",
        "edges",
    ] {
        assert!(t[k].is_u64(), "topology.{k}: {t}");
    }
    let fit = &report["fit"];
    for k in ["two_sided_mean_rel", "bbox_diagonal"] {
        assert!(
            fit[k].as_f64().is_some_and(f64::is_finite),
            "fit.{k}: {fit}"
        );
    }
    assert!(fit["cloud_to_mesh"]["max_rel"].as_f64().unwrap() > 0.0);
    assert_eq!(
        report["cloud_topology"]["genus"], 1,
        "{}",
        report["cloud_topology"]
    );
    assert_eq!(report["warnings"], j["result"]["warnings"]);
    let conformal = &report["conformal_map"];
    assert_eq!(conformal["flipped_triangles"], 0, "{conformal}");
    for k in ["quasi_conformal", "angle_distortion_deg", "log_area_ratio"] {
        for q in ["mean", "p50", "p95", "max"] {
            assert!(
                conformal[k][q].as_f64().is_some_and(f64::is_finite),
                "{k}.{q}: {conformal}"
            );
        }
    }
    assert_eq!(
        conformal["quasi_conformal"]["mean"],
        j["result"]["conformal_map"]["quasi_conformal_mean"]
    );
    let share = fit["surface_to_cloud"]["far_area_share"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&share), "{}", fit["surface_to_cloud"]);
    for k in ["Q_total", "K_total", "E_total"] {
        assert!(
            report["paper"][k].as_f64().is_some_and(f64::is_finite),
            "{k}: {}",
            report["paper"]
        );
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_sphere_like_cloud_gives_a_job_without_warnings() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(4000, 3)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    let id = queue_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 8, "epochs": 20}),
    )
    .await;
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert_eq!(j["result"]["warnings"], json!([]), "{}", j["result"]);
    assert_eq!(j["result"]["cloud_genus"], 0);
    assert!(j["result"]["fit_far_area_share"].as_f64().unwrap() < 0.01);
    // Nearly a sphere: its own conformal map is close to conformal (the dome map's mean
    // s1/s2 is compared with it, and the conformal map must do better).
    let conformal = j["result"]["conformal_map"]["quasi_conformal_mean"]
        .as_f64()
        .unwrap();
    let dome = j["result"]["quasi_conformal_mean"].as_f64().unwrap();
    assert!(conformal < 1.1 && conformal < dome, "{conformal} vs {dome}");
    let attributes = assert_valid_glb(&c, &s, &id, dir.path(), "sphere.glb").await;
    assert!(
        attributes.iter().any(|x| x == "_SPHERE_CONFORMAL"),
        "{attributes:?}"
    );

    // Turned off: none of it.
    let id = queue_job(
        &c,
        &s,
        json!({"cloud_id": cloud["id"], "frequency": 4, "epochs": 2, "conformal_map": false}),
    )
    .await;
    let j = wait_state(&c, &s, &id, &["succeeded", "failed"]).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert!(j["result"]["conformal_map"].is_null(), "{}", j["result"]);
    assert_eq!(j["params"]["conformal_map"], false, "{}", j["params"]);
    let attributes = assert_valid_glb(&c, &s, &id, dir.path(), "plain.glb").await;
    assert!(
        !attributes.iter().any(|x| x.contains("CONFORMAL")),
        "{attributes:?}"
    );
}
