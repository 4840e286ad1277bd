//! `ace record`: demonstrations as a LeRobot dataset (#19), for training a mask-conditioned
//! policy in LeRobot.
//!
//! Two sources. **Simulation** (`[arm] kind = "mujoco"`): each episode is one generic primitive
//! on a freshly seeded scene (layout and `[arm.variation]` looks): a random object → a random
//! free spot on the table, the pick mask from the simulator's segmentation and the place mask the
//! spot's square projected into the image, executed by the stack's policy (the `mask-ik`
//! expert) with the stack's tracker refreshing the mask; the ground truth says whether the
//! object ended in the spot, and failed demonstrations are dropped (or kept and labelled with
//! `--keep-failed`). **Teleoperation** (`--leader-port`, `[arm] kind = "so101"`): a leader arm
//! drives the follower at LeRobot's 30 Hz while the camera, grounder and tracker make the mask
//! (see [`crate::record_teleop`]).
//!
//! Each frame holds `observation.state` (what the arm reported), `action` (the command sent,
//! after the arm's safety clamps) in LeRobot's SO-101 names and units, the camera's RGB image,
//! `observation.images.mask` (the tracked goal mask as the policy sees it: 127 pick, 255 place)
//! and the task text. With `--action-noise` (simulation) the arm executes the expert's command
//! plus a wandering offset and `action` is the expert's clean command (see
//! [`crate::record_noise`]). Ctrl-C keeps every saved episode; labels and provenance per episode are
//! in `meta/ace_episodes.jsonl` (LeRobot ignores the file).

use std::borrow::Cow;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use crate::record_noise::ActionNoise;
use ace_backends::lerobot_dataset::{
    DatasetSpec, DatasetWriter, FrameData, ImageFeature, SO101_NAMES,
};
use ace_backends::mujoco::scene::{CUBE_SIZE, LayoutConfig, free_spot};
use ace_backends::policy_io::{Units, resize_mask, resize_rgb, state_vector};
use ace_backends::rng::SeededRng;
use ace_backends::sim::sim_world;
use ace_core::{
    BuildContext, Frame, GoalMask, JointCommand, JointState, PolicyInput, Registry, Slot, Stack,
    Track,
};
use anyhow::Context;
use clap::Args;
use serde::Serialize;

/// `ace record` arguments.
#[derive(Debug, Args)]
pub(crate) struct RecordArgs {
    /// The stack file: its arm, camera, tracker and policy (simulation), or its arm (the
    /// follower), camera, grounder and tracker (teleoperation).
    #[arg(short, long)]
    pub(crate) config: PathBuf,
    /// The dataset directory to create (must not exist or be empty).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Episodes to save.
    #[arg(long, default_value_t = 10)]
    pub(crate) episodes: u64,
    /// Seed of the run (episode attempt i has seed `seed × 1 000 003 + i`).
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Keep failed demonstrations (labelled in `meta/ace_episodes.jsonl`) instead of dropping
    /// them.
    #[arg(long)]
    pub(crate) keep_failed: bool,
    /// Give up after this many attempts (default: three per episode).
    #[arg(long)]
    pub(crate) max_attempts: Option<u64>,
    /// The task text of every episode (generic primitives carry no task semantics).
    #[arg(
        long,
        default_value = "pick the object under the pick mask and place it on the place mask"
    )]
    pub(crate) task: String,
    /// Store the images at this size, `WIDTHxHEIGHT` (RGB resized with a triangle filter, the
    /// mask with nearest neighbour so it keeps its three values); default: the camera's.
    #[arg(long, value_parser = parse_size)]
    pub(crate) image_size: Option<(u32, u32)>,
    /// Simulation: perturb the expert's executed commands by a slowly wandering offset of this
    /// standard deviation per arm joint, degrees, while recording its clean commands as the
    /// actions (DART: demonstrations of recovering from the errors a cloned policy makes).
    #[arg(long, value_name = "DEG", value_parser = parse_noise)]
    pub(crate) action_noise: Option<f64>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub(crate) json: bool,
    /// Teleoperation: the leader arm's serial port.
    #[arg(long)]
    pub(crate) leader_port: Option<String>,
    /// Teleoperation: the leader's calibration file or LeRobot id.
    #[arg(long)]
    pub(crate) leader_calibration: Option<String>,
    /// Teleoperation: what to pick, for the grounder (e.g. "the red cube").
    #[arg(long)]
    pub(crate) pick: Option<String>,
    /// Teleoperation: where to place it, for the grounder (e.g. "the left area").
    #[arg(long)]
    pub(crate) place: Option<String>,
    /// Teleoperation: seconds per episode.
    #[arg(long, default_value_t = 20.0)]
    pub(crate) seconds: f64,
    /// Teleoperation: control and recording rate, Hz (LeRobot's SO-101 default).
    #[arg(long, default_value_t = 30)]
    pub(crate) fps: u32,
}

