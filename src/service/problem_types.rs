//! The problem types' own pages: every `type` in a problem+json answer is a path of this
//! service (`/problems/<kind>`), and `GET` on it answers a short HTML page that says what
//! went wrong and how to fix it (`GET /problems` lists them all). The catalogue below is the
//! one list of kinds; `openapi.yaml` names the same.

use axum::extract::Path;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};

use super::problem::Problem;

/// Where the pages live; a problem's `type` is this followed by its kind.
pub const BASE: &str = "/problems/";

/// One kind: its usual status, a title, what happened and what to do.
pub struct ProblemType {
    pub kind: &'static str,
    pub status: u16,
    pub title: &'static str,
    pub what: &'static str,
    pub fix: &'static str,
}

const fn t(
    kind: &'static str,
    status: u16,
    title: &'static str,
    what: &'static str,
    fix: &'static str,
) -> ProblemType {
    ProblemType {
        kind,
        status,
        title,
        what,
        fix,
    }
}

const CLOUD_FIX: &str = "Check the file named in `detail` (its line, byte offset or glTF accessor \
                         is given there), fix or re-export it, or name its format with `?format=` \
                         if detection guessed wrong.";

/// Every kind the service answers with.
pub const TYPES: &[ProblemType] = &[
    t("malformed-request", 400, "Malformed request", "The request could not be parsed: invalid JSON, a malformed multipart body, a bad header value or an interrupted upload.", "Send well-formed JSON (`Content-Type: application/json`) or a complete upload; `detail` says where parsing stopped."),
    t("unauthorized", 401, "Unauthorized", "The service runs with API keys and the request carried none, or one it does not know.", "Send `Authorization: Bearer <key>` with a key from the server's keys file."),
    t("storage-quota-exceeded", 403, "Storage quota exceeded", "Your API key stores as many bytes as the server allows one key (`max_stored_bytes_per_owner`: its clouds and its jobs' artifacts), or the upload would take it over; nothing was stored. Waiting does not help.", "Delete clouds (`DELETE /v1/clouds/{id}`) or finished jobs (`DELETE /v1/jobs/{id}`) you no longer need, then send the request again; `GET /v1/usage` shows what your key stores."),
    t("not-found", 404, "Not found", "No resource with that id belongs to this key (it never existed, was deleted, or belongs to another key), or no route has that path.", "Check the id (from the `Location` of the answer that created it) and the key you send."),
    t("method-not-allowed", 405, "Method not allowed", "The path exists but not with this method.", "See `openapi.yaml` (or the `Allow` header) for the methods of the path."),
    t("request-timeout", 408, "Request timeout", "The request body stalled or took longer than the server allows.", "Send the body at a steady rate; for large uploads see `--body-idle-timeout` and `--body-timeout`."),
    t("cloud-in-use", 409, "Cloud in use", "A queued or running job uses the cloud, so it cannot be deleted now.", "Cancel the job or wait for it to finish, then delete the cloud."),
    t("job-finished", 409, "Job finished", "The job has already succeeded, failed or been cancelled, so it cannot be cancelled.", "Nothing to do; `DELETE /v1/jobs/{id}` removes a finished job."),
    t("job-not-finished", 409, "Job not finished", "The job is still queued or running: it cannot be deleted and its artifacts do not exist yet.", "Cancel it first, or wait for its final `state` event."),
    t("init-job-not-finished", 409, "Starting job not finished", "`init_job_id` names a job that has not succeeded, so it has no weights to start from.", "Wait for that job to succeed, or start without `init_job_id`."),
    t("idempotency-key-in-use", 409, "Idempotency key in use", "A request with the same `Idempotency-Key` is still being processed.", "Wait for the first request's answer, then retry with the same key: the retry gets that answer."),
    t("too-large", 413, "Too large", "The body exceeds a limit (the JSON body limit, or `max_upload_bytes` for uploads); `limit` names it.", "Send a smaller body, or raise the server's limit."),
    t("uri-too-long", 414, "URI too long", "The request target is longer than the server accepts.", "Shorten the path and query."),
    t("unsupported-media-type", 415, "Unsupported media type", "The body's `Content-Type` is not one this endpoint takes.", "Send uploads as `application/octet-stream` or `multipart/form-data`, job parameters as `application/json`."),
    t("range-not-satisfiable", 416, "Range not satisfiable", "The `Range` header asks for bytes outside the artifact.", "Ask for a range within `Content-Length`, or drop the header."),
    t("invalid-parameter", 422, "Invalid parameter", "A parameter has a wrong type or value, or is unknown; `field` names it and `detail` says what is allowed.", "Fix the named field; `openapi.yaml` documents every parameter and its range."),
    t("callback-url", 422, "Invalid callback URL", "`callback_url` is not an absolute `http` or `https` URL of at most 2048 bytes, carries a user name, password or `#fragment`, or its host does not resolve.", "Give the full URL of your webhook receiver, such as `https://hooks.example.com/cssm`; authenticate the webhooks by their signature, not by credentials in the URL."),
    t("callback-url-forbidden", 422, "Callback address not allowed", "The `callback_url` host is, or resolves to, a loopback, private, link-local or other internal address; the server calls public addresses only, so that a job cannot make it reach internal services.", "Use a receiver on a public address. An operator whose receivers are on the same host or network starts the server with `--allow-private-callbacks`."),
    t("webhook-secret-missing", 422, "No webhook secret", "The job asks for a `callback_url`, but the server has no secret to sign webhooks for your API key (webhooks are never sent unsigned).", "Ask the operator to set `--webhook-secret` (`CSSM_WEBHOOK_SECRET`) or a `webhook_secret=` for your key in the API keys file, or leave out `callback_url` and poll the job."),
    t("idempotency-key-mismatch", 422, "Idempotency key reused", "The `Idempotency-Key` was used before with a different request (another body, query, content type or endpoint).", "Use a new key for a new request; a retry must send exactly the same request as the first."),
    t("too-many-points", 422, "Too many points", "The cloud (or a mesh's `sample_points`) exceeds the server's `max_points`.", "Subsample the cloud, ask for fewer `sample_points`, or raise `--max-points`."),
    t("unreadable-cloud", 422, "Unreadable cloud", "The job's stored cloud could not be read back.", "Upload the cloud again and start a new job."),
    t("unreadable-cloud/empty", 422, "Empty upload", "The upload has no bytes.", "Send the file as the body (`curl --data-binary @file`, note the `@`)."),
    t("unreadable-cloud/no-area", 422, "Mesh without area", "The file has faces but all of them are degenerate, so there is no surface to sample.", "Check the file's face indices, or upload its points without faces."),
    t("unreadable-cloud/unknown_format", 422, "Unknown format", "The content is not PLY, OBJ, XYZ/CSV or glTF.", CLOUD_FIX),
    t("unreadable-cloud/unknown_format_name", 422, "Unknown format name", "The format named is not one of `ply obj xyz csv txt glb gltf`.", "Use one of those names."),
    t("unreadable-cloud/truncated", 422, "Truncated file", "The file ends before the data its header announces.", CLOUD_FIX),
    t("unreadable-cloud/header_count_too_large", 422, "Header count too large", "The header declares more records than the file's bytes can hold.", CLOUD_FIX),
    t("unreadable-cloud/unsupported_ply_format", 422, "Unsupported PLY format", "The PLY `format` line names something other than ascii, binary_little_endian or binary_big_endian.", CLOUD_FIX),
    t("unreadable-cloud/unknown_property_type", 422, "Unknown PLY property type", "A PLY property has a type that is not a PLY scalar type.", CLOUD_FIX),
    t("unreadable-cloud/syntax", 422, "Syntax error", "A line or token cannot be parsed (a number that is not one, a malformed header line).", CLOUD_FIX),
    t("unreadable-cloud/missing_element", 422, "Missing element", "The PLY file has no `vertex` element.", CLOUD_FIX),
    t("unreadable-cloud/missing_property", 422, "Missing property", "The vertices lack an `x`, `y` or `z` property.", CLOUD_FIX),
    t("unreadable-cloud/index_out_of_range", 422, "Index out of range", "A face refers to a vertex that does not exist.", CLOUD_FIX),
    t("unreadable-cloud/non_finite", 422, "Non-finite coordinate", "A coordinate is NaN or infinite.", CLOUD_FIX),
    t("unreadable-cloud/too_few_distinct_points", 422, "Too few distinct points", "Fewer than four distinct points: no surface can be fitted.", "Upload a cloud of the whole object."),
    t("unreadable-cloud/collinear", 422, "Collinear points", "All points lie on one line.", "Upload a cloud of the whole object."),
    t("unreadable-cloud/coplanar", 422, "Coplanar points", "All points lie in one plane: a closed surface cannot be fitted.", "Upload a cloud of the whole object, not one side of it."),
    t("unreadable-cloud/no_faces", 422, "No faces", "A mesh was expected but the file has no faces.", CLOUD_FIX),
    t("unreadable-cloud/external_reference", 422, "External reference", "The glTF file refers to a buffer outside itself, which an upload cannot carry.", "Upload a `.glb`, or embed the buffers as `data:` URIs."),
    t("unreadable-cloud/gltf", 422, "Invalid glTF", "The glTF JSON, its buffers or its accessors are invalid.", CLOUD_FIX),
    t("unreadable-cloud/io", 422, "Read error", "The file could not be read.", "Try the upload again."),
    t("invalid-job", 422, "Invalid job", "The job's stored parameters no longer resolve (a job from an older version).", "Start a new job with the same parameters."),
    t("cloud-missing", 422, "Cloud missing", "The job's cloud was deleted before the job ran.", "Upload the cloud again and start a new job."),
    t("init-missing", 422, "Starting weights missing", "The job named in `init_job_id` was deleted before this job ran.", "Start without `init_job_id`, or from another finished job."),
    t("too-many-jobs", 429, "Too many jobs for this key", "Your API key has as many jobs queued or running as the server allows one key (`max_queued_per_owner`).", "Retry after the `Retry-After` seconds (when one of your jobs should have finished), or cancel a job you no longer need; `GET /v1/usage` shows your jobs and limits."),
    t("rate-limited", 429, "Rate limited", "Your API key sent requests faster than the server allows one key (`rate_limit_per_s`, with a burst of `RateLimit-Policy`'s `q`).", "Wait the `Retry-After` seconds; pace requests by the `RateLimit` field of earlier answers (`r` requests left, full again in `t` seconds)."),
    t("queue-full", 429, "Queue full", "The queue holds as many jobs as the server allows.", "Retry after the `Retry-After` seconds, or cancel jobs you no longer need."),
    t("headers-too-large", 431, "Headers too large", "Too many request headers, or too large ones.", "Send fewer or shorter headers."),
    t("internal", 500, "Internal error", "Something failed inside the server; this is a bug.", "Retry; if it persists, report it with the `X-Request-Id` of the answer."),
    t("storage", 500, "Storage error", "The server could not read or write its data folder for a reason other than space or permissions.", "Retry later; the operator should check the server's log."),
    t("unavailable", 503, "Unavailable", "The server is shutting down.", "Retry in a moment (against another node, if there is one)."),
    t("too-many-uploads", 503, "Too many uploads", "As many uploads as `--max-concurrent-uploads` are being read.", "Retry after the `Retry-After` seconds."),
    t("storage-unavailable", 503, "Storage unavailable", "The server's data folder cannot be written (read-only or missing), or its database cannot be reached. Nothing partial was kept.", "Retry later; the same request succeeds once the folder is writable and the database is back."),
    t("insufficient-storage", 507, "Insufficient storage", "The server's data folder (or its database) is out of space. Nothing partial was kept.", "Retry later; the same request succeeds once space returns."),
];

