//! The running server against its contract, `openapi.yaml` (OpenAPI 3.1, SPEC §7).
//!
//! The real `cssm` binary runs as a child process on a real socket; every documented
//! operation is called with real requests, on its success paths and on at least one error
//! path per documented error status. Each answer is checked against the document: the status
//! is one the operation lists, the `Content-Type` is one of that response's media types,
//! JSON bodies (and every server-sent event's data) validate against the documented schema
//! (JSON Schema 2020-12, `$ref`s resolved into `components`), and the documented headers are
//! there and match their schemas. At the end, every documented (operation, status) must have
//! been seen, except the few listed in `NOT_EXERCISED`. It runs on each backend: SQLite and a
//! folder, PostgreSQL and a folder, PostgreSQL and S3 (moto).
//!
//! Two more tests need no server: the router's routes (read from `src/service/mod.rs`) and
//! the document's paths are the same set, and the document's examples validate against
//! their own schemas.

mod common;

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use eventsource_stream::Eventsource;
use futures_util::StreamExt;
use reqwest::header::{self, HeaderMap};
use reqwest::{Client, Method, RequestBuilder, StatusCode};
use serde_json::{json, Value};
use tokio::io::AsyncWriteExt;

use common::{Server, IGEA};

const SPEC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml");
const ROUTER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/src/service/mod.rs");
const METHODS: [&str; 8] = [
    "get", "put", "post", "delete", "options", "head", "patch", "trace",
];

/// Documented (path, method, status) that this test does not provoke: `500` needs a broken
/// disk or database, and `/readyz` answers `503` only to a request that arrives after the
/// shutdown began, which the server no longer accepts.
const NOT_EXERCISED: &[(&str, &str, &str)] = &[("/readyz", "get", "503")];

/// The `507` / `503` of a full or unwritable data folder: `tests/faults.rs` provokes them on a
/// real full or read-only file system, and checks them against the same response objects.
fn is_storage_fault(response: &Value) -> bool {
    matches!(
        response["$ref"].as_str(),
        Some(
            "#/components/responses/InsufficientStorage"
                | "#/components/responses/StorageUnavailable"
        )
    )
}

// ---------------------------------------------------------------- the server

// ---------------------------------------------------------------- the contract

/// `openapi.yaml`, with schema validators and a record of what the test has seen.
struct Contract {
    doc: Value,
    validators: Mutex<HashMap<String, Arc<jsonschema::Validator>>>,
    seen: Mutex<BTreeSet<(String, String, String)>>,
    /// Every problem `type` an answer carried (each must resolve to its page).
    problem_types: Mutex<BTreeSet<String>>,
}

/// One checked answer.
struct Got {
    status: StatusCode,
    headers: HeaderMap,
    body: bytes::Bytes,
    json: Option<Value>,
}

impl Got {
    fn header(&self, name: &str) -> &str {
        self.headers
            .get(name)
            .and_then(|v| v.to_str().ok())
            .unwrap_or_else(|| panic!("no {name} header"))
    }
    fn json(&self) -> &Value {
        self.json.as_ref().expect("a JSON body")
    }
}

fn load_spec() -> Value {
    let text = std::fs::read_to_string(SPEC).expect("openapi.yaml at the repository root");
    yaml_serde::from_str(&text).expect("openapi.yaml is YAML")
}

/// Media type `key` (from the document) matches the `Content-Type` header `value`: the same
/// type/subtype, and the same parameters when the document names any.
fn media_matches(key: &str, value: &str) -> bool {
    let norm = |s: &str| {
        s.split(';')
            .map(|p| p.trim().to_ascii_lowercase())
            .filter(|p| !p.is_empty())
            .collect::<Vec<_>>()
    };
    let (k, v) = (norm(key), norm(value));
    if k.len() > 1 {
        k == v
    } else {
        !v.is_empty() && k[0] == v[0]
    }
}

fn is_json(media: &str) -> bool {
    let essence = media.split(';').next().unwrap_or("").trim();
    essence == "application/json" || essence.ends_with("+json")
}

impl Contract {
    fn load() -> Contract {
        let doc = load_spec();
        assert_eq!(doc["openapi"], "3.1.0");
        Contract {
            doc,
            validators: Mutex::new(HashMap::new()),
            seen: Mutex::new(BTreeSet::new()),
            problem_types: Mutex::new(BTreeSet::new()),
        }
    }

    /// Follows OpenAPI `$ref`s (responses, headers, parameters) to the object itself.
    fn deref(&self, v: &Value) -> Value {
        let mut v = v.clone();
        for _ in 0..16 {
            match v.get("$ref").and_then(Value::as_str) {
                Some(r) => {
                    let p = r
                        .strip_prefix('#')
                        .unwrap_or_else(|| panic!("only local $refs: {r}"));
                    v = self
                        .doc
                        .pointer(p)
                        .unwrap_or_else(|| panic!("dangling $ref {r}"))
                        .clone();
                }
                None => return v,
            }
        }
        panic!("$ref loop at {v}")
    }

    fn validator(&self, schema: &Value) -> Arc<jsonschema::Validator> {
        let key = schema.to_string();
        let mut cache = self.validators.lock().unwrap();
        cache
            .entry(key)
            .or_insert_with(|| {
                // The schema as the root's one `$def`, beside the document's `components`, so
                // that its `#/components/schemas/…` references resolve as in the document.
                let root = json!({
                    "$schema": "https://json-schema.org/draft/2020-12/schema",
                    "$ref": "#/$defs/target",
                    "$defs": {"target": schema},
                    "components": self.doc["components"],
                });
                let v = jsonschema::options()
                    .with_draft(jsonschema::Draft::Draft202012)
                    .should_validate_formats(true)
                    .build(&root)
                    .unwrap_or_else(|e| panic!("schema {schema} does not compile: {e}"));
                Arc::new(v)
            })
            .clone()
    }

    /// Panics with every error when `instance` does not validate against `schema`.
    fn validate(&self, schema: &Value, instance: &Value, what: &str) {
        let v = self.validator(schema);
        let errors: Vec<String> = v
            .iter_errors(instance)
            .map(|e| format!("{e} (at {})", e.instance_path()))
            .collect();
        assert!(
            errors.is_empty(),
            "{what}: does not match the documented schema:\n  {}\ninstance: {instance}",
            errors.join("\n  ")
        );
    }

    fn is_valid(&self, schema: &Value, instance: &Value) -> bool {
        self.validator(schema).is_valid(instance)
    }

    fn operation(&self, path: &str, method: &str) -> &Value {
        let op = &self.doc["paths"][path][method];
        assert!(
            op.is_object(),
            "{} {path} is not in openapi.yaml",
            method.to_uppercase()
        );
        op
    }

    /// The documented response of an operation for `status`; records it as seen.
    fn response(&self, path: &str, method: &str, status: StatusCode) -> Value {
        let op = self.operation(path, method);
        let code = status.as_u16().to_string();
        let r = op["responses"].get(&code).unwrap_or_else(|| {
            let documented: Vec<&String> = op["responses"]
                .as_object()
                .map(|m| m.keys().collect())
                .unwrap_or_default();
            panic!(
                "{} {path} answered {status}, which is not documented (documented: {documented:?})",
                method.to_uppercase()
            )
        });
        self.seen
            .lock()
            .unwrap()
            .insert((path.to_string(), method.to_string(), code));
        self.deref(r)
    }

    /// The request body schema of an operation for a media type.
    fn request_schema(&self, path: &str, method: &str, media: &str) -> Value {
        let body = self.deref(&self.operation(path, method)["requestBody"]);
        body["content"][media]["schema"].clone()
    }

