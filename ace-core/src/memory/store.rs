//! Journal stores: in memory (tests, ephemeral runs) and a run directory (JSONL + PNG files).

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use async_trait::async_trait;
use serde::{Deserialize, Serialize};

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
/// Each record is one JSON line carrying a sequence number (`"seq": 1, 2, …`), flushed and
/// synced before `append` returns, so a killed process loses at most the line it was writing.
/// The first write to a task takes an exclusive lock on `<task>/lock` (held until the store is
/// dropped, with the holder's pid inside) and truncates a torn last line before appending; a
/// failed write is rolled back so the next record never lands glued onto half a line.
#[derive(Debug)]
pub struct RunDirStore {
    root: PathBuf,
    // The tasks this store writes: their lock and the next sequence number. Also serialises
    // appends so lines never interleave.
    open: Mutex<HashMap<TaskId, OpenTask>>,
}

#[derive(Debug)]
struct OpenTask {
    _lock: std::fs::File,
    next_seq: u64,
}

/// The journal's file name inside a task directory.
pub const JOURNAL_FILE: &str = "journal.jsonl";

/// The lock file's name inside a task directory.
pub const LOCK_FILE: &str = "lock";

#[derive(Serialize)]
struct LineOut<'a> {
    seq: u64,
    #[serde(flatten)]
    record: &'a Record,
}

#[derive(Deserialize)]
struct LineIn {
    seq: Option<u64>,
    #[serde(flatten)]
    record: Record,
}

/// A journal as read: its records and, when its last line is torn, where the good part ends.
struct Read {
    records: Vec<Record>,
    last_seq: u64,
    torn_at: Option<u64>,
}

