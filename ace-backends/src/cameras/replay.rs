//! `[camera] kind = "replay"`: plays a recording (`ace camera record`) or one episode of a
//! LeRobot dataset's camera stream (`ace record`, or any LeRobot v3.0 dataset whose images are
//! stored as images) back as a camera, for tests and offline runs.

use std::time::Instant;

use ace_core::{BackendInfo, Camera, Capability, Error, Frame, Result};
use async_trait::async_trait;
use serde::Deserialize;

use super::calibration_file::CameraCalibration;
use super::recording::Recording;

/// How frames are handed out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Pace {
    /// Like a live camera: each capture returns the latest frame recorded by the time elapsed
    /// since the first capture.
    #[default]
    Recorded,
    /// Each capture returns the next frame, however fast frames are asked for (deterministic).
    Step,
}

/// What happens after the last frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AtEnd {
    /// Keep returning the last frame (a still scene).
    #[default]
    Hold,
    /// Start again from the first.
    Loop,
    /// Every further capture is an error.
    Error,
}

/// `[camera] kind = "replay"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ReplayConfig {
    /// The recording directory, or a LeRobot dataset's (relative to the config file).
    pub path: String,
    /// `"recorded"` (default) or `"step"`.
    #[serde(default)]
    pub pace: Pace,
    /// `"hold"` (default), `"loop"` or `"error"`.
    #[serde(default)]
    pub at_end: AtEnd,
    /// Hand out the recorded depth (default true); false replays RGB only.
    #[serde(default = "yes")]
    pub depth: bool,
    /// A calibration file whose intrinsics and pose replace the recorded ones.
    #[serde(default)]
    pub calibration: Option<String>,
    /// A LeRobot dataset (`path` holds `meta/info.json`): which image feature to play, e.g.
    /// `observation.images.front` (default: its first image that is not the goal mask).
    #[serde(default)]
    pub image_key: Option<String>,
    /// A LeRobot dataset: which episode to play (default 0).
    #[serde(default)]
    pub episode: u64,
}

/// Where the frames come from.
#[derive(Debug)]
enum Source {
    Recording(Recording),
    /// One episode of a LeRobot dataset's camera stream: timestamps and images.
    #[cfg(feature = "lerobot-dataset")]
    Dataset {
        what: String,
        images: Vec<(f64, DatasetImage)>,
    },
}

/// A dataset frame: stored as an image (decoded when it is played), or decoded from video.
#[cfg(feature = "lerobot-dataset")]
#[derive(Debug)]
enum DatasetImage {
    Encoded(Vec<u8>),
    Decoded(image::RgbImage),
}

impl Source {
    fn open(config: &ReplayConfig, dir: &std::path::Path) -> Result<Source> {
        if dir.join("meta/info.json").exists() {
            return Self::dataset(config, dir);
        }
        Recording::open(dir).map(Source::Recording)
    }

    #[cfg(feature = "lerobot-dataset")]
    fn dataset(config: &ReplayConfig, dir: &std::path::Path) -> Result<Source> {
        let ds = crate::lerobot_dataset::DatasetReader::open(dir)?;
        let key = match &config.image_key {
            Some(k) => k.clone(),
            None => ds
                .info()
                .features
                .0
                .iter()
                .find(|(k, f)| {
                    (f.dtype == "image" || f.dtype == "video") && k != "observation.images.mask"
                })
                .map(|(k, _)| k.clone())
                .ok_or_else(|| {
                    Error::config(format!(
                        "{}: the dataset has no camera image",
                        dir.display()
                    ))
                })?,
        };
        // Image datasets decode frame by frame as they play; a video decodes in one go (a
        // seek per frame would cost a decoder start each).
        let images: Vec<(f64, DatasetImage)> = if ds
            .info()
            .features
            .get(&key)
            .is_some_and(|f| f.dtype == "video")
        {
            ds.video_frames(config.episode, &key)?
                .into_iter()
                .map(|(t, rgb)| (t, DatasetImage::Decoded(rgb)))
                .collect()
        } else {
            ds.images(config.episode, &key)?
                .into_iter()
                .map(|(t, bytes)| (t, DatasetImage::Encoded(bytes)))
                .collect()
        };
        if images.is_empty() {
            return Err(Error::config(format!(
                "{}: episode {} has no frames",
                dir.display(),
                config.episode
            )));
        }
        Ok(Source::Dataset {
            what: format!(
                "LeRobot dataset {} episode {} `{key}`",
                dir.display(),
                config.episode
            ),
            images,
        })
    }