    /// Checks status line and headers; returns the matched media type, if the response has content.
    fn check_head(&self, what: &str, spec: &Value, headers: &HeaderMap) -> Option<String> {
        if let Some(hs) = spec["headers"].as_object() {
            for (name, h) in hs {
                if name.eq_ignore_ascii_case("content-type") {
                    continue; // OpenAPI: described by `content`, not here
                }
                let h = self.deref(h);
                match headers.get(name.as_str()) {
                    None => assert!(
                        !h["required"].as_bool().unwrap_or(false),
                        "{what}: the documented header {name} is missing; headers: {headers:?}"
                    ),
                    Some(v) => {
                        let s = v
                            .to_str()
                            .unwrap_or_else(|_| panic!("{what}: header {name} is not text"));
                        let schema = &h["schema"];
                        let instance = if self.deref(schema)["type"] == "integer" {
                            json!(s.trim().parse::<i64>().unwrap_or_else(|_| panic!(
                                "{what}: header {name}: {s:?} is not an integer"
                            )))
                        } else {
                            json!(s)
                        };
                        self.validate(schema, &instance, &format!("{what}: header {name}"));
                    }
                }
            }
        }
        let content = spec["content"].as_object()?;
        let ct = headers
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .unwrap_or_else(|| panic!("{what}: no Content-Type"));
        let media = content
            .keys()
            .find(|k| media_matches(k, ct))
            .unwrap_or_else(|| {
                panic!(
                    "{what}: Content-Type {ct:?} is not documented (documented: {:?})",
                    content.keys().collect::<Vec<_>>()
                )
            });
        Some(media.clone())
    }

    /// Checks a whole answer against the documented response `spec`.
    fn check_answer(
        &self,
        what: &str,
        spec: &Value,
        status: StatusCode,
        headers: HeaderMap,
        body: bytes::Bytes,
    ) -> Got {
        let media = self.check_head(what, spec, &headers);
        let mut json = None;
        match &media {
            None => assert!(
                body.is_empty(),
                "{what}: documented without content, yet has {} bytes",
                body.len()
            ),
            Some(m) => {
                if status == StatusCode::PARTIAL_CONTENT {
                    let cr = headers[header::CONTENT_RANGE].to_str().unwrap();
                    let (range, _) = cr.trim_start_matches("bytes ").split_once('/').unwrap();
                    let (a, b) = range.split_once('-').unwrap();
                    let n = b.parse::<usize>().unwrap() - a.parse::<usize>().unwrap() + 1;
                    assert_eq!(body.len(), n, "{what}: {cr} but {} bytes", body.len());
                } else if is_json(m) {
                    let v: Value = serde_json::from_slice(&body).unwrap_or_else(|e| {
                        panic!(
                            "{what}: {m} body is not JSON: {e}: {}",
                            String::from_utf8_lossy(&body)
                        )
                    });
                    let schema = &spec["content"][m.as_str()]["schema"];
                    if !schema.is_null() {
                        self.validate(schema, &v, what);
                    }
                    if let Some(t) = v.get("type").and_then(Value::as_str) {
                        if m.starts_with("application/problem+json") {
                            self.problem_types.lock().unwrap().insert(t.to_string());
                        }
                    }
                    json = Some(v);
                } else if m.starts_with("model/gltf-binary") {
                    assert_eq!(&body[..4], b"glTF", "{what}: not a GLB");
                } else {
                    assert!(!body.is_empty(), "{what}: empty {m} body");
                }
            }
        }
        Got {
            status,
            headers,
            body,
            json,
        }
    }

    /// Sends `req` to the documented operation `method path` and checks the answer.
    async fn call(&self, path: &str, method: &str, req: RequestBuilder) -> Got {
        let resp = req
            .send()
            .await
            .unwrap_or_else(|e| panic!("{method} {path}: {e}"));
        let (status, headers) = (resp.status(), resp.headers().clone());
        let spec = self.response(path, method, status);
        let what = format!("{} {path} → {status}", method.to_uppercase());
        let body = resp.bytes().await.unwrap();
        self.check_answer(&what, &spec, status, headers, body)
    }

    /// Like [`Contract::call`], and the status must be `want`.
    async fn expect(&self, path: &str, method: &str, want: u16, req: RequestBuilder) -> Got {
        let got = self.call(path, method, req).await;
        assert_eq!(
            got.status.as_u16(),
            want,
            "{} {path}: {}",
            method.to_uppercase(),
            String::from_utf8_lossy(&got.body)
        );
        got
    }

    /// A request outside the listed operations: checked against `x-cssm-fallback-responses`.
    async fn fallback(&self, kind: &str, want: u16, req: RequestBuilder) -> Got {
        let resp = req.send().await.unwrap();
        let (status, headers) = (resp.status(), resp.headers().clone());
        let spec = self.deref(&self.doc["x-cssm-fallback-responses"][kind]);
        assert!(spec.is_object(), "x-cssm-fallback-responses has no {kind}");
        let body = resp.bytes().await.unwrap();
        let got = self.check_answer(
            &format!("fallback {kind} → {status}"),
            &spec,
            status,
            headers,
            body,
        );
        assert_eq!(
            got.status.as_u16(),
            want,
            "{kind}: {}",
            String::from_utf8_lossy(&got.body)
        );
        self.seen
            .lock()
            .unwrap()
            .insert(("*".into(), kind.into(), want.to_string()));
        got
    }

    /// Reads `GET /v1/jobs/{id}/events` to its end, checking every event's data against
    /// the schema `x-sse-events` gives for its name. Returns (id, event, data).
    async fn events(
        &self,
        c: &Client,
        s: &Server,
        job: &str,
        last_id: Option<&str>,
    ) -> Vec<(i64, String, Value)> {
        let path = "/v1/jobs/{id}/events";
        let mut req = c.get(s.url(&format!("/v1/jobs/{job}/events")));
        if let Some(id) = last_id {
            req = req.header("Last-Event-ID", id);
        }
        let resp = req.send().await.unwrap();
        let status = resp.status();
        assert_eq!(status, StatusCode::OK);
        let spec = self.response(path, "get", status);
        let media = self
            .check_head("GET events", &spec, resp.headers())
            .expect("content");
        assert_eq!(media, "text/event-stream");
        let schemas = spec["x-sse-events"]
            .as_object()
            .expect("x-sse-events")
            .clone();
        let mut out = Vec::new();
        let mut stream = resp.bytes_stream().eventsource();
        while let Some(ev) = tokio::time::timeout(Duration::from_secs(60), stream.next())
            .await
            .expect("an event within 60 s")
        {
            let ev = ev.expect("well-formed SSE");
            let schema = schemas
                .get(&ev.event)
                .unwrap_or_else(|| panic!("event {:?} is not in x-sse-events", ev.event));
            let data: Value = serde_json::from_str(&ev.data)
                .unwrap_or_else(|e| panic!("event {} data is not JSON: {e}", ev.event));
            self.validate(schema, &data, &format!("event {} ({})", ev.event, ev.id));
            self.seen
                .lock()
                .unwrap()
                .insert(("sse".into(), ev.event.clone(), "data".into()));
            out.push((
                ev.id
                    .parse()
                    .unwrap_or_else(|_| panic!("event id {:?} is not an integer", ev.id)),
                ev.event,
                data,
            ));
        }
        out
    }