/// The `type` URI of a kind.
pub fn uri(kind: &str) -> String {
    format!("{BASE}{kind}")
}

pub fn find(kind: &str) -> Option<&'static ProblemType> {
    TYPES.iter().find(|p| p.kind == kind)
}

/// Minimal escaping for text put into the pages (`<`, `>`, `&`, quotes), and `code` spans.
fn html(s: &str) -> String {
    let escaped = s
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;");
    let mut out = String::new();
    for (i, part) in escaped.split('`').enumerate() {
        if i % 2 == 1 {
            out.push_str("<code>");
            out.push_str(part);
            out.push_str("</code>");
        } else {
            out.push_str(part);
        }
    }
    out
}

fn page(title: &str, body: &str) -> Response {
    let doc = format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title></head>\n<body>\n{body}\n</body></html>\n",
        html(title)
    );
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "text/html; charset=utf-8")],
        doc,
    )
        .into_response()
}

/// `GET /problems/{kind}`.
pub async fn show(Path(kind): Path<String>) -> Response {
    match find(&kind) {
        Some(p) => page(
            p.title,
            &format!(
                "<h1>{}</h1>\n<p>HTTP {} · <code>{}</code></p>\n<h2>What happened</h2>\n<p>{}</p>\n<h2>How to fix it</h2>\n<p>{}</p>\n<p><a href=\"{BASE}\">All problem types</a></p>",
                html(p.title),
                p.status,
                html(&uri(p.kind)),
                html(p.what),
                html(p.fix)
            ),
        ),
        None => Problem::new(
            StatusCode::NOT_FOUND,
            "not-found",
            format!("no problem type {kind:?}; GET {BASE} lists them"),
        )
        .into_response(),
    }
}

