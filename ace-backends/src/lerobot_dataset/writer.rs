//! Writing a dataset: frames buffered per episode, each saved episode one data file, and the
//! metadata rewritten (atomically) after every episode, so a crash or Ctrl-C loses at most the
//! episode being recorded.

use std::collections::BTreeMap;
use std::fs;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use ace_core::{Error, Result};
use arrow_array::builder::{Float64Builder, Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StringArray,
    StructArray,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use serde_json::{Value, json};

use super::info::{CHUNKS_SIZE, CODEBASE_VERSION, DATA_PATH, Feature, Features, Info, chunk_file};
use super::stats::{Shape, Stats, downsample_stride, rgb_histograms, sample_indices};

/// One camera-like image feature (RGB8, stored as PNG in the data files).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageFeature {
    /// Its key, e.g. `observation.images.front` or `observation.images.mask`.
    pub key: String,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
}

/// What a dataset holds: the robot, the rate, the joint names (one per `observation.state` and
/// `action` value) and the image features.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSpec {
    /// Frames per second.
    pub fps: u32,
    /// LeRobot's robot name, e.g. `so101_follower`.
    pub robot_type: String,
    /// `observation.state` / `action` names, e.g. `shoulder_pan.pos`.
    pub joint_names: Vec<String>,
    /// Images per frame, in this order.
    pub images: Vec<ImageFeature>,
}

impl DatasetSpec {
    /// The features LeRobot's `info.json` declares, in LeRobot's order.
    pub fn features(&self) -> Features {
        let vector = |n: usize| Feature {
            dtype: "float32".into(),
            shape: vec![n as u64],
            names: Some(json!(self.joint_names)),
        };
        let scalar = |dtype: &str| Feature {
            dtype: dtype.into(),
            shape: vec![1],
            names: None,
        };
        let n = self.joint_names.len();
        let mut f = vec![
            ("action".to_string(), vector(n)),
            ("observation.state".to_string(), vector(n)),
        ];
        for im in &self.images {
            f.push((
                im.key.clone(),
                Feature {
                    dtype: "image".into(),
                    shape: vec![im.height as u64, im.width as u64, 3],
                    names: Some(json!(["height", "width", "channels"])),
                },
            ));
        }
        f.push(("timestamp".into(), scalar("float32")));
        for k in ["frame_index", "episode_index", "index", "task_index"] {
            f.push((k.into(), scalar("int64")));
        }
        Features(f)
    }
}

/// One frame: the state observed, the action sent, the images (RGB8, interleaved, in
/// [`DatasetSpec::images`] order) and the task text.
#[derive(Debug, Clone, Copy)]
pub struct FrameData<'a> {
    /// `observation.state`.
    pub state: &'a [f32],
    /// `action`.
    pub action: &'a [f32],
    /// One RGB8 buffer per image feature.
    pub images: &'a [&'a [u8]],
    /// The task text (one per episode in practice).
    pub task: &'a str,
}

/// What [`DatasetWriter::save_episode`] saved.
#[derive(Debug, Clone, PartialEq)]
pub struct SavedEpisode {
    /// Its index in the dataset.
    pub index: u64,
    /// Frames.
    pub frames: u64,
    /// Its data file, relative to the dataset root.
    pub data_file: String,
}

struct EpisodeMeta {
    index: u64,
    tasks: Vec<String>,
    length: u64,
    chunk: u64,
    file: u64,
    from: u64,
    to: u64,
    stats: Vec<(String, Stats, Shape)>,
}

#[derive(Default)]
struct Buffer {
    state: Vec<Vec<f64>>,
    action: Vec<Vec<f64>>,
    /// Per image feature, per frame: PNG bytes.
    png: Vec<Vec<Vec<u8>>>,
    /// Per image feature, per frame: channel histograms of the downsampled image.
    hists: Vec<Vec<[[u64; 256]; 3]>>,
    task_index: Vec<i64>,
}

impl Buffer {
    /// An empty episode buffer for `images` image features.
    fn for_images(images: usize) -> Self {
        Buffer {
            png: vec![Vec::new(); images],
            hists: vec![Vec::new(); images],
            ..Buffer::default()
        }
    }
}

