//! `ace camera list|show|record|board|calibrate`: the camera of a stack, its recordings and
//! its calibration.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use ace_backends::cameras::Recorder;
use ace_core::{Arm, BuildContext, Camera, Registry, Slot, StackConfig};
use anyhow::Context;
use clap::Subcommand;
use serde_json::json;

/// `ace camera` subcommands.
#[derive(Debug, Subcommand)]
pub(crate) enum CameraCommand {
    /// The video devices of this machine (V4L2), with their formats, as JSON.
    List,
    /// One frame of the stack's camera: its size, camera model and timestamp as JSON on
    /// stdout, the picture to `--out`.
    Show {
        /// The stack file.
        #[arg(short, long)]
        config: PathBuf,
        /// Where to write the picture (PNG).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Records the stack's camera into a directory that `[camera] kind = "replay"` plays back.
    Record {
        /// The stack file.
        #[arg(short, long)]
        config: PathBuf,
        /// A new directory for the recording.
        #[arg(long)]
        out: PathBuf,
        /// How long to record, seconds (with neither this nor `--frames`: until Ctrl-C).
        #[arg(long)]
        seconds: Option<f64>,
        /// How many frames to record.
        #[arg(long)]
        frames: Option<u64>,
        /// Frames per second at most (default: as fast as the camera gives them).
        #[arg(long)]
        fps: Option<f64>,
        /// Take a frame each time Enter is pressed (board views for `ace camera calibrate`);
        /// end with `q` or end of input.
        #[arg(long)]
        on_enter: bool,
    },
    /// Writes a printable AprilTag 36h11 board (PNG) and prints its layout as JSON.
    #[cfg(feature = "calibration")]
    Board {
        /// The PNG to write.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        board: BoardArgs,
        /// Pixels per tag cell in the PNG (a cell is tag-mm / 8).
        #[arg(long, default_value_t = 20)]
        px_per_cell: u32,
    },
    /// Estimates the camera's intrinsics, lens distortion and pose in the arm's base frame
    /// from pictures of the printed board, and writes the file `[camera] calibration` names.
    #[cfg(feature = "calibration")]
    Calibrate {
        /// Pictures of the board held at different tilts (a directory of PNG/JPEG files, e.g.
        /// a recording's `rgb/`), 3 at least, 10–20 recommended.
        #[arg(long)]
        images: PathBuf,
        /// A picture of the board lying flat on the table at `--board-at`, for the pose in the
        /// base frame (without it only the intrinsics are calibrated).
        #[arg(long, requires = "board_at")]
        reference: Option<PathBuf>,
        /// Where the board lies in that picture: `x,y,z,yaw_deg` of its origin (the outer
        /// top-left corner of the first tag's black square) in the base frame, metres, with
        /// yaw the direction of its rows.
        #[arg(long, value_parser = parse_board_at)]
        board_at: Option<[f64; 4]>,
        #[command(flatten)]
        board: BoardArgs,
        /// Hold the lens distortion at zero (an ideal camera, e.g. a simulator's).
        #[arg(long)]
        no_distortion: bool,
        /// The calibration file to write (JSON).
        #[arg(long)]
        out: PathBuf,
    },
}

/// The board's layout on the command line.
#[cfg(feature = "calibration")]
#[derive(Debug, clap::Args)]
pub(crate) struct BoardArgs {
    /// Tags per row.
    #[arg(long, default_value_t = 5)]
    cols: u32,
    /// Rows of tags.
    #[arg(long, default_value_t = 4)]
    rows: u32,
    /// Edge of a tag's black square as printed, millimetres (measure the print).
    #[arg(long, default_value_t = 30.0)]
    tag_mm: f64,
    /// White cells between tags.
    #[arg(long, default_value_t = 2)]
    gap_cells: u32,
    /// Id of the top-left tag.
    #[arg(long, default_value_t = 0)]
    first_id: u32,
}

#[cfg(feature = "calibration")]
impl BoardArgs {
    fn board(&self) -> anyhow::Result<ace_backends::calibrate::Board> {
        let b = ace_backends::calibrate::Board {
            cols: self.cols,
            rows: self.rows,
            tag_m: self.tag_mm / 1000.0,
            gap_cells: self.gap_cells,
            first_id: self.first_id,
        };
        b.check()?;
        Ok(b)
    }
}

#[cfg(feature = "calibration")]
fn parse_board_at(s: &str) -> Result<[f64; 4], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("expected x,y,z,yaw_deg (four numbers): {e}"))?;
    <[f64; 4]>::try_from(v)
        .map_err(|v| format!("expected four numbers x,y,z,yaw_deg, found {}", v.len()))
}