/// `GET /problems/`: the list.
pub async fn index() -> Response {
    let items: String = TYPES
        .iter()
        .map(|p| {
            format!(
                "<li><a href=\"{}\">{}</a> (HTTP {}): {}</li>\n",
                html(&uri(p.kind)),
                html(p.kind),
                p.status,
                html(p.title)
            )
        })
        .collect();
    page(
        "Problem types",
        &format!("<h1>Problem types</h1>\n<p>Every error of this service is <code>application/problem+json</code> whose <code>type</code> is one of these pages.</p>\n<ul>\n{items}</ul>"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_are_unique_and_every_read_error_has_a_page() {
        let mut kinds: Vec<&str> = TYPES.iter().map(|p| p.kind).collect();
        kinds.sort_unstable();
        let n = kinds.len();
        kinds.dedup();
        assert_eq!(kinds.len(), n, "duplicate kinds");
        // Every reader error becomes `unreadable-cloud/<kind>`.
        let samples = [
            b"garbage".to_vec(),
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n".to_vec(),
            b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n".to_vec(),
            b"0 0 0\n1 0 0\n2 0 0\n3 0 0\n".to_vec(),
            b"0 0 0\n1 0 0\n0 1 0\n1 1 0\n".to_vec(),
            b"0 0 0\n0 0 0\n".to_vec(),
        ];
        for b in samples {
            let e = crate::io::read::read_cloud(&b, None).unwrap_err();
            let kind = format!("unreadable-cloud/{}", e.kind());
            assert!(find(&kind).is_some(), "no page for {kind}");
        }
    }

    #[test]
    fn pages_escape_their_text() {
        assert_eq!(html("a <b> & `c`"), "a &lt;b&gt; &amp; <code>c</code>");
    }
}