/// Writes a LeRobot v3.0 dataset with images stored in the data files (LeRobot's
/// `use_videos=False` layout): no video codec is involved and every frame is lossless.
pub struct DatasetWriter {
    root: PathBuf,
    spec: DatasetSpec,
    tasks: Vec<String>,
    episodes: Vec<EpisodeMeta>,
    buf: Buffer,
}

impl std::fmt::Debug for DatasetWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DatasetWriter")
            .field("root", &self.root)
            .field("episodes", &self.episodes.len())
            .finish()
    }
}

fn io_err(path: &Path, what: &str, e: impl std::fmt::Display) -> Error {
    Error::config(format!("{}: cannot {what}: {e}", path.display()))
}

/// Writes `bytes` to `path` through a temporary file and a rename, so readers see the old file
/// or the new one, never half of one.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent() {
        fs::create_dir_all(dir).map_err(|e| io_err(dir, "create the directory", e))?;
    }
    let tmp = path.with_extension("tmp");
    fs::write(&tmp, bytes).map_err(|e| io_err(&tmp, "write", e))?;
    fs::rename(&tmp, path).map_err(|e| io_err(path, "replace", e))
}

fn parquet_bytes(batch: &RecordBatch) -> Result<Vec<u8>> {
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build();
    let mut out = Vec::new();
    let mut w = ArrowWriter::try_new(&mut out, batch.schema(), Some(props))
        .map_err(|e| Error::backend(format!("parquet: {e}")))?;
    w.write(batch)
        .map_err(|e| Error::backend(format!("parquet: {e}")))?;
    w.close()
        .map_err(|e| Error::backend(format!("parquet: {e}")))?;
    Ok(out)
}

fn item(dt: DataType) -> Arc<Field> {
    Arc::new(Field::new("element", dt, true))
}

fn fixed_list(rows: &[Vec<f64>], n: usize) -> Result<ArrayRef> {
    let flat: Float32Array = rows.iter().flatten().map(|v| *v as f32).collect();
    FixedSizeListArray::try_new(item(DataType::Float32), n as i32, Arc::new(flat), None)
        .map(|a| Arc::new(a) as ArrayRef)
        .map_err(|e| Error::backend(format!("arrow: {e}")))
}

fn image_column(png: &[Vec<u8>]) -> ArrayRef {
    let bytes = BinaryArray::from_iter_values(png.iter());
    let paths = StringArray::from_iter_values((0..png.len()).map(|i| format!("frame-{i:06}.png")));
    Arc::new(StructArray::from(vec![
        (
            Arc::new(Field::new("bytes", DataType::Binary, true)),
            Arc::new(bytes) as ArrayRef,
        ),
        (
            Arc::new(Field::new("path", DataType::Utf8, true)),
            Arc::new(paths) as ArrayRef,
        ),
    ]))
}

/// The `datasets` library's description of the data file's columns (the `huggingface` schema
/// metadata that `datasets` reads when a file is opened on its own).
fn hf_features(spec: &DatasetSpec) -> Value {
    let n = spec.joint_names.len();
    let list =
        json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": n, "_type": "List"});
    let mut m = serde_json::Map::new();
    m.insert("action".into(), list.clone());
    m.insert("observation.state".into(), list);
    for im in &spec.images {
        m.insert(im.key.clone(), json!({"_type": "Image"}));
    }
    m.insert(
        "timestamp".into(),
        json!({"dtype": "float32", "_type": "Value"}),
    );
    for k in ["frame_index", "episode_index", "index", "task_index"] {
        m.insert(k.into(), json!({"dtype": "int64", "_type": "Value"}));
    }
    json!({"info": {"features": m}})
}