    /// Every documented (path, method, status), and the SSE event names.
    fn documented(&self) -> BTreeSet<(String, String, String)> {
        let mut all = BTreeSet::new();
        for (path, item) in self.doc["paths"].as_object().unwrap() {
            for m in METHODS {
                if let Some(op) = item.get(m) {
                    for code in op["responses"].as_object().unwrap().keys() {
                        all.insert((path.clone(), m.to_string(), code.clone()));
                    }
                    for r in op["responses"].as_object().unwrap().values() {
                        if let Some(evs) = self.deref(r)["x-sse-events"].as_object() {
                            for name in evs.keys() {
                                all.insert(("sse".into(), name.clone(), "data".into()));
                            }
                        }
                    }
                }
            }
        }
        for (kind, r) in self.doc["x-cssm-fallback-responses"].as_object().unwrap() {
            if r.get("$ref").is_some() {
                let code = match self.deref(r)["content"]["application/problem+json"]["example"]
                    ["status"]
                    .as_u64()
                {
                    Some(c) => c.to_string(),
                    None => panic!("fallback {kind} needs an example with its status"),
                };
                all.insert(("*".into(), kind.clone(), code));
            }
        }
        all
    }
}

// ---------------------------------------------------------------- helpers

fn client() -> Client {
    Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap()
}

fn id_of(got: &Got) -> String {
    got.json()["id"].as_str().unwrap().to_string()
}

