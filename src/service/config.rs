//! Service settings: flags with `CSSM_*` environment variables and defaults that need nothing
//! else installed (`cargo run --release` serves on 127.0.0.1:8080 with `./data`).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "CSSM_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Folder for the SQLite database (by default), uploads in progress and, unless
    /// `--blob-store` says otherwise, the blobs (created on first start).
    #[arg(long, env = "CSSM_DATA_DIR", default_value = "./data")]
    pub data_dir: PathBuf,
    /// The database: `sqlite://PATH` or `postgres://USER:PASSWORD@HOST:PORT/DATABASE`
    /// (cluster mode). Unset: SQLite in `<data-dir>/cssm.sqlite`. Never shown in
    /// logs (a URL may carry a password).
    #[arg(long, env = "CSSM_DATABASE_URL", hide_env_values = true)]
    pub database_url: Option<super::db::DatabaseUrl>,
    /// Where blobs live (clouds, artifacts, snapshots, checkpoints): a folder, or
    /// `s3://BUCKET/PREFIX` with the usual `AWS_*` variables (`AWS_ENDPOINT_URL` for an
    /// S3-compatible store). Unset: the data folder, as always.
    #[arg(long, env = "CSSM_BLOB_STORE")]
    pub blob_store: Option<super::blobs::BlobStore>,
    /// Jobs that run at the same time (each on one rayon worker thread).
    #[arg(long, env = "CSSM_WORKERS", default_value_t = default_workers())]
    pub workers: usize,
    /// Jobs that may wait in the queue; beyond it, POST /v1/jobs answers 429.
    #[arg(long, env = "CSSM_QUEUE_CAPACITY", default_value_t = 64)]
    pub queue_capacity: usize,
    /// Jobs one owner (API key) may have queued or running at once; beyond, POST /v1/jobs
    /// answers 429 (limit `max_queued_per_owner`). 0: no limit of its own.
    #[arg(long, env = "CSSM_MAX_QUEUED_PER_OWNER", default_value_t = 16)]
    pub max_queued_per_owner: u64,
    /// Bytes one owner may store: its clouds (upload sizes) and its jobs' artifacts. An upload
    /// that would exceed it, and a job while the owner is at or over it, answer 403 (limit
    /// `max_stored_bytes_per_owner`). 0: no limit.
    #[arg(long, env = "CSSM_MAX_STORED_BYTES_PER_OWNER", default_value_t = 0)]
    pub max_stored_bytes_per_owner: u64,
    /// Requests per second one owner may make on /v1, on average (a token bucket refilled at
    /// this rate); beyond, 429 with `Retry-After` (limit `rate_limit_per_s`). 0: no rate limit.
    #[arg(long, env = "CSSM_RATE_LIMIT_PER_S", default_value_t = 0.0)]
    pub rate_limit_per_s: f64,
    /// The token bucket's size: requests one owner may make at once after a pause.
    #[arg(long, env = "CSSM_RATE_LIMIT_BURST", default_value_t = 60)]
    pub rate_limit_burst: u32,
    /// Largest upload in bytes (413 beyond).
    #[arg(long, env = "CSSM_MAX_UPLOAD_BYTES", default_value_t = 256 * 1024 * 1024)]
    pub max_upload_bytes: u64,
    /// Most points a cloud may have (scanners hand over 1–20M). Memory follows it: parsing
    /// an upload holds the file and 24 bytes a point, a running job about 50 bytes a point
    /// over a fixed ~100 MiB (README "Large clouds"), so 20M points is about 1 GiB per job.
    #[arg(long, env = "CSSM_MAX_POINTS", default_value_t = 20_000_000)]
    pub max_points: usize,
    /// Highest dome frequency a job may ask for.
    #[arg(long, env = "CSSM_MAX_FREQUENCY", default_value_t = 64)]
    pub max_frequency: u32,
    /// Most epochs a job may ask for.
    #[arg(long, env = "CSSM_MAX_EPOCHS", default_value_t = 1000)]
    pub max_epochs: u32,
    /// Seconds between progress events of a running job (at most 1).
    #[arg(long, env = "CSSM_PROGRESS_INTERVAL_S", default_value_t = 0.5)]
    pub progress_interval_s: f64,
    /// Log as JSON lines instead of text.
    #[arg(long, env = "CSSM_LOG_JSON")]
    pub log_json: bool,
    /// API keys, comma-separated: when set (here or in the file), every `/v1` request needs
    /// `Authorization: Bearer KEY`. Never shown in `--help` or logs.
    #[arg(long, env = "CSSM_API_KEYS", hide_env_values = true)]
    pub api_keys: Option<Secret>,
    /// A file of API keys, one per line (blank lines and `#` comments ignored).
    #[arg(long, env = "CSSM_API_KEYS_FILE")]
    pub api_keys_file: Option<PathBuf>,
    /// Origins allowed to call the API from a browser: comma-separated exact origins
    /// (`https://app.example.com`), or `*`. Unset: no CORS headers.
    #[arg(long, env = "CSSM_CORS_ORIGINS")]
    pub cors_origins: Option<String>,
    /// Seconds a client has to send a request's headers; then the connection is closed.
    #[arg(long, env = "CSSM_HEADER_READ_TIMEOUT_S", default_value_t = 10.0)]
    pub header_read_timeout_s: f64,
    /// Seconds a request body may stall without sending a byte (`408`).
    #[arg(long, env = "CSSM_BODY_IDLE_TIMEOUT_S", default_value_t = 30.0)]
    pub body_idle_timeout_s: f64,
    /// Seconds a whole request body may take (`408`).
    #[arg(long, env = "CSSM_BODY_TIMEOUT_S", default_value_t = 600.0)]
    pub body_timeout_s: f64,
    /// Uploads (cloud bodies, one-shot job forms) read at the same time; beyond, `503`.
    #[arg(long, env = "CSSM_MAX_CONCURRENT_UPLOADS", default_value_t = 8)]
    pub max_concurrent_uploads: usize,
    /// Largest request target (path and query) in bytes (`414`).
    #[arg(long, env = "CSSM_MAX_URI_BYTES", default_value_t = 8192)]
    pub max_uri_bytes: usize,
    /// Largest total size of a request's header fields in bytes (`431`).
    #[arg(long, env = "CSSM_MAX_HEADER_BYTES", default_value_t = 32768)]
    pub max_header_bytes: usize,
    /// Most header fields in a request (`431`).
    #[arg(long, env = "CSSM_MAX_HEADERS", default_value_t = 100)]
    pub max_headers: usize,
    /// Prune finished jobs (with their events and files) this long after they finished:
    /// `30m`, `12h`, `7d`, `2w`, or a sum such as `1d12h`. Unset: keep them forever.
    #[arg(long, env = "CSSM_JOB_RETENTION", value_parser = super::retention::parse_duration)]
    pub job_retention: Option<Duration>,
    /// The secret that signs webhooks (`whsec_` and base64 of 24 to 64 random bytes) for
    /// every owner without its own in the keys file. Without any, `callback_url` is refused.
    #[arg(long, env = "CSSM_WEBHOOK_SECRET", hide_env_values = true)]
    pub webhook_secret: Option<Secret>,
    /// Let callbacks go to loopback, private and link-local addresses (receivers on this
    /// host or network). Off: only public addresses.
    #[arg(long, env = "CSSM_ALLOW_PRIVATE_CALLBACKS")]
    pub allow_private_callbacks: bool,
    /// Seconds a webhook receiver has to answer one attempt (connect, send, status line).
    #[arg(long, env = "CSSM_WEBHOOK_TIMEOUT_S", default_value_t = 10.0)]
    pub webhook_timeout_s: f64,
    /// Seconds before the first webhook retry; each retry doubles it (tests shorten it).
    #[arg(
        long,
        env = "CSSM_WEBHOOK_RETRY_BASE_S",
        default_value_t = 30.0,
        hide = true
    )]
    pub webhook_retry_base_s: f64,
    /// What this process does: `all` (the API and the workers: one node, the default),
    /// `api` (the HTTP API; runs no jobs) or `worker` (runs jobs; serves only `/healthz`,
    /// `/readyz` and `/metrics` on `--addr`). `api` and `worker` need a PostgreSQL
    /// `--database-url` (SQLite is one node's).
    #[arg(long, env = "CSSM_ROLE", value_enum, default_value_t = Role::All)]
    pub role: Role,
    /// This node's id in a cluster: the lease owner of the jobs it runs, in `/metrics`.
    /// Letters, digits, `.`, `_`, `-`; at most 40. Unset: a random UUID per process.
    #[arg(long, env = "CSSM_NODE_ID")]
    pub node_id: Option<String>,
    /// Seconds a worker's claim on a job lasts without a heartbeat; after it, any node's
    /// rescuer returns the job to the queue (it resumes from its last checkpoint).
    #[arg(long, env = "CSSM_LEASE_SECONDS", default_value_t = 30.0)]
    pub lease_seconds: f64,
    /// Seconds between a worker's heartbeats, which extend the leases of its jobs (less
    /// than `--lease-seconds`).
    #[arg(long, env = "CSSM_HEARTBEAT_SECONDS", default_value_t = 5.0)]
    pub heartbeat_seconds: f64,
}

