//! Faults the service must survive: a full disk, an unwritable data folder, and kill -9 at
//! any moment (during an upload, during a job, while artifacts are written). The real `cssm`
//! binary runs on a real socket with its data on a real file system; the disk fills for real
//! (a small tmpfs, or a file-size limit set on the server process with `prlimit`), the folder
//! really is read-only or gone, and the process really dies.
//!
//! After every fault the invariants are checked from outside and in the blob store: every
//! upload that got `201`/`200` is there with the same SHA-256, every job that got `202` reaches
//! a terminal state, every listed artifact is whole (size and hash as listed, each `.glb`
//! through the Khronos validator), and no file exists that no row names.
//!
//! Each test runs on SQLite + folder and PostgreSQL + folder; the kill -9 tests and those whose
//! fault hits the uploads' way through the data folder also on PostgreSQL + S3 (moto), where
//! the check lists and reads the bucket ([`common::blobs::BlobView`]). The tests of a job's
//! results on a full or read-only local disk do not apply there (each says why).

mod common;

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::blobs::BlobView;
use common::*;
use reqwest::{header, Client, StatusCode};
use serde_json::{json, Value};

// ---------------------------------------------------------------- helpers

async fn get_json(c: &Client, s: &Server, path: &str) -> (StatusCode, Value) {
    let r = c.get(s.url(path)).send().await.unwrap();
    let st = r.status();
    (st, r.json().await.unwrap_or(Value::Null))
}

async fn new_job(c: &Client, s: &Server, body: Value) -> (StatusCode, header::HeaderMap, Value) {
    let r = create_job(c, s, body).await;
    let (st, h) = (r.status(), r.headers().clone());
    (st, h, r.json().await.unwrap())
}