async fn wait_state(k: &Contract, c: &Client, s: &Server, job: &str, want: &[&str]) -> Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let j = k
            .expect(
                "/v1/jobs/{id}",
                "get",
                200,
                c.get(s.url(&format!("/v1/jobs/{job}"))),
            )
            .await
            .json()
            .clone();
        if want.contains(&j["state"].as_str().unwrap()) {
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

/// A small valid XYZ cloud: points on an ellipsoid.
fn xyz_cloud() -> String {
    let mut s = String::new();
    for i in 0..400 {
        let t = i as f64 * 0.61803398875 * std::f64::consts::TAU;
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / 400.0;
        let r = (1.0 - z * z).sqrt();
        s.push_str(&format!(
            "{} {} {}\n",
            2.0 * r * t.cos(),
            r * t.sin(),
            0.5 * z
        ));
    }
    s
}

/// Replaces `{…}` path templates with real values.
fn fill(path: &str, job: &str, cloud: &str) -> String {
    let out = if path.starts_with("/v1/clouds/") {
        path.replace("{id}", cloud)
    } else {
        path.replace("{id}", job)
    };
    out.replace("{epoch}", "1")
        .replace("{kind}", "unreadable-cloud/truncated")
        .replace("{file}", "app.js")
}

// ---------------------------------------------------------------- tests

on_all_backends!(the_running_server_matches_openapi_yaml);
async fn the_running_server_matches_openapi_yaml() {
    let began = Instant::now();
    let k = Contract::load();
    let c = client();
    let dir = tempfile::tempdir().unwrap();
    // A webhook receiver for the small job's callback_url (its bodies are checked against
    // createJob's jobFinished callback below).
    let hook = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let hook_url = format!("http://{}/hook", hook.local_addr().unwrap());
    let hook_bodies = Arc::new(Mutex::new(Vec::<bytes::Bytes>::new()));
    let bodies = hook_bodies.clone();
    let app = axum::Router::new().route(
        "/hook",
        axum::routing::post(move |body: bytes::Bytes| async move {
            bodies.lock().unwrap().push(body);
            axum::http::StatusCode::NO_CONTENT
        }),
    );
    tokio::spawn(async move { axum::serve(hook, app).await });
    let s = Server::start(
        dir.path(),
        &[
            "--workers",
            "1",
            "--queue-capacity",
            "2",
            "--progress-interval-s",
            "0.05",
            "--webhook-secret",
            "whsec_b3BlbmFwaS10ZXN0LXdlYmhvb2stc2VjcmV0LTAx",
            "--allow-private-callbacks",
        ],
    );
    let igea = std::fs::read(IGEA).unwrap();

    // ---- operations
    k.expect("/healthz", "get", 200, c.get(s.url("/healthz")))
        .await;

    // ---- the web page and its files (one of each media type), 304, 404
    for path in [
        "/",
        "/app/app.js",
        "/app/style.css",
        "/app/vendor/three/LICENSE",
        "/app/vendor/three/package.json",
    ] {
        let doc = if path == "/" { "/" } else { "/app/{file}" };
        let got = k.expect(doc, "get", 200, c.get(s.url(path))).await;
        let tag = got.header("etag").to_string();
        k.expect(
            doc,
            "get",
            304,
            c.get(s.url(path)).header(header::IF_NONE_MATCH, &tag),
        )
        .await;
    }
    k.expect(
        "/app/{file}",
        "get",
        404,
        c.get(s.url("/app/no-such-file.js")),
    )
    .await;
    let got = k
        .expect(
            "/readyz",
            "get",
            200,
            c.get(s.url("/readyz"))
                .header("X-Request-Id", "openapi-test-1"),
        )
        .await;
    assert_eq!(
        got.header("x-request-id"),
        "openapi-test-1",
        "X-Request-Id is echoed"
    );
    let got = k
        .expect("/metrics", "get", 200, c.get(s.url("/metrics")))
        .await;
    assert!(String::from_utf8_lossy(&got.body).contains("cssm_queue_depth 0"));
    let got = k
        .expect("/v1/usage", "get", 200, c.get(s.url("/v1/usage")))
        .await;
    assert_eq!(got.json()["owner"], "anonymous");
    assert!(got.headers.get("ratelimit").is_none(), "no rate limit set");

    // ---- clouds
    let post_clouds = || c.post(s.url("/v1/clouds"));
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            201,
            post_clouds()
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body(igea.clone()),
        )
        .await;
    let cloud = id_of(&got);
    assert_eq!(got.header("location"), format!("/v1/clouds/{cloud}"));
    assert_eq!(got.json()["points"], 50_000);
    let form = reqwest::multipart::Form::new().part(
        "file",
        reqwest::multipart::Part::bytes(igea.clone()).file_name("igea-50k.ply"),
    );
    let got = k
        .expect("/v1/clouds", "post", 200, post_clouds().multipart(form))
        .await;
    assert_eq!(id_of(&got), cloud, "identical bytes give the stored cloud");
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            201,
            c.post(s.url("/v1/clouds?format=xyz")).body(xyz_cloud()),
        )
        .await;
    let spare_cloud = id_of(&got);
    assert_eq!(got.json()["format"], "xyz");
    // A file with faces: sampled, and the cloud says so (schema-checked like the others).
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            201,
            c.post(s.url("/v1/clouds?sample_points=4000&seed=1"))
                .body(std::fs::read("../shared/data/spot.obj").unwrap()),
        )
        .await;
    assert_eq!(got.json()["source"], "mesh");
    assert_eq!(got.json()["points"], 4000);
    k.expect(
        "/v1/clouds/{id}",
        "get",
        200,
        c.get(s.url(&format!("/v1/clouds/{cloud}"))),
    )
    .await;
    k.expect(
        "/v1/clouds/{id}",
        "get",
        404,
        c.get(s.url("/v1/clouds/nope")),
    )
    .await;
    k.expect(
        "/v1/clouds",
        "post",
        415,
        post_clouds()
            .header(header::CONTENT_TYPE, "text/html")
            .body("<p>"),
    )
    .await;
    k.expect(
        "/v1/clouds",
        "post",
        400,
        post_clouds()
            .header(header::CONTENT_TYPE, "multipart/form-data")
            .body("no boundary"),
    )
    .await;
    k.expect(
        "/v1/clouds",
        "post",
        422,
        post_clouds()
            .header(header::CONTENT_TYPE, "application/octet-stream")
            .body(""),
    )
    .await;
    k.expect(
        "/v1/clouds",
        "post",
        422,
        post_clouds()
            .header(header::CONTENT_TYPE, "application/octet-stream")
            .body("1 2 3\n4 5 6\n"),
    )
    .await;
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            422,
            c.post(s.url("/v1/clouds?format=stl")).body("x"),
        )
        .await;
    assert_eq!(got.json()["field"], "format");

    // ---- a small job, followed to its end
    let job_schema = k.request_schema("/v1/jobs", "post", "application/json");
    // With the remeshing stage, so that its `dome.glb` is there to fetch.
    let small = json!({"cloud_id": cloud, "frequency": 3, "epochs": 1, "refine_iterations": 1, "snapshot_every": 1, "seed": 1, "callback_url": hook_url, "remesh": true});
    k.validate(&job_schema, &small, "the test's own request");
    let got = k
        .expect(
            "/v1/jobs",
            "post",
            202,
            c.post(s.url("/v1/jobs")).json(&small),
        )
        .await;
    let job = id_of(&got);
    assert_eq!(got.header("location"), format!("/v1/jobs/{job}"));
    let events = k.events(&c, &s, &job, None).await;
    let ids: Vec<i64> = events.iter().map(|e| e.0).collect();
    assert_eq!(
        ids,
        (1..=ids.len() as i64).collect::<Vec<_>>(),
        "event ids 1, 2, 3, …"
    );
    let states: Vec<&str> = events
        .iter()
        .filter(|e| e.1 == "state")
        .map(|e| e.2["state"].as_str().unwrap())
        .collect();
    assert_eq!(states, ["queued", "running", "succeeded"]);
    assert!(events.iter().any(|e| e.1 == "snapshot") && events.iter().any(|e| e.1 == "progress"));
    let tail = k
        .events(&c, &s, &job, Some(&(ids.len() as i64 - 1).to_string()))
        .await;
    assert_eq!(
        tail.iter().map(|e| e.0).collect::<Vec<_>>(),
        [ids.len() as i64],
        "Last-Event-ID resumes after it"
    );
    k.expect(
        "/v1/jobs/{id}/events",
        "get",
        400,
        c.get(s.url(&format!("/v1/jobs/{job}/events")))
            .header("Last-Event-ID", "abc"),
    )
    .await;
    k.expect(
        "/v1/jobs/{id}/events",
        "get",
        404,
        c.get(s.url("/v1/jobs/nope/events")),
    )
    .await;

    let got = k
        .expect(
            "/v1/jobs/{id}",
            "get",
            200,
            c.get(s.url(&format!("/v1/jobs/{job}"))),
        )
        .await;
    assert_eq!(got.json()["state"], "succeeded");
    let etag = got.header("etag").to_string();
    k.expect(
        "/v1/jobs/{id}",
        "get",
        304,
        c.get(s.url(&format!("/v1/jobs/{job}")))
            .header(header::IF_NONE_MATCH, &etag),
    )
    .await;
    k.expect("/v1/jobs/{id}", "get", 404, c.get(s.url("/v1/jobs/nope")))
        .await;

    // ---- its webhook: delivered, listed, and its body is the documented callback's
    let deadline = Instant::now() + Duration::from_secs(60);
    let delivered = loop {
        let got = k
            .expect(
                "/v1/jobs/{id}/deliveries",
                "get",
                200,
                c.get(s.url(&format!("/v1/jobs/{job}/deliveries"))),
            )
            .await;
        if got.json()["items"][0]["state"] == "delivered" {
            break got.json().clone();
        }
        assert!(
            Instant::now() < deadline,
            "webhook not delivered: {}",
            got.json()
        );
        tokio::time::sleep(Duration::from_millis(40)).await;
    };
    assert_eq!(delivered["items"][0]["attempts"][0]["status_code"], 204);
    let callback = &k.doc["paths"]["/v1/jobs"]["post"]["callbacks"]["jobFinished"]
        ["{$request.body#/callback_url}"]["post"];
    let body_schema = callback["requestBody"]["content"]["application/json"]["schema"].clone();
    let bodies = hook_bodies.lock().unwrap().clone();
    assert_eq!(bodies.len(), 1);
    let body: Value = serde_json::from_slice(&bodies[0]).unwrap();
    k.validate(&body_schema, &body, "the webhook body");
    assert_eq!(body["id"], job.as_str());
    k.expect(
        "/v1/jobs/{id}/deliveries",
        "get",
        404,
        c.get(s.url("/v1/jobs/nope/deliveries")),
    )
    .await;

    // ---- artifacts of the finished job
    let artifacts = [
        "/v1/jobs/{id}/mesh.glb",
        "/v1/jobs/{id}/dome.glb",
        "/v1/jobs/{id}/mesh.ply",
        "/v1/jobs/{id}/mesh.obj",
        "/v1/jobs/{id}/report.json",
        "/v1/jobs/{id}/report.svg",
        "/v1/jobs/{id}/snapshots/{epoch}.glb",
    ];
    for path in artifacts {
        let url = s.url(&fill(path, &job, &cloud));
        let got = k.expect(path, "get", 200, c.get(&url)).await;
        let (len, etag) = (got.body.len(), got.header("etag").to_string());
        let part = k
            .expect(
                path,
                "get",
                206,
                c.get(&url).header(header::RANGE, "bytes=2-9"),
            )
            .await;
        assert_eq!(part.header("content-range"), format!("bytes 2-9/{len}"));
        assert_eq!(&part.body[..], &got.body[2..10]);
        k.expect(
            path,
            "get",
            304,
            c.get(&url).header(header::IF_NONE_MATCH, &etag),
        )
        .await;
        let got = k
            .expect(
                path,
                "get",
                416,
                c.get(&url)
                    .header(header::RANGE, format!("bytes={}-", len + 10)),
            )
            .await;
        assert_eq!(got.header("content-range"), format!("bytes */{len}"));
        k.expect(path, "get", 404, c.get(s.url(&fill(path, "nope", &cloud))))
            .await;
    }
    k.expect(
        "/v1/jobs/{id}/snapshots/{epoch}.glb",
        "get",
        404,
        c.get(s.url(&format!("/v1/jobs/{job}/snapshots/99.glb"))),
    )
    .await;

    // ---- the one-shot form
    let form = reqwest::multipart::Form::new()
        .part(
            "file",
            reqwest::multipart::Part::bytes(igea.clone()).file_name("igea-50k.ply"),
        )
        .text(
            "params",
            json!({"frequency": 2, "epochs": 1, "refine_iterations": 0}).to_string(),
        );
    let got = k
        .expect(
            "/v1/jobs",
            "post",
            202,
            c.post(s.url("/v1/jobs")).multipart(form),
        )
        .await;
    assert_eq!(
        got.json()["cloud_id"],
        cloud.as_str(),
        "the same bytes: the stored cloud"
    );
    let one_shot = id_of(&got);
    wait_state(&k, &c, &s, &one_shot, &["succeeded"]).await;

    // ---- listing
    let got = k
        .expect("/v1/jobs", "get", 200, c.get(s.url("/v1/jobs?limit=1")))
        .await;
    assert_eq!(
        got.json()["items"][0]["id"],
        one_shot.as_str(),
        "newest first"
    );
    let cursor = got.json()["next_cursor"]
        .as_str()
        .expect("a next page")
        .to_string();
    let got = k
        .expect(
            "/v1/jobs",
            "get",
            200,
            c.get(s.url(&format!("/v1/jobs?limit=1&cursor={cursor}"))),
        )
        .await;
    assert_eq!(got.json()["items"][0]["id"], job.as_str());
    let got = k
        .expect(
            "/v1/jobs",
            "get",
            200,
            c.get(s.url("/v1/jobs?state=succeeded")),
        )
        .await;
    assert_eq!(got.json()["items"].as_array().unwrap().len(), 2);
    assert!(got.json()["next_cursor"].is_null());
    // The list's ETag: 304 while the page is unchanged.
    let tag = got.header("etag").to_string();
    k.expect(
        "/v1/jobs",
        "get",
        304,
        c.get(s.url("/v1/jobs?state=succeeded"))
            .header(header::IF_NONE_MATCH, &tag),
    )
    .await;
    // A query string that does not parse (a repeated parameter): 400, found by schemathesis.
    k.expect(
        "/v1/jobs",
        "get",
        400,
        c.get(s.url("/v1/jobs?state=queued&state=queued")),
    )
    .await;
    for q in ["limit=0", "limit=x", "state=done", "cursor=abc"] {
        k.expect(
            "/v1/jobs",
            "get",
            422,
            c.get(s.url(&format!("/v1/jobs?{q}"))),
        )
        .await;
    }

    // ---- a long job: conflicts while it runs, a full queue, cancellation
    let long = json!({"cloud_id": cloud, "frequency": 16, "epochs": 500});
    let got = k
        .expect(
            "/v1/jobs",
            "post",
            202,
            c.post(s.url("/v1/jobs")).json(&long),
        )
        .await;
    let running = id_of(&got);
    wait_state(&k, &c, &s, &running, &["running"]).await;
    for path in &artifacts[..6] {
        let got = k
            .expect(
                path,
                "get",
                409,
                c.get(s.url(&fill(path, &running, &cloud))),
            )
            .await;
        assert_eq!(got.json()["type"], "/problems/job-not-finished");
    }
    let got = k
        .expect(
            "/v1/jobs/{id}/snapshots/{epoch}.glb",
            "get",
            404,
            c.get(s.url(&format!("/v1/jobs/{running}/snapshots/1.glb"))),
        )
        .await;
    assert_eq!(got.json()["type"], "/problems/not-found");
    k.expect(
        "/v1/jobs/{id}",
        "delete",
        409,
        c.delete(s.url(&format!("/v1/jobs/{running}"))),
    )
    .await;
    k.expect(
        "/v1/clouds/{id}",
        "delete",
        409,
        c.delete(s.url(&format!("/v1/clouds/{cloud}"))),
    )
    .await;
    let init = json!({"cloud_id": cloud, "frequency": 16, "init_job_id": running});
    let got = k
        .expect(
            "/v1/jobs",
            "post",
            409,
            c.post(s.url("/v1/jobs")).json(&init),
        )
        .await;
    assert_eq!(got.json()["type"], "/problems/init-job-not-finished");
    let quick = json!({"cloud_id": cloud, "frequency": 2, "epochs": 1, "refine_iterations": 0});
    let queued_a = id_of(
        &k.expect(
            "/v1/jobs",
            "post",
            202,
            c.post(s.url("/v1/jobs")).json(&quick),
        )
        .await,
    );
    let queued_b = id_of(
        &k.expect(
            "/v1/jobs",
            "post",
            202,
            c.post(s.url("/v1/jobs")).json(&quick),
        )
        .await,
    );
    let got = k
        .expect(
            "/v1/jobs",
            "post",
            429,
            c.post(s.url("/v1/jobs")).json(&quick),
        )
        .await;
    assert_eq!(got.json()["limit"], "queue_capacity");
    let got = k
        .expect(
            "/v1/jobs/{id}/cancel",
            "post",
            202,
            c.post(s.url(&format!("/v1/jobs/{queued_a}/cancel"))),
        )
        .await;
    assert_eq!(
        got.json()["state"],
        "cancelled",
        "a queued job is cancelled at once"
    );
    let got = k
        .expect(
            "/v1/jobs/{id}/cancel",
            "post",
            202,
            c.post(s.url(&format!("/v1/jobs/{running}/cancel"))),
        )
        .await;
    assert_eq!(got.json()["cancel_requested"], true);
    wait_state(&k, &c, &s, &running, &["cancelled"]).await;
    k.expect(
        "/v1/jobs/{id}/cancel",
        "post",
        409,
        c.post(s.url(&format!("/v1/jobs/{running}/cancel"))),
    )
    .await;
    k.expect(
        "/v1/jobs/{id}/cancel",
        "post",
        404,
        c.post(s.url("/v1/jobs/nope/cancel")),
    )
    .await;
    let events = k.events(&c, &s, &running, None).await;
    assert_eq!(events.last().unwrap().2["state"], "cancelled");
    wait_state(&k, &c, &s, &queued_b, &["succeeded"]).await;
    k.expect(
        "/v1/jobs/{id}",
        "delete",
        204,
        c.delete(s.url(&format!("/v1/jobs/{running}"))),
    )
    .await;
    k.expect(
        "/v1/jobs/{id}",
        "get",
        404,
        c.get(s.url(&format!("/v1/jobs/{running}"))),
    )
    .await;
    k.expect(
        "/v1/jobs/{id}",
        "delete",
        404,
        c.delete(s.url(&format!("/v1/jobs/{running}"))),
    )
    .await;

    // ---- bad job requests
    let post_jobs = || c.post(s.url("/v1/jobs"));
    k.expect(
        "/v1/jobs",
        "post",
        415,
        post_jobs()
            .header(header::CONTENT_TYPE, "text/plain")
            .body("{}"),
    )
    .await;
    k.expect(
        "/v1/jobs",
        "post",
        400,
        post_jobs()
            .header(header::CONTENT_TYPE, "application/json")
            .body("{not json"),
    )
    .await;
    let huge = json!({"cloud_id": "x".repeat(1 << 20)});
    let got = k
        .expect("/v1/jobs", "post", 413, post_jobs().json(&huge))
        .await;
    assert_eq!(got.json()["limit"], "json_body");
    for (body, field) in [
        (json!({"cloud_id": cloud, "colour": "red"}), None),
        (
            json!({"cloud_id": cloud, "alpha": [2.0, 0.1]}),
            Some("alpha"),
        ),
        (json!({"cloud_id": cloud, "epochs": -3}), Some("epochs")),
        (
            json!({"cloud_id": cloud, "method": "kohonen"}),
            Some("method"),
        ),
        // `field` is "refine.iterations" here (the engine's name, not the request's): not pinned.
        (json!({"cloud_id": cloud, "refine_iterations": 5000}), None),
        (json!({"cloud_id": cloud, "sigma": [0.3]}), Some("sigma")),
    ] {
        assert!(
            !k.is_valid(&job_schema, &body),
            "the schema should reject {body}"
        );
        let got = k
            .expect("/v1/jobs", "post", 422, post_jobs().json(&body))
            .await;
        if let Some(f) = field {
            assert_eq!(got.json()["field"], f, "{body}");
        }
    }
    // Valid by the schema, refused by the server's state or limits.
    for (body, field) in [
        (json!({}), "cloud_id"),
        (json!({"cloud_id": "nope"}), "cloud_id"),
        (json!({"cloud_id": cloud, "frequency": 100}), "frequency"),
        (
            json!({"cloud_id": cloud, "callback_url": "ftp://example.com/hook"}),
            "callback_url",
        ),
    ] {
        assert!(k.is_valid(&job_schema, &body), "{body}");
        let got = k
            .expect("/v1/jobs", "post", 422, post_jobs().json(&body))
            .await;
        assert_eq!(got.json()["field"], field);
    }

    // ---- idempotency keys
    let key = "Idempotency-Key";
    let keyed = json!({"cloud_id": cloud, "frequency": 2, "epochs": 1, "refine_iterations": 0});
    let first = k
        .expect(
            "/v1/jobs",
            "post",
            202,
            post_jobs().header(key, "openapi-job").json(&keyed),
        )
        .await;
    let again = k
        .expect(
            "/v1/jobs",
            "post",
            202,
            post_jobs().header(key, "openapi-job").json(&keyed),
        )
        .await;
    assert_eq!(again.body, first.body, "a replay is the first answer");
    assert_eq!(again.header("idempotent-replayed"), "true");
    let got = k
        .expect(
            "/v1/jobs",
            "post",
            422,
            post_jobs()
                .header(key, "openapi-job")
                .json(&json!({"cloud_id": cloud, "frequency": 3, "epochs": 1})),
        )
        .await;
    assert_eq!(got.json()["type"], "/problems/idempotency-key-mismatch");
    let got = k
        .expect(
            "/v1/jobs",
            "post",
            400,
            post_jobs().header(key, "two words").json(&keyed),
        )
        .await;
    assert_eq!(got.json()["field"], "Idempotency-Key");
    // An upload in progress holds its key (the server asks for the body only after it has
    // claimed it): another request with the key meanwhile is 409.
    let upload = common::cloud_xyz(700, 77);
    let mut conn = tokio::net::TcpStream::connect(common::addr(&s))
        .await
        .unwrap();
    let head = format!(
        "POST /v1/clouds HTTP/1.1\r\nHost: x\r\nContent-Type: application/octet-stream\r\n\
         Content-Length: {}\r\n{key}: openapi-upload\r\nExpect: 100-continue\r\n\r\n",
        upload.len()
    );
    conn.write_all(head.as_bytes()).await.unwrap();
    assert_eq!(common::read_response(&mut conn).await.0, 100);
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            409,
            post_clouds()
                .header(key, "openapi-upload")
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body(upload.clone()),
        )
        .await;
    assert_eq!(got.json()["type"], "/problems/idempotency-key-in-use");
    conn.write_all(&upload).await.unwrap();
    let stored = common::read_response(&mut conn).await;
    assert_eq!(stored.0, 201, "{}", String::from_utf8_lossy(&stored.2));
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            201,
            post_clouds()
                .header(key, "openapi-upload")
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body(upload.clone()),
        )
        .await;
    assert_eq!(&got.body[..], &stored.2[..]);
    assert_eq!(got.header("idempotent-replayed"), "true");
    k.expect(
        "/v1/clouds",
        "post",
        422,
        post_clouds()
            .header(key, "openapi-upload")
            .header(header::CONTENT_TYPE, "application/octet-stream")
            .body(xyz_cloud()),
    )
    .await;
    k.expect(
        "/v1/clouds",
        "post",
        400,
        post_clouds()
            .header(key, "")
            .header(header::CONTENT_TYPE, "application/octet-stream")
            .body(xyz_cloud()),
    )
    .await;
    wait_state(&k, &c, &s, &id_of(&first), &["succeeded"]).await;

    // ---- deleting clouds
    k.expect(
        "/v1/clouds/{id}",
        "delete",
        204,
        c.delete(s.url(&format!("/v1/clouds/{spare_cloud}"))),
    )
    .await;
    k.expect(
        "/v1/clouds/{id}",
        "delete",
        404,
        c.delete(s.url(&format!("/v1/clouds/{spare_cloud}"))),
    )
    .await;

    // ---- outside the operations: unknown paths, unlisted methods
    k.fallback("unknown-path", 404, c.get(s.url("/v1/nothing")))
        .await;
    k.fallback(
        "unknown-path",
        404,
        c.get(s.url(&format!("/v1/jobs/{job}/snapshots/1.glb/more"))),
    )
    .await;
    let paths: Vec<(String, BTreeSet<String>)> = k.doc["paths"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(p, item)| {
            (
                p.clone(),
                METHODS
                    .iter()
                    .filter(|m| item.get(**m).is_some())
                    .map(|m| m.to_string())
                    .collect(),
            )
        })
        .collect();
    for (path, listed) in &paths {
        for m in ["get", "put", "post", "delete", "patch"] {
            if !listed.contains(m) {
                let url = s.url(&fill(path, &job, &cloud));
                let got = k
                    .fallback(
                        "unlisted-method",
                        405,
                        c.request(
                            Method::from_bytes(m.to_uppercase().as_bytes()).unwrap(),
                            url,
                        ),
                    )
                    .await;
                // `Allow` lists exactly the documented methods (and HEAD with GET).
                let allow: BTreeSet<String> = got
                    .header("allow")
                    .split(',')
                    .map(|t| t.trim().to_ascii_lowercase())
                    .collect();
                let mut want = listed.clone();
                if want.contains("get") {
                    want.insert("head".into());
                }
                assert_eq!(
                    allow, want,
                    "{path}: the router serves other methods than openapi.yaml lists"
                );
            }
        }
    }
    let got = k
        .expect("/metrics", "get", 200, c.get(s.url("/metrics")))
        .await;
    // job, one_shot, queued_b and the keyed job (once: its replay made none).
    assert!(String::from_utf8_lossy(&got.body).contains("cssm_jobs{state=\"succeeded\"} 4"));
    drop(s);

    // ---- a second server: a small upload limit, shutdown (503) and resumption
    let dir2 = tempfile::tempdir().unwrap();
    let args = [
        "--max-upload-bytes",
        "700000",
        "--progress-interval-s",
        "0.05",
    ];
    let mut s = Server::start(dir2.path(), &args);
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            413,
            c.post(s.url("/v1/clouds")).body(vec![b'1'; 800_000]),
        )
        .await;
    assert_eq!(got.json()["limit"], "max_upload_bytes");
    let cloud = id_of(
        &k.expect(
            "/v1/clouds",
            "post",
            201,
            c.post(s.url("/v1/clouds")).body(igea.clone()),
        )
        .await,
    );
    // No webhook secret on this server: a callback_url cannot be signed, so it is refused.
    let got = k
        .expect(
            "/v1/jobs",
            "post",
            422,
            c.post(s.url("/v1/jobs"))
                .json(&json!({"cloud_id": cloud, "callback_url": "https://example.com/hook"})),
        )
        .await;
    assert_eq!(got.json()["type"], "/problems/webhook-secret-missing");
    let resumable =
        json!({"cloud_id": cloud, "frequency": 24, "epochs": 80, "refine_iterations": 0});
    let job = id_of(
        &k.expect(
            "/v1/jobs",
            "post",
            202,
            c.post(s.url("/v1/jobs")).json(&resumable),
        )
        .await,
    );
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let j = k
            .expect(
                "/v1/jobs/{id}",
                "get",
                200,
                c.get(s.url(&format!("/v1/jobs/{job}"))),
            )
            .await
            .json()
            .clone();
        // The coarse stage (the first 60 epochs) writes no checkpoint; the job's dome does.
        if j["progress"]["epoch"].as_u64().unwrap_or(0) >= 62 {
            assert_eq!(
                j["state"], "running",
                "the job should still run: make it longer"
            );
            break;
        }
        assert!(Instant::now() < deadline, "no epoch done");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // A job request whose body is still arriving when the shutdown begins: 503.
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let body = serde_json::to_vec(&resumable).unwrap();
    let stream = futures_util::stream::once(async move {
        let _ = rx.await;
        Ok::<_, std::io::Error>(body)
    });
    let req = c
        .post(s.url("/v1/jobs"))
        .header(header::CONTENT_TYPE, "application/json")
        .body(reqwest::Body::wrap_stream(stream));
    let pending = tokio::spawn(req.send());
    tokio::time::sleep(Duration::from_millis(300)).await;
    s.sigterm();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let _ = tx.send(());
    let resp = pending
        .await
        .unwrap()
        .expect("the in-flight request is answered");
    let (status, headers) = (resp.status(), resp.headers().clone());
    let spec = k.response("/v1/jobs", "post", status);
    let got = k.check_answer(
        "POST /v1/jobs during shutdown",
        &spec,
        status,
        headers,
        resp.bytes().await.unwrap(),
    );
    assert_eq!(got.status, StatusCode::SERVICE_UNAVAILABLE);
    assert!(s.wait_exit().success());
    let s = Server::start(dir2.path(), &args);
    wait_state(&k, &c, &s, &job, &["succeeded"]).await;
    let events = k.events(&c, &s, &job, None).await;
    assert!(
        events.iter().any(|e| e.1 == "resumed"),
        "the job resumed from its checkpoint"
    );
    assert!(
        events
            .iter()
            .any(|e| e.1 == "state" && e.2["reason"].is_string()),
        "re-queued with a reason"
    );
    drop(s);

    // ---- a third server: API keys, request limits, upload slots
    let dir3 = tempfile::tempdir().unwrap();
    let key = "openapi-test-key-0123456789";
    let s = Server::start(
        dir3.path(),
        &[
            "--api-keys",
            key,
            "--body-idle-timeout-s",
            "1",
            "--max-concurrent-uploads",
            "1",
        ],
    );
    let bearer = format!("Bearer {key}");
    for (path, item) in k.doc["paths"].as_object().unwrap() {
        for m in METHODS.iter().filter(|m| item.get(**m).is_some()) {
            let method = Method::from_bytes(m.to_uppercase().as_bytes()).unwrap();
            let url = s.url(&fill(path, "nope", "nope"));
            if path.starts_with("/v1/") {
                let got = k
                    .expect(path, m, 401, c.request(method.clone(), &url))
                    .await;
                assert!(got.header("www-authenticate").starts_with("Bearer"));
                let wrong = c.request(method, &url).bearer_auth("not-the-key");
                let got = k.expect(path, m, 401, wrong).await;
                assert!(!String::from_utf8_lossy(&got.body).contains("not-the-key"));
            } else {
                k.expect(path, m, 200, c.request(method, &url)).await;
            }
        }
    }
    let got = k
        .expect(
            "/v1/jobs",
            "get",
            200,
            c.get(s.url("/v1/jobs"))
                .header(header::AUTHORIZATION, &bearer),
        )
        .await;
    assert_eq!(got.json()["items"], json!([]));
    let got = k
        .fallback(
            "uri-too-long",
            414,
            c.get(s.url(&format!("/v1/jobs/{}", "a".repeat(9000)))),
        )
        .await;
    assert_eq!(got.json()["limit"], "max_uri_bytes");
    let mut many = c.get(s.url("/healthz"));
    for i in 0..150 {
        many = many.header(format!("x-filler-{i}"), "1");
    }
    let got = k.fallback("headers-too-large", 431, many).await;
    assert_eq!(got.json()["limit"], "max_headers");
    let got = k
        .fallback(
            "headers-too-large",
            431,
            c.get(s.url("/healthz"))
                .header("x-filler", "a".repeat(40_000)),
        )
        .await;
    assert_eq!(got.json()["limit"], "max_header_bytes");
    // One upload holds the only slot while the test feeds it; a second gets 503; then the
    // first stalls and gets 408.
    let (feed, chunks) = tokio::sync::mpsc::channel::<Result<Vec<u8>, std::io::Error>>(4);
    let slow = c
        .post(s.url("/v1/clouds"))
        .header(header::AUTHORIZATION, &bearer)
        .header(header::CONTENT_TYPE, "application/octet-stream")
        .body(reqwest::Body::wrap_stream(
            tokio_stream::wrappers::ReceiverStream::new(chunks),
        ));
    let slow = tokio::spawn(slow.send());
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        feed.send(Ok(b"1 2 3\n".to_vec())).await.unwrap();
        let m = c.get(s.url("/metrics")).send().await.unwrap();
        if m.text()
            .await
            .unwrap()
            .contains("cssm_uploads_in_progress 1")
        {
            break;
        }
        assert!(Instant::now() < deadline, "the slow upload never started");
    }
    feed.send(Ok(b"4 5 6\n".to_vec())).await.unwrap();
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            503,
            c.post(s.url("/v1/clouds"))
                .header(header::AUTHORIZATION, &bearer)
                .body(xyz_cloud()),
        )
        .await;
    assert_eq!(got.json()["limit"], "max_concurrent_uploads");
    got.header("retry-after");
    // Stop feeding (the sender stays open): the body stalls.
    let resp = slow.await.unwrap().expect("the stalled upload is answered");
    let (status, headers) = (resp.status(), resp.headers().clone());
    let spec = k.deref(&k.doc["x-cssm-fallback-responses"]["request-timeout"]);
    let got = k.check_answer(
        "stalled upload",
        &spec,
        status,
        headers,
        resp.bytes().await.unwrap(),
    );
    assert_eq!(got.status, StatusCode::REQUEST_TIMEOUT);
    k.seen
        .lock()
        .unwrap()
        .insert(("*".into(), "request-timeout".into(), "408".into()));
    // ---- limits per key: a storage allowance of exactly one cloud, then a request rate
    let dir4 = tempfile::tempdir().unwrap();
    let small = xyz_cloud();
    let allowance = small.len().to_string();
    let s4 = Server::start(dir4.path(), &["--max-stored-bytes-per-owner", &allowance]);
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            201,
            c.post(s4.url("/v1/clouds")).body(small.clone()),
        )
        .await;
    let full_cloud = id_of(&got);
    let got = k
        .expect(
            "/v1/clouds",
            "post",
            403,
            c.post(s4.url("/v1/clouds"))
                .body(format!("{small}0 0 0.25\n")),
        )
        .await;
    assert_eq!(got.json()["limit"], "max_stored_bytes_per_owner");
    let got = k
        .expect(
            "/v1/jobs",
            "post",
            403,
            c.post(s4.url("/v1/jobs"))
                .json(&json!({"cloud_id": full_cloud, "frequency": 2, "epochs": 1})),
        )
        .await;
    assert_eq!(got.json()["type"], "/problems/storage-quota-exceeded");
    drop(s4);
    // One token, and the next in 1000 s: every /v1 operation answers 429 after the first.
    let dir5 = tempfile::tempdir().unwrap();
    let s5 = Server::start(
        dir5.path(),
        &["--rate-limit-per-s", "0.001", "--rate-limit-burst", "1"],
    );
    let got = k
        .expect("/v1/usage", "get", 200, c.get(s5.url("/v1/usage")))
        .await;
    assert_eq!(got.header("ratelimit"), "\"per-key\";r=0;t=1000");
    assert_eq!(got.header("ratelimit-policy"), "\"per-key\";q=1;w=1000");
    assert_eq!(
        got.json()["rate_limit"],
        json!({"remaining": 0, "reset_s": 1000})
    );
    for (path, item) in k.doc["paths"].as_object().unwrap() {
        if !path.starts_with("/v1/") {
            continue;
        }
        for m in METHODS.iter().filter(|m| item.get(**m).is_some()) {
            let method = Method::from_bytes(m.to_uppercase().as_bytes()).unwrap();
            let url = s5.url(&fill(path, "nope", "nope"));
            let got = k.expect(path, m, 429, c.request(method, &url)).await;
            assert_eq!(got.json()["type"], "/problems/rate-limited", "{m} {path}");
            assert_eq!(got.header("retry-after"), "1000", "{m} {path}");
        }
    }
    drop(s5);

    // ---- problem types: every `type` this test was answered with resolves to its page
    let types = k.problem_types.lock().unwrap().clone();
    assert!(types.len() > 10, "{types:?}");
    for t in &types {
        let got = k
            .expect("/problems/{kind}", "get", 200, c.get(s.url(t)))
            .await;
        let page = String::from_utf8_lossy(&got.body).to_string();
        assert!(page.contains("How to fix it"), "{t}: {page}");
    }
    let got = k
        .expect("/problems/", "get", 200, c.get(s.url("/problems/")))
        .await;
    assert!(String::from_utf8_lossy(&got.body).matches("<li>").count() >= types.len());
    k.expect(
        "/problems/{kind}",
        "get",
        404,
        c.get(s.url("/problems/no-such-kind")),
    )
    .await;
    drop(feed);
    drop(s);

    // ---- everything documented was seen
    let seen = k.seen.lock().unwrap().clone();
    let missing: Vec<_> = k
        .documented()
        .into_iter()
        .filter(|t| !seen.contains(t))
        .filter(|(p, m, code)| {
            code != "500"
                && !is_storage_fault(&k.doc["paths"][p][m]["responses"][code])
                && !NOT_EXERCISED.contains(&(p.as_str(), m.as_str(), code.as_str()))
        })
        .collect();
    assert!(
        missing.is_empty(),
        "documented but never exercised (test them, or list them in NOT_EXERCISED): {missing:#?}"
    );
    eprintln!(
        "checked {} documented (operation, status) pairs in {:.1} s",
        seen.len(),
        began.elapsed().as_secs_f64()
    );
}