/// A list column of one statistic over episodes: `list<double>` per episode for vectors,
/// `list<list<list<double>>>` (`C × 1 × 1`) for images.
fn stat_column(values: &[&[f64]], shape: Shape) -> ArrayRef {
    match shape {
        Shape::Vector => {
            let mut b = ListBuilder::new(Float64Builder::new()).with_field(item(DataType::Float64));
            for v in values {
                b.values().append_slice(v);
                b.append(true);
            }
            Arc::new(b.finish())
        }
        Shape::Image => {
            let inner = ListBuilder::new(Float64Builder::new()).with_field(item(DataType::Float64));
            let inner_t = DataType::List(item(DataType::Float64));
            let mid = ListBuilder::new(inner).with_field(item(inner_t.clone()));
            let mut b = ListBuilder::new(mid).with_field(item(DataType::List(item(inner_t))));
            for v in values {
                for x in *v {
                    b.values().values().values().append_value(*x);
                    b.values().values().append(true);
                    b.values().append(true);
                }
                b.append(true);
            }
            Arc::new(b.finish())
        }
    }
}

fn count_column(counts: &[u64]) -> ArrayRef {
    let mut b = ListBuilder::new(Int64Builder::new()).with_field(item(DataType::Int64));
    for c in counts {
        b.values().append_value(*c as i64);
        b.append(true);
    }
    Arc::new(b.finish())
}

fn batch(columns: Vec<(String, ArrayRef)>, metadata: Vec<(&str, String)>) -> Result<RecordBatch> {
    let fields: Vec<Field> = columns
        .iter()
        .map(|(n, a)| Field::new(n, a.data_type().clone(), true))
        .collect();
    let schema = Schema::new(fields).with_metadata(
        metadata
            .into_iter()
            .map(|(k, v)| (k.to_string(), v))
            .collect::<std::collections::HashMap<_, _>>(),
    );
    RecordBatch::try_new(
        Arc::new(schema),
        columns.into_iter().map(|(_, a)| a).collect(),
    )
    .map_err(|e| Error::backend(format!("arrow: {e}")))
}

impl DatasetWriter {
    /// A new, empty dataset at `root`.
    ///
    /// # Errors
    /// `Config` when `root` already holds a dataset or files (nothing there is touched), or
    /// the spec is unusable (no joints, fps 0, an image of size 0 or a key used twice).
    pub fn create(root: impl Into<PathBuf>, spec: DatasetSpec) -> Result<Self> {
        let root = root.into();
        if root.exists()
            && fs::read_dir(&root)
                .map_err(|e| io_err(&root, "read", e))?
                .next()
                .is_some()
        {
            return Err(Error::config(format!(
                "{}: exists and is not empty; record into a new directory (nothing was changed)",
                root.display()
            )));
        }
        if spec.fps == 0 || spec.joint_names.is_empty() {
            return Err(Error::config(
                "a dataset needs fps > 0 and at least one joint name",
            ));
        }
        let mut keys: Vec<&str> = spec.images.iter().map(|i| i.key.as_str()).collect();
        keys.sort_unstable();
        if keys.windows(2).any(|w| w[0] == w[1])
            || spec.images.iter().any(|i| i.width == 0 || i.height == 0)
        {
            return Err(Error::config(
                "dataset images need distinct keys and non-zero sizes",
            ));
        }
        fs::create_dir_all(&root).map_err(|e| io_err(&root, "create the directory", e))?;
        let buf = Buffer::for_images(spec.images.len());
        Ok(DatasetWriter {
            root,
            spec,
            tasks: Vec::new(),
            episodes: Vec::new(),
            buf,
        })
    }

    /// The dataset's directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// What the dataset holds.
    pub fn spec(&self) -> &DatasetSpec {
        &self.spec
    }

    /// Frames per second.
    pub fn fps(&self) -> u32 {
        self.spec.fps
    }

    /// Episodes saved so far.
    pub fn episodes(&self) -> u64 {
        self.episodes.len() as u64
    }

    /// Frames buffered for the episode being recorded.
    pub fn pending_frames(&self) -> usize {
        self.buf.state.len()
    }