/// A tmpfs of `size` mounted at `at` (root only), unmounted on drop.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Result<Tmpfs, String> {
        std::fs::create_dir_all(at).unwrap();
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "cssm-test"])
            .arg(at)
            .output()
            .map_err(|e| e.to_string())?;
        if out.status.success() {
            Ok(Tmpfs(at.to_path_buf()))
        } else {
            Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// A read-only bind mount of `dir` over itself (root only), undone on drop.
struct ReadOnly(PathBuf);

impl ReadOnly {
    fn mount(dir: &Path) -> Result<ReadOnly, String> {
        let run = |args: &[&str]| -> Result<(), String> {
            let out = Command::new("mount")
                .args(args)
                .arg(dir)
                .arg(dir)
                .output()
                .map_err(|e| e.to_string())?;
            if out.status.success() {
                Ok(())
            } else {
                Err(String::from_utf8_lossy(&out.stderr).trim().to_string())
            }
        };
        run(&["--bind"])?;
        let ro = ReadOnly(dir.to_path_buf());
        run(&["-o", "remount,bind,ro"])?;
        Ok(ro)
    }
}

impl Drop for ReadOnly {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// Writes zeros to `path` until the file system is full; returns the error (ENOSPC).
fn fill(path: &Path) -> std::io::Error {
    let mut f = std::fs::File::create(path).unwrap();
    let chunk = vec![0u8; 4096];
    loop {
        if let Err(e) = f.write_all(&chunk).and_then(|_| f.sync_all()) {
            return e;
        }
    }
}

/// Sets the server process's file-size limit (`RLIMIT_FSIZE`, soft), keeping its hard limit:
/// a write past `bytes` fails with EFBIG. Any process may lower and raise its own child's
/// soft limit, so this works without privileges.
fn set_file_size_limit(pid: u32, bytes: u64) {
    let mut old = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: prlimit reads `new` and writes `old`, both valid for the call.
    let rc = unsafe {
        libc::prlimit(
            pid as libc::pid_t,
            libc::RLIMIT_FSIZE,
            std::ptr::null(),
            &mut old,
        )
    };
    assert_eq!(rc, 0, "prlimit (read): {}", std::io::Error::last_os_error());
    let new = libc::rlimit {
        rlim_cur: bytes.min(old.rlim_max),
        rlim_max: old.rlim_max,
    };
    let rc = unsafe {
        libc::prlimit(
            pid as libc::pid_t,
            libc::RLIMIT_FSIZE,
            &new,
            std::ptr::null_mut(),
        )
    };
    assert_eq!(rc, 0, "prlimit (set): {}", std::io::Error::last_os_error());
}

fn assert_storage_problem(st: StatusCode, h: &header::HeaderMap, body: &Value, want: StatusCode) {
    assert_problem(st, h, body, want);
    let kind = if want == StatusCode::INSUFFICIENT_STORAGE {
        "insufficient-storage"
    } else {
        "storage-unavailable"
    };
    assert_eq!(body["type"], format!("/problems/{kind}"), "{body}");
}

async fn readiness(c: &Client, s: &Server) -> (StatusCode, Value) {
    get_json(c, s, "/readyz").await
}

/// Panics unless the data folder holds its invariants (see `data_folder_problems`); returns
/// the `.glb` artifacts.
async fn assert_data_folder_consistent(data: &Path, after_start: bool) -> Vec<PathBuf> {
    let (problems, glbs) = data_folder_problems(data, after_start).await;
    assert!(
        problems.is_empty(),
        "data folder inconsistent: {problems:#?}"
    );
    glbs
}

/// Downloads every listed artifact of a job and checks it against its listing; returns the
/// downloaded `.glb` files (in `into`).
async fn fetch_artifacts(c: &Client, s: &Server, job: &Value, into: &Path) -> Vec<PathBuf> {
    let id = job["id"].as_str().unwrap();
    let mut glbs = Vec::new();
    for (name, a) in job["artifacts"].as_object().unwrap() {
        let r = c
            .get(s.url(a["url"].as_str().unwrap()))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{id}/{name}");
        let bytes = r.bytes().await.unwrap();
        assert_eq!(
            bytes.len() as u64,
            a["bytes"].as_u64().unwrap(),
            "{id}/{name}"
        );
        assert_eq!(
            sha_hex(&bytes),
            a["sha256"].as_str().unwrap(),
            "{id}/{name}"
        );
        if name.ends_with(".glb") {
            let p = into.join(format!("{id}-{}", name.replace('/', "-")));
            std::fs::write(&p, &bytes).unwrap();
            glbs.push(p);
        }
    }
    glbs
}

/// A job that takes milliseconds.
fn small_job(cloud: &str) -> Value {
    json!({"cloud_id": cloud, "frequency": 4, "epochs": 2, "refine_iterations": 1, "snapshot_every": 1})
}

// ---------------------------------------------------------------- a full disk

// Uploads stream to the data folder's `tmp/` whatever the blob store, so a full data disk
// answers 507 on S3 too: all three backends.
on_all_backends!(a_full_disk_answers_507_keeps_nothing_partial_and_recovers);
/// Fills the data folder's disk (a 16 MiB tmpfs) under a running server: uploads answer 507,
/// `/readyz` says not ready, nothing partial stays; once space returns, uploads and jobs work
/// again. Where mounting is not allowed, a file-size limit on the server process (EFBIG)
/// drives the same 507 path instead.
async fn a_full_disk_answers_507_keeps_nothing_partial_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let mnt = dir.path().join("mnt");
    let tmpfs = Tmpfs::mount(&mnt, "16m");
    let data = mnt.join("data");
    let s = Server::start(&data, &[]);
    let c = client();
    let (st, _, a) = upload_bytes(&c, &s, cloud_xyz(500, 1)).await;
    assert_eq!(st, StatusCode::CREATED, "{a}");
    let big = std::fs::read(IGEA).unwrap();

    let filler = mnt.join("filler");
    match &tmpfs {
        Ok(_) => {
            let e = fill(&filler);
            assert_eq!(e.raw_os_error(), Some(libc::ENOSPC), "{e}");
            let (st, body) = readiness(&c, &s).await;
            assert_eq!(st, StatusCode::SERVICE_UNAVAILABLE, "{body}");
            assert_eq!(body["storage"], false, "{body}");
            assert_eq!(body["database"], true, "{body}");
        }
        Err(why) => {
            eprintln!("tmpfs not available ({why}); filling with a file-size limit instead");
            set_file_size_limit(s.child.id(), 256 * 1024);
        }
    }
    for _ in 0..3 {
        let (st, h, body) = upload_bytes(&c, &s, big.clone()).await;
        assert_storage_problem(st, &h, &body, StatusCode::INSUFFICIENT_STORAGE);
    }
    assert_eq!(
        files_under(&data.join("tmp")),
        Vec::<PathBuf>::new(),
        "a failed upload left its temporary file"
    );
    let (st, _) = get_json(&c, &s, &format!("/v1/clouds/{}", a["id"].as_str().unwrap())).await;
    assert_eq!(st, StatusCode::OK, "the server still serves");

    // Space returns: the same upload succeeds, and a job on it runs to the end.
    match &tmpfs {
        Ok(_) => std::fs::remove_file(&filler).unwrap(),
        Err(_) => set_file_size_limit(s.child.id(), u64::MAX),
    }
    let (st, body) = readiness(&c, &s).await;
    assert_eq!(st, StatusCode::OK, "{body}");
    let (st, _, b) = upload_bytes(&c, &s, big).await;
    assert_eq!(st, StatusCode::CREATED, "{b}");
    assert_eq!(b["sha256"], sha_hex(&std::fs::read(IGEA).unwrap()));
    let (st, _, job) = new_job(&c, &s, small_job(a["id"].as_str().unwrap())).await;
    assert_eq!(st, StatusCode::ACCEPTED, "{job}");
    let j = wait_state(
        &c,
        &s,
        job["id"].as_str().unwrap(),
        &["succeeded", "failed"],
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let glbs = fetch_artifacts(&c, &s, &j, dir.path()).await;
    cssm::gltf_validator::assert_all_valid(&glbs);
    assert_data_folder_consistent(&data, false).await;
    drop(s);
}

// Not on S3: there a job's results are puts to the bucket, no local file the limit could stop
// (an unreachable store is tests/blob_store.rs's outage test).
on_both_backends!(a_job_whose_results_do_not_fit_fails_with_507_and_succeeds_once_space_returns);
/// A job whose results do not fit fails with a 507 problem, lists no artifact and leaves no
/// file behind; the same job succeeds once space returns. Likewise for a snapshot. The limit
/// is a file-size limit on the server process (EFBIG, the server ignores SIGXFSZ): smaller
/// than the job's mesh files, larger than anything the database writes.
async fn a_job_whose_results_do_not_fit_fails_with_507_and_succeeds_once_space_returns() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(800, 2)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    let cloud = cloud["id"].as_str().unwrap().to_string();
    // f = 64: 40 962 vertices, a mesh.glb of about 2.5 MB.
    let big = json!({"cloud_id": cloud, "frequency": 64, "epochs": 1, "refine_iterations": 1});
    let snapshots = json!({"cloud_id": cloud, "frequency": 64, "epochs": 2, "snapshot_every": 1, "refine_iterations": 1});
    set_file_size_limit(s.child.id(), 1024 * 1024);
    for body in [&big, &snapshots] {
        let (st, _, job) = new_job(&c, &s, body.clone()).await;
        assert_eq!(st, StatusCode::ACCEPTED, "{job}");
        let id = job["id"].as_str().unwrap();
        let j = wait_state(&c, &s, id, &["succeeded", "failed", "cancelled"]).await;
        assert_eq!(
            j["state"], "failed",
            "a job must not succeed without its artifacts: {j}"
        );
        assert_eq!(j["error"]["status"], 507, "{j}");
        assert_eq!(j["error"]["type"], "/problems/insufficient-storage", "{j}");
        assert_eq!(j["artifacts"], json!({}), "{j}");
        let events = read_events(&c, &s, id, None, usize::MAX).await;
        let last = events.last().unwrap();
        assert_eq!(
            (last.1.as_str(), &last.2["state"]),
            ("state", &json!("failed"))
        );
        assert_eq!(
            files_under(&dir.path().join("jobs").join(id)),
            Vec::<PathBuf>::new(),
            "a failed job keeps no file"
        );
    }
    set_file_size_limit(s.child.id(), u64::MAX);
    let (st, _, job) = new_job(&c, &s, snapshots).await;
    assert_eq!(st, StatusCode::ACCEPTED, "{job}");
    let j = wait_state(
        &c,
        &s,
        job["id"].as_str().unwrap(),
        &["succeeded", "failed"],
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert!(j["artifacts"]["snapshots/2.glb"].is_object(), "{j}");
    let glbs = fetch_artifacts(&c, &s, &j, dir.path()).await;
    cssm::gltf_validator::assert_all_valid(&glbs);
}

// ---------------------------------------------------------------- an unwritable folder

// Uploads pass through the data folder's `tmp/` whatever the blob store: all three backends.
on_all_backends!(an_unwritable_data_folder_answers_503_and_recovers);
/// The data folder's `tmp/` gone (always) and read-only (where bind mounts are allowed):
/// uploads answer 503 storage-unavailable, `/readyz` says not ready, and both recover.
async fn an_unwritable_data_folder_answers_503_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(dir.path(), &[]);
    let c = client();
    let tmp = dir.path().join("tmp");
    let moved = dir.path().join("tmp-away");

    // Missing: ENOENT.
    std::fs::rename(&tmp, &moved).unwrap();
    let (st, h, body) = upload_bytes(&c, &s, cloud_xyz(500, 3)).await;
    assert_storage_problem(st, &h, &body, StatusCode::SERVICE_UNAVAILABLE);
    let (st, body) = readiness(&c, &s).await;
    assert_eq!(st, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    assert_eq!(body["storage"], false, "{body}");
    std::fs::rename(&moved, &tmp).unwrap();
    let (st, body) = readiness(&c, &s).await;
    assert_eq!(st, StatusCode::OK, "{body}");
    let (st, _, a) = upload_bytes(&c, &s, cloud_xyz(500, 3)).await;
    assert_eq!(st, StatusCode::CREATED, "{a}");

    // Read-only: EROFS.
    match ReadOnly::mount(&tmp) {
        Ok(ro) => {
            let (st, h, body) = upload_bytes(&c, &s, cloud_xyz(500, 4)).await;
            assert_storage_problem(st, &h, &body, StatusCode::SERVICE_UNAVAILABLE);
            let (st, body) = readiness(&c, &s).await;
            assert_eq!(st, StatusCode::SERVICE_UNAVAILABLE, "{body}");
            drop(ro);
            let (st, _, b) = upload_bytes(&c, &s, cloud_xyz(500, 4)).await;
            assert_eq!(st, StatusCode::CREATED, "{b}");
        }
        Err(why) => eprintln!(
            "read-only bind mount not available ({why}); the missing-folder case above covered 503"
        ),
    }
    let (st, body) = readiness(&c, &s).await;
    assert_eq!(st, StatusCode::OK, "{body}");
    drop(s);
}

// Not on S3: a job there writes nothing to the data folder (no job folder, its blobs are puts
// to the bucket), so it does not fail; uploads' 503 is the test above's.
on_both_backends!(a_read_only_data_folder_answers_503_fails_jobs_with_503_and_recovers);
/// The whole data folder read-only (a read-only bind mount over it, where mounts are
/// allowed): uploads answer 503, `/readyz` says not ready, a job (the database still takes
/// writes through its open files) fails with a 503 problem as it cannot make its folder;
/// once writable again, the same job succeeds.
async fn a_read_only_data_folder_answers_503_fails_jobs_with_503_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let s = Server::start(&data, &[]);
    let c = client();
    let (st, _, a) = upload_bytes(&c, &s, cloud_xyz(500, 5)).await;
    assert_eq!(st, StatusCode::CREATED, "{a}");
    let id = a["id"].as_str().unwrap();
    let ro = match ReadOnly::mount(&data) {
        Ok(ro) => ro,
        Err(why) => {
            // The missing-folder test above drives the same 503 mapping without privileges.
            eprintln!(
                "read-only bind mount not available ({why}); only the missing-folder 503 ran"
            );
            return;
        }
    };
    let (st, h, body) = upload_bytes(&c, &s, cloud_xyz(500, 6)).await;
    assert_storage_problem(st, &h, &body, StatusCode::SERVICE_UNAVAILABLE);
    let (st, body) = readiness(&c, &s).await;
    assert_eq!(st, StatusCode::SERVICE_UNAVAILABLE, "{body}");
    let (st, h, job) = new_job(&c, &s, small_job(id)).await;
    if st == StatusCode::ACCEPTED {
        let j = wait_state(
            &c,
            &s,
            job["id"].as_str().unwrap(),
            &["succeeded", "failed"],
        )
        .await;
        assert_eq!(j["state"], "failed", "{j}");
        assert_eq!(j["error"]["status"], 503, "{j}");
        assert_eq!(j["error"]["type"], "/problems/storage-unavailable", "{j}");
        assert_eq!(j["artifacts"], json!({}), "{j}");
    } else {
        assert_storage_problem(st, &h, &job, StatusCode::SERVICE_UNAVAILABLE);
    }
    let (st, _) = get_json(&c, &s, &format!("/v1/clouds/{id}")).await;
    assert_eq!(st, StatusCode::OK, "reads still work");
    drop(ro);
    // A database connection that SQLite opened read-only meanwhile is replaced within its
    // pool lifetime (15 s): poll until the writes are taken again.
    let deadline = Instant::now() + Duration::from_secs(60);
    let job = loop {
        let (st, h, job) = new_job(&c, &s, small_job(id)).await;
        if st == StatusCode::ACCEPTED {
            break job;
        }
        assert_storage_problem(st, &h, &job, StatusCode::SERVICE_UNAVAILABLE);
        assert!(Instant::now() < deadline, "writes never recovered: {job}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let j = wait_state(
        &c,
        &s,
        job["id"].as_str().unwrap(),
        &["succeeded", "failed"],
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let (st, body) = readiness(&c, &s).await;
    assert_eq!(st, StatusCode::OK, "{body}");
}

// ---------------------------------------------------------------- kill -9

/// A body that sends `first` bytes and then waits forever (the upload the kill interrupts).
fn stalled_body(bytes: Vec<u8>, first: usize) -> reqwest::Body {
    let head = bytes::Bytes::from(bytes[..first].to_vec());
    let stream = futures_util::stream::once(async move { Ok::<_, std::io::Error>(head) })
        .chain(futures_util::stream::pending());
    reqwest::Body::wrap_stream(stream)
}

use futures_util::StreamExt;

on_all_backends!(kill_9_during_uploads_loses_no_accepted_cloud_and_leaves_no_partial_file);
/// kill -9 while uploads are in flight (one of them stalled after half its body), several
/// times: after each restart every upload that got its answer is there with the same hash,
/// and no temporary or row-less file is left.
async fn kill_9_during_uploads_loses_no_accepted_cloud_and_leaves_no_partial_file() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_path_buf();
    let mut s = Server::start(&data, &[]);
    let c = client();
    let mut accepted: BTreeMap<String, String> = BTreeMap::new(); // id -> sha
    for round in 0..4u64 {
        // One upload stalled half-way, and several whole ones racing the kill.
        let stalled = cloud_xyz(40_000, 1000 + round);
        let half = stalled.len() / 2;
        let url = s.url("/v1/clouds");
        let cs = c.clone();
        let stall = tokio::spawn(async move {
            cs.post(url)
                .header(header::CONTENT_TYPE, "application/octet-stream")
                .body(stalled_body(stalled, half))
                .send()
                .await
        });
        let mut racing = Vec::new();
        for k in 0..6u64 {
            let bytes = cloud_xyz(2_000 + 3_000 * k as usize, round * 100 + k);
            let sha = sha_hex(&bytes);
            let url = s.url("/v1/clouds");
            let cs = c.clone();
            racing.push(tokio::spawn(async move {
                let r = cs
                    .post(url)
                    .header(header::CONTENT_TYPE, "application/octet-stream")
                    .body(bytes)
                    .send()
                    .await
                    .ok()?;
                let st = r.status();
                let v: Value = r.json().await.ok()?;
                Some((st, v, sha))
            }));
        }
        // Kill once the stalled upload's bytes are on disk, in the temporary file.
        let deadline = Instant::now() + Duration::from_secs(60);
        while !files_under(&data.join("tmp"))
            .iter()
            .any(|f| std::fs::metadata(f).map(|m| m.len() > 0).unwrap_or(false))
        {
            assert!(
                Instant::now() < deadline,
                "the stalled upload never reached tmp/"
            );
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        s.kill9();
        assert!(
            stall.await.unwrap().is_err(),
            "the stalled upload cannot have an answer"
        );
        for r in racing {
            if let Some((st, v, sha)) = r.await.unwrap() {
                if st == StatusCode::CREATED || st == StatusCode::OK {
                    assert_eq!(v["sha256"], sha.as_str(), "{v}");
                    accepted.insert(v["id"].as_str().unwrap().to_string(), sha);
                } else {
                    panic!("unexpected answer {st}: {v}");
                }
            }
        }
        s = Server::start(&data, &[]);
        for (id, sha) in &accepted {
            let (st, v) = get_json(&c, &s, &format!("/v1/clouds/{id}")).await;
            assert_eq!(
                st,
                StatusCode::OK,
                "accepted cloud {id} lost after kill -9 (round {round})"
            );
            assert_eq!(v["sha256"], sha.as_str());
        }
        assert_data_folder_consistent(&data, true).await;
    }
    assert!(
        !accepted.is_empty(),
        "some uploads finished before the kills"
    );
}

/// What the test kills at: a moment in a job's life, seen from its folder or its progress.
#[derive(Debug, Clone, Copy)]
enum Moment {
    /// The first checkpoint exists (training under way).
    Checkpointed,
    /// A snapshot file exists.
    Snapshot,
    /// `weights.bin` exists: the final artifacts are being written.
    Weights,
    /// `mesh.glb` exists, the rest of the artifacts not all yet.
    Mesh,
    /// `report.json` exists: the last ones, or the end's transaction.
    Report,
}

impl Moment {
    /// Whether job `id`'s blobs (in the folder or on S3) show the moment.
    async fn reached(self, store: &BlobView, id: &str) -> bool {
        let name = match self {
            Moment::Checkpointed => "checkpoint.bin",
            Moment::Snapshot => "snapshots/1.glb",
            Moment::Weights => "weights.bin",
            Moment::Mesh => "mesh.glb",
            Moment::Report => "report.json",
        };
        store.exists(&format!("jobs/{id}/{name}")).await
    }
}

on_all_backends!(kill_9_during_jobs_and_artifact_writes_loses_no_job_and_lists_only_whole_files);
/// kill -9 at varied moments of running jobs (training, a snapshot, the final artifacts
/// half-written), several times: after each restart the jobs resume, and at the end every
/// accepted job has succeeded, every listed artifact is whole and every `.glb` is valid.
async fn kill_9_during_jobs_and_artifact_writes_loses_no_job_and_lists_only_whole_files() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let mut s = Server::start(&data, &["--workers", "2"]);
    let c = client();
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(6_000, 7)).await;
    assert_eq!(st, StatusCode::CREATED, "{cloud}");
    let cloud = cloud["id"].as_str().unwrap().to_string();
    let moments = [
        Moment::Checkpointed,
        Moment::Snapshot,
        Moment::Weights,
        Moment::Mesh,
        Moment::Report,
        Moment::Weights,
        Moment::Mesh,
    ];
    let mut jobs: Vec<String> = Vec::new();
    let mut kills = 0;
    for (round, moment) in moments.iter().enumerate() {
        // f = 32: artifacts of a few MB, so that writing them takes a while.
        let (st, _, job) = new_job(
            &c,
            &s,
            json!({"cloud_id": cloud, "frequency": 32, "epochs": 3, "snapshot_every": 1, "refine_iterations": 2, "seed": round}),
        )
        .await;
        assert_eq!(st, StatusCode::ACCEPTED, "{job}");
        let id = job["id"].as_str().unwrap().to_string();
        jobs.push(id.clone());
        let store = BlobView::of(&data);
        let deadline = Instant::now() + Duration::from_secs(120);
        let mut hit = false;
        while Instant::now() < deadline {
            if moment.reached(&store, &id).await {
                hit = true;
                break;
            }
            tokio::time::sleep(Duration::from_micros(200)).await;
        }
        assert!(hit, "job {id} never reached {moment:?}");
        s.kill9();
        kills += 1;
        s = Server::start(&data, &["--workers", "2"]);
        // Jobs resume at once, so only what rows list is checked here (whole, as listed);
        // leftovers are checked once everything has finished.
        assert_data_folder_consistent(&data, false).await;
    }
    assert_eq!(kills, moments.len());
    let mut glbs = Vec::new();
    for id in &jobs {
        let j = wait_state(&c, &s, id, &["succeeded", "failed", "cancelled"]).await;
        assert_eq!(j["state"], "succeeded", "{j}");
        for name in [
            "mesh.glb",
            "mesh.ply",
            "mesh.obj",
            "report.json",
            "report.svg",
            "snapshots/3.glb",
        ] {
            assert!(j["artifacts"][name].is_object(), "{id} lacks {name}: {j}");
        }
        glbs.extend(fetch_artifacts(&c, &s, &j, dir.path()).await);
        let events = read_events(&c, &s, id, None, usize::MAX).await;
        let ids: Vec<i64> = events.iter().map(|e| e.0.parse().unwrap()).collect();
        assert_eq!(
            ids,
            (1..=ids.len() as i64).collect::<Vec<_>>(),
            "{id}: event ids without gaps"
        );
        assert_eq!(events.last().unwrap().2["state"], "succeeded");
    }
    // One more kill with everything finished, then the sweep has nothing to remove but the
    // on-disk state still holds.
    s.kill9();
    let s = Server::start(&data, &[]);
    let on_disk = assert_data_folder_consistent(&data, true).await;
    assert!(on_disk.len() >= jobs.len() * 4);
    cssm::gltf_validator::assert_all_valid(&glbs);
    eprintln!("{} .glb files valid after {kills} kills", glbs.len());
    drop(s);
}
