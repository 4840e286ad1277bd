//! Journal stores: in memory (tests, ephemeral runs) and a run directory (JSONL + PNG files).

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use async_trait::async_trait;

use super::{Record, TaskId};
use crate::error::{Error, ErrorKind, Result};
use crate::traits::{BackendInfo, MemoryStore};

/// Keeps journals in process memory; lost when the process ends.
#[derive(Debug, Default)]
pub struct InMemoryStore {
    journals: Mutex<HashMap<TaskId, Vec<Record>>>,
    artifacts: Mutex<HashMap<(TaskId, String), Vec<u8>>>,
}

impl InMemoryStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// A stored artifact's bytes (for tests).
    pub fn artifact(&self, task: &TaskId, name: &str) -> Option<Vec<u8>> {
        self.artifacts
            .lock()
            .unwrap()
            .get(&(task.clone(), name.to_string()))
            .cloned()
    }
}

#[async_trait]
impl MemoryStore for InMemoryStore {
    fn info(&self) -> BackendInfo {
        BackendInfo::new("in-memory", "journal kept in process memory", [])
    }

    async fn append(&self, task: &TaskId, record: &Record) -> Result<()> {
        self.journals
            .lock()
            .unwrap()
            .entry(task.clone())
            .or_default()
            .push(record.clone());
        Ok(())
    }

    async fn load(&self, task: &TaskId) -> Result<Vec<Record>> {
        Ok(self
            .journals
            .lock()
            .unwrap()
            .get(task)
            .cloned()
            .unwrap_or_default())
    }

    async fn put_artifact(
        &self,
        task: &TaskId,
        name: &str,
        bytes: &[u8],
    ) -> Result<Option<String>> {
        self.artifacts
            .lock()
            .unwrap()
            .insert((task.clone(), name.to_string()), bytes.to_vec());
        Ok(None)
    }
}

/// A run directory: `<root>/<task>/journal.jsonl` plus side files (masks, overlays, frames).
///
/// Each record is one JSON line, flushed and synced before `append` returns, so a killed
/// process loses at most the line it was writing — which `load` then drops.
#[derive(Debug)]
pub struct RunDirStore {
    root: PathBuf,
    // Serialises appends so lines never interleave.
    write_lock: Mutex<()>,
}

/// The journal's file name inside a task directory.
pub const JOURNAL_FILE: &str = "journal.jsonl";

impl RunDirStore {
    /// A store rooted at `root` (created on first write).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RunDirStore {
            root: root.into(),
            write_lock: Mutex::new(()),
        }
    }

    /// The directory of one task.
    pub fn task_dir(&self, task: &TaskId) -> PathBuf {
        self.root.join(&task.0)
    }

    /// The root directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn io_error(what: String, e: std::io::Error) -> Error {
        Error::new(ErrorKind::Backend, what)
            .with_operation("RunDirStore")
            .with_source(e)
    }
}

#[async_trait]
impl MemoryStore for RunDirStore {
    fn info(&self) -> BackendInfo {
        BackendInfo::new(
            "run-dir",
            format!("JSONL journal and PNG files under {}", self.root.display()),
            [],
        )
    }

    async fn append(&self, task: &TaskId, record: &Record) -> Result<()> {
        let dir = self.task_dir(task);
        let mut line = serde_json::to_string(record)
            .map_err(|e| Error::unexpected("journal record does not serialise").with_source(e))?;
        line.push('\n');
        let _guard = self.write_lock.lock().unwrap();
        std::fs::create_dir_all(&dir)
            .map_err(|e| Self::io_error(format!("cannot create {}", dir.display()), e))?;
        let path = dir.join(JOURNAL_FILE);
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| Self::io_error(format!("cannot open {}", path.display()), e))?;
        f.write_all(line.as_bytes())
            .and_then(|_| f.sync_data())
            .map_err(|e| Self::io_error(format!("cannot write {}", path.display()), e))
    }

    async fn load(&self, task: &TaskId) -> Result<Vec<Record>> {
        let path = self.task_dir(task).join(JOURNAL_FILE);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(Self::io_error(format!("cannot read {}", path.display()), e)),
        };
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        let complete = text.ends_with('\n');
        let mut out = Vec::with_capacity(lines.len());
        for (i, line) in lines.iter().enumerate() {
            match serde_json::from_str::<Record>(line) {
                Ok(r) => out.push(r),
                // A torn final line is what a kill mid-write leaves; anything else is corruption.
                Err(_) if i + 1 == lines.len() && !complete => break,
                Err(e) => {
                    return Err(Error::new(
                        ErrorKind::Backend,
                        format!(
                            "{}:{}: unreadable journal record: {e}",
                            path.display(),
                            i + 1
                        ),
                    ));
                }
            }
        }
        Ok(out)
    }

    async fn put_artifact(
        &self,
        task: &TaskId,
        name: &str,
        bytes: &[u8],
    ) -> Result<Option<String>> {
        if name.contains("..") || name.starts_with('/') {
            return Err(Error::unexpected(format!(
                "artifact name `{name}` leaves the run dir"
            )));
        }
        let path = self.task_dir(task).join(name);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| Self::io_error(format!("cannot create {}", parent.display()), e))?;
        }
        std::fs::write(&path, bytes)
            .map_err(|e| Self::io_error(format!("cannot write {}", path.display()), e))?;
        Ok(Some(path.display().to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::memory::{DialogueTurn, Speaker};

    fn said(t: &str) -> Record {
        Record::Said {
            turn: DialogueTurn {
                speaker: Speaker::User,
                text: t.into(),
            },
        }
    }

    #[tokio::test]
    async fn run_dir_round_trip_and_torn_line() {
        let dir = tempfile::tempdir().unwrap();
        let store = RunDirStore::new(dir.path());
        let task = TaskId::new("t/../1");
        assert_eq!(task.0, "t..1");
        store.append(&task, &said("a")).await.unwrap();
        store.append(&task, &said("b")).await.unwrap();
        assert_eq!(store.load(&task).await.unwrap(), vec![said("a"), said("b")]);
        // A kill mid-write leaves half a line: it is dropped.
        let path = store.task_dir(&task).join(JOURNAL_FILE);
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap();
        f.write_all(b"{\"record\":\"sa").unwrap();
        assert_eq!(store.load(&task).await.unwrap().len(), 2);
        // Corruption in the middle is an error naming the line.
        std::fs::write(&path, "garbage\n{}\n").unwrap();
        let err = store.load(&task).await.unwrap_err();
        assert!(err.to_string().contains(":1:"), "{err}");
        assert!(store.load(&TaskId::new("none")).await.unwrap().is_empty());
        let p = store
            .put_artifact(&task, "masks/a.png", b"x")
            .await
            .unwrap();
        assert!(p.unwrap().ends_with("masks/a.png"));
        assert!(store.put_artifact(&task, "../x", b"x").await.is_err());
    }
}