/// One attempt as `meta/ace_episodes.jsonl` and the summary report it.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct AttemptLabel {
    /// The dataset's episode index, when saved.
    pub(crate) episode_index: Option<u64>,
    /// `sim` or `teleop`.
    pub(crate) source: &'static str,
    /// The attempt's scene seed.
    pub(crate) seed: u64,
    /// By the ground truth (simulation); `None` when nobody knows (teleoperation).
    pub(crate) success: Option<bool>,
    /// The object moved.
    pub(crate) object: String,
    /// Where it was to go (x, y metres), when known.
    pub(crate) target_xy: Option<[f64; 2]>,
    /// Where it ended, when known.
    pub(crate) final_xy: Option<[f64; 2]>,
    /// Frames recorded.
    pub(crate) frames: u64,
    /// Whether the object was ever between the jaws (simulation; checked each chunk).
    pub(crate) grasped: Option<bool>,
    /// How far the point between the jaws started from the object's centre, mm (simulation).
    pub(crate) gripper_start_mm: Option<f64>,
    /// The closest it came, mm (simulation; checked each frame): next to `gripper_start_mm` it
    /// tells an approach that misses (small but above a grasp's ~10 mm) from one that never
    /// starts (close to the start).
    pub(crate) gripper_closest_mm: Option<f64>,
    /// Why it failed, when it did.
    pub(crate) why: Option<String>,
    /// The `--action-noise` the arm executed under, degrees (simulation).
    pub(crate) action_noise_deg: Option<f64>,
}

#[derive(Debug, Serialize)]
struct Summary {
    out: PathBuf,
    source: &'static str,
    episodes: u64,
    frames: u64,
    attempts: u64,
    /// Attempts whose object was ever grasped (the policy's grasp success).
    grasped: u64,
    /// The median over attempts of how close the jaws came to their object, mm (simulation).
    median_gripper_closest_mm: Option<f64>,
    failed: u64,
    dropped: u64,
    fps: u32,
    interrupted: bool,
    wall_s: f64,
}

/// The distance from the point between the jaws to `object`'s centre, mm, when the world knows
/// both.
fn gripper_distance_mm(truth: &ace_backends::sim::SimTruth, object: &str) -> Option<f64> {
    let g = truth.grasp_point?;
    let o = truth.object(object)?.position;
    Some(((g[0] - o[0]).powi(2) + (g[1] - o[1]).powi(2) + (g[2] - o[2]).powi(2)).sqrt() * 1e3)
}

/// The median (the mean of the middle two for an even count), `None` for no values.
fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    (n > 0).then(|| (v[(n - 1) / 2] + v[n / 2]) / 2.0)
}

/// How far from the target an object may end and still count as placed, metres.
const PLACE_TOLERANCE_M: f64 = 0.015;
/// A pick target shows at least this many pixels (a mostly hidden object is a poor demo).
const MIN_VISIBLE_PX: usize = 80;

