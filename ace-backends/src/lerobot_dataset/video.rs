//! Camera streams stored as video (LeRobot's default `use_videos=True`: one MP4 per camera and
//! file, AV1 unless the recorder chose otherwise, episodes one after another in it), decoded by
//! the `ffmpeg` program.
//!
//! Why a program and not a linked decoder: LeRobot writes AV1 (or H.264 / HEVC on request)
//! in MP4, and a Rust build that links libavcodec (ffmpeg-next) needs its development headers
//! and bindgen on every machine that builds ace, for a path only dataset replay uses; the
//! program is one Debian package (`tools/setup-ffmpeg.sh`), decodes whatever LeRobot wrote,
//! and a missing one is a clear error at the moment a video is opened. `ACE_FFMPEG` names
//! another binary.

use std::path::Path;
use std::process::{Command, Stdio};

use ace_core::{Error, Result};
use image::RgbImage;

/// The ffmpeg binary: `ACE_FFMPEG`, else `ffmpeg` on the PATH.
fn program() -> std::ffi::OsString {
    std::env::var_os("ACE_FFMPEG").unwrap_or_else(|| "ffmpeg".into())
}

/// `frames` frames of `width`×`height` from `path`, starting at `from_s` seconds (the
/// episode's `from_timestamp`), as RGB.
pub(super) fn decode(
    path: &Path,
    from_s: f64,
    frames: usize,
    size: (u32, u32),
) -> Result<Vec<RgbImage>> {
    decode_with(&program(), path, from_s, frames, size)
}

fn decode_with(
    program: &std::ffi::OsStr,
    path: &Path,
    from_s: f64,
    frames: usize,
    (width, height): (u32, u32),
) -> Result<Vec<RgbImage>> {
    let out = Command::new(program)
        .args(["-v", "error", "-nostdin", "-ss"])
        .arg(format!("{from_s:.6}"))
        .arg("-i")
        .arg(path)
        .args(["-frames:v", &frames.to_string()])
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            Error::unsupported(format!(
                "{}: decoding a video-stored camera needs the `ffmpeg` program ({e}); \
                 install it (`apt-get install ffmpeg`, or `cargo xtask setup`) or set ACE_FFMPEG",
                path.display()
            ))
        })?;
    if !out.status.success() {
        return Err(Error::config(format!(
            "{}: ffmpeg could not decode it: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        )));
    }
    let size = width as usize * height as usize * 3;
    if out.stdout.len() != size * frames {
        return Err(Error::config(format!(
            "{}: ffmpeg gave {} of the episode's {frames} frames of {width}×{height} from {from_s:.3} s \
             (is the episodes table's from_timestamp right?)",
            path.display(),
            out.stdout.len() / size.max(1)
        )));
    }
    Ok(out
        .stdout
        .chunks_exact(size)
        .map(|px| RgbImage::from_raw(width, height, px.to_vec()).expect("exact chunk"))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_decoder_is_a_clear_error() {
        let e = decode_with(
            "/nonexistent/ffmpeg".as_ref(),
            Path::new("x.mp4"),
            0.0,
            3,
            (4, 4),
        )
        .unwrap_err();
        assert_eq!(e.kind(), ace_core::ErrorKind::Unsupported);
        assert!(e.to_string().contains("needs the `ffmpeg` program"), "{e}");
    }

    #[test]
    fn a_file_that_is_no_video_is_a_config_error_naming_it() {
        if Command::new("ffmpeg").arg("-version").output().is_err() {
            eprintln!("skipped: no ffmpeg (tools/setup-ffmpeg.sh installs it)");
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("broken.mp4");
        std::fs::write(&p, b"not a video").unwrap();
        let e = decode(&p, 0.0, 3, (4, 4)).unwrap_err().to_string();
        assert!(
            e.contains("broken.mp4") && e.contains("could not decode"),
            "{e}"
        );
    }
}