    /// Adds one frame to the episode being recorded.
    ///
    /// # Errors
    /// `Config` when a vector's length or an image's size differs from the spec, or a value is
    /// not finite; the frame is not added.
    pub fn add_frame(&mut self, frame: FrameData<'_>) -> Result<()> {
        let n = self.spec.joint_names.len();
        for (what, v) in [("observation.state", frame.state), ("action", frame.action)] {
            if v.len() != n {
                return Err(Error::config(format!(
                    "{what} has {} values; the dataset's joints are {n}",
                    v.len()
                )));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(Error::config(format!("{what} holds a non-finite value")));
            }
        }
        if frame.images.len() != self.spec.images.len() {
            return Err(Error::config(format!(
                "the frame has {} images; the dataset has {}",
                frame.images.len(),
                self.spec.images.len()
            )));
        }
        let mut pngs = Vec::with_capacity(frame.images.len());
        let mut hists = Vec::with_capacity(frame.images.len());
        for (spec, rgb) in self.spec.images.iter().zip(frame.images) {
            let want = (spec.width * spec.height * 3) as usize;
            if rgb.len() != want {
                return Err(Error::config(format!(
                    "{}: {} bytes; {}×{} RGB is {want}",
                    spec.key,
                    rgb.len(),
                    spec.width,
                    spec.height
                )));
            }
            pngs.push(encode_png(rgb, spec.width, spec.height)?);
            hists.push(rgb_histograms(
                rgb,
                spec.width,
                spec.height,
                downsample_stride(spec.width, spec.height),
            ));
        }
        let task = match self.tasks.iter().position(|t| t == frame.task) {
            Some(i) => i,
            None => {
                self.tasks.push(frame.task.to_string());
                self.tasks.len() - 1
            }
        };
        let b = &mut self.buf;
        b.state
            .push(frame.state.iter().map(|v| *v as f64).collect());
        b.action
            .push(frame.action.iter().map(|v| *v as f64).collect());
        for (i, (p, h)) in pngs.into_iter().zip(hists).enumerate() {
            b.png[i].push(p);
            b.hists[i].push(h);
        }
        b.task_index.push(task as i64);
        Ok(())
    }

    /// Drops the frames of the episode being recorded (a failed demonstration).
    pub fn discard_episode(&mut self) {
        self.buf = Buffer::for_images(self.spec.images.len());
        // Tasks no saved episode uses are dropped too.
        let used: std::collections::BTreeSet<&String> =
            self.episodes.iter().flat_map(|e| &e.tasks).collect();
        let keep: Vec<String> = self
            .tasks
            .iter()
            .filter(|t| used.contains(t))
            .cloned()
            .collect();
        self.tasks = keep;
    }

