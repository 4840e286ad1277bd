//! LeRobot datasets (format v3.0, what LeRobot 0.6 reads and writes), for demonstrations
//! recorded by `ace record` and for replaying a dataset's camera stream.
//!
//! The layout, checked against a dataset LeRobot itself wrote (`tools/lerobot/check_dataset.py`
//! loads ours with `LeRobotDataset`):
//! - `meta/info.json`: format, fps, features, totals, path patterns;
//! - `meta/stats.json`: per-feature `min/max/mean/std/count/q01…q99` (images per channel);
//! - `meta/tasks.parquet`: task text (the pandas index) → `task_index`;
//! - `meta/episodes/chunk-000/file-000.parquet`: one row per episode (length, data file, global
//!   row range, per-episode stats);
//! - `data/chunk-CCC/file-FFF.parquet`: the frames; images as `struct<bytes, path>` holding
//!   PNGs (LeRobot's `use_videos=False` layout, no video codec).
//!
//! The reader also replays datasets LeRobot wrote with its default `use_videos=True`
//! (`videos/<camera>/chunk-CCC/file-FFF.mp4`, decoded by the `ffmpeg` program, `video.rs`).
//!
//! Parquet and Arrow are the Apache `parquet` / `arrow` crates (Snappy compression).

mod info;
mod reader;
mod stats;
mod video;
mod writer;

pub use info::{Feature, Features, Info};
pub use reader::{DatasetReader, EpisodeEntry};
pub use writer::{DatasetSpec, DatasetWriter, FrameData, ImageFeature, SavedEpisode};

/// LeRobot's names of the SO-101's `observation.state` / `action` values, in bus order.
pub const SO101_NAMES: [&str; 6] = [
    "shoulder_pan.pos",
    "shoulder_lift.pos",
    "elbow_flex.pos",
    "wrist_flex.pos",
    "wrist_roll.pos",
    "gripper.pos",
];
