//! The LeRobot dataset writer against its reader, and against LeRobot itself when the LeRobot
//! venv is there (`tools/setup-lerobot.sh`, which `cargo xtask test` runs).
#![cfg(feature = "lerobot-dataset")]

use std::path::Path;
use std::process::Command;

use ace_backends::lerobot_dataset::{
    DatasetReader, DatasetSpec, DatasetWriter, FrameData, ImageFeature, SO101_NAMES,
};

const W: u32 = 32;
const H: u32 = 24;

fn spec() -> DatasetSpec {
    DatasetSpec {
        fps: 30,
        robot_type: "so101_follower".into(),
        joint_names: SO101_NAMES.map(String::from).to_vec(),
        images: ["observation.images.front", "observation.images.mask"]
            .map(|k| ImageFeature {
                key: k.into(),
                width: W,
                height: H,
            })
            .to_vec(),
    }
}

/// Episode `e`'s frame `i`: a gradient picture and a mask with a pick and a place square.
fn frame(e: usize, i: usize) -> (Vec<f32>, Vec<f32>, Vec<u8>, Vec<u8>) {
    let state: Vec<f32> = (0..6)
        .map(|j| (e * 100 + i * 10 + j) as f32 * 0.5)
        .collect();
    let action: Vec<f32> = state.iter().map(|v| v + 1.0).collect();
    let mut rgb = Vec::new();
    let mut mask = Vec::new();
    for y in 0..H {
        for x in 0..W {
            rgb.extend([(x * 8) as u8, (y * 10) as u8, (e * 40 + i) as u8]);
            let v = if x < 8 && y < 8 {
                127
            } else if x >= 20 && y >= 12 {
                255
            } else {
                0
            };
            mask.extend([v, v, v]);
        }
    }
    (state, action, rgb, mask)
}

fn write(root: &Path, episodes: &[usize], discard_after: bool) -> DatasetWriter {
    let mut w = DatasetWriter::create(root, spec()).unwrap();
    for (e, &len) in episodes.iter().enumerate() {
        for i in 0..len {
            let (s, a, rgb, mask) = frame(e, i);
            w.add_frame(FrameData {
                state: &s,
                action: &a,
                images: &[&rgb, &mask],
                task: if e % 2 == 0 {
                    "pick and place"
                } else {
                    "move it"
                },
            })
            .unwrap();
        }
        w.save_episode().unwrap();
    }
    if discard_after {
        let (s, a, rgb, mask) = frame(9, 0);
        w.add_frame(FrameData {
            state: &s,
            action: &a,
            images: &[&rgb, &mask],
            task: "a failed one",
        })
        .unwrap();
        w.discard_episode();
    }
    w
}

#[test]
fn what_is_written_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, &[5, 7, 3], true);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!(r.info().fps, 30);
    assert_eq!(r.info().total_episodes, 3);
    assert_eq!(r.info().total_frames, 15);
    assert_eq!(
        r.info().total_tasks,
        2,
        "the discarded episode's task is not kept"
    );
    let eps = r.episodes();
    assert_eq!(
        eps.iter().map(|e| (e.length, e.range)).collect::<Vec<_>>(),
        vec![(5, (0, 5)), (7, (5, 12)), (3, (12, 15))]
    );
    assert_eq!(eps[1].tasks, vec!["move it".to_string()]);
    let states = r.vectors(1, "observation.state").unwrap();
    assert_eq!(states.len(), 7);
    assert_eq!(states[2], frame(1, 2).0);
    let images = r.images(2, "observation.images.mask").unwrap();
    assert_eq!(images.len(), 3);
    assert!(
        (images[1].0 - 1.0 / 30.0).abs() < 1e-6,
        "timestamp {}",
        images[1].0
    );
    let png = image::load_from_memory(&images[1].1).unwrap().to_rgb8();
    assert_eq!(png.as_raw(), &frame(2, 1).3, "PNG is lossless");
    let err = r
        .images(0, "observation.images.side")
        .unwrap_err()
        .to_string();
    assert!(err.contains("observation.images.front"), "{err}");
}

#[test]
fn bad_frames_are_refused_and_nothing_is_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut w = write(&root, &[2], false);
    let (s, a, rgb, mask) = frame(0, 0);
    let short = &s[..5];
    let e = w
        .add_frame(FrameData {
            state: short,
            action: &a,
            images: &[&rgb, &mask],
            task: "t",
        })
        .unwrap_err();
    assert!(
        e.to_string().contains("observation.state has 5 values"),
        "{e}"
    );
    let e = w
        .add_frame(FrameData {
            state: &s,
            action: &a,
            images: &[&rgb[1..], &mask],
            task: "t",
        })
        .unwrap_err();
    assert!(e.to_string().contains("observation.images.front"), "{e}");
    let nan = [f32::NAN; 6];
    assert!(
        w.add_frame(FrameData {
            state: &s,
            action: &nan,
            images: &[&rgb, &mask],
            task: "t",
        })
        .is_err()
    );
    assert_eq!(w.pending_frames(), 0);
    let e = DatasetWriter::create(&root, spec())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not empty"), "{e}");
    assert_eq!(DatasetReader::open(&root).unwrap().info().total_frames, 2);
}