    /// Saves the buffered frames as the next episode: its data file, then the metadata.
    ///
    /// # Errors
    /// `Config` for an empty episode; file errors name the path.
    pub fn save_episode(&mut self) -> Result<SavedEpisode> {
        let len = self.buf.state.len();
        if len == 0 {
            return Err(Error::config("an episode needs at least one frame"));
        }
        let index = self.episodes.len() as u64;
        let from = self.episodes.last().map_or(0, |e| e.to);
        let (chunk, file) = (index / CHUNKS_SIZE, index % CHUNKS_SIZE);
        let fps = self.spec.fps as f64;
        let b = std::mem::take(&mut self.buf);
        let frame_index: Vec<i64> = (0..len as i64).collect();
        let timestamps: Vec<f32> = frame_index
            .iter()
            .map(|i| (*i as f64 / fps) as f32)
            .collect();
        let global: Vec<i64> = (from as i64..(from + len as u64) as i64).collect();

        // Statistics, in the features' order.
        let scalar =
            |v: Vec<f64>| Stats::of_rows(&v.into_iter().map(|x| vec![x]).collect::<Vec<_>>());
        let mut stats: Vec<(String, Stats, Shape)> = Vec::new();
        let mut push = |k: &str, s: Option<Stats>, shape| {
            if let Some(s) = s {
                stats.push((k.to_string(), s, shape));
            }
        };
        push("action", Stats::of_rows(&b.action), Shape::Vector);
        push("observation.state", Stats::of_rows(&b.state), Shape::Vector);
        let picks = sample_indices(len);
        for (i, im) in self.spec.images.iter().enumerate() {
            let mut h = [[0u64; 256]; 3];
            for &f in &picks {
                for (c, hc) in h.iter_mut().enumerate() {
                    for (k, v) in hc.iter_mut().enumerate() {
                        *v += b.hists[i][f][c][k];
                    }
                }
            }
            push(
                &im.key,
                Stats::of_histograms(&h, picks.len() as u64),
                Shape::Image,
            );
        }
        push(
            "timestamp",
            scalar(timestamps.iter().map(|t| *t as f64).collect()),
            Shape::Vector,
        );
        push(
            "frame_index",
            scalar(frame_index.iter().map(|v| *v as f64).collect()),
            Shape::Vector,
        );
        push(
            "episode_index",
            scalar(vec![index as f64; len]),
            Shape::Vector,
        );
        push(
            "index",
            scalar(global.iter().map(|v| *v as f64).collect()),
            Shape::Vector,
        );
        push(
            "task_index",
            scalar(b.task_index.iter().map(|v| *v as f64).collect()),
            Shape::Vector,
        );

        // The data file.
        let n = self.spec.joint_names.len();
        let mut cols: Vec<(String, ArrayRef)> = vec![
            ("action".into(), fixed_list(&b.action, n)?),
            ("observation.state".into(), fixed_list(&b.state, n)?),
        ];
        for (i, im) in self.spec.images.iter().enumerate() {
            cols.push((im.key.clone(), image_column(&b.png[i])));
        }
        cols.push((
            "timestamp".into(),
            Arc::new(Float32Array::from(timestamps)) as ArrayRef,
        ));
        cols.push((
            "frame_index".into(),
            Arc::new(Int64Array::from(frame_index)),
        ));
        cols.push((
            "episode_index".into(),
            Arc::new(Int64Array::from(vec![index as i64; len])),
        ));
        cols.push(("index".into(), Arc::new(Int64Array::from(global))));
        cols.push((
            "task_index".into(),
            Arc::new(Int64Array::from(b.task_index.clone())),
        ));
        let data = batch(
            cols,
            vec![("huggingface", hf_features(&self.spec).to_string())],
        )?;
        let rel = chunk_file("data", chunk, file);
        write_atomic(&self.root.join(&rel), &parquet_bytes(&data)?)?;

        let mut tasks: Vec<String> = Vec::new();
        for t in &b.task_index {
            let name = &self.tasks[*t as usize];
            if !tasks.contains(name) {
                tasks.push(name.clone());
            }
        }
        self.episodes.push(EpisodeMeta {
            index,
            tasks,
            length: len as u64,
            chunk,
            file,
            from,
            to: from + len as u64,
            stats,
        });
        self.buf = Buffer::for_images(self.spec.images.len());
        self.write_meta()?;
        Ok(SavedEpisode {
            index,
            frames: len as u64,
            data_file: rel,
        })
    }