/// `(route, METHOD)` pairs the router serves, read from `src/service/mod.rs`.
fn router_routes() -> BTreeSet<(String, String)> {
    let raw = std::fs::read_to_string(ROUTER).unwrap();
    // rustfmt may break `.route(` before its path: drop whitespace right after a `(`.
    let mut src = String::with_capacity(raw.len());
    for ch in raw.chars() {
        if !(ch.is_whitespace() && src.ends_with('(')) {
            src.push(ch);
        }
    }
    assert!(
        !src.contains(".nest(") && !src.contains(".route_service("),
        "the router uses nest/route_service: teach this test to read them"
    );
    assert!(
        src.contains(".fallback(") && src.contains(".method_not_allowed_fallback("),
        "x-cssm-fallback-responses documents both fallbacks"
    );
    let mut out = BTreeSet::new();
    let mut rest = src.as_str();
    while let Some(i) = rest.find(".route(\"") {
        rest = &rest[i + 8..];
        let end = rest.find('"').unwrap();
        // A catch-all `{*name}` is documented as the parameter `{name}`.
        let route = rest[..end].replace("{*", "{");
        // The method-router expression: up to the `)` that closes `.route(`.
        let (mut depth, mut stop) = (1, rest.len());
        for (j, ch) in rest[end..].char_indices() {
            match ch {
                '(' => depth += 1,
                ')' => {
                    depth -= 1;
                    if depth == 0 {
                        stop = end + j;
                        break;
                    }
                }
                _ => {}
            }
        }
        let expr = &rest[end + 1..stop];
        let mut found = false;
        for m in METHODS {
            let pat = format!("{m}(");
            for (j, _) in expr.match_indices(&pat) {
                let before = expr[..j].chars().next_back();
                if !before.is_some_and(|b| b.is_alphanumeric() || b == '_' || b == ':') {
                    out.insert((route.clone(), m.to_string()));
                    found = true;
                }
            }
        }
        assert!(found, "no method in the route {route}: {expr}");
        rest = &rest[stop..];
    }
    assert!(
        out.len() >= 10,
        "the router parse found too little: {out:?}"
    );
    out
}

