//! Files a cluster executor shares with its jobs through the store's folder: `v1/jobs/<name>.*`
//! (a job's specification, its script, its Slurm log, the key it built). Mutable metadata, not
//! artifacts: each file is replaced atomically, nothing in an object or a record refers to
//! one, and a run that finds them from an earlier run overwrites them.

use super::atomic_file::{self, READ_ONLY_MODE};
use super::error::StoreError;
use super::layout::Store;
use std::path::PathBuf;

impl Store {
    /// The folder of the executor's job files, created on first use.
    pub fn jobs_dir(&self) -> Result<PathBuf, StoreError> {
        let dir = self.version_dir().join("jobs");
        if !dir.is_dir() {
            atomic_file::create_dir_durably(&dir)?;
        }
        Ok(dir)
    }

    /// Replaces job file `name` (a file name, no folder) with `bytes`, read-only; its path.
    pub fn put_job_text(&self, name: &str, bytes: &[u8]) -> Result<PathBuf, StoreError> {
        let path = self.jobs_dir()?.join(name);
        atomic_file::write_atomically(&self.tmp_dir(), "job", &path, bytes, READ_ONLY_MODE)?;
        Ok(path)
    }

    /// The bytes of job file `name`, `None` if there is none.
    pub fn read_job_file(&self, name: &str) -> Result<Option<Vec<u8>>, StoreError> {
        let path = self.version_dir().join("jobs").join(name);
        match std::fs::read(&path) {
            Ok(bytes) => Ok(Some(bytes)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(StoreError::io("read", &path, e)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_files_are_replaced_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        assert_eq!(store.read_job_file("a.json").unwrap(), None);
        store.put_job_text("a.json", b"1").unwrap();
        store.put_job_text("a.json", b"2").unwrap();
        assert_eq!(store.read_job_file("a.json").unwrap(), Some(b"2".to_vec()));
    }
}
