//! `[camera] kind = "v4l2"`: a Linux video device (a USB webcam, a capture card) through the
//! `linuxvideo` crate (pure Rust V4L2 ioctls, no system library).
//!
//! A thread owns the device and captures free-running, so the loop always gets the newest
//! frame and never a queue of stale ones; `capture` waits for a frame newer than the last it
//! returned. MJPEG is decoded with the `image` crate's JPEG decoder, YUYV converted (BT.601,
//! studio range). Timestamps are the host's monotonic clock when a buffer is dequeued
//! (`linuxvideo` does not expose the driver's), relative to when the camera opened. With a
//! calibration the frames are undistorted and carry its intrinsics and pose.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use ace_core::{BackendInfo, Camera, Error, Frame, Intrinsics, Result};
use async_trait::async_trait;
use linuxvideo::format::{PixFormat, PixelFormat};
use linuxvideo::{BufType, Device};
use serde::{Deserialize, Serialize};

use super::calibration_file::CameraCalibration;
use super::undistort::Remap;

/// Which pixel format to ask the device for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// MJPEG when the device offers it (most USB webcams reach full rate only so), else YUYV.
    #[default]
    Auto,
    /// Motion JPEG.
    Mjpeg,
    /// YUYV 4:2:2.
    Yuyv,
}

/// `[camera] kind = "v4l2"` keys.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct V4l2Config {
    /// The device node.
    pub device: String,
    /// Requested image size (the driver may choose the nearest it has; the frame says which).
    pub width: u32,
    /// See `width`.
    pub height: u32,
    /// Requested frame rate.
    pub fps: Option<f64>,
    /// `"auto"`, `"mjpeg"` or `"yuyv"`.
    pub format: Format,
    /// The calibration file (`ace camera calibrate`); without one the intrinsics are those of
    /// an ideal lens of `fovy_deg` and there is no pose, so geometric policies refuse to run.
    pub calibration: Option<String>,
    /// Vertical field of view assumed without a calibration, degrees.
    pub fovy_deg: f64,
    /// How long `capture` waits for a new frame before it reports the camera stalled, ms.
    pub timeout_ms: u64,
}

impl Default for V4l2Config {
    fn default() -> Self {
        V4l2Config {
            device: "/dev/video0".into(),
            width: 640,
            height: 480,
            fps: None,
            format: Format::Auto,
            calibration: None,
            fovy_deg: 60.0,
            timeout_ms: 2000,
        }
    }
}

/// A device as `ace camera list` shows it.
#[derive(Debug, Clone, Serialize)]
pub struct DeviceInfo {
    /// The node, e.g. /dev/video0.
    pub path: String,
    /// The card's name.
    pub card: String,
    /// The driver.
    pub driver: String,
    /// Where it is attached.
    pub bus: String,
    /// Capture pixel formats, as FourCC.
    pub formats: Vec<String>,
}

fn fourcc(f: PixelFormat) -> String {
    String::from_utf8_lossy(&f.as_fourcc()).into_owned()
}

/// The video capture devices of this machine (an empty list when there are none).
pub fn list() -> Result<Vec<DeviceInfo>> {
    let mut out = Vec::new();
    let devices = match linuxvideo::list() {
        Ok(d) => d,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(Error::backend(format!("cannot list video devices: {e}"))),
    };
    for dev in devices.flatten() {
        let Ok(caps) = dev.capabilities() else {
            continue;
        };
        let formats: Vec<String> = dev
            .formats(BufType::VIDEO_CAPTURE)
            .filter_map(|f| f.ok().map(|f| fourcc(f.pixel_format())))
            .collect();
        if formats.is_empty() {
            continue; // metadata nodes of the same camera
        }
        out.push(DeviceInfo {
            path: dev
                .path()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
            card: caps.card().to_string(),
            driver: caps.driver().to_string(),
            bus: caps.bus_info().to_string(),
            formats,
        });
    }
    Ok(out)
}

/// YUYV 4:2:2 (Y0 U Y1 V per two pixels) to RGB, BT.601 studio range.
pub fn yuyv_to_rgb(width: u32, height: u32, data: &[u8]) -> Option<image::RgbImage> {
    let n = width as usize * height as usize;
    if data.len() < n * 2 || !width.is_multiple_of(2) {
        return None;
    }
    let mut out = Vec::with_capacity(n * 3);
    let clamp = |v: f32| v.round().clamp(0.0, 255.0) as u8;
    for quad in data[..n * 2].chunks_exact(4) {
        let (u, v) = (quad[1] as f32 - 128.0, quad[3] as f32 - 128.0);
        for y in [quad[0], quad[2]] {
            let c = 1.164 * (y as f32 - 16.0);
            out.extend([
                clamp(c + 1.596 * v),
                clamp(c - 0.392 * u - 0.813 * v),
                clamp(c + 2.017 * u),
            ]);
        }
    }
    image::RgbImage::from_raw(width, height, out)
}

