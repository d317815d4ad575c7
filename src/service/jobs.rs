//! The job runner: a dispatcher on tokio that claims queued jobs from the database, the engine
//! running them on a rayon pool (never on a tokio thread), and a sink on tokio that turns what
//! the engine reports into database rows and live events.
//!
//! ```text
//! POST /v1/jobs ─▶ jobs row (queued) ─▶ dispatcher ─claim─▶ rayon worker: engine::reconstruct
//!                                                              │ progress, snapshots, checkpoints,
//!                                                              ▼ artifacts (atomic files)
//!                          database + Hub ◀── sink (tokio) ◀── Msg channel
//! ```
//!
//! Fairness: the dispatcher's claim ([`Db::claim_next`]) takes owners in turn (the owner whose
//! last claim is oldest, then its oldest queued job), from the database's `owner_turns`, so
//! one owner's burst of jobs does not starve the others and a restart keeps the rotation.
//!
//! Durability: every epoch the worker writes `checkpoint.bin` whole into the blob store
//! ([`Blobs`]: the data folder, or S3, where a worker on another machine reads it back). A job
//! found `running` at start-up (a crash; on PostgreSQL: one whose lease ended or whose node is
//! gone) or interrupted by a shutdown goes back to `queued` and resumes from its checkpoint,
//! which the training makes bit-identical to an uninterrupted run (so checkpoints need no
//! fence: any attempt's checkpoint of an epoch is the same state).
//!
//! Leases (cluster mode, issue 11): a claim leases the job to this node
//! ([`QueueSettings`]); the heartbeat extends the leases of the jobs it runs; on a database
//! many nodes share, the rescuer returns jobs whose lease ended to the queue. Every write of
//! a running attempt is fenced by its [`Fence`]; one that matches nothing means the attempt
//! lost the job ([`Jobs::lose`]): it stops and its result is discarded. Its snapshots,
//! artifacts and weights are staged ([`Blobs::stage_blocking`]) and put at their keys only
//! under the attempt's locked row ([`Jobs::place`]), so a late attempt never overwrites the
//! blobs of the attempt that replaced it.
//! The node's one listener ([`Db::listen`], PostgreSQL only) wakes the dispatcher when any
//! node queues a job, and hands every node's stored events to [`Relay`] for this node's
//! event streams.
//! A job ends in one transaction (its artifact rows, its state, its terminal event), after
//! every artifact file is complete; files a crash left without rows are swept at start-up.
//!
//! Storage faults: a checkpoint that cannot be written is skipped (it only shortens a resume;
//! the previous one stays whole). A snapshot or final artifact that cannot be written for
//! lack of space fails the job with an `insufficient-storage` error (status 507; 503
//! `storage-unavailable` for an unwritable folder), its unlisted files removed: a job never
//! succeeds without all its artifacts, and a client resubmits once space returns. A job whose
//! end cannot be recorded (the database's disk is full) stays `running` while the sink retries
//! every few seconds, so it reaches its terminal state when space returns.

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use glam::DVec3;
use serde_json::{json, Value};
use tokio::sync::{mpsc, Notify};

use super::blobs::{cloud_key, job_key, Blobs, Staged};
use super::db::{ArtifactRow, Channels, CloudRow, Db, Fence, Hear, Heard, JobRow};
use super::hub::{Hub, JobEvent};
use super::problem::StorageFault;
use super::relay::Relay;
use crate::engine::reconstruct::{Event, Params, ReconstructError, Start};
use crate::engine::train::{Checkpoint, TrainError};
use crate::io::{read, write};
use crate::report;

