//! A recorded camera stream on disk: what `ace camera record` writes and
//! `[camera] kind = "replay"` plays back.
//!
//! Layout of a recording directory:
//! - `recording.json`: format, camera name, image size, intrinsics, the pose when known;
//! - `frames.jsonl`: one line per frame, appended as it is taken (a recording cut short by a
//!   crash keeps every frame written so far): `{"index", "t_s", "rgb", "depth"}`, with file
//!   names relative to the directory;
//! - `rgb/NNNNNN.png` (8-bit RGB) and, when the camera has depth, `depth/NNNNNN.png` (16-bit
//!   grey, tenths of a millimetre along the optical axis, 0 = no reading; 6.5 m at most).

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use ace_core::{DepthMap, Error, Frame, Intrinsics, Result};
use serde::{Deserialize, Serialize};

use super::calibration_file::Pose;

/// The recording's version.
pub const FORMAT: u32 = 1;
/// Depth units in the 16-bit PNGs (and on the remote perception wire): metres per count.
pub const DEPTH_M_PER_COUNT: f64 = 1e-4;

/// Metres to 16-bit counts of [`DEPTH_M_PER_COUNT`]; 0 for no reading, at most 6.5535 m.
pub fn depth_to_counts(depth: &[f32]) -> Vec<u16> {
    depth
        .iter()
        .map(|&m| {
            if m.is_finite() && m > 0.0 {
                (m as f64 / DEPTH_M_PER_COUNT).round().clamp(1.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect()
}

/// [`depth_to_counts`] back to metres (0 stays "no reading").
pub fn counts_to_depth(counts: impl IntoIterator<Item = u16>) -> Vec<f32> {
    counts
        .into_iter()
        .map(|c| {
            if c == 0 {
                0.0
            } else {
                (c as f64 * DEPTH_M_PER_COUNT) as f32
            }
        })
        .collect()
}

/// `recording.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`FORMAT`].
    pub format: u32,
    /// The camera's name when recorded.
    pub camera: String,
    /// Its pinhole model.
    pub intrinsics: Intrinsics,
    /// `world_from_camera` when the camera knew it.
    pub extrinsics: Option<Pose>,
    /// Whether frames carry depth.
    pub depth: bool,
}

/// One line of `frames.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameEntry {
    /// 0, 1, 2, … in recording order.
    pub index: u64,
    /// Seconds since the camera started (its own timestamp).
    pub t_s: f64,
    /// The RGB file, relative to the directory.
    pub rgb: String,
    /// The depth file, when there is one.
    #[serde(default)]
    pub depth: Option<String>,
}

fn io_err(what: &str, path: &Path, e: impl std::fmt::Display) -> Error {
    Error::config(format!("{what} {}: {e}", path.display()))
}

/// Writes a recording frame by frame.
#[derive(Debug)]
pub struct Recorder {
    dir: PathBuf,
    index: u64,
    frames: BufWriter<File>,
    header: Header,
}

impl Recorder {
    /// Starts a recording in `dir` (created; it must not hold a recording already) from the
    /// first frame's camera model.
    pub fn create(dir: &Path, first: &Frame) -> Result<Self> {
        if dir.join("recording.json").exists() {
            return Err(Error::config(format!(
                "{} already holds a recording; choose a new directory",
                dir.display()
            )));
        }
        for sub in ["rgb", "depth"] {
            std::fs::create_dir_all(dir.join(sub))
                .map_err(|e| io_err("cannot create", &dir.join(sub), e))?;
        }
        let header = Header {
            format: FORMAT,
            camera: first.camera.clone(),
            intrinsics: first.intrinsics,
            extrinsics: first.extrinsics.as_ref().map(Pose::from_isometry),
            depth: first.depth.is_some(),
        };
        let path = dir.join("recording.json");
        let text =
            serde_json::to_string_pretty(&header).map_err(|e| Error::unexpected(e.to_string()))?;
        std::fs::write(&path, text + "\n").map_err(|e| io_err("cannot write", &path, e))?;
        let fpath = dir.join("frames.jsonl");
        let frames = File::create(&fpath).map_err(|e| io_err("cannot create", &fpath, e))?;
        Ok(Recorder {
            dir: dir.to_path_buf(),
            index: 0,
            frames: BufWriter::new(frames),
            header,
        })
    }

    /// Appends a frame (same size and camera model as the first).
    pub fn push(&mut self, frame: &Frame) -> Result<()> {
        if frame.intrinsics != self.header.intrinsics {
            return Err(Error::perception(format!(
                "frame {} has another camera model than the recording's first",
                frame.sequence
            )));
        }
        let rgb = format!("rgb/{:06}.png", self.index);
        let path = self.dir.join(&rgb);
        frame
            .colour()?
            .save(&path)
            .map_err(|e| io_err("cannot write", &path, e))?;
        let depth = match &frame.depth {
            Some(d) if self.header.depth => {
                let name = format!("depth/{:06}.png", self.index);
                let (w, h) = d.size();
                let counts = depth_to_counts(d.as_slice());
                let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(w, h, counts)
                    .ok_or_else(|| Error::unexpected("depth buffer size"))?;
                let path = self.dir.join(&name);
                img.save(&path)
                    .map_err(|e| io_err("cannot write", &path, e))?;
                Some(name)
            }
            _ => None,
        };
        let entry = FrameEntry {
            index: self.index,
            t_s: frame.timestamp.as_secs_f64(),
            rgb,
            depth,
        };
        let line = serde_json::to_string(&entry).map_err(|e| Error::unexpected(e.to_string()))?;
        writeln!(self.frames, "{line}")
            .and_then(|_| self.frames.flush())
            .map_err(|e| io_err("cannot write", &self.dir.join("frames.jsonl"), e))?;
        self.index += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn len(&self) -> u64 {
        self.index
    }

    /// Whether no frame was written yet.
    pub fn is_empty(&self) -> bool {
        self.index == 0
    }
}

/// A recording opened for reading.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Its directory.
    pub dir: PathBuf,
    /// `recording.json`.
    pub header: Header,
    /// Every frame, in order.
    pub frames: Vec<FrameEntry>,
}

impl Recording {
    /// Opens a recording directory: header and frame list (images are read on demand).
    pub fn open(dir: &Path) -> Result<Self> {
        let hpath = dir.join("recording.json");
        let text = std::fs::read_to_string(&hpath).map_err(|e| {
            io_err(
                "not a recording (make one with `ace camera record`): cannot read",
                &hpath,
                e,
            )
        })?;
        let header: Header = serde_json::from_str(&text)
            .map_err(|e| io_err("not a recording header:", &hpath, e))?;
        if header.format != FORMAT {
            return Err(Error::config(format!(
                "{}: recording format {} (this build reads {FORMAT})",
                hpath.display(),
                header.format
            )));
        }
        let fpath = dir.join("frames.jsonl");
        let file = File::open(&fpath).map_err(|e| io_err("cannot read", &fpath, e))?;
        let mut frames = Vec::new();
        for (n, line) in BufReader::new(file).lines().enumerate() {
            let line = line.map_err(|e| io_err("cannot read", &fpath, e))?;
            if line.trim().is_empty() {
                continue;
            }
            let entry: FrameEntry = serde_json::from_str(&line).map_err(|e| {
                Error::config(format!(
                    "{}:{}: not a frame entry: {e}",
                    fpath.display(),
                    n + 1
                ))
            })?;
            if let Some(prev) = frames.last().map(|f: &FrameEntry| f.t_s)
                && entry.t_s < prev
            {
                return Err(Error::config(format!(
                    "{}:{}: time goes backwards ({} s after {prev} s)",
                    fpath.display(),
                    n + 1,
                    entry.t_s
                )));
            }
            frames.push(entry);
        }
        if frames.is_empty() {
            return Err(Error::config(format!(
                "{}: the recording has no frames",
                fpath.display()
            )));
        }
        Ok(Recording {
            dir: dir.to_path_buf(),
            header,
            frames,
        })
    }

    /// Loads frame `i` as the camera recorded it (its sequence number is `i`).
    pub fn load(&self, i: usize) -> Result<Frame> {
        let entry = &self.frames[i];
        let k = self.header.intrinsics;
        let path = self.dir.join(&entry.rgb);
        let rgb = image::open(&path)
            .map_err(|e| io_err("cannot read", &path, e))?
            .to_rgb8();
        if rgb.dimensions() != (k.width, k.height) {
            return Err(Error::config(format!(
                "{}: {}×{} but the recording is {}×{}",
                path.display(),
                rgb.width(),
                rgb.height(),
                k.width,
                k.height
            )));
        }
        let depth = match &entry.depth {
            Some(name) => {
                let path = self.dir.join(name);
                let img = image::open(&path)
                    .map_err(|e| io_err("cannot read", &path, e))?
                    .into_luma16();
                let data = counts_to_depth(img.as_raw().iter().copied());
                Some(DepthMap::new(img.width(), img.height(), data)?)
            }
            None => None,
        };
        Ok(Frame {
            camera: self.header.camera.clone(),
            sequence: i as u64,
            timestamp: Duration::from_secs_f64(entry.t_s.max(0.0)),
            rgb: Some(rgb),
            depth,
            segmentation: None,
            intrinsics: k,
            extrinsics: self.header.extrinsics.map(|p| p.isometry()),
        })
    }
}