#[derive(Debug, Default)]
struct Latest {
    frame: Option<(u64, Duration, image::RgbImage)>,
    /// The last frame's decode error (a corrupt frame; capture goes on).
    error: Option<String>,
    /// Why capture ended, once it has (the device went away).
    stopped: Option<String>,
}

#[derive(Debug, Default)]
struct Shared {
    latest: Mutex<Latest>,
    fresh: Condvar,
}

/// The V4L2 camera.
#[derive(Debug)]
pub struct V4l2Camera {
    config: V4l2Config,
    shared: Arc<Shared>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    negotiated: (u32, u32, String),
    calibration: Option<(CameraCalibration, Option<Remap>)>,
    last: u64,
    sequence: u64,
}

fn open_error(device: &str, e: std::io::Error) -> Error {
    let hint = match e.raw_os_error() {
        Some(2) => {
            "no such device: is the camera plugged in? `ace camera list` shows what there is"
        }
        Some(16) => "the device is busy: another program (a browser, another ace) is using it",
        Some(13) => "permission denied: add your user to the `video` group",
        _ => "see `ace camera list`",
    };
    Error::backend(format!("cannot open the camera {device}: {e} ({hint})"))
}

impl V4l2Camera {
    /// Opens the device, negotiates the format and starts capturing; the calibration, when
    /// named, is read first (its path already resolved).
    pub fn open(config: V4l2Config, calibration: Option<&Path>) -> Result<Self> {
        let calibration = calibration.map(CameraCalibration::load).transpose()?;
        let dev = Device::open(&config.device).map_err(|e| open_error(&config.device, e))?;
        let offered: Vec<PixelFormat> = dev
            .formats(BufType::VIDEO_CAPTURE)
            .filter_map(|f| f.ok().map(|f| f.pixel_format()))
            .collect();
        let want = match config.format {
            Format::Mjpeg => PixelFormat::MJPG,
            Format::Yuyv => PixelFormat::YUYV,
            Format::Auto if offered.contains(&PixelFormat::MJPG) => PixelFormat::MJPG,
            Format::Auto => PixelFormat::YUYV,
        };
        if !offered.contains(&want) {
            return Err(Error::config(format!(
                "the camera {} offers {} but not {} ([camera] format)",
                config.device,
                offered
                    .iter()
                    .map(|f| fourcc(*f))
                    .collect::<Vec<_>>()
                    .join(", "),
                fourcc(want)
            )));
        }
        let capture = dev
            .video_capture(PixFormat::new(config.width, config.height, want))
            .map_err(|e| open_error(&config.device, e))?;
        let fmt = capture.format();
        let (w, h, pf) = (fmt.width(), fmt.height(), fmt.pixel_format());
        if let Some(fps) = config.fps.filter(|f| *f > 0.0) {
            let interval = linuxvideo::Fract::new(1000, (fps * 1000.0).round() as u32);
            capture.set_frame_interval(interval).ok();
        }
        let calibration = match calibration {
            Some(cal) => {
                let k = cal.intrinsics_for(w, h)?;
                let remap = cal.distorted().then(|| Remap::new(&k, &cal.distortion));
                Some((cal, remap))
            }
            None => None,
        };
        let mut stream = capture
            .into_stream()
            .map_err(|e| open_error(&config.device, e))?;
        let shared = Arc::new(Shared::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st, device) = (shared.clone(), stop.clone(), config.device.clone());
        let thread = std::thread::Builder::new()
            .name("ace-v4l2".into())
            .spawn(move || {
                let start = Instant::now();
                let mut n = 0u64;
                while !st.load(Ordering::Relaxed) {
                    let got = stream.dequeue(|buf| {
                        let t = start.elapsed();
                        if buf.is_error() {
                            return Ok(None);
                        }
                        Ok(Some((t, decode(pf, w, h, &buf))))
                    });
                    let mut latest = s.latest.lock().unwrap_or_else(|p| p.into_inner());
                    match got {
                        Ok(Some((t, Ok(img)))) => {
                            n += 1;
                            latest.frame = Some((n, t, img));
                            latest.error = None;
                        }
                        Ok(Some((_, Err(e)))) => latest.error = Some(e), // a corrupt frame: keep going
                        Ok(None) => {}
                        Err(e) => {
                            latest.stopped = Some(format!("the camera {device} stopped: {e}"));
                            s.fresh.notify_all();
                            return;
                        }
                    }
                    s.fresh.notify_all();
                }
            })
            .map_err(|e| Error::backend(format!("cannot start the capture thread: {e}")))?;
        Ok(V4l2Camera {
            config,
            shared,
            stop,
            thread: Some(thread),
            negotiated: (w, h, fourcc(pf)),
            calibration,
            last: 0,
            sequence: 0,
        })
    }