/// `cssm serve --role`.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    All,
    Api,
    Worker,
}

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::All => "all",
            Role::Api => "api",
            Role::Worker => "worker",
        }
    }

    /// Whether it serves the `/v1` API.
    pub fn serves_api(self) -> bool {
        self != Role::Worker
    }

    /// Whether it runs jobs.
    pub fn runs_jobs(self) -> bool {
        self != Role::Api
    }
}

/// A setting that must never be printed: its `Debug` is `[redacted]`.
#[derive(Clone)]
pub struct Secret(pub String);

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("[redacted]")
    }
}

impl std::str::FromStr for Secret {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Secret, Self::Err> {
        Ok(Secret(s.to_string()))
    }
}

/// Half the cores (at least one): each job also uses the shared pool for its parallel stages.
fn default_workers() -> usize {
    (std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        / 2)
    .max(1)
}

impl Default for ServeArgs {
    fn default() -> Self {
        ServeArgs {
            addr: "127.0.0.1:8080".parse().expect("valid address"),
            data_dir: PathBuf::from("./data"),
            database_url: None,
            blob_store: None,
            workers: default_workers(),
            queue_capacity: 64,
            max_queued_per_owner: 16,
            max_stored_bytes_per_owner: 0,
            rate_limit_per_s: 0.0,
            rate_limit_burst: 60,
            max_upload_bytes: 256 * 1024 * 1024,
            max_points: 20_000_000,
            max_frequency: 64,
            max_epochs: 1000,
            progress_interval_s: 0.5,
            log_json: false,
            api_keys: None,
            api_keys_file: None,
            cors_origins: None,
            header_read_timeout_s: 10.0,
            body_idle_timeout_s: 30.0,
            body_timeout_s: 600.0,
            max_concurrent_uploads: 8,
            max_uri_bytes: 8192,
            max_header_bytes: 32768,
            max_headers: 100,
            job_retention: None,
            webhook_secret: None,
            allow_private_callbacks: false,
            webhook_timeout_s: 10.0,
            webhook_retry_base_s: 30.0,
            role: Role::All,
            node_id: None,
            lease_seconds: 30.0,
            heartbeat_seconds: 5.0,
        }
    }
}