/// The stack's camera; a simulator's camera comes with the arm whose world it shares
/// (connected), any other camera alone, so nothing moves.
async fn open(
    cfg: &StackConfig,
    registry: &Registry,
) -> anyhow::Result<(Box<dyn Camera>, Option<Box<dyn Arm>>)> {
    let ctx = BuildContext::new(cfg.base_dir.clone(), 0);
    let cam_slot = cfg.slot(Slot::Camera);
    let mut arm = None;
    if cam_slot.kind == "mujoco" {
        let mut a = registry.build_arm(cfg.slot(Slot::Arm), &ctx)?;
        a.connect().await?;
        arm = Some(a);
    }
    let camera = registry.build_camera(cam_slot, &ctx)?;
    Ok((camera, arm))
}

async fn close(arm: Option<Box<dyn Arm>>) {
    if let Some(mut a) = arm {
        a.stop().await.ok();
    }
}

pub(crate) async fn camera(cmd: CameraCommand, registry: Registry) -> anyhow::Result<ExitCode> {
    match cmd {
        CameraCommand::List => list(),
        CameraCommand::Show { config, out } => {
            let cfg = crate::cli::load_config(&config, &registry)?;
            let (mut camera, arm) = open(&cfg, &registry).await?;
            let frame = camera.capture().await;
            close(arm).await;
            let frame = frame?;
            if let Some(out) = &out {
                frame
                    .colour()?
                    .save(out)
                    .with_context(|| format!("cannot write {}", out.display()))?;
            }
            let k = frame.intrinsics;
            println!(
                "{}",
                json!({
                    "kind": camera.info().kind,
                    "description": camera.info().description,
                    "width": k.width,
                    "height": k.height,
                    "intrinsics": k,
                    "depth": frame.depth.is_some(),
                    "calibrated_pose": frame.extrinsics.is_some(),
                    "timestamp_s": frame.timestamp.as_secs_f64(),
                    "picture": out,
                })
            );
            Ok(ExitCode::SUCCESS)
        }
        CameraCommand::Record {
            config,
            out,
            seconds,
            frames,
            fps,
            on_enter,
        } => {
            let cfg = crate::cli::load_config(&config, &registry)?;
            let (mut camera, arm) = open(&cfg, &registry).await?;
            let result = record(camera.as_mut(), &out, seconds, frames, fps, on_enter).await;
            close(arm).await;
            let n = result?;
            println!("{}", json!({"recording": out, "frames": n}));
            Ok(ExitCode::SUCCESS)
        }
        #[cfg(feature = "calibration")]
        CameraCommand::Board {
            out,
            board,
            px_per_cell,
        } => {
            let b = board.board()?;
            b.render(px_per_cell)?
                .save(&out)
                .with_context(|| format!("cannot write {}", out.display()))?;
            let (w, h) = b.print_size_m();
            println!(
                "{}",
                json!({
                    "png": out,
                    "print_mm": [w * 1000.0, h * 1000.0],
                    "tag_mm": b.tag_m * 1000.0,
                    "origin_from_print_corner_mm": b.origin_on_print_m() * 1000.0,
                    "tags": b.cols * b.rows,
                    "family": "tag36h11",
                })
            );
            Ok(ExitCode::SUCCESS)
        }
        #[cfg(feature = "calibration")]
        CameraCommand::Calibrate {
            images,
            reference,
            board_at,
            board,
            no_distortion,
            out,
        } => calibrate(
            &images,
            reference.as_deref(),
            board_at,
            &board.board()?,
            !no_distortion,
            &out,
        ),
    }
}