    #[cfg(not(feature = "lerobot-dataset"))]
    fn dataset(_: &ReplayConfig, dir: &std::path::Path) -> Result<Source> {
        Err(Error::config(format!(
            "{} is a LeRobot dataset: replaying one needs ace-backends' `lerobot-dataset` feature \
             (ace-cli's `record`, on by default)",
            dir.display()
        )))
    }

    fn len(&self) -> usize {
        match self {
            Source::Recording(r) => r.frames.len(),
            #[cfg(feature = "lerobot-dataset")]
            Source::Dataset { images, .. } => images.len(),
        }
    }

    fn t_s(&self, i: usize) -> f64 {
        match self {
            Source::Recording(r) => r.frames[i].t_s,
            #[cfg(feature = "lerobot-dataset")]
            Source::Dataset { images, .. } => images[i].0,
        }
    }

    fn has_depth(&self) -> bool {
        match self {
            Source::Recording(r) => r.header.depth,
            #[cfg(feature = "lerobot-dataset")]
            Source::Dataset { .. } => false,
        }
    }

    fn describe(&self) -> String {
        match self {
            Source::Recording(r) => format!(
                "recording {} ({} frames of `{}`)",
                r.dir.display(),
                r.frames.len(),
                r.header.camera
            ),
            #[cfg(feature = "lerobot-dataset")]
            Source::Dataset { what, images } => format!("{what} ({} frames)", images.len()),
        }
    }

    /// Frame `i`. A dataset's frames carry no camera model: an ideal pinhole (60° vertical
    /// field of view) unless the config names a calibration.
    fn load(&self, i: usize) -> Result<Frame> {
        match self {
            Source::Recording(r) => r.load(i),
            #[cfg(feature = "lerobot-dataset")]
            Source::Dataset { what, images } => {
                let (t, stored) = &images[i];
                let rgb = match stored {
                    DatasetImage::Encoded(bytes) => image::load_from_memory(bytes)
                        .map_err(|e| Error::perception(format!("{what}: frame {i}: {e}")))?
                        .to_rgb8(),
                    DatasetImage::Decoded(rgb) => rgb.clone(),
                };
                let mut f = Frame::from_rgb("replay", i as u64, rgb);
                f.timestamp = std::time::Duration::from_secs_f64(t.max(0.0));
                Ok(f)
            }
        }
    }

    fn end_error(&self) -> Error {
        Error::perception(format!("the replay has ended: {}", self.describe()))
    }
}

fn yes() -> bool {
    true
}

/// The replay camera.
#[derive(Debug)]
pub struct ReplayCamera {
    source: Source,
    config: ReplayConfig,
    calibration: Option<CameraCalibration>,
    started: Option<Instant>,
    next: usize,
    sequence: u64,
}

impl ReplayCamera {
    /// Opens the recording (and the calibration, when one is named) at `path`s already
    /// resolved against the config file.
    pub fn open(
        config: ReplayConfig,
        dir: &std::path::Path,
        calibration: Option<&std::path::Path>,
    ) -> Result<Self> {
        let source = Source::open(&config, dir)?;
        let calibration = calibration.map(CameraCalibration::load).transpose()?;
        Ok(ReplayCamera {
            source,
            config,
            calibration,
            started: None,
            next: 0,
            sequence: 0,
        })
    }

    fn pick(&mut self) -> Result<usize> {
        let n = self.source.len();
        let i = match self.config.pace {
            Pace::Step => {
                let i = self.next;
                self.next += 1;
                i
            }
            Pace::Recorded => {
                let started = *self.started.get_or_insert_with(Instant::now);
                let t0 = self.source.t_s(0);
                let span = self.source.t_s(n - 1) - t0;
                let mut elapsed = started.elapsed().as_secs_f64();
                if self.config.at_end == AtEnd::Loop && span > 0.0 {
                    elapsed %= span + 1e-9;
                }
                // The first frame recorded after `elapsed` (timestamps increase).
                let (mut later, mut hi) = (0, n);
                while later < hi {
                    let mid = (later + hi) / 2;
                    if self.source.t_s(mid) - t0 <= elapsed {
                        later = mid + 1;
                    } else {
                        hi = mid;
                    }
                }
                if later == n && elapsed > span && self.config.at_end == AtEnd::Error {
                    n
                } else {
                    later.saturating_sub(1)
                }
            }
        };
        match (i >= n, self.config.at_end) {
            (false, _) => Ok(i),
            (true, AtEnd::Hold) => Ok(n - 1),
            (true, AtEnd::Loop) => {
                self.next = 1;
                Ok(0)
            }
            (true, AtEnd::Error) => Err(self.source.end_error()),
        }
    }
}