impl RunDirStore {
    /// A store rooted at `root` (created on first write).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RunDirStore {
            root: root.into(),
            open: Mutex::new(HashMap::new()),
        }
    }

    /// The directory of one task.
    pub fn task_dir(&self, task: &TaskId) -> PathBuf {
        self.root.join(task.as_str())
    }

    /// The root directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Checks that the root is a directory or can become one (what `ace check` asks).
    pub fn check_root(&self) -> Result<()> {
        let mut p = self.root.as_path();
        loop {
            match std::fs::metadata(p) {
                Ok(m) if m.is_dir() => return Ok(()),
                Ok(_) => {
                    return Err(Error::config(format!(
                        "run directory {}: {} is not a directory",
                        self.root.display(),
                        p.display()
                    )));
                }
                Err(_) => match p.parent() {
                    Some(parent) if !parent.as_os_str().is_empty() => p = parent,
                    _ => return Ok(()),
                },
            }
        }
    }

    fn io_error(what: String, e: std::io::Error) -> Error {
        Error::new(ErrorKind::Backend, what)
            .with_operation("RunDirStore")
            .with_source(e)
    }

    /// Refuses anything but a regular file (a FIFO would hang, a directory cannot be a journal).
    fn regular_or_absent(path: &Path) -> Result<bool> {
        match std::fs::symlink_metadata(path) {
            Ok(m) if m.file_type().is_file() => Ok(true),
            Ok(_) => Err(Error::new(
                ErrorKind::Backend,
                format!("{} is not a regular file", path.display()),
            )
            .with_operation("RunDirStore")),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(false),
            Err(e) => Err(Self::io_error(format!("cannot read {}", path.display()), e)),
        }
    }

    fn read(&self, task: &TaskId) -> Result<Read> {
        let path = self.task_dir(task).join(JOURNAL_FILE);
        let empty = Read {
            records: Vec::new(),
            last_seq: 0,
            torn_at: None,
        };
        if !Self::regular_or_absent(&path)? {
            return Ok(empty);
        }
        let bytes = std::fs::read(&path)
            .map_err(|e| Self::io_error(format!("cannot read {}", path.display()), e))?;
        let mut read = empty;
        let mut offset = 0usize;
        let mut line_no = 0usize;
        while offset < bytes.len() {
            line_no += 1;
            let end = bytes[offset..].iter().position(|&b| b == b'\n');
            let Some(len) = end else {
                // No newline: what a kill or a full disk leaves mid-write. Not a record.
                read.torn_at = Some(offset as u64);
                break;
            };
            let line = &bytes[offset..offset + len];
            let at = |msg: String| {
                Error::new(
                    ErrorKind::Backend,
                    format!("{}:{line_no}: {msg}", path.display()),
                )
                .with_operation("RunDirStore")
            };
            let parsed: LineIn = serde_json::from_slice(line)
                .map_err(|e| at(format!("unreadable journal record: {e}")))?;
            let seq = parsed.seq.ok_or_else(|| {
                at("the record has no sequence number (`seq`); it was not written by this version of ace".into())
            })?;
            if seq != read.last_seq + 1 {
                return Err(at(format!(
                    "sequence number {seq} where {} was expected: records are missing or repeated",
                    read.last_seq + 1
                )));
            }
            read.last_seq = seq;
            read.records.push(parsed.record);
            offset += len + 1;
        }
        Ok(read)
    }

    /// Opens a task for writing once: lock it, truncate a torn tail, learn the next number.
    fn open_task<'a>(
        &self,
        open: &'a mut HashMap<TaskId, OpenTask>,
        task: &TaskId,
    ) -> Result<&'a mut OpenTask> {
        if !open.contains_key(task) {
            let dir = self.task_dir(task);
            if std::fs::symlink_metadata(&dir).is_ok_and(|m| !m.is_dir()) {
                return Err(Error::new(
                    ErrorKind::Backend,
                    format!("{} is not a directory", dir.display()),
                )
                .with_operation("RunDirStore"));
            }
            std::fs::create_dir_all(&dir)
                .map_err(|e| Self::io_error(format!("cannot create {}", dir.display()), e))?;
            let lock_path = dir.join(LOCK_FILE);
            Self::regular_or_absent(&lock_path)?;
            let mut lock = std::fs::OpenOptions::new()
                .create(true)
                .truncate(false)
                .read(true)
                .write(true)
                .open(&lock_path)
                .map_err(|e| Self::io_error(format!("cannot open {}", lock_path.display()), e))?;
            if lock.try_lock().is_err() {
                let holder = std::fs::read_to_string(&lock_path).unwrap_or_default();
                let holder = holder.trim();
                return Err(Error::new(
                    ErrorKind::NotReady,
                    format!(
                        "task {task} is running (pid {})",
                        if holder.is_empty() { "unknown" } else { holder }
                    ),
                )
                .with_operation("RunDirStore"));
            }
            let _ = lock.set_len(0);
            let _ = write!(lock, "{}", std::process::id());
            let _ = lock.sync_data();
            let read = self.read(task)?;
            if let Some(at) = read.torn_at {
                let path = dir.join(JOURNAL_FILE);
                tracing::warn!(
                    "{}: dropping a torn last line at byte {at} (a write that did not finish)",
                    path.display()
                );
                eprintln!(
                    "note: {}: dropped a torn last line at byte {at} (a write that did not finish)",
                    path.display()
                );
                std::fs::OpenOptions::new()
                    .write(true)
                    .open(&path)
                    .and_then(|f| f.set_len(at).and_then(|()| f.sync_data()))
                    .map_err(|e| {
                        Self::io_error(format!("cannot truncate {}", path.display()), e)
                    })?;
            }
            open.insert(
                task.clone(),
                OpenTask {
                    _lock: lock,
                    next_seq: read.last_seq + 1,
                },
            );
        }
        Ok(open.get_mut(task).expect("inserted above"))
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

    async fn claim(&self, task: &TaskId) -> Result<()> {
        let mut open = self.open.lock().unwrap();
        self.open_task(&mut open, task).map(|_| ())
    }

    async fn append(&self, task: &TaskId, record: &Record) -> Result<()> {
        let mut open = self.open.lock().unwrap();
        let t = self.open_task(&mut open, task)?;
        let mut line = serde_json::to_string(&LineOut {
            seq: t.next_seq,
            record,
        })
        .map_err(|e| Error::unexpected("journal record does not serialise").with_source(e))?;
        line.push('\n');
        let path = self.task_dir(task).join(JOURNAL_FILE);
        Self::regular_or_absent(&path)?;
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| Self::io_error(format!("cannot open {}", path.display()), e))?;
        let before = f
            .metadata()
            .map_err(|e| Self::io_error(format!("cannot stat {}", path.display()), e))?
            .len();
        if let Err(e) = f.write_all(line.as_bytes()).and_then(|_| f.sync_data()) {
            // Half a line must not stay: the next record would be glued onto it.
            let _ = f.set_len(before);
            return Err(Self::io_error(
                format!("cannot write {}", path.display()),
                e,
            ));
        }
        t.next_seq += 1;
        Ok(())
    }

    async fn load(&self, task: &TaskId) -> Result<Vec<Record>> {
        Ok(self.read(task)?.records)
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
        // Relative to the task's run directory: the journal stays true wherever the run
        // directory is moved or read from.
        Ok(Some(name.to_string()))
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

    fn lines(path: &Path) -> Vec<String> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(str::to_string)
            .collect()
    }

    #[tokio::test]
    async fn run_dir_round_trip_sequence_and_torn_tail() {
        let dir = tempfile::tempdir().unwrap();
        let store = RunDirStore::new(dir.path());
        let task = TaskId::new("t/../1");
        assert_eq!(task.as_str(), "t..1");
        store.append(&task, &said("a")).await.unwrap();
        store.append(&task, &said("b")).await.unwrap();
        assert_eq!(store.load(&task).await.unwrap(), vec![said("a"), said("b")]);
        let path = store.task_dir(&task).join(JOURNAL_FILE);
        assert!(
            lines(&path)[1].starts_with("{\"seq\":2,"),
            "{:?}",
            lines(&path)
        );
        drop(store);

        // A kill mid-write leaves half a line: loading skips it, the next writer truncates it
        // before appending, so the journal stays readable.
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap();
        f.write_all(b"{\"seq\":3,\"record\":\"sa").unwrap();
        let store = RunDirStore::new(dir.path());
        assert_eq!(store.load(&task).await.unwrap().len(), 2);
        store.append(&task, &said("c")).await.unwrap();
        assert_eq!(
            store.load(&task).await.unwrap(),
            vec![said("a"), said("b"), said("c")]
        );
        assert_eq!(lines(&path).len(), 3);
        assert!(lines(&path)[2].starts_with("{\"seq\":3,"));
        drop(store);

        // Corruption in the middle is an error naming the line; so is a gap or a repeat.
        std::fs::write(&path, "garbage\n{}\n").unwrap();
        let store = RunDirStore::new(dir.path());
        let err = store.load(&task).await.unwrap_err();
        assert!(err.to_string().contains(":1:"), "{err}");
        let good = lines(&{
            let d = tempfile::tempdir().unwrap();
            let s = RunDirStore::new(d.path());
            for t in ["a", "b", "c"] {
                s.append(&task, &said(t)).await.unwrap();
            }
            let p = s.task_dir(&task).join(JOURNAL_FILE);
            let copy = dir.path().join("copy.jsonl");
            std::fs::copy(&p, &copy).unwrap();
            copy
        });
        std::fs::write(&path, format!("{}\n{}\n", good[0], good[2])).unwrap();
        let err = store.load(&task).await.unwrap_err();
        assert!(
            err.to_string().contains(":2: sequence number 3 where 2"),
            "{err}"
        );
        std::fs::write(&path, format!("{}\n{}\n", good[0], good[0])).unwrap();
        assert!(store.load(&task).await.is_err());
        assert!(store.load(&TaskId::new("none")).await.unwrap().is_empty());
        let p = store
            .put_artifact(&task, "masks/a.png", b"x")
            .await
            .unwrap();
        assert_eq!(p.as_deref(), Some("masks/a.png"));
        assert!(store.task_dir(&task).join("masks/a.png").is_file());
        assert!(store.put_artifact(&task, "../x", b"x").await.is_err());
    }

    #[tokio::test]
    async fn a_second_writer_is_refused_while_the_first_holds_the_task() {
        let dir = tempfile::tempdir().unwrap();
        let task = TaskId::new("busy");
        let first = RunDirStore::new(dir.path());
        first.claim(&task).await.unwrap();
        first.append(&task, &said("a")).await.unwrap();
        let second = RunDirStore::new(dir.path());
        let err = second.append(&task, &said("b")).await.unwrap_err();
        assert_eq!(err.kind(), ErrorKind::NotReady);
        assert!(
            err.to_string().contains(&format!(
                "task busy is running (pid {})",
                std::process::id()
            )),
            "{err}"
        );
        // Reading is allowed; the lock goes with the first store.
        assert_eq!(second.load(&task).await.unwrap().len(), 1);
        drop(first);
        // Another test of this process may be forking a child right now: flock(2) locks are
        // shared with a forked child until it execs (the fd is close-on-exec), so the lock
        // can outlive `first` by that moment.
        let mut again = second.append(&task, &said("b")).await;
        for _ in 0..100 {
            if again.is_ok() {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
            again = second.append(&task, &said("b")).await;
        }
        again.unwrap();
        assert_eq!(second.load(&task).await.unwrap().len(), 2);
    }

    #[cfg(unix)]
    #[tokio::test]
    async fn non_regular_journals_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let store = RunDirStore::new(dir.path());
        let task = TaskId::new("fifo");
        std::fs::create_dir_all(store.task_dir(&task)).unwrap();
        let path = store.task_dir(&task).join(JOURNAL_FILE);
        let status = std::process::Command::new("mkfifo")
            .arg(&path)
            .status()
            .unwrap();
        assert!(status.success());
        let err = store.load(&task).await.unwrap_err();
        assert!(err.to_string().contains("is not a regular file"), "{err}");
        assert!(store.append(&task, &said("a")).await.is_err());
        let file_root = dir.path().join("plain-file");
        std::fs::write(&file_root, "x").unwrap();
        assert!(
            RunDirStore::new(file_root.join("runs"))
                .check_root()
                .is_err()
        );
        assert!(
            RunDirStore::new(dir.path().join("new/runs"))
                .check_root()
                .is_ok()
        );
    }
}