async fn record(
    camera: &mut dyn Camera,
    out: &Path,
    seconds: Option<f64>,
    frames: Option<u64>,
    fps: Option<f64>,
    on_enter: bool,
) -> anyhow::Result<u64> {
    let until = seconds.map(|s| Instant::now() + Duration::from_secs_f64(s.max(0.0)));
    let period = fps
        .filter(|f| *f > 0.0)
        .map(|f| Duration::from_secs_f64(1.0 / f));
    let mut recorder: Option<Recorder> = None;
    let mut lines = on_enter.then(|| std::io::stdin().lock().lines());
    // Ctrl-C (or SIGTERM) ends the recording with every frame taken so far kept.
    let caught = crate::signals::watch(|_, _| {})?;
    loop {
        if let Some(lines) = &mut lines {
            eprintln!("Enter: take a frame; q: finish");
            match lines.next() {
                Some(Ok(l)) if l.trim() != "q" => {}
                _ => break,
            }
        }
        let started = Instant::now();
        let frame = camera.capture().await?;
        let r = match &mut recorder {
            Some(r) => r,
            None => recorder.insert(Recorder::create(out, &frame)?),
        };
        r.push(&frame)?;
        if on_enter {
            eprintln!("frame {} taken", r.len());
        }
        if frames.is_some_and(|n| r.len() >= n)
            || until.is_some_and(|t| Instant::now() >= t)
            || caught.signal().is_some()
        {
            break;
        }
        if let Some(p) = period {
            tokio::time::sleep(p.saturating_sub(started.elapsed())).await;
        }
    }
    Ok(recorder.map_or(0, |r| r.len()))
}

#[cfg(feature = "calibration")]
fn calibrate(
    images: &Path,
    reference: Option<&Path>,
    board_at: Option<[f64; 4]>,
    board: &ace_backends::calibrate::Board,
    fit_distortion: bool,
    out: &Path,
) -> anyhow::Result<ExitCode> {
    let read = |p: &Path| -> anyhow::Result<image::RgbImage> {
        Ok(image::open(p)
            .with_context(|| format!("cannot read the picture {}", p.display()))?
            .to_rgb8())
    };
    let mut paths: Vec<PathBuf> = std::fs::read_dir(images)
        .with_context(|| format!("cannot read the picture directory {}", images.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    paths.sort();
    if paths.is_empty() {
        anyhow::bail!("{} holds no PNG or JPEG pictures", images.display());
    }
    let pictures: Vec<image::RgbImage> = paths
        .iter()
        .map(|p| read(p))
        .collect::<anyhow::Result<_>>()?;
    let reference_img = reference.map(read).transpose()?;
    let placed = board_at.map(|[x, y, z, yaw_deg]| ace_backends::calibrate::BoardOnTable {
        x,
        y,
        z,
        yaw_deg,
    });
    let (cal, report) = ace_backends::calibrate::calibrate(
        board,
        &pictures,
        reference_img.as_ref().zip(placed),
        fit_distortion,
    )?;
    cal.save(out)?;
    let per_image: Vec<_> = paths
        .iter()
        .zip(&report.tags_per_image)
        .map(|(p, n)| json!({"picture": p, "tags": n}))
        .collect();
    println!(
        "{}",
        json!({
            "calibration": out,
            "intrinsics": cal.intrinsics,
            "distortion": cal.distortion,
            "base_from_camera": cal.base_from_camera,
            "rms_px": report.rms_px,
            "reference_rms_px": report.reference_rms_px,
            "images_used": cal.quality.images,
            "pictures": per_image,
        })
    );
    if cal.base_from_camera.is_none() {
        eprintln!(
            "note: only the intrinsics were calibrated; give --reference and --board-at for the camera's pose in the arm's base frame"
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(feature = "v4l2")]
fn list() -> anyhow::Result<ExitCode> {
    println!(
        "{}",
        serde_json::to_string(&ace_backends::cameras::v4l2::list()?)?
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(not(feature = "v4l2"))]
fn list() -> anyhow::Result<ExitCode> {
    anyhow::bail!(
        "`ace camera list` lists V4L2 devices, which needs the cargo feature `v4l2`; build with: {}",
        crate::features::build_command("v4l2")
    )
}
