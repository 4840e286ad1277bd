//! Reading a dataset back: its info, episodes table, vectors and image streams (for the replay
//! camera and for checks of what was recorded).

use std::fs::File;
use std::path::{Path, PathBuf};

use ace_core::{Error, Result};
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Int64Type};
use arrow_array::{Array, RecordBatch};
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::info::{CODEBASE_VERSION, Info, chunk_file};

/// One row of the episodes table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeEntry {
    /// Its index.
    pub index: u64,
    /// Frames.
    pub length: u64,
    /// Its data file's chunk and file index.
    pub data_file: (u64, u64),
    /// Its rows' global indices, `from..to`.
    pub range: (u64, u64),
    /// Task texts.
    pub tasks: Vec<String>,
}

/// A LeRobot v3.0 dataset on disk.
#[derive(Debug, Clone)]
pub struct DatasetReader {
    root: PathBuf,
    info: Info,
    episodes: Vec<EpisodeEntry>,
    /// The episodes table's files (for the per-camera video columns, read when asked).
    episode_files: Vec<PathBuf>,
}

fn bad(root: &Path, what: impl std::fmt::Display) -> Error {
    Error::config(format!(
        "{}: not a readable LeRobot dataset: {what}",
        root.display()
    ))
}

/// The batches of a parquet file, only the named root columns.
fn read_columns(path: &Path, columns: &[&str]) -> Result<Vec<RecordBatch>> {
    let file = File::open(path).map_err(|e| bad(path, format!("cannot open: {e}")))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| bad(path, format!("parquet: {e}")))?;
    let schema = builder.schema().clone();
    let mut roots = Vec::new();
    for c in columns {
        roots.push(
            schema
                .index_of(c)
                .map_err(|_| bad(path, format!("no column `{c}`")))?,
        );
    }
    let mask = ProjectionMask::roots(builder.parquet_schema(), roots);
    builder
        .with_projection(mask)
        .build()
        .map_err(|e| bad(path, format!("parquet: {e}")))?
        .map(|b| b.map_err(|e| bad(path, format!("parquet: {e}"))))
        .collect()
}

fn int_column(b: &RecordBatch, name: &str, path: &Path) -> Result<Vec<u64>> {
    let col = b
        .column_by_name(name)
        .ok_or_else(|| bad(path, format!("no column `{name}`")))?;
    let ints = col
        .as_primitive_opt::<Int64Type>()
        .ok_or_else(|| bad(path, format!("`{name}` is not int64")))?;
    Ok(ints.values().iter().map(|v| *v as u64).collect())
}