fn parse_noise(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=30.0).contains(&v) => Ok(v),
        _ => Err(format!(
            "expected a standard deviation in degrees from 0 to 30, e.g. 2, found {s:?}"
        )),
    }
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("expected WIDTHxHEIGHT, e.g. 128x96, found {s:?}"))?;
    match (w.parse::<u32>(), h.parse::<u32>()) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => Ok((w, h)),
        _ => Err(format!(
            "expected WIDTHxHEIGHT in pixels, e.g. 128x96, found {s:?}"
        )),
    }
}

/// The dataset's images: the camera's RGB and the goal mask, both at `size` (default: the
/// camera's).
pub(crate) fn spec_for(frame: &Frame, fps: u32, size: Option<(u32, u32)>) -> DatasetSpec {
    let (w, h) = size.unwrap_or_else(|| frame.size());
    let image = |key: String| ImageFeature {
        key,
        width: w,
        height: h,
    };
    DatasetSpec {
        fps,
        robot_type: "so101_follower".into(),
        joint_names: SO101_NAMES.map(String::from).to_vec(),
        images: vec![
            image(format!("observation.images.{}", frame.camera)),
            image("observation.images.mask".into()),
        ],
    }
}

/// The mask as the RGB image LeRobot's pipeline reads (each value in all three channels).
pub(crate) fn mask_rgb(mask: &GoalMask) -> Vec<u8> {
    mask.as_bytes().iter().flat_map(|v| [*v, *v, *v]).collect()
}

/// A command as an `action` row: the command's joints and gripper (the held opening when the
/// command leaves the gripper as it is).
pub(crate) fn action_row(cmd: &JointCommand, held: &JointState) -> Vec<f32> {
    let as_state = JointState {
        positions: cmd.positions.clone(),
        gripper: cmd.gripper.or(held.gripper),
        velocities: None,
        timestamp: held.timestamp,
    };
    state_vector(&as_state, Units::Lerobot)
}

/// Adds one frame to the episode being recorded.
pub(crate) fn add_frame(
    writer: &mut DatasetWriter,
    frame: &Frame,
    state: &JointState,
    mask: &GoalMask,
    sent: &JointCommand,
    task: &str,
) -> anyhow::Result<()> {
    let want = writer
        .spec()
        .images
        .first()
        .map_or(frame.size(), |i| (i.width, i.height));
    let rgb = resize_rgb(frame.colour()?, want.0, want.1);
    let mask = match resize_mask(mask, want.0, want.1) {
        Cow::Borrowed(_) => Cow::Borrowed(mask),
        Cow::Owned(small) => Cow::Owned(GoalMask::from_gray(want.0, want.1, small)?),
    };
    let mask_rgb = mask_rgb(&mask);
    writer.add_frame(FrameData {
        state: &state_vector(state, Units::Lerobot),
        action: &action_row(sent, state),
        images: &[rgb.as_raw(), &mask_rgb],
        task,
    })?;
    Ok(())
}

/// Appends one attempt's label to `meta/ace_episodes.jsonl`.
pub(crate) fn append_label(root: &Path, label: &AttemptLabel) -> anyhow::Result<()> {
    let path = root.join("meta/ace_episodes.jsonl");
    std::fs::create_dir_all(root.join("meta"))
        .with_context(|| format!("{}: cannot create meta/", root.display()))?;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("{}: cannot append", path.display()))?;
    writeln!(f, "{}", serde_json::to_string(label)?)?;
    Ok(())
}

