//! `--job-retention` on the real server and data folder: finished jobs older than the
//! retention go with their events and files and answer `404`; recent and unfinished jobs and
//! every cloud stay. The clock is not waited for: a job's `finished_at` is set back in the
//! database, as if days had passed, and the pruner runs with the present time.

mod common;

use std::time::Duration;

use common::*;
use cssm::service::{blobs::Blobs, retention};
use reqwest::{Client, StatusCode};
use serde_json::{json, Value};

/// Sets a job's `finished_at` to `days` days ago, through a connection of the test's own.
async fn finished_days_ago(data: &std::path::Path, job: &str, days: i64) {
    let at = (time::OffsetDateTime::now_utc() - time::Duration::days(days))
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap();
    // Both are the server's own values (an RFC 3339 time, a UUID): no quoting to do.
    let sql = format!("UPDATE jobs SET finished_at = '{at}' WHERE id = '{job}'");
    assert_eq!(backend::execute(data, &sql).await, 1);
}

async fn status_of(c: &Client, s: &Server, path: &str) -> StatusCode {
    c.get(s.url(path)).send().await.unwrap().status()
}

async fn finished_job(c: &Client, s: &Server, cloud: &str) -> String {
    let job = queue_job(
        c,
        s,
        json!({"cloud_id": cloud, "frequency": 2, "epochs": 2, "refine_iterations": 0, "snapshot_every": 1}),
    )
    .await;
    assert_eq!(
        wait_state(c, s, &job, &["succeeded"]).await["state"],
        "succeeded"
    );
    job
}

on_both_backends!(finished_jobs_older_than_the_retention_are_pruned_with_their_files);
async fn finished_jobs_older_than_the_retention_are_pruned_with_their_files() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = Server::start(dir.path(), &["--workers", "1"]);
    let c = client();
    let (st, _, cloud) = upload_bytes(&c, &s, cloud_xyz(800, 1)).await;
    assert_eq!(st, StatusCode::CREATED);
    let cloud = cloud["id"].as_str().unwrap().to_string();
    let old = finished_job(&c, &s, &cloud).await;
    let recent = finished_job(&c, &s, &cloud).await;
    let waiting = {
        // A long job that runs while the pruner does.
        let id = queue_job(
            &c,
            &s,
            json!({"cloud_id": cloud, "frequency": 8, "epochs": 1000}),
        )
        .await;
        wait_state(&c, &s, &id, &["running"]).await;
        id
    };
    finished_days_ago(&s.data, &old, 8).await;
    finished_days_ago(&s.data, &recent, 6).await;
    let old_dir = s.data.join("jobs").join(&old);
    assert!(old_dir.join("mesh.glb").exists() && old_dir.join("snapshots/1.glb").exists());

    // The pruner, run beside the live server on its database and data folder.
    let blobs = Blobs::open(&s.data, None).await.unwrap();
    let db = backend::open_db(&s.data).await;
    let week = retention::parse_duration("7d").unwrap();
    let pruned = retention::prune(&db, &blobs, week, time::OffsetDateTime::now_utc())
        .await
        .unwrap();
    assert_eq!(pruned.jobs, std::slice::from_ref(&old));
    assert_eq!(pruned.batches, 1);
    assert!(!old_dir.exists(), "the pruned job's folder is gone");
    assert!(db.events_after(&old, 0).await.unwrap().is_empty());
    assert!(db.artifacts(&old).await.unwrap().is_empty());
    drop(db);

    // The server answers for the pruned job as for a deleted one.
    for path in [
        format!("/v1/jobs/{old}"),
        format!("/v1/jobs/{old}/mesh.glb"),
        format!("/v1/jobs/{old}/snapshots/1.glb"),
        format!("/v1/jobs/{old}/events"),
    ] {
        assert_eq!(
            status_of(&c, &s, &path).await,
            StatusCode::NOT_FOUND,
            "{path}"
        );
    }
    let list: Value = get_json(&c, &s, "/v1/jobs").await;
    let ids: Vec<&str> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, [waiting.as_str(), recent.as_str()]);
    assert_valid_glb(&c, &s, &recent, dir.path(), "recent.glb").await;
    assert_eq!(
        status_of(&c, &s, &format!("/v1/clouds/{cloud}")).await,
        StatusCode::OK,
        "clouds stay"
    );
    let (problems, _) = data_folder_problems(&s.data, false).await;
    assert!(problems.is_empty(), "{problems:?}");

    // The server's own pruner: started with a retention of 5 days (by variable), its
    // start-up run removes the job that finished 6 days ago; the running one stays.
    let cancel = c
        .post(s.url(&format!("/v1/jobs/{waiting}/cancel")))
        .send()
        .await
        .unwrap();
    assert_eq!(cancel.status(), StatusCode::ACCEPTED);
    wait_state(&c, &s, &waiting, &["cancelled"]).await;
    s.terminate();
    let s = Server::start_env(&s.data, &[], &[("CSSM_JOB_RETENTION", "5d")]);
    // The run logs once its rows and folders are gone.
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while !s
        .log_text()
        .contains("pruned finished jobs older than the retention")
    {
        assert!(
            std::time::Instant::now() < deadline,
            "no start-up run: {}",
            s.log_text()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(
        status_of(&c, &s, &format!("/v1/jobs/{recent}")).await,
        StatusCode::NOT_FOUND
    );
    assert_eq!(
        status_of(&c, &s, &format!("/v1/jobs/{waiting}")).await,
        StatusCode::OK,
        "it finished just now"
    );
    assert!(!s.data.join("jobs").join(&recent).exists());
    let (problems, _) = data_folder_problems(&s.data, true).await;
    assert!(problems.is_empty(), "{problems:?}");
}

/// Retention values the server cannot use stop it at start-up, naming the setting.
#[test]
fn bad_retention_values_stop_the_server_at_start_up() {
    for (args, env) in [
        (vec!["--job-retention", "0s"], vec![]),
        (vec!["--job-retention", "7"], vec![]),
        (vec!["--job-retention", "1y"], vec![]),
        (vec![], vec![("CSSM_JOB_RETENTION", "soon")]),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_cssm"))
            .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
            .arg(dir.path())
            .args(&args)
            .envs(env.iter().copied())
            .output()
            .unwrap();
        assert!(!out.status.success(), "started with {args:?} {env:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("--job-retention"), "{err}");
    }
}
