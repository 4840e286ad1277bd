//! `ace ui <run-dir>`: the console on a finished or killed run, from what its directory keeps:
//! the journal (workflow, dialogue, status), `events.jsonl` (every transition with its time,
//! written line by line as the run went, so a killed run keeps all but its last moments) and
//! the pictures under `masks/`, `overlays/` and `appearance/`.

use std::path::Path;

use ace_core::memory::{JOURNAL_FILE, RunDirStore};
use ace_core::{Event, Memory, MemoryStore, TaskId};

use crate::hub::{Console, Push, memory_push};

/// The file `ace run` writes every engine event to, one JSON object per line.
pub const EVENTS_FILE: &str = "events.jsonl";

/// The run directory's pictures, as paths relative to it, sorted.
fn pictures(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for sub in ["masks", "overlays", "appearance"] {
        if let Ok(entries) = std::fs::read_dir(dir.join(sub)) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().to_string();
                if name.ends_with(".png") {
                    out.push(format!("{sub}/{name}"));
                }
            }
        }
    }
    out.sort();
    out
}

impl Console {
    /// A console showing the run in `dir` (a task's run directory, holding `journal.jsonl`).
    ///
    /// # Errors
    /// A sentence when `dir` is no run directory or its journal cannot be read.
    pub async fn look_back(dir: &Path) -> Result<Console, String> {
        if !dir.join(JOURNAL_FILE).is_file() {
            return Err(format!(
                "{} is not a run directory: it has no {JOURNAL_FILE} (a run directory is <[memory] path>/<task>, e.g. runs/run-…)",
                dir.display()
            ));
        }
        let dir = dir
            .canonicalize()
            .map_err(|e| format!("cannot open {}: {e}", dir.display()))?;
        let (root, task) = match (dir.parent(), dir.file_name()) {
            (Some(r), Some(t)) => (r.to_path_buf(), TaskId::new(t.to_string_lossy())),
            _ => return Err(format!("{} is not a run directory", dir.display())),
        };
        let records = RunDirStore::new(root)
            .load(&task)
            .await
            .map_err(|e| format!("cannot read the journal of {}: {e}", dir.display()))?;
        let console = Console::new();
        console.set_run_dir(dir.clone());
        console.push(Push::Hello {
            task: task.to_string(),
            mode: "look-back",
            artifacts: pictures(&dir),
        });
        // The journal's final word first: the workflow and dialogue beside every moment of
        // the timeline.
        console.push(memory_push(&Memory::replay(&records)));
        let mut skipped = 0usize;
        match std::fs::read_to_string(dir.join(EVENTS_FILE)) {
            Ok(text) => {
                for line in text.lines().filter(|l| !l.trim().is_empty()) {
                    match serde_json::from_str::<Event>(line) {
                        Ok(event) => console.push(Push::Event { event }),
                        // A line cut short by a kill, or an event of a newer ace.
                        Err(_) => skipped += 1,
                    }
                }
            }
            Err(_) => skipped = usize::MAX,
        }
        console.close(match skipped {
            0 => "looked back on from the run directory".to_string(),
            usize::MAX => format!(
                "this run directory has no {EVENTS_FILE}: the timeline is empty, the workflow and dialogue come from the journal"
            ),
            n => format!("looked back on from the run directory ({n} unreadable event line(s) skipped)"),
        });
        Ok(console)
    }
}