    fn wait_newer(
        shared: &Shared,
        last: u64,
        timeout: Duration,
    ) -> std::result::Result<(u64, Duration, image::RgbImage), String> {
        let deadline = Instant::now() + timeout;
        let mut latest = shared.latest.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if let Some((n, t, img)) = &latest.frame
                && *n > last
            {
                return Ok((*n, *t, img.clone()));
            }
            if let Some(e) = &latest.stopped {
                return Err(e.clone());
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(match &latest.error {
                    Some(e) => format!("no good frame within {} ms: {e}", timeout.as_millis()),
                    None => format!("no frame within {} ms", timeout.as_millis()),
                });
            }
            latest = shared
                .fresh
                .wait_timeout(latest, left)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

fn decode(
    pf: PixelFormat,
    w: u32,
    h: u32,
    data: &[u8],
) -> std::result::Result<image::RgbImage, String> {
    if pf == PixelFormat::MJPG {
        let img = image::load_from_memory_with_format(data, image::ImageFormat::Jpeg)
            .map_err(|e| format!("corrupt MJPEG frame: {e}"))?
            .to_rgb8();
        if img.dimensions() != (w, h) {
            return Err(format!(
                "MJPEG frame of {}×{} in a {w}×{h} stream",
                img.width(),
                img.height()
            ));
        }
        Ok(img)
    } else {
        yuyv_to_rgb(w, h, data)
            .ok_or_else(|| format!("short YUYV frame ({} bytes for {w}×{h})", data.len()))
    }
}

impl Drop for V4l2Camera {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // The thread wakes with the next frame (a few tens of ms) and exits; dropping the
        // stream turns streaming off.
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[async_trait]
impl Camera for V4l2Camera {
    fn info(&self) -> BackendInfo {
        let (w, h, f) = &self.negotiated;
        BackendInfo::new(
            "v4l2",
            format!(
                "{} at {w}×{h} {f}{}",
                self.config.device,
                if self.calibration.is_some() {
                    ", calibrated"
                } else {
                    ", uncalibrated"
                }
            ),
            [],
        )
    }

    async fn capture(&mut self) -> Result<Frame> {
        let shared = self.shared.clone();
        let (last, timeout) = (self.last, Duration::from_millis(self.config.timeout_ms));
        let got = tokio::task::spawn_blocking(move || Self::wait_newer(&shared, last, timeout))
            .await
            .map_err(|e| Error::unexpected(format!("capture wait: {e}")))?;
        let (n, t, raw) =
            got.map_err(|e| Error::backend(format!("{}: {e}", self.config.device)))?;
        self.last = n;
        let (w, h) = raw.dimensions();
        let (rgb, intrinsics, extrinsics) = match &self.calibration {
            Some((cal, remap)) => (
                remap.as_ref().and_then(|r| r.apply(&raw)).unwrap_or(raw),
                cal.intrinsics_for(w, h)?,
                cal.base_from_camera.map(|p| p.isometry()),
            ),
            None => (raw, Intrinsics::from_fovy(w, h, self.config.fovy_deg), None),
        };
        let frame = Frame {
            camera: self.config.device.clone(),
            sequence: self.sequence,
            timestamp: t,
            rgb: Some(rgb),
            depth: None,
            segmentation: None,
            intrinsics,
            extrinsics,
        };
        self.sequence += 1;
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_grey_white_and_red() {
        // Y=16 black, Y=235 white (neutral chroma); a saturated red from its BT.601 YUV.
        let data = [16, 128, 235, 128, 81, 90, 81, 240];
        let img = yuyv_to_rgb(4, 1, &data).unwrap();
        assert_eq!(img.get_pixel(0, 0).0, [0, 0, 0]);
        assert_eq!(img.get_pixel(1, 0).0, [255, 255, 255]);
        let r = img.get_pixel(2, 0).0;
        assert!(r[0] > 240 && r[1] < 10 && r[2] < 10, "{r:?}");
        assert!(
            yuyv_to_rgb(4, 1, &data[..6]).is_none(),
            "short frames are refused"
        );
    }

    #[test]
    fn a_missing_device_is_a_clear_error() {
        let cfg = V4l2Config {
            device: "/dev/video-ace-test-missing".into(),
            ..V4l2Config::default()
        };
        let e = V4l2Camera::open(cfg, None).unwrap_err().to_string();
        assert!(
            e.contains("/dev/video-ace-test-missing") && e.contains("plugged in"),
            "{e}"
        );
    }

    #[test]
    fn listing_works_without_any_camera() {
        // This machine may have no video device at all: an empty list, not an error.
        let devices = list().unwrap();
        assert!(devices.iter().all(|d| d.path.starts_with("/dev/")));
    }
}