/// Replaces a frame's camera model with a calibration's (intrinsics scaled to the image).
pub fn apply_calibration(frame: &mut Frame, cal: &CameraCalibration) -> Result<()> {
    let (w, h) = frame.size();
    frame.intrinsics = cal.intrinsics_for(w, h)?;
    frame.extrinsics = cal.base_from_camera.map(|p| p.isometry());
    Ok(())
}

#[async_trait]
impl Camera for ReplayCamera {
    fn info(&self) -> BackendInfo {
        let mut caps = vec![];
        if self.config.depth && self.source.has_depth() {
            caps.push(Capability::Depth);
        }
        BackendInfo::new("replay", self.source.describe(), caps)
    }

    async fn capture(&mut self) -> Result<Frame> {
        let i = self.pick()?;
        let mut frame = self.source.load(i)?;
        if !self.config.depth {
            frame.depth = None;
        }
        if let Some(cal) = &self.calibration {
            apply_calibration(&mut frame, cal)?;
        }
        frame.sequence = self.sequence;
        self.sequence += 1;
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cameras::Recorder;

    fn frame(i: u64) -> Frame {
        let mut f = Frame::from_rgb(
            "test",
            i,
            image::RgbImage::from_pixel(8, 6, image::Rgb([i as u8 * 20, 3, 4])),
        );
        f.timestamp = std::time::Duration::from_millis(100 * i);
        let depth: Vec<f32> = (0..48)
            .map(|p| {
                if p == 0 {
                    0.0
                } else {
                    0.3 + p as f32 * 0.01 + i as f32 * 1e-3
                }
            })
            .collect();
        f.depth = Some(ace_core::DepthMap::new(8, 6, depth).unwrap());
        f
    }

    fn config(pace: Pace, at_end: AtEnd) -> ReplayConfig {
        ReplayConfig {
            path: String::new(),
            pace,
            at_end,
            depth: true,
            calibration: None,
            image_key: None,
            episode: 0,
        }
    }

    #[tokio::test]
    async fn a_recording_plays_back_frame_for_frame_then_holds_loops_or_ends() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = Recorder::create(dir.path(), &frame(0)).unwrap();
        for i in 0..3 {
            rec.push(&frame(i)).unwrap();
        }
        assert!(
            Recorder::create(dir.path(), &frame(0)).is_err(),
            "never overwrites a recording"
        );
        let mut cam =
            ReplayCamera::open(config(Pace::Step, AtEnd::Hold), dir.path(), None).unwrap();
        for i in 0..3u64 {
            let f = cam.capture().await.unwrap();
            let want = frame(i);
            assert_eq!(f.rgb, want.rgb);
            assert_eq!(f.sequence, i);
            assert_eq!(f.timestamp, want.timestamp);
            let (a, b) = (f.depth.unwrap(), want.depth.unwrap());
            assert_eq!(a.at(0, 0), None, "no reading stays no reading");
            for (x, y) in a.as_slice().iter().zip(b.as_slice()).skip(1) {
                assert!((x - y).abs() <= 0.6e-4, "{x} vs {y}");
            }
        }
        let held = cam.capture().await.unwrap();
        assert_eq!(
            (held.rgb.clone(), held.sequence),
            (frame(2).rgb, 3),
            "holds the last frame, sequence still rising"
        );
        let mut looped =
            ReplayCamera::open(config(Pace::Step, AtEnd::Loop), dir.path(), None).unwrap();
        for _ in 0..3 {
            looped.capture().await.unwrap();
        }
        assert_eq!(looped.capture().await.unwrap().rgb, frame(0).rgb);
        let mut ends =
            ReplayCamera::open(config(Pace::Step, AtEnd::Error), dir.path(), None).unwrap();
        for _ in 0..3 {
            ends.capture().await.unwrap();
        }
        assert!(
            ends.capture()
                .await
                .unwrap_err()
                .to_string()
                .contains("has ended")
        );
        let mut rgb_only = ReplayCamera::open(
            ReplayConfig {
                depth: false,
                ..config(Pace::Recorded, AtEnd::Hold)
            },
            dir.path(),
            None,
        )
        .unwrap();
        assert!(rgb_only.capture().await.unwrap().depth.is_none());
    }

    #[test]
    fn a_directory_that_is_not_a_recording_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let e = ReplayCamera::open(config(Pace::Step, AtEnd::Hold), dir.path(), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("not a recording") && e.contains("ace camera record"),
            "{e}"
        );
    }
}
