//! Retention (`--job-retention`, `CSSM_JOB_RETENTION`; unset: keep everything): finished jobs
//! (succeeded, failed, cancelled) that finished longer ago than the retention are pruned with
//! their events, artifact rows and folders, at start-up and every five minutes, on a tokio
//! task that only awaits the database and the blocking pool (it never holds up requests).
//!
//! What a caller may rely on:
//! - A pruned job is gone as a deleted one is: its id answers `404` and no listing shows it.
//! - Rows go first, [`BATCH`] jobs per transaction (one `DELETE … RETURNING`, events and
//!   artifacts by cascade), then the folders of those jobs; a crash between the two leaves
//!   blobs without rows, which the start-up sweep removes ([`super::blobs::Blobs::sweep`]).
//! - Queued and running jobs are never pruned, and neither is a succeeded job whose weights a
//!   queued or running job starts from (`init_job_id`) until that job has finished.
//! - Clouds are not pruned: they are the client's uploads, kept until `DELETE
//!   /v1/clouds/{id}`, so a cloud a remaining job names is never removed by retention.

use std::sync::Arc;
use std::time::Duration;

use time::OffsetDateTime;

use super::blobs::Blobs;
use super::db::Db;
use super::jobs::Jobs;

/// Jobs deleted per transaction.
pub const BATCH: i64 = 100;
/// Time between two runs.
const EVERY: Duration = Duration::from_secs(300);
/// The longest retention taken (about 100 years).
const MAX_DAYS: u64 = 36_500;

/// Parses a retention: a whole number with a unit, `s`, `m`, `h`, `d` or `w` (`30m`, `12h`,
/// `7d`), or several of them added up (`1d12h`). At least one second.
pub fn parse_duration(text: &str) -> Result<Duration, String> {
    let s = text.trim();
    let hint = "use a whole number with a unit: 45s, 30m, 12h, 7d, 2w (or a sum such as 1d12h)";
    if s.is_empty() {
        return Err(format!("empty duration; {hint}"));
    }
    let mut total: u64 = 0;
    let mut rest = s;
    while !rest.is_empty() {
        let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
        if digits == 0 {
            return Err(format!("{text:?} is not a duration; {hint}"));
        }
        let n: u64 = rest[..digits]
            .parse()
            .map_err(|_| format!("{text:?}: the number is too large"))?;
        let unit = rest[digits..].chars().next();
        let secs = match unit {
            Some('s') => 1,
            Some('m') => 60,
            Some('h') => 3600,
            Some('d') => 86_400,
            Some('w') => 7 * 86_400,
            None => return Err(format!("{text:?} has no unit; {hint}")),
            Some(u) => return Err(format!("{text:?}: unknown unit {u:?}; {hint}")),
        };
        total = n
            .checked_mul(secs)
            .and_then(|v| total.checked_add(v))
            .filter(|&t| t <= MAX_DAYS * 86_400)
            .ok_or_else(|| format!("{text:?} is longer than {MAX_DAYS}d"))?;
        rest = &rest[digits + 1..];
    }
    if total == 0 {
        return Err(format!(
            "{text:?} is zero; the retention is at least 1s (unset keeps jobs forever)"
        ));
    }
    Ok(Duration::from_secs(total))
}

/// What one run pruned.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Pruned {
    /// The ids of the pruned jobs.
    pub jobs: Vec<String>,
    /// Transactions it took.
    pub batches: usize,
}

/// Prunes every finished job that finished before `now − retention`, [`BATCH`] per
/// transaction, and then each batch's folders. `now` is a parameter so that tests (and
/// operators' tools) can ask what a later run would remove.
pub async fn prune(
    db: &Db,
    blobs: &Blobs,
    retention: Duration,
    now: OffsetDateTime,
) -> Result<Pruned, sqlx::Error> {
    let mut out = Pruned::default();
    let cutoff = time::Duration::try_from(retention)
        .ok()
        .and_then(|r| now.checked_sub(r));
    let Some(cutoff) = cutoff else {
        return Ok(out);
    };
    let before = cutoff
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_default();
    loop {
        let ids = db.prune_finished_jobs(&before, BATCH).await?;
        if ids.is_empty() {
            return Ok(out);
        }
        out.batches += 1;
        for id in &ids {
            match blobs.delete_job(id).await {
                Ok(()) => {}
                // The start-up sweep removes a folder without a row.
                Err(e) => {
                    tracing::warn!(job = %id, error = %e, "cannot remove a pruned job's folder")
                }
            }
        }
        let full = ids.len() as i64 == BATCH;
        out.jobs.extend(ids);
        if !full {
            return Ok(out);
        }
        tokio::task::yield_now().await;
    }
}