#[test]
fn every_route_of_the_router_is_documented_and_nothing_else() {
    let doc = load_spec();
    let router = router_routes();
    let mut documented = BTreeSet::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        let route = item
            .get("x-router-route")
            .and_then(Value::as_str)
            .unwrap_or(path);
        // A documented path must be one the route matches, segment by segment.
        let (ps, rs): (Vec<&str>, Vec<&str>) =
            (path.split('/').collect(), route.split('/').collect());
        assert_eq!(
            ps.len(),
            rs.len(),
            "{path} is not an instance of the route {route}"
        );
        for (p, r) in ps.iter().zip(&rs) {
            assert!(
                r.starts_with('{') || p == r,
                "{path} is not an instance of the route {route}"
            );
        }
        for m in METHODS {
            if item.get(m).is_some() {
                documented.insert((route.to_string(), m.to_string()));
            }
        }
    }
    let undocumented: Vec<_> = router.difference(&documented).collect();
    let unserved: Vec<_> = documented.difference(&router).collect();
    assert!(
        undocumented.is_empty(),
        "served by the router but not in openapi.yaml: {undocumented:?}"
    );
    assert!(
        unserved.is_empty(),
        "in openapi.yaml but not served by the router: {unserved:?}"
    );
}

#[test]
fn the_documented_examples_match_their_schemas() {
    let k = Contract::load();
    let mut checked = 0;
    // Media types with `schema` and `example(s)`, anywhere in the document; schemas with an `example`.
    fn walk(k: &Contract, v: &Value, at: &str, checked: &mut usize) {
        match v {
            Value::Object(m) => {
                if let Some(schema) = m.get("schema") {
                    if let Some(ex) = m.get("example") {
                        k.validate(schema, ex, &format!("example at {at}"));
                        *checked += 1;
                    }
                    for (name, ex) in m
                        .get("examples")
                        .and_then(Value::as_object)
                        .into_iter()
                        .flatten()
                    {
                        k.validate(schema, &ex["value"], &format!("example {name} at {at}"));
                        *checked += 1;
                    }
                }
                for (key, child) in m {
                    walk(k, child, &format!("{at}/{key}"), checked);
                }
            }
            Value::Array(a) => a
                .iter()
                .enumerate()
                .for_each(|(i, child)| walk(k, child, &format!("{at}/{i}"), checked)),
            _ => {}
        }
    }
    walk(&k, &k.doc, "#", &mut checked);
    let schemas: BTreeMap<String, Value> =
        serde_json::from_value(k.doc["components"]["schemas"].clone()).unwrap();
    for (name, schema) in &schemas {
        if let Some(ex) = schema.get("example") {
            k.validate(
                &json!({"$ref": format!("#/components/schemas/{name}")}),
                ex,
                &format!("example of {name}"),
            );
            checked += 1;
        }
    }
    assert!(checked >= 10, "only {checked} examples found");
}

/// Errors raised by axum's own extractors (a repeated query field, invalid UTF-8 in a path)
/// come out as problem+json too, through the server's catch-all response mapping.
#[tokio::test(flavor = "multi_thread")]
async fn extractor_rejections_are_problem_json_too() {
    let k = Contract::load();
    let c = client();
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    for path in ["/v1/jobs?state=queued&state=running", "/v1/jobs/%FF"] {
        let r = c.get(s.url(path)).send().await.unwrap();
        let (status, ct) = (
            r.status(),
            r.headers()
                .get(header::CONTENT_TYPE)
                .map(|v| v.to_str().unwrap().to_string()),
        );
        let body = r.text().await.unwrap();
        assert!(status.is_client_error(), "{path}: {status}");
        assert_eq!(
            ct.as_deref(),
            Some("application/problem+json"),
            "{path}: {status} {body}"
        );
        let got: Value = serde_json::from_str(&body).unwrap();
        k.validate(&json!({"$ref": "#/components/schemas/Problem"}), &got, path);
    }
}
