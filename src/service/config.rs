//! Service settings: flags with `CSSM_*` environment variables and defaults that need nothing
//! else installed (`cargo run --release` serves on 127.0.0.1:8080 with `./data`).

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::Args;

#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "CSSM_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// Folder for the SQLite database and the blobs (created on first start).
    #[arg(long, env = "CSSM_DATA_DIR", default_value = "./data")]
    pub data_dir: PathBuf,
    /// Jobs that run at the same time (each on one rayon worker thread).
    #[arg(long, env = "CSSM_WORKERS", default_value_t = default_workers())]
    pub workers: usize,
    /// Jobs that may wait in the queue; beyond it, POST /v1/jobs answers 429.
    #[arg(long, env = "CSSM_QUEUE_CAPACITY", default_value_t = 64)]
    pub queue_capacity: usize,
    /// Largest upload in bytes (413 beyond).
    #[arg(long, env = "CSSM_MAX_UPLOAD_BYTES", default_value_t = 256 * 1024 * 1024)]
    pub max_upload_bytes: u64,
    /// Most points a cloud may have.
    #[arg(long, env = "CSSM_MAX_POINTS", default_value_t = 5_000_000)]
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
            workers: default_workers(),
            queue_capacity: 64,
            max_upload_bytes: 256 * 1024 * 1024,
            max_points: 5_000_000,
            max_frequency: 64,
            max_epochs: 1000,
            progress_interval_s: 0.5,
            log_json: false,
        }
    }
}