pub(crate) async fn record(args: RecordArgs, registry: Registry) -> anyhow::Result<ExitCode> {
    let cfg = crate::cli::load_config(&args.config, &registry)?;
    anyhow::ensure!(args.episodes > 0, "--episodes must be at least 1");
    if args.leader_port.is_some() {
        anyhow::ensure!(
            args.action_noise.is_none(),
            "--action-noise perturbs the simulated expert; a teleoperated arm follows its leader"
        );
        return crate::record_teleop::record(args, cfg, registry).await;
    }
    let arm = cfg.slot(Slot::Arm);
    anyhow::ensure!(
        arm.kind == "mujoco",
        "{}: [arm] kind is \"{}\": the simulated source needs \"mujoco\" (for a real arm, \
         teleoperate with --leader-port and --leader-calibration)",
        args.config.display(),
        arm.kind
    );
    let layout: LayoutConfig = match arm.keys.get("layout") {
        Some(v) => v
            .clone()
            .try_into()
            .with_context(|| format!("{}: [arm.layout]", args.config.display()))?,
        None => LayoutConfig::default(),
    };
    let caught = crate::signals::watch(|_, name| {
        eprintln!("ace record: {name}: stopping after this episode's frames are dropped");
    })?;
    let started = Instant::now();
    let max_attempts = args.max_attempts.unwrap_or(args.episodes * 3);
    let mut writer: Option<DatasetWriter> = None;
    let (mut attempts, mut failed, mut dropped, mut frames) = (0u64, 0u64, 0u64, 0u64);
    let mut grasped = 0u64;
    let mut closest = Vec::new();
    let mut fps = 0;
    while writer.as_ref().map_or(0, |w| w.episodes()) < args.episodes
        && attempts < max_attempts
        && caught.signal().is_none()
    {
        let seed = args.seed.wrapping_mul(1_000_003).wrapping_add(attempts);
        attempts += 1;
        let ctx = BuildContext::new(cfg.base_dir.clone(), seed);
        let stack = registry.build(&cfg, &ctx)?;
        let world = sim_world(&ctx, "ace record")?;
        let mut episode = SimEpisode {
            stack,
            world,
            seed,
            layout: &layout,
            task: &args.task,
            max_ticks: cfg.engine.max_ticks,
            horizon: cfg.engine.execute_horizon.max(1),
            lost_frames: cfg.engine.lost_frames.max(1),
            image_size: args.image_size,
            noise_deg: args.action_noise,
        };
        let outcome = episode.run(&mut writer, &args.out, &caught).await;
        let stopped = episode.stack.arm.stop().await;
        let mut label = outcome?;
        stopped.context("stopping the arm")?;
        let w = writer
            .as_mut()
            .expect("the first episode creates the dataset");
        fps = w.fps();
        if caught.signal().is_some() {
            w.discard_episode();
            break;
        }
        let ok = label.success == Some(true);
        failed += u64::from(!ok);
        grasped += u64::from(label.grasped == Some(true));
        closest.extend(label.gripper_closest_mm);
        // An attempt that ended before its first frame (no free spot) has nothing to keep.
        if (ok || args.keep_failed) && w.pending_frames() > 0 {
            let saved = w.save_episode()?;
            frames += saved.frames;
            label.episode_index = Some(saved.index);
        } else {
            dropped += 1;
            w.discard_episode();
        }
        append_label(w.root(), &label)?;
        if !args.json || std::io::IsTerminal::is_terminal(&std::io::stderr()) {
            eprintln!(
                "attempt {attempts} (seed {seed}): {} {} → [{:.3}, {:.3}] {}{}",
                label.object,
                if ok { "placed" } else { "FAILED" },
                label.target_xy.map_or(f64::NAN, |t| t[0]),
                label.target_xy.map_or(f64::NAN, |t| t[1]),
                label
                    .episode_index
                    .map_or("dropped".to_string(), |i| format!("saved as episode {i}")),
                label
                    .why
                    .as_ref()
                    .map_or(String::new(), |w| format!(" ({w})")),
            );
        }
    }
    let episodes = writer.as_ref().map_or(0, |w| w.episodes());
    let summary = Summary {
        out: args.out.clone(),
        source: "sim",
        episodes,
        frames,
        attempts,
        grasped,
        median_gripper_closest_mm: median(&mut closest),
        failed,
        dropped,
        fps,
        interrupted: caught.signal().is_some(),
        wall_s: started.elapsed().as_secs_f64(),
    };
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        eprintln!(
            "{episodes} episodes ({frames} frames at {fps} Hz) in {}: {attempts} attempts, {failed} failed, {dropped} dropped, {:.1} s",
            args.out.display(),
            summary.wall_s
        );
    }
    if let Some(code) = caught.exit_code() {
        return Ok(ExitCode::from(code));
    }
    Ok(if episodes < args.episodes {
        eprintln!(
            "ace record: only {episodes} of {} episodes succeeded in {attempts} attempts",
            args.episodes
        );
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

struct SimEpisode<'a> {
    stack: Stack,
    world: std::sync::Arc<dyn ace_backends::sim::SimWorld>,
    seed: u64,
    layout: &'a LayoutConfig,
    task: &'a str,
    max_ticks: u32,
    horizon: u32,
    lost_frames: u32,
    image_size: Option<(u32, u32)>,
    noise_deg: Option<f64>,
}

impl SimEpisode<'_> {
    /// One generic primitive, its frames added to the writer's open episode (the caller saves
    /// or discards it); the label says what the ground truth makes of it.
    async fn run(
        &mut self,
        writer: &mut Option<DatasetWriter>,
        out: &Path,
        caught: &crate::signals::Caught,
    ) -> anyhow::Result<AttemptLabel> {
        let s = &mut self.stack;
        s.arm.connect().await?;
        let info = s.arm.info();
        let period_ms = info.control_period.as_secs_f64() * 1e3;
        let fps = (1000.0 / period_ms).round() as u32;
        anyhow::ensure!(
            ((1000.0 / period_ms) - fps as f64).abs() < 1e-3,
            "the arm's control period is {period_ms} ms: LeRobot datasets need a whole number of \
             frames per second (e.g. control_period_ms = 33.333333333333336 for 30 Hz)"
        );
        let mut noise = self.noise_deg.map(|deg| {
            ActionNoise::new(
                deg.to_radians(),
                info.control_period.as_secs_f64(),
                self.seed ^ 0x6461_7274,
            )
        });
        let mut frame = s.camera.capture().await?;
        if writer.is_none() {
            *writer = Some(DatasetWriter::create(
                out,
                spec_for(&frame, fps, self.image_size),
            )?);
        }
        let writer = writer.as_mut().expect("created above");
        let truth = self.world.truth().await?;
        let labels = match frame.segmentation.clone() {
            Some(l) => l,
            None => self.world.labels(&frame).await?,
        };
        // Seeded twice: SplitMix's first draws from neighbouring seeds agree in their low bits
        // (consecutive attempts picked the same cube).
        let mut rng = SeededRng::new(SeededRng::new(self.seed ^ 0x7265_636f_7264).next_u64());
        let visible: Vec<(&ace_backends::sim::TruthObject, ace_core::BinaryMask)> = truth
            .objects
            .iter()
            .filter(|o| !o.held && o.id.starts_with("cube_"))
            .filter_map(|o| {
                let id = labels.labels.iter().find(|(_, n)| **n == o.id)?.0;
                let m = labels.mask_of(*id);
                (m.area() >= MIN_VISIBLE_PX).then_some((o, m))
            })
            .collect();
        anyhow::ensure!(!visible.is_empty(), "no object is in view");
        let (object, pick) = &visible[rng.below(visible.len())];
        let others: Vec<([f64; 2], String)> = truth
            .objects
            .iter()
            .map(|o| ([o.position[0], o.position[1]], o.id.clone()))
            .collect();
        let base = AttemptLabel {
            episode_index: None,
            source: "sim",
            seed: self.seed,
            success: Some(false),
            object: object.id.clone(),
            target_xy: None,
            final_xy: None,
            frames: 0,
            grasped: Some(false),
            gripper_start_mm: None,
            gripper_closest_mm: None,
            why: None,
            action_noise_deg: self.noise_deg,
        };
        let Some(xy) = free_spot(self.layout, &others, &mut rng) else {
            return Ok(AttemptLabel {
                why: Some("no free spot in reach".into()),
                ..base
            });
        };
        let table_z = object.position[2] - CUBE_SIZE / 2.0;
        // The place region as the engine composes it (the paper's mask): the pick region moved
        // to where it would show with the object standing on the spot, so the demonstrations
        // see the masks a policy is given at run time.
        let project = |p: [f64; 3]| self.world.project(&frame, p);
        let place_at = match (
            pick.centroid(),
            project(object.position),
            project([xy[0], xy[1], object.position[2]]),
        ) {
            (Some(c), Some(now), Some(there)) => {
                ace_core::PixelPoint::new(there.x + c.x - now.x, there.y + c.y - now.y)
            }
            _ => anyhow::bail!("the place spot does not project into the camera"),
        };
        let mut mask = GoalMask::compose(pick, place_at)?;
        s.policy.reset().await?;
        s.tracker.start(&frame, &mask).await?;
        let (mut ticks, mut executed, mut lost) = (0u32, 0usize, 0u32);
        let mut held = false;
        let mut why = None;
        // Nothing has moved since `truth` was read.
        let gripper_start = gripper_distance_mm(&truth, &object.id);
        let mut gripper_closest = gripper_start;
        'episode: loop {
            let joints = s.arm.observe().await?;
            let chunk = s
                .policy
                .act(&PolicyInput::new(&frame, &joints, &mask, &info).with_executed(executed))
                .await;
            let chunk = match chunk {
                Ok(c) => c,
                Err(e) => {
                    why = Some(format!("the policy refused: {e}"));
                    break;
                }
            };
            if chunk.actions.is_empty() {
                break;
            }
            let n = chunk.actions.len().min(self.horizon as usize);
            executed = n;
            for action in &chunk.actions[..n] {
                if caught.signal().is_some() {
                    break 'episode;
                }
                let state = s.arm.observe().await?;
                let sent = match &mut noise {
                    // The arm runs the perturbed command; the dataset keeps the expert's.
                    Some(noise) => {
                        s.arm.send(&noise.perturb(action)).await?;
                        action.clone()
                    }
                    None => s.arm.send(action).await?,
                };
                add_frame(writer, &frame, &state, &mask, &sent, self.task)?;
                ticks += 1;
                frame = s.camera.capture().await?;
                if let Some(d) = gripper_distance_mm(&self.world.truth().await?, &object.id) {
                    gripper_closest = Some(gripper_closest.map_or(d, |c| c.min(d)));
                }
                // As the engine does: the last mask stands while the object is hidden (the arm
                // covers it), up to `lost_frames` in a row.
                match s.tracker.step(&frame).await? {
                    Track::Visible { mask: m } => {
                        mask = m;
                        lost = 0;
                    }
                    _ => lost += 1,
                }
                if lost >= self.lost_frames {
                    why = Some(format!("the tracker lost the object for {lost} frames"));
                    break 'episode;
                }
                if ticks >= self.max_ticks {
                    why = Some(format!("not done after max_ticks = {}", self.max_ticks));
                    break 'episode;
                }
            }
            held |= self
                .world
                .truth()
                .await?
                .object(&object.id)
                .is_some_and(|o| o.held);
            if chunk.done_hint && n == chunk.actions.len() {
                break;
            }
        }
        let after = self.world.truth().await?;
        let end = after.object(&object.id);
        let final_xy = end.map(|o| [o.position[0], o.position[1]]);
        let placed = end.is_some_and(|o| {
            !o.held
                && (o.position[0] - xy[0]).hypot(o.position[1] - xy[1]) <= PLACE_TOLERANCE_M
                && o.position[2] - table_z < CUBE_SIZE
        });
        if !placed && why.is_none() {
            why = Some(match end {
                Some(o) if o.held => "still held".into(),
                Some(o) if o.position[2] - table_z >= CUBE_SIZE => {
                    "not resting on the table".into()
                }
                Some(o) => format!(
                    "ended {:.0} mm from the target",
                    (o.position[0] - xy[0]).hypot(o.position[1] - xy[1]) * 1e3
                ),
                None => "gone from the scene".into(),
            });
        }
        Ok(AttemptLabel {
            success: Some(placed && why.is_none()),
            target_xy: Some(xy),
            final_xy,
            frames: writer.pending_frames() as u64,
            grasped: Some(held),
            gripper_start_mm: gripper_start,
            gripper_closest_mm: gripper_closest,
            why,
            ..base
        })
    }
}
