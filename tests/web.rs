//! The web page (`web/`, served by `service::web`): its embedded files over HTTP, the vendored
//! three.js against the npm package its lockfile pins, and the page itself in a real browser
//! (Debian's chromium driven by `tools/playwright/drive.mjs`) against the real server with
//! API keys: upload Igea through the file input, the progress bar to 100%, the mesh drawn on
//! the canvas in every colour mode, the report's numbers read off the page and compared to
//! the API's, a second job cancelled and deleted through the page, no console errors, and a
//! screenshot in the test's temporary folder.
//!
//! Needs Node.js with npm (`npm ci` installs playwright-core from
//! `tools/playwright/package-lock.json` on first use, and three.js into a temporary folder
//! for the vendoring check) and `/usr/bin/chromium`: when it is missing and the test runs as
//! root with apt-get (CI), the test installs Debian's `chromium` package; otherwise it fails
//! saying what to install. `CSSM_WEB_SCREENSHOT=path.png` also copies the screenshot there.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use reqwest::{header, StatusCode};
use serde_json::{json, Value};

use common::{Server, IGEA};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const CHROMIUM: &str = "/usr/bin/chromium";

fn web_dir() -> PathBuf {
    Path::new(ROOT).join("web")
}

/// The vendored files, as `web/vendor.list` names them (paths under `node_modules/`).
fn vendor_list() -> Vec<String> {
    std::fs::read_to_string(web_dir().join("vendor.list"))
        .unwrap()
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect()
}

