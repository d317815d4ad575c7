//! The data folder: blobs written atomically (temporary name in `tmp/`, fsync, rename, fsync
//! of the folder), so that a file that has a name is always complete.
//!
//! ```text
//! data/cssm.sqlite            the database
//! data/clouds/<sha256>        uploaded cloud bytes, content-addressed
//! data/jobs/<id>/…            artifacts, checkpoint and weights of one job
//! data/tmp/                   uploads and writes in progress (emptied at start-up)
//! ```

use std::io::Write;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

#[derive(Debug, Clone)]
pub struct Store {
    root: PathBuf,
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
        })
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
            std::fs::create_dir_all(dir)?;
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

/// Flushes a folder's entries (the rename) to disk.
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}