/// Runs [`prune`] at start-up and every five minutes.
pub fn spawn(jobs: Arc<Jobs>, retention: Duration) {
    tokio::spawn(async move {
        loop {
            match prune(&jobs.db, &jobs.blobs, retention, OffsetDateTime::now_utc()).await {
                Ok(p) if p.jobs.is_empty() => {}
                Ok(p) => tracing::info!(
                    jobs = p.jobs.len(),
                    batches = p.batches,
                    retention_s = retention.as_secs(),
                    "pruned finished jobs older than the retention"
                ),
                Err(e) => {
                    tracing::warn!(error = %e, "cannot prune finished jobs; trying again later")
                }
            }
            tokio::time::sleep(EVERY).await;
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::db::{JobInsert, JobRow};
    use crate::service::store::Store;

    #[test]
    fn durations_take_a_unit_and_add_up() {
        let ok = |s: &str| parse_duration(s).unwrap().as_secs();
        assert_eq!(ok("45s"), 45);
        assert_eq!(ok("30m"), 1800);
        assert_eq!(ok("12h"), 43_200);
        assert_eq!(ok("7d"), 604_800);
        assert_eq!(ok("2w"), 1_209_600);
        assert_eq!(ok(" 1d12h "), 129_600);
        for bad in [
            "",
            "7",
            "d",
            "0s",
            "0d0h",
            "7x",
            "1.5h",
            "-3d",
            "7d h",
            "7dd",
            "99999999999999999999d",
            "36501d",
        ] {
            assert!(parse_duration(bad).is_err(), "{bad:?}");
        }
    }

    fn job(id: &str, seq: i64, init: Option<&str>) -> JobRow {
        JobRow {
            id: id.into(),
            owner: "anonymous".into(),
            seq,
            cloud_id: "c".into(),
            init_job_id: init.map(str::to_string),
            request: "{}".into(),
            params: "{}".into(),
            state: "queued".into(),
            cancel_requested: 0,
            progress: None,
            error: None,
            result: None,
            attempts: 0,
            resumed_from_epoch: None,
            created_at: "2020-01-01T00:00:00Z".into(),
            started_at: None,
            finished_at: None,
            version: 0,
            callback_url: None,
        }
    }

    /// 250 finished jobs on a real database and data folder go in three transactions with
    /// their events and folders; a queued job, a succeeded job a queued one starts from, and
    /// a job that finished after the cut-off stay.
    #[tokio::test]
    async fn prunes_in_batches_and_keeps_what_is_still_needed() {
        let dir = tempfile::tempdir().unwrap();
        let blobs = crate::service::blobs::Blobs::open(dir.path(), None)
            .await
            .unwrap();
        let store = Store::open(dir.path()).unwrap();
        let db = Db::open(&store.database_path()).await.unwrap();
        let insert = |row: JobRow| {
            let db = db.clone();
            async move {
                assert_eq!(
                    db.insert_job(&row, 10_000, None, "{}", None).await.unwrap(),
                    JobInsert::Inserted
                );
            }
        };
        for i in 0..250 {
            let id = format!("old-{i:03}");
            insert(job(&id, 0, None)).await;
            db.finish_job(&id, "queued", "cancelled", None, None, &[], "{}")
                .await
                .unwrap()
                .unwrap();
            std::fs::create_dir_all(store.job_dir(&id)).unwrap();
            std::fs::write(store.job_dir(&id).join("mesh.glb"), b"x").unwrap();
        }
        insert(job("base", 0, None)).await;
        db.finish_job("base", "queued", "succeeded", None, None, &[], "{}")
            .await
            .unwrap()
            .unwrap();
        insert(job("morph", 0, Some("base"))).await;
        insert(job("waiting", 0, None)).await;
        // Everything above finished "now"; a run a day later with a retention of one hour
        // prunes the 250 old ones only.
        let later = OffsetDateTime::now_utc() + time::Duration::days(1);
        insert(job("recent", 0, None)).await;
        let recent_end = (later - time::Duration::minutes(30))
            .format(&time::format_description::well_known::Rfc3339)
            .unwrap();
        db.finish_job("recent", "queued", "failed", None, None, &[], "{}")
            .await
            .unwrap()
            .unwrap();
        sqlx_set_finished(&store, "recent", &recent_end).await;

        let p = prune(&db, &blobs, Duration::from_secs(3600), later)
            .await
            .unwrap();
        assert_eq!(p.jobs.len(), 250);
        assert_eq!(p.batches, 3);
        assert!(p.jobs.iter().all(|id| id.starts_with("old-")));
        for id in ["old-000", "old-249"] {
            assert!(db.job(id).await.unwrap().is_none());
            assert!(db.events_after(id, 0).await.unwrap().is_empty());
            assert!(!store.job_dir(id).exists());
        }
        for id in ["base", "morph", "waiting", "recent"] {
            assert!(db.job(id).await.unwrap().is_some(), "{id} stays");
        }
        // Once the job that starts from it has finished, the base goes too.
        db.finish_job("morph", "queued", "cancelled", None, None, &[], "{}")
            .await
            .unwrap()
            .unwrap();
        let p = prune(&db, &blobs, Duration::from_secs(3600), later)
            .await
            .unwrap();
        let mut ids = p.jobs.clone();
        ids.sort();
        assert_eq!(ids, ["base", "morph"]);
        assert_eq!(
            prune(&db, &blobs, Duration::from_secs(3600), later)
                .await
                .unwrap(),
            Pruned::default()
        );
    }

    /// Sets a job's `finished_at` through a connection of its own (the test's clock).
    async fn sqlx_set_finished(store: &Store, id: &str, at: &str) {
        use std::str::FromStr;
        let opts = sqlx::sqlite::SqliteConnectOptions::from_str(&format!(
            "sqlite://{}",
            store.database_path().display()
        ))
        .unwrap();
        let pool = sqlx::SqlitePool::connect_with(opts).await.unwrap();
        sqlx::query("UPDATE jobs SET finished_at = ? WHERE id = ?")
            .bind(at)
            .bind(id)
            .execute(&pool)
            .await
            .unwrap();
        pool.close().await;
    }
}