#[test]
fn vendored_files_are_the_lockfile_packages_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    for f in ["package.json", "package-lock.json"] {
        std::fs::copy(web_dir().join(f), tmp.path().join(f)).unwrap();
    }
    let out = Command::new("npm")
        .args([
            "ci",
            "--no-audit",
            "--no-fund",
            "--loglevel=error",
            "--ignore-scripts",
        ])
        .current_dir(tmp.path())
        .output()
        .expect("run npm (install Node.js with npm)");
    assert!(
        out.status.success(),
        "npm ci: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let list = vendor_list();
    assert!(list.contains(&"three/LICENSE".to_string()));
    for f in &list {
        let want = std::fs::read(tmp.path().join("node_modules").join(f)).unwrap();
        let got = std::fs::read(web_dir().join("vendor").join(f))
            .unwrap_or_else(|e| panic!("web/vendor/{f}: {e} (run web/vendor.sh)"));
        assert!(
            got == want,
            "web/vendor/{f} differs from the package in web/package-lock.json (run web/vendor.sh)"
        );
    }
    // Nothing else under web/vendor/, and the binary embeds every vendored file.
    let mut on_disk: Vec<String> = common::files_under(&web_dir().join("vendor"))
        .iter()
        .map(|p| {
            p.strip_prefix(web_dir().join("vendor"))
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    on_disk.sort();
    let mut listed = list.clone();
    listed.sort();
    assert_eq!(on_disk, listed, "web/vendor/ holds exactly web/vendor.list");
    let embedded: Vec<&str> = cssm::service::web::ASSETS.iter().map(|a| a.path).collect();
    for f in &list {
        assert!(
            embedded.contains(&format!("vendor/{f}").as_str()),
            "service::web::ASSETS lacks vendor/{f}"
        );
    }
    // The lockfile pins three exactly, and the package.json asks for that exact version.
    let lock: Value =
        serde_json::from_slice(&std::fs::read(web_dir().join("package-lock.json")).unwrap())
            .unwrap();
    let pinned = lock["packages"]["node_modules/three"]["version"]
        .as_str()
        .unwrap();
    let pkg: Value =
        serde_json::from_slice(&std::fs::read(web_dir().join("package.json")).unwrap()).unwrap();
    assert_eq!(pkg["dependencies"]["three"], pinned);
}

#[test]
fn every_embedded_file_is_the_one_in_web() {
    for a in cssm::service::web::ASSETS {
        assert_eq!(
            std::fs::read(web_dir().join(a.path)).unwrap(),
            a.bytes,
            "{}",
            a.path
        );
    }
}

#[tokio::test]
async fn the_page_and_its_files_are_served_with_types_and_etags() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = common::client();
    let r = c.get(s.url("/")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(
        r.headers()[header::CONTENT_TYPE],
        "text/html; charset=utf-8"
    );
    assert_eq!(r.headers()[header::CACHE_CONTROL], "no-cache");
    let etag = r.headers()[header::ETAG].to_str().unwrap().to_string();
    let page = r.text().await.unwrap();
    assert!(page.contains("<html lang=\"en\">") && !page.contains("data-auth"));
    let r = c
        .get(s.url("/"))
        .header(header::IF_NONE_MATCH, &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_MODIFIED);
    // Every file the page names is served, with its type; nothing comes from elsewhere.
    for a in cssm::service::web::ASSETS {
        let r = c
            .get(s.url(&format!("/app/{}", a.path)))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{}", a.path);
        assert_eq!(r.headers()[header::CONTENT_TYPE], a.content_type);
        let tag = r.headers()[header::ETAG].to_str().unwrap().to_string();
        assert_eq!(
            tag,
            format!("\"{}\"", common::sha_hex(a.bytes)),
            "{}",
            a.path
        );
        assert_eq!(r.bytes().await.unwrap(), a.bytes);
        let r = c
            .get(s.url(&format!("/app/{}", a.path)))
            .header(header::IF_NONE_MATCH, &tag)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::NOT_MODIFIED);
    }
    for a in cssm::service::web::ASSETS
        .iter()
        .filter(|a| a.path.ends_with(".js") || a.path.ends_with(".css"))
    {
        let text = std::str::from_utf8(a.bytes).unwrap();
        for cdn in [
            "https://unpkg",
            "https://cdn",
            "//cdn.jsdelivr",
            "fonts.googleapis",
        ] {
            assert!(
                !text.contains(&format!("import '{cdn}"))
                    && !text.contains(&format!("from '{cdn}")),
                "{} imports from {cdn}",
                a.path
            );
        }
    }
    for src in [
        "/app/app.js",
        "/app/style.css",
        "/app/vendor/three/build/three.module.js",
    ] {
        assert!(page.contains(&format!("\"{src}\"")), "the page names {src}");
    }
    let r = c.get(s.url("/app/package.json")).send().await.unwrap();
    let (status, headers) = (r.status(), r.headers().clone());
    common::assert_problem(
        status,
        &headers,
        &r.json().await.unwrap(),
        StatusCode::NOT_FOUND,
    );
    let r = c.get(s.url("/app/../Cargo.toml")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);

    // With API keys the page says so, and it and its files need no key.
    drop(s);
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start_env(dir.path(), &[], &[("CSSM_API_KEYS", "web-test-key")]);
    let r = c.get(s.url("/")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let keyed_tag = r.headers()[header::ETAG].to_str().unwrap().to_string();
    assert_ne!(keyed_tag, etag);
    assert!(r
        .text()
        .await
        .unwrap()
        .contains("<html lang=\"en\" data-auth=\"required\">"));
    let r = c.get(s.url("/app/app.js")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
}

/// `/usr/bin/chromium`, installed with apt-get when missing and this runs as root.
fn ensure_chromium() {
    if Path::new(CHROMIUM).exists() {
        return;
    }
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    assert!(
        root,
        "{CHROMIUM} is missing: install Debian's chromium (apt-get install -y chromium)"
    );
    let lock =
        std::fs::File::create(std::env::temp_dir().join("cssm-chromium-install.lock")).unwrap();
    lock.lock().unwrap();
    if Path::new(CHROMIUM).exists() {
        return;
    }
    let ok = Command::new("sh")
        .args([
            "-c",
            "apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium",
        ])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok && Path::new(CHROMIUM).exists(),
        "apt-get install chromium failed"
    );
}

/// Runs `tools/playwright/drive.mjs` with `args`; its JSON and whether it exited 0.
fn drive(args: &Value) -> (bool, Value) {
    let dir = Path::new(ROOT).join("tools/playwright");
    cssm::node_tools::npm_ci_once(&dir, "playwright-core").unwrap_or_else(|e| panic!("{e}"));
    let out = Command::new("node")
        .arg(dir.join("drive.mjs"))
        .arg(args.to_string())
        .current_dir(ROOT)
        .output()
        .expect("run node");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout.lines().last().unwrap_or("");
    let got: Value = serde_json::from_str(line).unwrap_or_else(|e| {
        panic!(
            "drive.mjs printed no JSON ({e}): {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (out.status.success(), got)
}

/// The value at a dotted path (`result.timing.total_s`) of `v`.
fn at<'a>(v: &'a Value, path: &str) -> &'a Value {
    path.split('.').fold(v, |v, k| &v[k])
}

/// Whether the page's text shows `want` (numbers to 4 significant digits).
fn shows(text: &str, want: &Value) -> bool {
    match want {
        Value::Bool(b) => text == if *b { "yes" } else { "no" },
        Value::Null => text == "–",
        Value::Number(n) if n.is_i64() || n.is_u64() => text == n.to_string(),
        Value::Number(n) => {
            let w = n.as_f64().unwrap();
            text.parse::<f64>()
                .is_ok_and(|g| (g - w).abs() <= 6e-4 * w.abs() + 1e-300)
        }
        _ => false,
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_page_runs_cancels_and_deletes_jobs_in_chromium() {
    ensure_chromium();
    let dir = tempfile::tempdir().unwrap();
    let key = "web-page-test-key-0123456789abcdef";
    let s = Server::start_env(
        dir.path(),
        &["--progress-interval-s", "0.1"],
        &[("CSSM_API_KEYS", key)],
    );
    let out = tempfile::tempdir().unwrap();
    let args = json!({
        "base": s.base,
        "key": key,
        "file": Path::new(ROOT).join(IGEA),
        "out": out.path(),
        "job": {"frequency": 4, "epochs": 4, "snapshot_every": 2, "refine_iterations": 5},
        "second": {"frequency": 32, "epochs": 400},
    });
    let (ok, got) = drive(&args);
    assert!(
        ok,
        "the page run failed: {got:#}\nserver log:\n{}",
        s.log_text()
    );
    assert_eq!(got["console_errors"], json!([]), "{got:#}");
    assert_eq!(got["unlabelled"], json!([]), "controls without labels");
    assert_eq!(got["key_in_session_storage"], key);
    assert_eq!(got["upload_progress"], 100);
    assert_eq!(got["progress"], 100);
    assert_eq!(got["percent_text"], "100%");
    // Two snapshots (epochs 2 and 4) and the final mesh, played back to the end.
    assert_eq!(got["snapshots_listed"], 2, "{got:#}");
    assert_eq!(got["frames"], 3);
    assert_eq!(got["played_to"], "final mesh");
    for mode in ["qc", "logm", "shade", "distance", "wireframe"] {
        let c = &got["canvas"][mode];
        let (other, pixels) = (c["other"].as_f64().unwrap(), c["pixels"].as_f64().unwrap());
        // Lines alone cover less of the canvas than the shaded surface.
        let least = if mode == "wireframe" { 0.002 } else { 0.05 };
        assert!(
            other > least * pixels && other < 0.95 * pixels,
            "{mode}: the canvas did not draw the mesh: {c}"
        );
    }
    for mode in ["qc", "logm", "distance"] {
        let legend = &got["canvas"][mode]["legend"];
        assert!(
            legend["mean"].as_f64().is_some_and(f64::is_finite),
            "{mode}: {legend}"
        );
    }
    assert!(got["canvas"]["shade"]["legend"]["mean"].is_null());

    // The numbers on the page are the API's (fetched here, independently, with the key).
    let c = common::client();
    let job = got["job"].as_str().unwrap();
    let get = |path: String| {
        let c = c.clone();
        let url = s.url(&path);
        async move {
            let r = c.get(url).bearer_auth(key).send().await.unwrap();
            (r.status(), r.json::<Value>().await.unwrap_or(Value::Null))
        }
    };
    let (status, j) = get(format!("/v1/jobs/{job}")).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(j["state"], "succeeded");
    assert_eq!(j["params"]["frequency"], 4);
    let (_, report) = get(format!("/v1/jobs/{job}/report.json")).await;
    let both = json!({"result": j["result"], "report": report});
    let numbers = got["numbers"].as_object().unwrap();
    assert!(numbers.len() >= 15, "{numbers:?}");
    for (k, text) in numbers {
        let want = at(&both, k);
        assert!(
            shows(text.as_str().unwrap(), want),
            "{k}: the page shows {text}, the API says {want}"
        );
    }
    assert_eq!(numbers["report.topology.vertices"], "162");
    // The page's own distance colouring is the report's mesh → data distance.
    let mean = got["canvas"]["distance"]["legend"]["mean"]
        .as_f64()
        .unwrap();
    let want = report["fit"]["mesh_to_cloud"]["mean"].as_f64().unwrap();
    assert!(
        (mean - want).abs() <= 1e-3 * want,
        "page {mean}, report {want}"
    );
    let mut links: Vec<String> = got["downloads"]
        .as_array()
        .unwrap()
        .iter()
        .map(|u| u.as_str().unwrap().to_string())
        .collect();
    links.sort();
    let mut want: Vec<String> = j["artifacts"]
        .as_object()
        .unwrap()
        .values()
        .map(|a| a["url"].as_str().unwrap().to_string())
        .collect();
    want.sort();
    assert_eq!(links, want, "a download link for every artifact");
    assert_eq!(
        got["downloaded_report_bytes"],
        j["artifacts"]["report.json"]["bytes"]
    );
    let warnings = got["warnings"].as_array().unwrap();
    let api_warnings = j["result"]["warnings"].as_array().unwrap();
    assert_eq!(warnings.len(), api_warnings.len().max(1));
    assert_eq!(got["list_state"], "succeeded");

    // The second job was running, then cancelled and deleted through the page.
    let second = got["second"].as_str().unwrap();
    assert!(got["second_progress_seen"].as_f64().unwrap() > 0.0);
    assert_eq!(got["second_deleted_from_list"], true);
    let (status, _) = get(format!("/v1/jobs/{second}")).await;
    assert_eq!(status, StatusCode::NOT_FOUND);

    let shot = PathBuf::from(got["screenshot"].as_str().unwrap());
    assert!(shot.starts_with(out.path()));
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000);
    if let Some(copy) = std::env::var_os("CSSM_WEB_SCREENSHOT") {
        std::fs::copy(&shot, copy).unwrap();
    }
    // The server's log never shows the key.
    assert!(!s.log_text().contains(key));
}
