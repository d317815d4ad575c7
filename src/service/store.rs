//! The data folder: blobs written atomically (temporary name in `tmp/`, fsync, rename, fsync
//! of the folder), so that a file that has a name is always complete.
//!
//! ```text
//! data/cssm.sqlite            the database
//! data/clouds/<sha256>        uploaded cloud bytes, content-addressed
//! data/jobs/<id>/…            artifacts, checkpoint and weights of one job
//! data/tmp/                   uploads and writes in progress (emptied at start-up)
//! ```
//!
//! A file gets its database row only after its rename, so a crash at any point leaves at
//! worst a file without a row; [`Store::sweep`] removes those at start-up, before the server
//! answers anything. A write that fails (a full disk, a read-only folder) leaves nothing
//! behind: the temporary file is deleted when it is dropped.

use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use sha2::{Digest, Sha256};

/// What the database says a job may keep in its folder (for [`Store::sweep`]).
#[derive(Debug, Default)]
pub struct JobFiles {
    /// The job's state.
    pub state: String,
    /// Names of its artifact rows (`mesh.glb`, `snapshots/3.glb`, …).
    pub artifacts: HashSet<String>,
}

/// What [`Store::sweep`] removed.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Swept {
    pub clouds: usize,
    pub job_files: usize,
    pub job_dirs: usize,
}

#[derive(Debug, Clone)]
pub struct Store {
    root: PathBuf,
    /// Held while a cloud's file and row change together (upload: check, rename, insert;
    /// delete: row, then file), so that a delete and an upload of the same bytes cannot
    /// interleave into a row without its file.
    clouds: Arc<tokio::sync::Mutex<()>>,
}

impl Store {
    /// Creates the folder layout if needed and clears leftovers of interrupted writes.
    pub fn open(root: &Path) -> std::io::Result<Store> {
        for sub in ["clouds", "jobs", "tmp"] {
            std::fs::create_dir_all(root.join(sub))?;
        }
        for entry in std::fs::read_dir(root.join("tmp"))? {
            let _ = std::fs::remove_file(entry?.path());
        }
        Ok(Store {
            root: root.to_path_buf(),
            clouds: Arc::new(tokio::sync::Mutex::new(())),
        })
    }

    /// The lock of cloud files and rows (see the field).
    pub async fn lock_clouds(&self) -> tokio::sync::MutexGuard<'_, ()> {
        self.clouds.lock().await
    }

    /// Removes what no row names: cloud files without a cloud, folders of jobs that do not
    /// exist, and inside a job's folder every file that is not one of its artifacts, except
    /// `checkpoint.bin` and the snapshots of a job that will run again (its resume lists the
    /// snapshots up to its checkpoint that lack rows) and `weights.bin` of a succeeded job
    /// (the start of jobs with `init_job_id`). Run at start-up, before serving. With
    /// `min_age` (a folder other nodes share), what was modified more recently stays: another
    /// node may have just placed it, its row just after.
    pub fn sweep(
        &self,
        cloud_shas: &HashSet<String>,
        jobs: &HashMap<String, JobFiles>,
        min_age: Option<std::time::Duration>,
    ) -> std::io::Result<Swept> {
        let young = |entry: &std::fs::DirEntry| {
            min_age.is_some_and(|age| {
                entry
                    .metadata()
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .is_none_or(|elapsed| elapsed < age)
            })
        };
        let mut swept = Swept::default();
        for entry in std::fs::read_dir(self.root.join("clouds"))? {
            let entry = entry?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if !cloud_shas.contains(&name) && !young(&entry) {
                remove_any(&entry.path())?;
                swept.clouds += 1;
            }
        }
        for entry in std::fs::read_dir(self.root.join("jobs"))? {
            let entry = entry?;
            let id = entry.file_name().to_string_lossy().into_owned();
            let Some(job) = jobs.get(&id) else {
                if !young(&entry) {
                    remove_any(&entry.path())?;
                    swept.job_dirs += 1;
                }
                continue;
            };
            let keep = |rel: &str| job_keeps(job, rel);
            swept.job_files += sweep_dir(&entry.path(), "", &keep, &young)?;
        }
        Ok(swept)
    }

    /// Checks that the data folder takes a small durable write (for `/readyz`).
    pub fn probe_writable(&self) -> std::io::Result<()> {
        let mut tmp = self.temp_file()?;
        tmp.write_all(&[0u8; 4096])?;
        tmp.as_file().sync_all()?;
        tmp.close()
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn database_path(&self) -> PathBuf {
        self.root.join("cssm.sqlite")
    }

    pub fn cloud_path(&self, sha256: &str) -> PathBuf {
        self.root.join("clouds").join(sha256)
    }

    pub fn job_dir(&self, job_id: &str) -> PathBuf {
        self.root.join("jobs").join(job_id)
    }

    /// A fresh temporary file for a write in progress.
    pub fn temp_file(&self) -> std::io::Result<tempfile::NamedTempFile> {
        tempfile::NamedTempFile::new_in(self.root.join("tmp"))
    }

    /// Makes a finished temporary file durable under `dest`.
    pub fn persist(&self, tmp: tempfile::NamedTempFile, dest: &Path) -> std::io::Result<()> {
        tmp.as_file().sync_all()?;
        if let Some(dir) = dest.parent() {
            if !dir.is_dir() {
                std::fs::create_dir_all(dir)?;
                sync_dir(dir.parent().unwrap_or(&self.root))?;
            }
        }
        tmp.persist(dest).map_err(|e| e.error)?;
        sync_dir(dest.parent().unwrap_or(&self.root))
    }

    /// Writes `bytes` to `dest` atomically; returns their SHA-256 (hex).
    pub fn write_atomic(&self, dest: &Path, bytes: &[u8]) -> std::io::Result<String> {
        let mut tmp = self.temp_file()?;
        tmp.write_all(bytes)?;
        self.persist(tmp, dest)?;
        Ok(sha256_hex(bytes))
    }
}