/// What a worker tells the sink.
enum Msg {
    Progress(Value),
    Stage(&'static str),
    Refine {
        iteration: u32,
        iterations: u32,
        elapsed_s: f64,
    },
    Resumed(u32),
    Snapshot {
        epoch: u32,
        artifact: ArtifactRow,
    },
    Succeeded {
        artifacts: Vec<ArtifactRow>,
        summary: Value,
    },
    Failed(Value),
    Cancelled,
    /// Stopped by a server shutdown: back to the queue, resumes from the checkpoint.
    Interrupted,
    /// The attempt lost its lease (see [`Jobs::lose`]): its result, whatever it was, is
    /// dropped.
    Lost,
}

/// Per-running-job controls.
struct Control {
    cancel: AtomicBool,
    /// The attempt: every write it makes is fenced by it.
    fence: Fence,
    /// It lost its lease: it stops, and nothing more of it is written.
    lost: AtomicBool,
    /// Its last message (the end) reached the sink: a heartbeat that finds the job no
    /// longer running is the end being recorded, not a lost lease.
    ending: AtomicBool,
}

/// The queue's settings of this node (`cssm serve --role`, `--node-id`, `--lease-seconds`,
/// `--heartbeat-seconds`).
#[derive(Debug, Clone)]
pub struct QueueSettings {
    /// This process's id in the cluster: the lease owner of the jobs it runs.
    pub node: String,
    /// `all`, `api` or `worker` (for `/metrics`).
    pub role: &'static str,
    /// Whether this node runs jobs (roles `all` and `worker`).
    pub runs_jobs: bool,
    /// Whether this node serves the API and its event streams (roles `all` and `api`).
    pub serves_api: bool,
    /// How long a claim or heartbeat holds a job.
    pub lease: Duration,
    /// How often the leases of the jobs it runs are extended.
    pub heartbeat: Duration,
}

impl Default for QueueSettings {
    fn default() -> Self {
        QueueSettings {
            node: uuid::Uuid::new_v4().to_string(),
            role: "all",
            runs_jobs: true,
            serves_api: true,
            lease: Duration::from_secs(30),
            heartbeat: Duration::from_secs(5),
        }
    }
}

/// Counters for `/metrics`.
#[derive(Default)]
pub struct Counters {
    pub points_processed: AtomicU64,
    pub jobs_finished: AtomicU64,
    /// Sum of durations of finished jobs, in milliseconds, and a histogram of them.
    pub duration_ms_sum: AtomicU64,
    pub duration_buckets: [AtomicU64; DURATION_BUCKETS.len()],
    /// Jobs this node's rescuer returned to the queue (a lease that ended, a node gone).
    pub lease_rescues: AtomicU64,
    /// Heartbeats that could not reach the database.
    pub heartbeat_failures: AtomicU64,
    /// Attempts of this node that lost their lease (a heartbeat or a fenced write matched
    /// nothing): stopped, their results dropped.
    pub leases_lost: AtomicU64,
}

/// Upper bounds (seconds) of the job-duration histogram buckets.
pub const DURATION_BUCKETS: [f64; 8] = [1.0, 5.0, 10.0, 30.0, 60.0, 300.0, 900.0, f64::INFINITY];

pub struct Jobs {
    pub db: Db,
    pub blobs: Blobs,
    pub hub: Arc<Hub>,
    pub counters: Counters,
    pool: rayon::ThreadPool,
    workers: usize,
    progress_interval: Duration,
    notify: Arc<Notify>,
    running: Mutex<HashMap<String, Arc<Control>>>,
    shutting_down: AtomicBool,
    dispatcher_alive: AtomicBool,
    tx: mpsc::UnboundedSender<(Arc<Control>, Msg)>,
    pub queue: QueueSettings,
    /// For the rayon workers' few database calls (the fenced renames).
    runtime: tokio::runtime::Handle,
    /// Notified when a job's end stored a webhook delivery ([`super::webhooks`]).
    pub deliveries_due: Arc<Notify>,
}

impl Jobs {
    /// Starts the sink and, on a node that runs jobs, the dispatcher and the heartbeat; on a
    /// database many nodes share, the rescuer; re-queues jobs a crash left running.
    pub async fn start(
        db: Db,
        blobs: Blobs,
        workers: usize,
        progress_interval: Duration,
        queue: QueueSettings,
    ) -> anyhow::Result<Arc<Jobs>> {
        let threads = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
            .max(workers);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("cssm-worker-{i}"))
            .build()?;
        let (shas, files) = db.files_in_use().await?;
        // A store that cannot be reached now does not stop the node (`/readyz` says so until
        // it answers; the sweep waits for a later start); one that refuses the bucket does.
        let swept = match blobs.sweep(&shas, &files, !db.single_node()).await {
            Ok(s) => s,
            Err(e) if e.kind() == std::io::ErrorKind::NotConnected => {
                tracing::warn!(error = %e, blob_store = blobs.kind(), "the blob store cannot be reached; starting without the sweep");
                Default::default()
            }
            Err(e) => anyhow::bail!("the blob store cannot be used: {e}"),
        };
        if swept != Default::default() {
            tracing::warn!(
                ?swept,
                "removed files an interrupted write or delete left without rows"
            );
        }
        let (tx, rx) = mpsc::unbounded_channel();
        let jobs = Arc::new(Jobs {
            db,
            blobs,
            hub: Arc::new(Hub::default()),
            counters: Counters::default(),
            pool,
            workers: workers.max(1),
            progress_interval,
            notify: Arc::new(Notify::new()),
            running: Mutex::new(HashMap::new()),
            shutting_down: AtomicBool::new(false),
            dispatcher_alive: AtomicBool::new(false),
            tx,
            deliveries_due: Arc::new(Notify::new()),
            queue,
            runtime: tokio::runtime::Handle::current(),
        });
        let event = json!({"state": "queued", "reason": "server restarted; the job resumes from its last checkpoint"}).to_string();
        for (id, seq) in jobs.db.requeue_at_start(&jobs.queue.node, &event).await? {
            tracing::warn!(job = %id, "job was running when its node stopped; re-queued to resume from its checkpoint");
            jobs.publish(&id, seq, "state", &event);
        }
        tokio::spawn(Jobs::sink(jobs.clone(), rx));
        // Present (and listening) before the first claim and the first follower.
        jobs.db
            .listen(&jobs.queue.node, jobs.channels(), jobs.hear())
            .await?;
        if jobs.queue.runs_jobs {
            tokio::spawn(Jobs::dispatch(jobs.clone()));
            tokio::spawn(Jobs::heartbeat(jobs.clone()));
        }
        if !jobs.db.single_node() {
            tokio::spawn(Jobs::rescuer(jobs.clone()));
        }
        Ok(jobs)
    }

    /// What this node's listener listens for: queued jobs where it runs jobs, stored
    /// events where it serves event streams.
    fn channels(&self) -> Channels {
        Channels {
            queued: self.queue.runs_jobs,
            events: self.queue.serves_api,
        }
    }