use ace_testkit::lerobot_python;

#[test]
fn lerobot_reads_what_is_written() {
    let Some(python) = lerobot_python() else {
        eprintln!(
            "skipped: no LeRobot venv at .lerobot-venv; `cargo xtask setup` (tools/setup-lerobot.sh) makes it"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, &[5, 7, 3], true);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/lerobot/check_dataset.py");
    let out = Command::new(python)
        .arg(script)
        .arg(&root)
        .args(["--episodes", "3", "--fps", "30", "--rrd-dir"])
        .arg(dir.path().join("rrd"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "LeRobot refused the dataset:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(report["frames"], 15);
    assert_eq!(report["tasks"], 2);
}

#[tokio::test]
async fn the_replay_camera_plays_a_datasets_camera_stream() {
    use ace_backends::cameras::{ReplayCamera, ReplayConfig};
    use ace_core::Camera;
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    write(&root, &[5, 4], false);
    let cfg: ReplayConfig = toml::from_str(
        r#"path = "ds"
pace = "step"
at_end = "error"
episode = 1"#,
    )
    .unwrap();
    let mut cam = ReplayCamera::open(cfg, &root, None).unwrap();
    assert!(
        cam.info().description.contains("observation.images.front"),
        "{:?}",
        cam.info()
    );
    for i in 0..4 {
        let f = cam.capture().await.unwrap();
        assert_eq!(
            f.colour().unwrap().as_raw(),
            &frame(1, i).2,
            "frame {i} of episode 1"
        );
        assert!((f.timestamp.as_secs_f64() - i as f64 / 30.0).abs() < 1e-6);
        assert!(f.depth.is_none());
    }
    let end = cam.capture().await.unwrap_err().to_string();
    assert!(end.contains("has ended"), "{end}");
    let bad: ReplayConfig =
        toml::from_str("path = \"ds\"\nimage_key = \"observation.images.side\"").unwrap();
    let e = ReplayCamera::open(bad, &root, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no feature `observation.images.side`"), "{e}");
}

/// Frame `i` of episode `e` in `tools/lerobot/make_video_dataset.py`.
fn video_colour(e: usize, i: usize) -> [i32; 3] {
    [20 + 9 * i as i32, 200 - 7 * i as i32, 60 + 80 * e as i32]
}

#[tokio::test]
async fn a_dataset_lerobot_stored_as_video_replays_frame_for_frame() {
    use ace_backends::cameras::{ReplayCamera, ReplayConfig};
    use ace_core::Camera;
    let Some(python) = lerobot_python() else {
        eprintln!(
            "skipped: no LeRobot venv at .lerobot-venv; `cargo xtask setup` (tools/setup-lerobot.sh) makes it"
        );
        return;
    };
    if Command::new("ffmpeg").arg("-version").output().is_err() {
        eprintln!("skipped: no ffmpeg; `cargo xtask setup` (tools/setup-ffmpeg.sh) installs it");
        return;
    }
    // LeRobot writes it, with its defaults: AV1 in MP4, both episodes in one file.
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tools/lerobot/make_video_dataset.py");
    let out = Command::new(python)
        .arg(script)
        .arg(&root)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "LeRobot did not write the dataset:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = DatasetReader::open(&root).unwrap();
    let key = "observation.images.front";
    let e = r.images(1, key).unwrap_err().to_string();
    assert!(e.contains("stored as video"), "{e}");
    let close = |rgb: &image::RgbImage, want: [i32; 3]| {
        let n = (rgb.width() * rgb.height()) as i64;
        let mean: Vec<i64> = (0..3)
            .map(|c| rgb.pixels().map(|p| p[c] as i64).sum::<i64>() / n)
            .collect();
        (0..3).all(|c| (mean[c] as i32 - want[c]).abs() <= 8)
    };
    // The second episode starts mid-file: its frames are its own, in order.
    let frames = r.video_frames(1, key).unwrap();
    assert_eq!(frames.len(), 20);
    for (i, (t, rgb)) in frames.iter().enumerate() {
        assert_eq!((rgb.width(), rgb.height()), (64, 48));
        assert!((t - i as f64 / 30.0).abs() < 1e-4, "frame {i} at {t}");
        assert!(close(rgb, video_colour(1, i)), "frame {i} of episode 1");
    }
    // The replay camera plays it.
    let cfg: ReplayConfig =
        toml::from_str("path = \"ds\"\npace = \"step\"\nat_end = \"error\"").unwrap();
    let mut cam = ReplayCamera::open(cfg, &root, None).unwrap();
    for i in 0..12 {
        let f = cam.capture().await.unwrap();
        assert!(
            close(f.colour().unwrap(), video_colour(0, i)),
            "replayed frame {i}"
        );
    }
    assert!(
        cam.capture()
            .await
            .unwrap_err()
            .to_string()
            .contains("has ended")
    );
}