/// Whether the sweep keeps the file `rel` (relative to the job's folder) of `job`: one of its
/// artifacts, the checkpoint and snapshots of a job that will run again, the weights of a
/// succeeded one (the rules of [`Store::sweep`], shared with the S3 store's).
pub fn job_keeps(job: &JobFiles, rel: &str) -> bool {
    let unfinished = matches!(job.state.as_str(), "queued" | "running");
    job.artifacts.contains(rel)
        || (unfinished && (rel == "checkpoint.bin" || rel.starts_with("snapshots/")))
        || (rel == "weights.bin" && job.state == "succeeded")
}

/// Removes every file under `dir` whose path relative to the job folder `keep` rejects;
/// returns how many.
fn sweep_dir(
    dir: &Path,
    prefix: &str,
    keep: &dyn Fn(&str) -> bool,
    young: &dyn Fn(&std::fs::DirEntry) -> bool,
) -> std::io::Result<usize> {
    let mut removed = 0;
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let rel = format!("{prefix}{}", entry.file_name().to_string_lossy());
        if entry.file_type()?.is_dir() {
            removed += sweep_dir(&entry.path(), &format!("{rel}/"), keep, young)?;
        } else if !keep(&rel) && !young(&entry) {
            std::fs::remove_file(entry.path())?;
            removed += 1;
        }
    }
    Ok(removed)
}

fn remove_any(path: &Path) -> std::io::Result<()> {
    if path.is_dir() {
        std::fs::remove_dir_all(path)
    } else {
        std::fs::remove_file(path)
    }
}

/// A file-size limit (`RLIMIT_FSIZE`) makes a write past it raise SIGXFSZ, whose default
/// action kills the process; ignored, the write fails with EFBIG instead, which the service
/// answers like a full disk. Called once at start-up.
pub fn ignore_file_size_signal() {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to SIG_IGN touches no memory of ours.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

/// Flushes a folder's entries (the rename) to disk.
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweep_removes_exactly_the_files_no_row_names() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        let put = |rel: &str| {
            let p = dir.path().join(rel);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, b"x").unwrap();
        };
        for f in [
            "clouds/aaa",
            "clouds/orphan",
            "jobs/done/mesh.glb",
            "jobs/done/mesh.ply",
            "jobs/done/weights.bin",
            "jobs/done/checkpoint.bin",
            "jobs/done/snapshots/1.glb",
            "jobs/run/checkpoint.bin",
            "jobs/run/snapshots/2.glb",
            "jobs/run/mesh.glb",
            "jobs/run/weights.bin",
            "jobs/gone/mesh.glb",
        ] {
            put(f);
        }
        let shas: HashSet<String> = ["aaa".to_string()].into();
        let jobs: HashMap<String, JobFiles> = [
            (
                "done".to_string(),
                JobFiles {
                    state: "succeeded".into(),
                    artifacts: ["mesh.glb".to_string()].into(),
                },
            ),
            (
                "run".to_string(),
                JobFiles {
                    state: "running".into(),
                    artifacts: HashSet::new(),
                },
            ),
        ]
        .into();
        let swept = store.sweep(&shas, &jobs, None).unwrap();
        assert_eq!(
            swept,
            Swept {
                clouds: 1,
                job_files: 5,
                job_dirs: 1
            }
        );
        let left = |rel: &str| dir.path().join(rel).exists();
        assert!(left("clouds/aaa") && !left("clouds/orphan"));
        assert!(left("jobs/done/mesh.glb") && left("jobs/done/weights.bin"));
        assert!(!left("jobs/done/mesh.ply") && !left("jobs/done/checkpoint.bin"));
        assert!(!left("jobs/done/snapshots/1.glb"));
        assert!(left("jobs/run/checkpoint.bin") && left("jobs/run/snapshots/2.glb"));
        assert!(!left("jobs/run/mesh.glb") && !left("jobs/run/weights.bin"));
        assert!(!left("jobs/gone"));
    }
}