    /// What the listener's notifications do: a queued job wakes the dispatcher, another
    /// node's event reaches this node's followers through the relay (read from the table),
    /// and after a reconnection both look again.
    fn hear(&self) -> Hear {
        let wake = self.notify.clone();
        let relay = Relay::new(self.db.clone(), self.hub.clone());
        Arc::new(move |heard: Heard<'_>| match heard {
            Heard::Queued => wake.notify_one(),
            Heard::Event { job, seq } => relay.heard(job, seq),
            Heard::Reconnected => {
                wake.notify_one();
                relay.reconnected();
            }
        })
    }

    fn publish(&self, job_id: &str, seq: i64, kind: &str, data: &str) {
        self.hub.publish(
            job_id,
            JobEvent {
                seq,
                kind: kind.to_string(),
                data: data.to_string(),
            },
        );
    }

    /// The attempt lost its lease (a heartbeat or one of its writes matched no row): it
    /// stops at its next check, and nothing more of it is written.
    fn lose(&self, c: &Control, what: &str) {
        if !c.lost.swap(true, Ordering::SeqCst) {
            self.counters.leases_lost.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(job = %c.fence.job, attempt = c.fence.attempt, what, "the attempt lost its lease; it stops and its result is discarded");
        }
        c.cancel.store(true, Ordering::SeqCst);
    }

    /// Stores an event of a running attempt (fenced), then wakes the job's followers.
    async fn emit_attempt(&self, c: &Control, kind: &str, data: Value) {
        if c.lost.load(Ordering::SeqCst) {
            return;
        }
        let data = data.to_string();
        match self.db.append_attempt_event(&c.fence, kind, &data).await {
            Ok(Some(seq)) => self.publish(&c.fence.job, seq, kind, &data),
            Ok(None) => self.lose(c, kind),
            Err(e) => tracing::error!(job = %c.fence.job, error = %e, "cannot store event"),
        }
    }

    /// Extends the leases of the jobs this node runs, every `--heartbeat-seconds`; a lease
    /// found lost stops its attempt, and a cancel asked on another node reaches it here.
    async fn heartbeat(self: Arc<Jobs>) {
        let mut tick = tokio::time::interval(self.queue.heartbeat);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tick.tick().await;
            let controls: Vec<Arc<Control>> = self
                .running
                .lock()
                .expect("running lock")
                .values()
                .cloned()
                .collect();
            for c in controls {
                if c.lost.load(Ordering::SeqCst) {
                    continue;
                }
                let lease_ms = self.queue.lease.as_millis() as i64;
                match self.db.heartbeat(&c.fence, lease_ms).await {
                    Ok(Some(cancel)) => {
                        if cancel {
                            c.cancel.store(true, Ordering::SeqCst);
                        }
                    }
                    Ok(None) if c.ending.load(Ordering::SeqCst) => {}
                    Ok(None) => self.lose(&c, "heartbeat"),
                    Err(e) => {
                        self.counters
                            .heartbeat_failures
                            .fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(job = %c.fence.job, error = %e, "heartbeat failed");
                    }
                }
            }
        }
    }

    /// Every half lease: jobs whose lease ended, or whose node is gone, go back to the
    /// queue (any node may do it, at once: one statement picks them).
    async fn rescuer(self: Arc<Jobs>) {
        let every = (self.queue.lease / 2).max(Duration::from_millis(100));
        let event = json!({"state": "queued", "reason": "its worker stopped holding it (lease ended); the job resumes from its last checkpoint"}).to_string();
        loop {
            tokio::time::sleep(every).await;
            match self.db.rescue_expired(&event).await {
                Ok(rescued) => {
                    for (id, seq) in &rescued {
                        self.counters.lease_rescues.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(job = %id, "lease ended; the job is back in the queue");
                        self.publish(id, *seq, "state", &event);
                    }
                    if !rescued.is_empty() {
                        self.notify.notify_one();
                    }
                }
                Err(e) => tracing::warn!(error = %e, "the rescuer cannot reach the database"),
            }
        }
    }

    /// Whether the data folder and the blob store take a small write now (for `/readyz`).
    pub async fn storage_writable(&self) -> bool {
        match self.blobs.probe().await {
            Ok(()) => true,
            Err(e) => {
                tracing::warn!(error = %e, blob_store = self.blobs.kind(), "the data folder or the blob store cannot be written");
                false
            }
        }
    }

    /// Whether the dispatcher runs (always true on a node that runs no jobs).
    pub fn is_alive(&self) -> bool {
        !self.queue.runs_jobs || self.dispatcher_alive.load(Ordering::Relaxed)
    }

    pub fn running_count(&self) -> usize {
        self.running.lock().expect("running lock").len()
    }

    /// Wakes the dispatcher (a job was queued).
    pub fn poke(&self) {
        self.notify.notify_one();
    }

    /// Cancels a job: a queued one at once, a running one at its next check (≤ 1024 steps).
    /// Returns the state the job is in afterwards, or `None` if it was already finished.
    pub async fn cancel(&self, job: &JobRow) -> Result<Option<&'static str>, sqlx::Error> {
        // State and terminal event in one transaction: a crash between the two would leave
        // a cancelled job whose stream never ends.
        let data = json!({"state": "cancelled"}).to_string();
        if let Some(seq) = self
            .db
            .finish_job(&job.id, "queued", "cancelled", None, None, &[], &data)
            .await?
        {
            self.deliveries_due.notify_one();
            self.hub.publish(
                &job.id,
                JobEvent {
                    seq,
                    kind: "state".into(),
                    data,
                },
            );
            return Ok(Some("cancelled"));
        }
        if job.state == "running"
            || self
                .running
                .lock()
                .expect("running lock")
                .contains_key(&job.id)
        {
            self.db.request_cancel(&job.id).await?;
            if let Some(c) = self.running.lock().expect("running lock").get(&job.id) {
                c.cancel.store(true, Ordering::Relaxed);
            }
            return Ok(Some("running"));
        }
        Ok(None)
    }

    /// Graceful shutdown: no new jobs start, running ones stop at their next check and go
    /// back to the queue (their checkpoints make the restart resume). Waits up to `grace`.
    pub async fn shutdown(&self, grace: Duration) {
        self.shutting_down.store(true, Ordering::SeqCst);
        for c in self.running.lock().expect("running lock").values() {
            c.cancel.store(true, Ordering::SeqCst);
        }
        self.notify.notify_one();
        let deadline = Instant::now() + grace;
        while self.running_count() > 0 && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    async fn dispatch(self: Arc<Jobs>) {
        self.dispatcher_alive.store(true, Ordering::Relaxed);
        loop {
            if self.shutting_down.load(Ordering::SeqCst) {
                break;
            }
            while self.running_count() < self.workers && !self.shutting_down.load(Ordering::SeqCst)
            {
                let lease_ms = self.queue.lease.as_millis() as i64;
                match self.db.claim_next(&self.queue.node, lease_ms).await {
                    Ok(Some(job)) => self.launch(job).await,
                    Ok(None) => break,
                    Err(e) => {
                        tracing::error!(error = %e, "cannot claim a job");
                        break;
                    }
                }
            }
            // Woken by a new job or a finished one; the timeout is only a safety net.
            let _ = tokio::time::timeout(Duration::from_secs(2), self.notify.notified()).await;
        }
        self.dispatcher_alive.store(false, Ordering::Relaxed);
    }

    async fn launch(self: &Arc<Jobs>, job: JobRow) {
        let control = Arc::new(Control {
            cancel: AtomicBool::new(job.cancel_requested != 0),
            fence: Fence {
                job: job.id.clone(),
                attempt: job.attempts,
                node: self.queue.node.clone(),
            },
            lost: AtomicBool::new(false),
            ending: AtomicBool::new(false),
        });
        self.running
            .lock()
            .expect("running lock")
            .insert(job.id.clone(), control.clone());
        self.emit_attempt(
            &control,
            "state",
            json!({"state": "running", "attempt": job.attempts}),
        )
        .await;
        tracing::info!(job = %job.id, attempt = job.attempts, "job started");
        let cloud = self.db.cloud(&job.cloud_id).await.ok().flatten();
        // What is already listed, so that a resumed job lists the snapshots a crash left
        // without rows (see `run`).
        let listed: HashSet<String> = self
            .db
            .artifacts(&job.id)
            .await
            .map(|rows| rows.into_iter().map(|a| a.name).collect())
            .unwrap_or_default();
        let me = self.clone();
        self.pool.spawn(move || {
            let tx = me.tx.clone();
            let msg = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| me.run(&job, cloud, &listed, &control, &tx))) {
                Ok(m) => m,
                Err(_) => Msg::Failed(json!({"type": super::problem_types::uri("internal"), "title": "Internal error", "status": 500, "detail": "the engine panicked; this is a bug"})),
            };
            // Whatever an attempt that lost its lease made of the job is not its result.
            let msg = if control.lost.load(Ordering::SeqCst) { Msg::Lost } else { msg };
            let _ = tx.send((control, msg));
        });
    }

    /// The body of a job, on a rayon thread.
    fn run(
        &self,
        job: &JobRow,
        cloud: Option<CloudRow>,
        listed: &HashSet<String>,
        control: &Arc<Control>,
        tx: &mpsc::UnboundedSender<(Arc<Control>, Msg)>,
    ) -> Msg {
        let send = |m: Msg| {
            let _ = tx.send((control.clone(), m));
        };
        // A failed job's `error` is a problem document: 422 when the job's input or
        // parameters were at fault, 500 when the server was.
        let fail = |kind: &str, detail: String| {
            let status = match kind {
                "internal" | "storage" => 500,
                "insufficient-storage" => 507,
                "storage-unavailable" => 503,
                _ => 422,
            };
            Msg::Failed(json!({
                "type": super::problem_types::uri(kind),
                "title": "Job failed",
                "status": status,
                "detail": detail,
            }))
        };
        let params: Params = match serde_json::from_str(&job.params) {
            Ok(p) => p,
            Err(e) => return fail("internal", format!("stored parameters unreadable: {e}")),
        };
        // A write of ours that failed: its kind names the fault (507 / 503 / 500).
        let storage_kind = |e: &std::io::Error| match StorageFault::of_io(e) {
            Some(f) => f.kind_and_status().0,
            None => "storage",
        };
        if let Err(e) = self.blobs.prepare_job_blocking(&job.id) {
            return fail(
                storage_kind(&e),
                format!("cannot create the job folder: {e}"),
            );
        }
        let cloud = match cloud {
            Some(c) => c,
            None => {
                return fail(
                    "cloud-missing",
                    format!("cloud {} no longer exists", job.cloud_id),
                )
            }
        };
        let bytes = match self.read_cloud_waiting(&cloud, control) {
            Ok(b) => b,
            Err(CloudRead::Stopped) => return self.stopped(control),
            // A remote store that cannot be reached is the server's fault, not the cloud's.
            Err(CloudRead::Unreachable(e)) => {
                return fail(
                    "storage-unavailable",
                    format!(
                        "cannot read the cloud: the blob store did not answer for {} s: {e}",
                        STORE_OUTAGE_WAIT.as_secs()
                    ),
                )
            }
            Err(CloudRead::Unreadable(e)) => return fail("unreadable-cloud", e.to_string()),
        };
        let (points, surface) = match cloud_points(&bytes, &cloud) {
            Ok(p) => p,
            Err(e) => return fail("unreadable-cloud", e),
        };
        drop(bytes); // the file's bytes are not kept beside the points
        let checkpoint_key = job_key(&job.id, "checkpoint.bin");
        let start = match read_checkpoint(&self.blobs, &checkpoint_key, params.frequency) {
            Some(ck) => {
                send(Msg::Resumed(ck.epoch));
                // Snapshots up to the checkpoint are not made again: list those a crash
                // left in the blob store (each written whole) without their rows.
                for epoch in 1..=ck.epoch {
                    let name = format!("snapshots/{epoch}.glb");
                    if listed.contains(&name) {
                        continue;
                    }
                    let key = job_key(&job.id, &name);
                    if let Ok(bytes) = self.blobs.read_blocking(&key) {
                        send(Msg::Snapshot {
                            epoch,
                            artifact: ArtifactRow {
                                path: self.blobs.location(&key),
                                name,
                                sha256: super::store::sha256_hex(&bytes),
                                bytes: bytes.len() as i64,
                                content_type: "model/gltf-binary".into(),
                            },
                        });
                    }
                }
                Start::Resume(ck)
            }
            None => match &job.init_job_id {
                Some(init) => match read_weights(&self.blobs, &job_key(init, "weights.bin")) {
                    Some(w) => Start::Weights(w),
                    None => {
                        return fail(
                            "init-missing",
                            format!("the weights of job {init} are gone"),
                        )
                    }
                },
                None => Start::Sphere,
            },
        };

        let began = Instant::now();
        let mut snapshot_err = None;
        // A snapshot that could not be stored: the job stops and fails (see the module doc).
        let mut snapshot_io_err: Option<std::io::Error> = None;
        // Built once for the snapshots' triangles and sphere map.
        let dome = crate::engine::dome::Dome::new(params.frequency);
        let mut last_refine = Instant::now();
        let result = crate::engine::reconstruct(
            &points,
            &params,
            start,
            &control.cancel,
            self.progress_interval,
            &mut |ev| match ev {
                Event::Progress(p) => {
                    let eta = if p.fraction > 0.0 {
                        p.elapsed_s / p.fraction * (1.0 - p.fraction)
                    } else {
                        f64::NAN
                    };
                    send(Msg::Progress(json!({
                        "stage": "training", "epoch": p.epoch, "epochs": p.epochs, "fraction": p.fraction,
                        "alpha": p.alpha, "sigma": p.sigma, "mean_winner_distance": p.mean_winner_distance,
                        "elapsed_s": began.elapsed().as_secs_f64(), "eta_s": if eta.is_finite() { json!(eta) } else { Value::Null },
                    })))
                }
                Event::Refine {
                    iteration,
                    iterations,
                } => {
                    // At most one event per progress interval, and always the last one.
                    if iteration == iterations || last_refine.elapsed() >= self.progress_interval {
                        last_refine = Instant::now();
                        send(Msg::Refine {
                            iteration,
                            iterations,
                            elapsed_s: began.elapsed().as_secs_f64(),
                        });
                    }
                }
                Event::Stage(s) => send(Msg::Stage(match s {
                    crate::engine::reconstruct::Stage::Wrapping => "wrapping",
                    crate::engine::reconstruct::Stage::Training => "training",
                    crate::engine::reconstruct::Stage::Refining => "refining",
                    crate::engine::reconstruct::Stage::Remeshing => "remeshing",
                    crate::engine::reconstruct::Stage::Measuring => "measuring",
                })),
                Event::Snapshot { epoch, weights } => {
                    if snapshot_io_err.is_some() {
                        return;
                    }
                    let mesh = report::snapshot_mesh(&dome, &weights, json!({"epoch": epoch}));
                    match write::glb_bytes(&mesh) {
                        Err(e) => snapshot_err = Some(e.to_string()),
                        Ok(b) => match self
                            .stage(
                                &job.id,
                                &format!("snapshots/{epoch}.glb"),
                                "model/gltf-binary",
                                &b,
                            )
                            .and_then(|(staged, artifact)| {
                                Ok(self.place(control, vec![staged])?.then_some(artifact))
                            }) {
                            Ok(Some(artifact)) => send(Msg::Snapshot { epoch, artifact }),
                            // No longer this attempt's job, or stopped: it stops anyway.
                            Ok(None) => control.cancel.store(true, Ordering::SeqCst),
                            Err(e) => {
                                tracing::warn!(job = %job.id, error = %e, "cannot write a snapshot; the job stops");
                                snapshot_io_err = Some(e);
                                control.cancel.store(true, Ordering::SeqCst);
                            }
                        },
                    }
                }
                Event::Checkpoint(ck) => {
                    if let Err(e) = self
                        .blobs
                        .write_blocking(&checkpoint_key, &encode_checkpoint(ck))
                    {
                        tracing::warn!(job = %job.id, error = %e, "cannot write checkpoint");
                    }
                }
            },
        );
        if let Some(e) = snapshot_io_err {
            return fail(storage_kind(&e), format!("cannot write a snapshot: {e}"));
        }
        match result {
            Ok(rec) => {
                self.counters.points_processed.fetch_add(
                    points.len() as u64 * params.train.epochs as u64,
                    Ordering::Relaxed,
                );
                let surface_fit = surface.as_ref().map(|m| {
                    crate::engine::measure::surface_fit(
                        &rec.mesh.positions,
                        &rec.dome.triangles,
                        (&m.points, &m.triangles),
                        &points,
                    )
                });
                match self.write_artifacts(control, &params, job, &cloud, &rec, surface_fit) {
                    Ok(None) => self.stopped(control),
                    Ok(Some(artifacts)) => {
                        let mut summary = report::mesh_extras(&rec)["summary"].clone();
                        summary["timing"] = json!(rec.timing);
                        if let Some(f) = surface_fit {
                            summary["input_surface"] = json!(f);
                        }
                        if let Some(e) = snapshot_err {
                            summary["snapshot_error"] = json!(e);
                        }
                        Msg::Succeeded { artifacts, summary }
                    }
                    Err(e) => {
                        // Nothing of a failed job's results stays (none of them has a row).
                        for name in ARTIFACT_FILES
                            .iter()
                            .chain(["weights.bin", "dome.glb"].iter())
                        {
                            self.blobs.remove_blocking(&job_key(&job.id, name));
                        }
                        let kind = match e.downcast_ref::<std::io::Error>() {
                            Some(io) => storage_kind(io),
                            None => "storage",
                        };
                        fail(kind, format!("cannot write the results: {e}"))
                    }
                }
            }
            Err(ReconstructError::Train(TrainError::Cancelled))
                if self.shutting_down.load(Ordering::SeqCst) =>
            {
                Msg::Interrupted
            }
            Err(ReconstructError::Train(TrainError::Cancelled)) => Msg::Cancelled,
            Err(e) => fail("invalid-job", e.to_string()),
        }
    }

    /// The cloud's bytes. While a remote blob store cannot be reached the attempt waits and
    /// tries again (1 s, doubling to 30 s, for [`STORE_OUTAGE_WAIT`]), holding its lease: an
    /// outage of the store does not fail the jobs that were accepted before it. A cancel, a
    /// shutdown or a lost lease ends the wait.
    fn read_cloud_waiting(
        &self,
        cloud: &CloudRow,
        control: &Control,
    ) -> Result<Vec<u8>, CloudRead> {
        let key = cloud_key(&cloud.sha256);
        let give_up = Instant::now() + STORE_OUTAGE_WAIT;
        let mut backoff = Duration::from_secs(1);
        loop {
            let e = match self.blobs.read_blocking(&key) {
                Ok(b) => return Ok(b),
                Err(e) if e.kind() != std::io::ErrorKind::NotConnected => {
                    return Err(CloudRead::Unreadable(e))
                }
                Err(e) => e,
            };
            let now = Instant::now();
            if now >= give_up {
                return Err(CloudRead::Unreachable(e));
            }
            let wait = backoff.min(give_up - now);
            tracing::warn!(job = %control.fence.job, error = %e, retry_in_s = wait.as_secs_f64(), "the blob store does not answer; the job waits for its cloud");
            let until = Instant::now() + wait;
            while Instant::now() < until {
                if control.cancel.load(Ordering::SeqCst) || control.lost.load(Ordering::SeqCst) {
                    return Err(CloudRead::Stopped);
                }
                std::thread::sleep(
                    Duration::from_millis(100).min(until.saturating_duration_since(Instant::now())),
                );
            }
            backoff = (backoff * 2).min(Duration::from_secs(30));
        }
    }

    /// What a run that stopped before its end is: back to the queue (a shutdown), nothing
    /// (a lost lease), or cancelled.
    fn stopped(&self, control: &Control) -> Msg {
        if control.lost.load(Ordering::SeqCst) {
            Msg::Lost
        } else if self.shutting_down.load(Ordering::SeqCst) {
            Msg::Interrupted
        } else {
            Msg::Cancelled
        }
    }

    /// Stages an artifact's bytes for the blob store ([`Blobs::stage_blocking`]); its row
    /// once placed ([`Jobs::place`]).
    fn stage(
        &self,
        job_id: &str,
        name: &str,
        content_type: &str,
        bytes: &[u8],
    ) -> std::io::Result<(Staged, ArtifactRow)> {
        let key = job_key(job_id, name);
        let (staged, sha256) = self.blobs.stage_blocking(&key, bytes)?;
        let row = ArtifactRow {
            name: name.to_string(),
            path: self.blobs.location(&key),
            sha256,
            bytes: bytes.len() as i64,
            content_type: content_type.to_string(),
        };
        Ok((staged, row))
    }

    /// Puts staged blobs at their keys ([`Blobs::place`]: renames in the folder store, puts
    /// on S3) while the attempt's row is locked and still its own
    /// ([`Db::with_attempt_locked`]), so that an attempt that lost its lease never replaces
    /// the blobs of the attempt after it. On SQLite (one process holds the database, and no
    /// other attempt of a running job can begin while it runs) they are placed at once, as a
    /// single node always did. `Ok(false)`: nothing placed (the attempt lost the job, or was
    /// stopped while the database was away).
    fn place(&self, control: &Control, staged: Vec<Staged>) -> std::io::Result<bool> {
        if self.db.single_node() {
            return self
                .runtime
                .block_on(self.blobs.place(staged))
                .map(|()| true);
        }
        let mut slot = Some(staged);
        let mut backoff = Duration::from_millis(250);
        loop {
            let placed = self
                .runtime
                .block_on(self.db.with_attempt_locked(&control.fence, || {
                    let staged = slot.take().unwrap_or_default();
                    self.blobs.place(staged)
                }));
            match placed {
                Ok(Some(done)) => return done.map(|()| true),
                Ok(None) => {
                    self.lose(control, "artifact files");
                    return Ok(false);
                }
                Err(e) => {
                    if control.cancel.load(Ordering::SeqCst) {
                        return Ok(false);
                    }
                    tracing::warn!(job = %control.fence.job, error = %e, retry_in_s = backoff.as_secs_f64(), "cannot lock the job to place its files; retrying");
                    std::thread::sleep(backoff);
                    backoff = (backoff * 2).min(Duration::from_secs(5));
                }
            }
        }
    }

    /// Writes the final artifacts and `weights.bin` (staged, then placed together, see
    /// [`Jobs::place`]) and returns their rows, in [`ARTIFACT_FILES`] order; `None` when the
    /// attempt no longer holds the job.
    #[allow(clippy::too_many_arguments)]
    fn write_artifacts(
        &self,
        control: &Control,
        params: &Params,
        job: &JobRow,
        cloud: &CloudRow,
        rec: &crate::engine::Reconstruction,
        surface_fit: Option<crate::engine::measure::SurfaceFit>,
    ) -> anyhow::Result<Option<Vec<ArtifactRow>>> {
        let extras = report::mesh_extras(rec);
        let mesh = report::export_mesh(rec, extras.clone());
        let mut glb = Vec::new();
        write::write_glb(&mesh, &mut glb)?;
        let mut ply = Vec::new();
        write::write_ply(&mesh, &mut ply)?;
        let mut obj = Vec::new();
        write::write_obj(&mesh, &mut obj)?;
        // A remeshed job keeps its trained dome beside the mesh (vertex i is neuron i).
        let dome = match rec.remesh {
            Some(_) => Some(write::glb_bytes(&report::export_dome(rec, extras))?),
            None => None,
        };
        let bbox: serde_json::Value = serde_json::from_str(&cloud.bbox).unwrap_or_default();
        let corner =
            |k: &str| -> [f64; 3] { serde_json::from_value(bbox[k].clone()).unwrap_or([0.0; 3]) };
        let input = report::InputInfo {
            name: format!("cloud {} (sha256 {})", cloud.id, cloud.sha256),
            format: cloud.format.clone(),
            points: cloud.points as usize,
            bbox_min: corner("min"),
            bbox_max: corner("max"),
            mesh: cloud
                .mesh
                .as_deref()
                .and_then(|m| serde_json::from_str(m).ok()),
            surface_fit,
        };
        let report_json = serde_json::to_vec_pretty(&report::report_json(&input, rec))?;
        let svg = report::report_svg(
            &format!(
                "job {} — {:?}, f = {}",
                job.id, params.train.method, params.frequency
            ),
            rec,
        );
        let (weights, _) = self.stage(
            &job.id,
            "weights.bin",
            "application/octet-stream",
            &encode_points(&rec.vertices),
        )?;
        let mut staged = vec![weights];
        let mut rows = Vec::new();
        for (name, content_type, bytes) in [
            ("mesh.glb", "model/gltf-binary", &glb[..]),
            ("mesh.ply", "application/x-ply", &ply[..]),
            ("mesh.obj", "model/obj", &obj[..]),
            ("report.json", "application/json", &report_json[..]),
            ("report.svg", "image/svg+xml", svg.as_bytes()),
        ]
        .into_iter()
        .chain(
            dome.as_deref()
                .map(|b| ("dome.glb", "model/gltf-binary", b)),
        ) {
            let (s, row) = self.stage(&job.id, name, content_type, bytes)?;
            staged.push(s);
            rows.push(row);
        }
        Ok(self.place(control, staged)?.then_some(rows))
    }

    /// Turns worker messages into database rows and events, in order; each write fenced by
    /// its attempt (one that matches nothing stops the attempt, see [`Jobs::lose`]).
    async fn sink(self: Arc<Jobs>, mut rx: mpsc::UnboundedReceiver<(Arc<Control>, Msg)>) {
        let mut last_progress: HashMap<String, Value> = HashMap::new();
        while let Some((c, msg)) = rx.recv().await {
            let id = c.fence.job.clone();
            let terminal = matches!(
                msg,
                Msg::Succeeded { .. }
                    | Msg::Failed(_)
                    | Msg::Cancelled
                    | Msg::Interrupted
                    | Msg::Lost
            );
            if terminal {
                last_progress.remove(&id);
                c.ending.store(true, Ordering::SeqCst);
            }
            if c.lost.load(Ordering::SeqCst) && !terminal {
                continue;
            }
            match msg {
                Msg::Progress(_) | Msg::Stage(_) | Msg::Refine { .. } => {
                    let mut p = last_progress.get(&id).cloned().unwrap_or_else(|| json!({}));
                    match msg {
                        Msg::Progress(new) => p = new,
                        Msg::Stage(s) => p["stage"] = json!(s),
                        Msg::Refine {
                            iteration,
                            iterations,
                            elapsed_s,
                        } => {
                            p["stage"] = json!("refining");
                            p["refine"] = json!({"iteration": iteration, "iterations": iterations});
                            p["elapsed_s"] = json!(elapsed_s);
                        }
                        _ => unreachable!(),
                    }
                    if let Ok(false) = self.db.set_progress(&c.fence, &p.to_string()).await {
                        self.lose(&c, "progress");
                        continue;
                    }
                    self.emit_attempt(&c, "progress", p.clone()).await;
                    last_progress.insert(id, p);
                }
                Msg::Resumed(epoch) => {
                    if let Ok(false) = self.db.set_resumed(&c.fence, epoch as i64).await {
                        self.lose(&c, "resumed");
                        continue;
                    }
                    self.emit_attempt(&c, "resumed", json!({"epoch": epoch}))
                        .await;
                }
                Msg::Snapshot { epoch, artifact } => {
                    match self.db.insert_attempt_artifact(&c.fence, &artifact).await {
                        Ok(true) => self.emit_attempt(&c, "snapshot", json!({"epoch": epoch, "url": format!("/v1/jobs/{id}/snapshots/{epoch}.glb")})).await,
                        Ok(false) => self.lose(&c, "snapshot"),
                        Err(_) => {}
                    }
                }
                Msg::Succeeded { artifacts, summary } => {
                    let me = self.clone();
                    tokio::spawn(async move {
                        me.finish(&c, "succeeded", None, Some(summary), artifacts)
                            .await
                    });
                }
                Msg::Failed(problem) => {
                    let me = self.clone();
                    tokio::spawn(async move {
                        me.finish(&c, "failed", Some(problem), None, vec![]).await
                    });
                }
                Msg::Cancelled => {
                    let me = self.clone();
                    tokio::spawn(
                        async move { me.finish(&c, "cancelled", None, None, vec![]).await },
                    );
                }
                Msg::Interrupted => {
                    let event = json!({"state": "queued", "reason": "server shutting down; the job resumes from its last checkpoint"}).to_string();
                    match self.db.hand_back(&c.fence, &event).await {
                        Ok(Some(seq)) => self.publish(&id, seq, "state", &event),
                        Ok(None) => self.lose(&c, "hand back"),
                        Err(e) => {
                            tracing::error!(job = %id, error = %e, "cannot hand the job back; its lease ends it")
                        }
                    }
                    self.release(&id);
                }
                Msg::Lost => {
                    tracing::warn!(job = %id, attempt = c.fence.attempt, "discarded the result of an attempt that lost its lease");
                    self.release(&id);
                }
            }
        }
    }

    /// Records the end of a job (its artifacts, state and terminal event, in one
    /// transaction), retrying while the database cannot be written; then frees its worker.
    async fn finish(
        &self,
        c: &Control,
        state: &str,
        error: Option<Value>,
        result: Option<Value>,
        artifacts: Vec<ArtifactRow>,
    ) {
        let mut data = json!({"state": state});
        if let Some(r) = &result {
            data["result"] = r.clone();
        }
        if let Some(e) = &error {
            data["error"] = e.clone();
        }
        let (error, result, data) = (
            error.map(|e| e.to_string()),
            result.map(|r| r.to_string()),
            data.to_string(),
        );
        let id = c.fence.job.as_str();
        let mut backoff = Duration::from_millis(250);
        loop {
            match self
                .db
                .finish_attempt(
                    &c.fence,
                    state,
                    error.as_deref(),
                    result.as_deref(),
                    &artifacts,
                    &data,
                )
                .await
            {
                Ok(Some(seq)) => {
                    self.deliveries_due.notify_one();
                    self.hub.publish(
                        id,
                        JobEvent {
                            seq,
                            kind: "state".into(),
                            data,
                        },
                    );
                    // The checkpoint has served its purpose once the end is recorded.
                    let _ = self.blobs.delete(&job_key(id, "checkpoint.bin")).await;
                    if let Ok(Some(job)) = self.db.job(id).await {
                        self.record_duration(&job);
                    }
                    tracing::info!(job = %id, state, "job finished");
                    break;
                }
                Ok(None) => {
                    // Cancelled meanwhile, or rescued and run by another attempt: not ours.
                    self.lose(c, "end");
                    break;
                }
                Err(e) => {
                    tracing::error!(job = %id, error = %e, retry_in_s = backoff.as_secs_f64(), "cannot record the end of a job; retrying");
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(Duration::from_secs(5));
                }
            }
        }
        self.release(id);
    }

    fn release(&self, id: &str) {
        self.running.lock().expect("running lock").remove(id);
        self.notify.notify_one();
    }

    fn record_duration(&self, job: &JobRow) {
        let parse = |s: &Option<String>| {
            s.as_deref().and_then(|t| {
                time::OffsetDateTime::parse(t, &time::format_description::well_known::Rfc3339).ok()
            })
        };
        if let (Some(a), Some(b)) = (parse(&job.started_at), parse(&job.finished_at)) {
            let secs = (b - a).as_seconds_f64().max(0.0);
            self.counters.jobs_finished.fetch_add(1, Ordering::Relaxed);
            self.counters
                .duration_ms_sum
                .fetch_add((secs * 1000.0) as u64, Ordering::Relaxed);
            for (i, &ub) in DURATION_BUCKETS.iter().enumerate() {
                if secs <= ub {
                    self.counters.duration_buckets[i].fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }
}

/// The files every succeeded job has, besides its snapshots and `weights.bin`.
/// How long a job waits for an unreachable blob store to give it its cloud before it fails
/// with `503 storage-unavailable` (see [`Jobs::read_cloud_waiting`]).
pub const STORE_OUTAGE_WAIT: Duration = Duration::from_secs(600);

/// Why [`Jobs::read_cloud_waiting`] has no bytes.
enum CloudRead {
    /// The store did not answer for [`STORE_OUTAGE_WAIT`].
    Unreachable(std::io::Error),
    /// The store answered: the object is missing or cannot be read.
    Unreadable(std::io::Error),
    /// Cancelled, shutting down, or the lease was lost while waiting.
    Stopped,
}

const ARTIFACT_FILES: [&str; 5] = [
    "mesh.glb",
    "mesh.ply",
    "mesh.obj",
    "report.json",
    "report.svg",
];

// ---- binary blobs of points and checkpoints (little-endian f64) ----

const CHECKPOINT_MAGIC: &[u8; 8] = b"CSSMCK01";

pub fn encode_points(points: &[DVec3]) -> Vec<u8> {
    let mut out = Vec::with_capacity(8 + points.len() * 24);
    out.extend_from_slice(&(points.len() as u64).to_le_bytes());
    for p in points {
        for c in p.to_array() {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    out
}

pub fn decode_points(bytes: &[u8]) -> Option<(Vec<DVec3>, &[u8])> {
    let n = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?) as usize;
    let body = bytes.get(8..8 + n.checked_mul(24)?)?;
    let pts = body
        .chunks_exact(24)
        .map(|c| {
            let f = |i: usize| f64::from_le_bytes(c[i..i + 8].try_into().expect("8 bytes"));
            DVec3::new(f(0), f(8), f(16))
        })
        .collect();
    Some((pts, &bytes[8 + n * 24..]))
}

fn read_weights(blobs: &Blobs, key: &str) -> Option<Vec<DVec3>> {
    decode_points(&blobs.read_blocking(key).ok()?).map(|(p, _)| p)
}

pub fn encode_checkpoint(ck: &Checkpoint) -> Vec<u8> {
    let mut out = CHECKPOINT_MAGIC.to_vec();
    out.extend_from_slice(&ck.epoch.to_le_bytes());
    out.extend_from_slice(&encode_points(&ck.weights));
    for m in &ck.log_m {
        out.extend_from_slice(&m.to_le_bytes());
    }
    out
}

pub fn decode_checkpoint(bytes: &[u8]) -> Option<Checkpoint> {
    let rest = bytes.strip_prefix(CHECKPOINT_MAGIC)?;
    let epoch = u32::from_le_bytes(rest.get(..4)?.try_into().ok()?);
    let (weights, rest) = decode_points(&rest[4..])?;
    if rest.len() != weights.len() * 8 {
        return None;
    }
    let log_m = rest
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    Some(Checkpoint {
        epoch,
        weights,
        log_m,
    })
}

/// The job's checkpoint from the blob store (so any worker resumes any job), if it has one
/// of its dome's size.
fn read_checkpoint(blobs: &Blobs, key: &str, frequency: u32) -> Option<Checkpoint> {
    let ck = decode_checkpoint(&blobs.read_blocking(key).ok()?)?;
    (ck.weights.len() == crate::engine::dome::vertex_count(frequency)).then_some(ck)
}

/// The points a job trains on: a cloud's own, or for a mesh upload the samples it was
/// recorded with (the same count and seed give the same points), with the mesh itself.
fn cloud_points(
    bytes: &[u8],
    cloud: &CloudRow,
) -> Result<(Vec<glam::DVec3>, Option<read::MeshData>), String> {
    if cloud.source != "mesh" {
        return read::read_cloud(bytes, None)
            .map(|(c, _)| (c.points, None))
            .map_err(|e| e.to_string());
    }
    let m: serde_json::Value = cloud
        .mesh
        .as_deref()
        .and_then(|m| serde_json::from_str(m).ok())
        .ok_or("the mesh cloud has no sampling on record")?;
    let n = m["sample_points"]
        .as_u64()
        .ok_or("no sample_points on record")? as usize;
    let seed = m["seed"].as_u64().ok_or("no seed on record")?;
    let (surface, _) = read::read_surface(bytes, None).map_err(|e| e.to_string())?;
    crate::io::sample::training_points(surface, n, seed).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoints_round_trip_bit_exactly_and_reject_damage() {
        let ck = Checkpoint {
            epoch: 7,
            weights: vec![
                DVec3::new(1.0, -2.5, f64::MIN_POSITIVE),
                DVec3::new(0.1, 0.2, 0.3),
            ],
            log_m: vec![1e-9, 3.5],
        };
        let bytes = encode_checkpoint(&ck);
        assert_eq!(decode_checkpoint(&bytes), Some(ck));
        assert_eq!(decode_checkpoint(&bytes[..bytes.len() - 1]), None);
        assert_eq!(decode_checkpoint(b"nonsense"), None);
    }
}