    /// `meta/`: the episodes table, the tasks, the statistics and `info.json` (last, so a
    /// reader that finds it finds the rest).
    fn write_meta(&self) -> Result<()> {
        let eps = &self.episodes;
        let ints = |f: &dyn Fn(&EpisodeMeta) -> u64| -> ArrayRef {
            Arc::new(Int64Array::from(
                eps.iter().map(|e| f(e) as i64).collect::<Vec<_>>(),
            ))
        };
        let mut tasks = ListBuilder::new(StringBuilder::new()).with_field(item(DataType::Utf8));
        for e in eps {
            for t in &e.tasks {
                tasks.values().append_value(t);
            }
            tasks.append(true);
        }
        let mut cols: Vec<(String, ArrayRef)> = vec![
            ("episode_index".into(), ints(&|e| e.index)),
            ("tasks".into(), Arc::new(tasks.finish())),
            ("length".into(), ints(&|e| e.length)),
            ("data/chunk_index".into(), ints(&|e| e.chunk)),
            ("data/file_index".into(), ints(&|e| e.file)),
            ("dataset_from_index".into(), ints(&|e| e.from)),
            ("dataset_to_index".into(), ints(&|e| e.to)),
        ];
        let mut global: BTreeMap<usize, (String, Shape, Vec<&Stats>)> = BTreeMap::new();
        if let Some(first) = eps.first() {
            for (k, (key, _, shape)) in first.stats.iter().enumerate() {
                let per: Vec<&Stats> = eps.iter().map(|e| &e.stats[k].1).collect();
                for (s, stat_key) in [
                    "min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99",
                ]
                .iter()
                .enumerate()
                {
                    let name = format!("stats/{key}/{stat_key}");
                    let col = match s {
                        4 => count_column(&per.iter().map(|p| p.count).collect::<Vec<_>>()),
                        _ => {
                            let vals: Vec<&[f64]> = per
                                .iter()
                                .map(|p| match s {
                                    0 => p.min.as_slice(),
                                    1 => p.max.as_slice(),
                                    2 => p.mean.as_slice(),
                                    3 => p.std.as_slice(),
                                    q => p.quantiles[q - 5].as_slice(),
                                })
                                .collect();
                            stat_column(&vals, *shape)
                        }
                    };
                    cols.push((name, col));
                }
                global.insert(k, (key.clone(), *shape, per));
            }
        }
        cols.push(("meta/episodes/chunk_index".into(), ints(&|_| 0)));
        cols.push(("meta/episodes/file_index".into(), ints(&|_| 0)));
        let table = batch(cols, Vec::new())?;
        write_atomic(
            &self.root.join(chunk_file("meta/episodes", 0, 0)),
            &parquet_bytes(&table)?,
        )?;

        // Tasks: `task` is the pandas index (LeRobot reads it with pandas and looks tasks up by
        // text), so the pandas metadata says so.
        let pandas = json!({
            "index_columns": ["task"],
            "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                                "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                 "numpy_type": "int64", "metadata": null},
                {"name": "task", "field_name": "task", "pandas_type": "unicode",
                 "numpy_type": "object", "metadata": null}
            ],
            "attributes": {},
            "creator": {"library": "ace", "version": env!("CARGO_PKG_VERSION")},
            "pandas_version": "2.3.3"
        });
        let used: Vec<&String> = self
            .tasks
            .iter()
            .filter(|t| eps.iter().any(|e| e.tasks.contains(t)))
            .collect();
        let task_table = batch(
            vec![
                (
                    "task_index".into(),
                    Arc::new(Int64Array::from(
                        used.iter()
                            .map(|t| self.tasks.iter().position(|x| x == *t).unwrap_or(0) as i64)
                            .collect::<Vec<_>>(),
                    )) as ArrayRef,
                ),
                (
                    "task".into(),
                    Arc::new(StringArray::from_iter_values(
                        used.iter().map(|t| t.as_str()),
                    )),
                ),
            ],
            vec![("pandas", pandas.to_string())],
        )?;
        write_atomic(
            &self.root.join("meta/tasks.parquet"),
            &parquet_bytes(&task_table)?,
        )?;

        let mut stats = serde_json::Map::new();
        for (key, shape, per) in global.values() {
            if let Some(s) = Stats::aggregate(per) {
                stats.insert(key.clone(), s.to_json(*shape));
            }
        }
        write_atomic(
            &self.root.join("meta/stats.json"),
            serde_json::to_string_pretty(&Value::Object(stats))
                .unwrap_or_default()
                .as_bytes(),
        )?;

        let frames = eps.last().map_or(0, |e| e.to);
        let mut splits = serde_json::Map::new();
        splits.insert("train".into(), json!(format!("0:{}", eps.len())));
        let info = Info {
            codebase_version: CODEBASE_VERSION.into(),
            fps: self.spec.fps,
            features: self.spec.features(),
            total_episodes: eps.len() as u64,
            total_frames: frames,
            total_tasks: used.len() as u64,
            chunks_size: CHUNKS_SIZE,
            data_files_size_in_mb: 100,
            video_files_size_in_mb: 200,
            data_path: DATA_PATH.into(),
            video_path: None,
            robot_type: Some(self.spec.robot_type.clone()),
            splits,
        };
        write_atomic(
            &self.root.join("meta/info.json"),
            serde_json::to_string_pretty(&info)
                .unwrap_or_default()
                .as_bytes(),
        )
    }
}

/// PNG of an RGB8 buffer (fast compression: recording keeps up with the control loop).
pub(crate) fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let mut out = Cursor::new(Vec::new());
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(rgb, width, height, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::backend(format!("PNG encoding: {e}")))?;
    Ok(out.into_inner())
}
