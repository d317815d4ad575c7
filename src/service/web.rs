//! The web page (issue 12): `GET /` and its files under `GET /app/{file}`, from `web/`.
//!
//! Every file is embedded in the binary at build time (`include_bytes!`), so the page works
//! offline and a deployment is the one binary: nothing is fetched from a CDN or the disk. The
//! front-end library (three.js) is a vendored copy of the npm package pinned in
//! `web/package-lock.json` (`web/vendor.sh` regenerates it, `tests/web.rs` checks it), so
//! `cargo build` needs no npm.
//!
//! What a client may rely on: each file has its own `Content-Type`, a strong `ETag` (the
//! SHA-256 of its bytes) and `Cache-Control: no-cache`, so browsers revalidate and get `304`
//! until a new binary serves new bytes; a name not in [`ASSETS`] is `404` (problem+json).
//! The page itself is served at `/` only; it says (`data-auth` on its `<html>`) whether the
//! server wants API keys, so it asks for one before its first `/v1` request instead of
//! collecting a `401`. The page uses the public `/v1` API like any other client.

use std::sync::LazyLock;

use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

use super::api::{content_etag, etag_matches};
use super::problem::Problem;
use super::AppState;

/// One embedded file: its path under `web/` (and under `/app/`), media type and bytes.
pub struct Asset {
    pub path: &'static str,
    pub content_type: &'static str,
    pub bytes: &'static [u8],
}

macro_rules! asset {
    ($path:literal, $ct:expr) => {
        Asset {
            path: $path,
            content_type: $ct,
            bytes: include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/web/", $path)),
        }
    };
}

const JS: &str = "text/javascript; charset=utf-8";

/// The page's files, served as `/app/<path>`. `web/vendor.list` names the vendored ones
/// (`tests/web.rs` checks that this table, that list and `web/vendor/` agree).
pub const ASSETS: &[Asset] = &[
    asset!("app.js", JS),
    asset!("api.js", JS),
    asset!("viewer.js", JS),
    asset!("style.css", "text/css; charset=utf-8"),
    asset!("vendor/three/LICENSE", "text/plain; charset=utf-8"),
    asset!("vendor/three/package.json", "application/json"),
    asset!("vendor/three/build/three.core.js", JS),
    asset!("vendor/three/build/three.module.js", JS),
    asset!("vendor/three/examples/jsm/controls/OrbitControls.js", JS),
    asset!("vendor/three/examples/jsm/loaders/GLTFLoader.js", JS),
    asset!("vendor/three/examples/jsm/loaders/PLYLoader.js", JS),
    asset!("vendor/three/examples/jsm/utils/BufferGeometryUtils.js", JS),
    asset!("vendor/three/examples/jsm/utils/SkeletonUtils.js", JS),
];

const INDEX: &str = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/web/index.html"));

/// The page for an open server and for one with API keys (`data-auth="required"`), with
/// their tags.
static PAGES: LazyLock<[(String, String); 2]> = LazyLock::new(|| {
    let keyed = INDEX.replacen(
        "<html lang=\"en\">",
        "<html lang=\"en\" data-auth=\"required\">",
        1,
    );
    assert_ne!(
        keyed, INDEX,
        "web/index.html starts with <html lang=\"en\">"
    );
    [INDEX.to_string(), keyed].map(|page| (content_etag(page.as_bytes()), page))
});

static ETAGS: LazyLock<Vec<String>> =
    LazyLock::new(|| ASSETS.iter().map(|a| content_etag(a.bytes)).collect());

/// The answer for one file: `304` when `If-None-Match` names its tag.
fn answer(
    headers: &HeaderMap,
    content_type: &'static str,
    etag: &str,
    bytes: &'static [u8],
) -> Response {
    let mut out = HeaderMap::new();
    if let Ok(tag) = HeaderValue::from_str(etag) {
        out.insert(header::ETAG, tag);
    }
    if etag_matches(headers, etag) {
        return (StatusCode::NOT_MODIFIED, out).into_response();
    }
    out.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    out.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    out.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    (StatusCode::OK, out, bytes).into_response()
}

/// `GET /`: the page.
pub async fn index(State(state): State<AppState>, headers: HeaderMap) -> Response {
    let (etag, page) = &PAGES[usize::from(!state.keys.is_empty())];
    answer(&headers, "text/html; charset=utf-8", etag, page.as_bytes())
}

/// `GET /app/{file}`: one of the page's files.
pub async fn file(Path(file): Path<String>, headers: HeaderMap) -> Response {
    match ASSETS.iter().position(|a| a.path == file) {
        Some(i) => {
            let a = &ASSETS[i];
            answer(&headers, a.content_type, &ETAGS[i], a.bytes)
        }
        None => Problem::new(
            StatusCode::NOT_FOUND,
            "not-found",
            format!("the web page has no file {file:?}"),
        )
        .into_response(),
    }
}