impl DatasetReader {
    /// Opens the dataset at `root` (its `meta/info.json` and episodes table).
    ///
    /// # Errors
    /// `Config` naming the file when something is missing, of another format version, or
    /// malformed.
    pub fn open(root: impl Into<PathBuf>) -> Result<Self> {
        let root = root.into();
        let info_path = root.join("meta/info.json");
        let text = std::fs::read_to_string(&info_path)
            .map_err(|e| bad(&root, format!("{}: {e}", info_path.display())))?;
        let info: Info = serde_json::from_str(&text)
            .map_err(|e| bad(&root, format!("{}: {e}", info_path.display())))?;
        if info.codebase_version != CODEBASE_VERSION {
            return Err(bad(
                &root,
                format!(
                    "format {} (this reader reads {CODEBASE_VERSION}; LeRobot's \
                     `convert_dataset_v21_to_v30` converts older ones)",
                    info.codebase_version
                ),
            ));
        }
        let mut episodes = Vec::new();
        let dir = root.join("meta/episodes");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|e| bad(&root, format!("{}: {e}", dir.display())))?
            .filter_map(|d| d.ok().map(|d| d.path()))
            .flat_map(|chunk| {
                std::fs::read_dir(chunk)
                    .into_iter()
                    .flatten()
                    .filter_map(|f| f.ok().map(|f| f.path()))
            })
            .filter(|p| p.extension().is_some_and(|e| e == "parquet"))
            .collect();
        files.sort();
        for f in &files {
            let cols = [
                "episode_index",
                "length",
                "data/chunk_index",
                "data/file_index",
                "dataset_from_index",
                "dataset_to_index",
                "tasks",
            ];
            for b in read_columns(f, &cols)? {
                let [idx, len, chunk, file, from, to] =
                    [0, 1, 2, 3, 4, 5].map(|i| int_column(&b, cols[i], f));
                let (idx, len, chunk, file, from, to) = (idx?, len?, chunk?, file?, from?, to?);
                let tasks = b
                    .column_by_name("tasks")
                    .and_then(|c| c.as_list_opt::<i32>())
                    .ok_or_else(|| bad(f, "`tasks` is not a list of strings"))?;
                for i in 0..b.num_rows() {
                    let t = tasks.value(i);
                    let texts = t
                        .as_string_opt::<i32>()
                        .ok_or_else(|| bad(f, "`tasks` is not a list of strings"))?;
                    episodes.push(EpisodeEntry {
                        index: idx[i],
                        length: len[i],
                        data_file: (chunk[i], file[i]),
                        range: (from[i], to[i]),
                        tasks: (0..texts.len())
                            .map(|k| texts.value(k).to_string())
                            .collect(),
                    });
                }
            }
        }
        episodes.sort_by_key(|e| e.index);
        Ok(DatasetReader {
            root,
            info,
            episodes,
            episode_files: files,
        })
    }

    /// `meta/info.json`.
    pub fn info(&self) -> &Info {
        &self.info
    }

    /// The episodes table.
    pub fn episodes(&self) -> &[EpisodeEntry] {
        &self.episodes
    }

    /// The dataset's directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    fn episode(&self, episode: u64) -> Result<&EpisodeEntry> {
        self.episodes
            .iter()
            .find(|e| e.index == episode)
            .ok_or_else(|| {
                bad(
                    &self.root,
                    format!("no episode {episode} (it has {})", self.episodes.len()),
                )
            })
    }

    /// The rows of `episode` in its data file, only the `columns` asked for.
    fn episode_rows(&self, episode: u64, columns: &[&str]) -> Result<Vec<RecordBatch>> {
        let e = self.episode(episode)?;
        let path = self
            .root
            .join(chunk_file("data", e.data_file.0, e.data_file.1));
        let mut cols = columns.to_vec();
        cols.push("episode_index");
        let batches = read_columns(&path, &cols)?;
        let mut out = Vec::new();
        for b in batches {
            let ep = int_column(&b, "episode_index", &path)?;
            let keep: arrow_array::BooleanArray = ep.iter().map(|v| Some(*v == episode)).collect();
            out.push(
                arrow_select::filter::filter_record_batch(&b, &keep)
                    .map_err(|e| bad(&path, format!("arrow: {e}")))?,
            );
        }
        Ok(out)
    }

    /// A float vector feature (`action`, `observation.state`) of every frame of `episode`.
    ///
    /// # Errors
    /// `Config` when the feature is missing or not a fixed-size float list.
    pub fn vectors(&self, episode: u64, key: &str) -> Result<Vec<Vec<f32>>> {
        let mut out = Vec::new();
        for b in self.episode_rows(episode, &[key])? {
            let col = b
                .column_by_name(key)
                .and_then(|c| c.as_fixed_size_list_opt())
                .ok_or_else(|| bad(&self.root, format!("`{key}` is not a fixed-size list")))?;
            for i in 0..col.len() {
                let row = col.value(i);
                let v = row
                    .as_primitive_opt::<Float32Type>()
                    .ok_or_else(|| bad(&self.root, format!("`{key}` is not float32")))?;
                out.push(v.values().to_vec());
            }
        }
        Ok(out)
    }

    /// The encoded images (PNG or JPEG bytes, as stored) and timestamps of an image feature
    /// over every frame of `episode`.
    ///
    /// # Errors
    /// `Unsupported` for a feature stored as video (its frames are no images to hand out
    /// encoded: [`DatasetReader::video_frames`] decodes them); `Config` for a missing feature.
    pub fn images(&self, episode: u64, key: &str) -> Result<Vec<(f64, Vec<u8>)>> {
        match self.info.features.get(key).map(|f| f.dtype.as_str()) {
            Some("image") => {}
            Some("video") => {
                return Err(Error::unsupported(format!(
                    "{}: `{key}` is stored as video: `DatasetReader::video_frames` decodes it",
                    self.root.display()
                )));
            }
            Some(other) => {
                return Err(bad(
                    &self.root,
                    format!("`{key}` is a {other}, not an image"),
                ));
            }
            None => {
                let keys: Vec<&str> = self
                    .info
                    .features
                    .0
                    .iter()
                    .filter(|(_, f)| f.dtype == "image" || f.dtype == "video")
                    .map(|(k, _)| k.as_str())
                    .collect();
                return Err(bad(
                    &self.root,
                    format!("no feature `{key}` (its images: {})", keys.join(", ")),
                ));
            }
        }
        let mut out = Vec::new();
        for b in self.episode_rows(episode, &[key, "timestamp"])? {
            let images = b
                .column_by_name(key)
                .and_then(|c| c.as_struct_opt())
                .ok_or_else(|| bad(&self.root, format!("`{key}` is not an image struct")))?;
            let bytes = images
                .column_by_name("bytes")
                .and_then(|c| c.as_binary_opt::<i32>())
                .ok_or_else(|| bad(&self.root, format!("`{key}` has no `bytes`")))?;
            let ts = b
                .column_by_name("timestamp")
                .and_then(|c| c.as_primitive_opt::<Float32Type>())
                .ok_or_else(|| bad(&self.root, "`timestamp` is not float32"))?;
            for i in 0..b.num_rows() {
                out.push((ts.value(i) as f64, bytes.value(i).to_vec()));
            }
        }
        Ok(out)
    }

    /// The frames of a camera stored as video (LeRobot's `use_videos=True`) over every frame
    /// of `episode`, decoded to RGB, with each frame's timestamp within the episode.
    ///
    /// # Errors
    /// `Config` when the feature is no video, the episodes table lacks its video columns, or
    /// the file decodes to another number of frames than the episode has; `Unsupported` when
    /// the `ffmpeg` program is missing.
    pub fn video_frames(&self, episode: u64, key: &str) -> Result<Vec<(f64, image::RgbImage)>> {
        let feature = self
            .info
            .features
            .get(key)
            .filter(|f| f.dtype == "video")
            .ok_or_else(|| bad(&self.root, format!("`{key}` is not a video feature")))?;
        // LeRobot's image shapes are (height, width, channels).
        let (height, width) = match feature.shape.as_slice() {
            [h, w, 3] => (*h as u32, *w as u32),
            other => {
                return Err(bad(
                    &self.root,
                    format!("`{key}` has shape {other:?}, not (height, width, 3)"),
                ));
            }
        };
        let (chunk, file, from_s) = self.video_span(episode, key)?;
        let pattern = self.info.video_path.as_deref().ok_or_else(|| {
            bad(
                &self.root,
                "meta/info.json has video features but no `video_path`",
            )
        })?;
        let rel = pattern
            .replace("{video_key}", key)
            .replace("{chunk_index:03d}", &format!("{chunk:03}"))
            .replace("{file_index:03d}", &format!("{file:03}"));
        let times: Vec<f64> = self
            .episode_rows(episode, &["timestamp"])?
            .iter()
            .map(|b| {
                b.column_by_name("timestamp")
                    .and_then(|c| c.as_primitive_opt::<Float32Type>())
                    .map(|t| t.values().iter().map(|v| *v as f64).collect::<Vec<_>>())
                    .ok_or_else(|| bad(&self.root, "`timestamp` is not float32"))
            })
            .collect::<Result<Vec<_>>>()?
            .concat();
        let frames =
            super::video::decode(&self.root.join(rel), from_s, times.len(), (width, height))?;
        Ok(times.into_iter().zip(frames).collect())
    }

    /// Where `episode` of camera `key` lies in the videos: chunk, file and start (seconds).
    fn video_span(&self, episode: u64, key: &str) -> Result<(u64, u64, f64)> {
        let cols = [
            "episode_index".to_string(),
            format!("videos/{key}/chunk_index"),
            format!("videos/{key}/file_index"),
            format!("videos/{key}/from_timestamp"),
        ];
        let names: Vec<&str> = cols.iter().map(String::as_str).collect();
        for f in &self.episode_files {
            for b in read_columns(f, &names)? {
                let idx = int_column(&b, &cols[0], f)?;
                let Some(row) = idx.iter().position(|i| *i == episode) else {
                    continue;
                };
                let chunk = int_column(&b, &cols[1], f)?[row];
                let file = int_column(&b, &cols[2], f)?[row];
                let from = b
                    .column_by_name(&cols[3])
                    .and_then(|c| c.as_primitive_opt::<arrow_array::types::Float64Type>())
                    .ok_or_else(|| bad(f, format!("`{}` is not float64", cols[3])))?
                    .value(row);
                return Ok((chunk, file, from));
            }
        }
        Err(bad(
            &self.root,
            format!("no episode {episode} in the episodes table"),
        ))
    }
}
