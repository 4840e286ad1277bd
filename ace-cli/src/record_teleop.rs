//! `ace record --leader-port …`: demonstrations from a leader/follower SO-101 pair, as
//! LeRobot records them (`lerobot-record` with an `so101_leader` teleoperator): each cycle at
//! `--fps` reads the follower's state and the camera, reads the leader's pose, sends it to the
//! follower (through every safety of the `so101` arm) and records the frame. The goal mask is
//! grounded once per episode from `--pick` and `--place` by the stack's grounder and tracked
//! frame by frame by its tracker, so the dataset holds the mask the policy will be given.
//!
//! Nobody knows here whether a teleoperated episode succeeded: every episode is saved, labelled
//! `success: null` in `meta/ace_episodes.jsonl`; delete bad ones with LeRobot's
//! `lerobot-edit-dataset`.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use ace_backends::lerobot_dataset::DatasetWriter;
use ace_backends::so101::tools::{Leader, LeaderConfig};
use ace_core::{
    BuildContext, GoalMask, GroundQuery, Registry, Slot, StackConfig, TargetKind, Track,
};
use anyhow::Context;

use crate::record::{AttemptLabel, RecordArgs, add_frame, append_label, spec_for};

/// The first candidate the grounder returns for `text`, as a region.
async fn ground(
    grounder: &dyn ace_core::Grounder,
    frame: &ace_core::Frame,
    text: &str,
    target: TargetKind,
) -> anyhow::Result<ace_core::BinaryMask> {
    let found = grounder
        .segment(frame, &GroundQuery::new(text, target))
        .await
        .with_context(|| format!("grounding {text:?}"))?;
    let best = found
        .into_iter()
        .max_by(|a, b| a.score.total_cmp(&b.score))
        .with_context(|| format!("the grounder found nothing for {text:?}"))?;
    Ok(best.mask)
}

pub(crate) async fn record(
    args: RecordArgs,
    cfg: StackConfig,
    registry: Registry,
) -> anyhow::Result<ExitCode> {
    let arm_kind = &cfg.slot(Slot::Arm).kind;
    anyhow::ensure!(
        arm_kind == "so101",
        "{}: teleoperation drives a real follower: [arm] kind must be \"so101\", not \"{arm_kind}\"",
        args.config.display()
    );
    let calibration = args
        .leader_calibration
        .clone()
        .context("--leader-port needs --leader-calibration (the leader's file or LeRobot id)")?;
    let (Some(pick), Some(place)) = (args.pick.clone(), args.place.clone()) else {
        anyhow::bail!(
            "teleoperation needs --pick and --place: what the grounder makes the mask of"
        );
    };
    anyhow::ensure!(
        args.fps > 0 && args.seconds > 0.0,
        "--fps and --seconds must be positive"
    );
    let leader_cfg = LeaderConfig::new(args.leader_port.clone().unwrap_or_default(), calibration);
    let mut leader = Leader::open(&leader_cfg).context("the leader arm")?;
    let ctx = BuildContext::new(cfg.base_dir.clone(), args.seed);
    let mut stack = registry.build(&cfg, &ctx)?;
    let caught = crate::signals::watch(|_, name| {
        eprintln!("ace record: {name}: stopping; the episode being recorded is dropped");
    })?;
    let started = Instant::now();
    let mut writer: Option<DatasetWriter> = None;
    let period = Duration::from_secs_f64(1.0 / args.fps as f64);
    let cycles = (args.seconds * args.fps as f64).round() as u64;
    let mut frames = 0u64;
    let result: anyhow::Result<()> = async {
        stack.arm.connect().await?;
        stack.grounder.connect().await?;
        for attempt in 0..args.episodes {
            if caught.signal().is_some() {
                break;
            }
            let mut frame = stack.camera.capture().await?;
            let w = match &mut writer {
                Some(w) => w,
                None => writer.insert(DatasetWriter::create(
                    &args.out,
                    spec_for(&frame, args.fps, args.image_size),
                )?),
            };
            let pick_region =
                ground(stack.grounder.as_ref(), &frame, &pick, TargetKind::Object).await?;
            let place_region =
                ground(stack.grounder.as_ref(), &frame, &place, TargetKind::Zone).await?;
            let mut mask = GoalMask::from_regions(&pick_region, &place_region)?;
            stack.tracker.start(&frame, &mask).await?;
            eprintln!(
                "episode {attempt}: teleoperate for {} s ({pick} → {place})",
                args.seconds
            );
            let mut next = Instant::now();
            for _ in 0..cycles {
                if caught.signal().is_some() {
                    break;
                }
                let state = stack.arm.observe().await?;
                let cmd = leader.command()?;
                let sent = stack.arm.send(&cmd).await?;
                add_frame(w, &frame, &state, &mask, &sent, &args.task)?;
                frame = stack.camera.capture().await?;
                if let Track::Visible { mask: m } = stack.tracker.step(&frame).await? {
                    mask = m;
                }
                next += period;
                let now = Instant::now();
                if now < next {
                    tokio::time::sleep(next - now).await;
                } else {
                    next = now;
                }
            }
            if caught.signal().is_some() {
                w.discard_episode();
                break;
            }
            let saved = w.save_episode()?;
            frames += saved.frames;
            append_label(
                w.root(),
                &AttemptLabel {
                    episode_index: Some(saved.index),
                    source: "teleop",
                    seed: args.seed,
                    success: None,
                    object: pick.clone(),
                    target_xy: None,
                    final_xy: None,
                    frames: saved.frames,
                    grasped: None,
                    gripper_start_mm: None,
                    gripper_closest_mm: None,
                    why: None,
                    action_noise_deg: None,
                },
            )?;
        }
        Ok(())
    }
    .await;
    let stopped = stack.arm.stop().await;
    result?;
    stopped.context("stopping the follower")?;
    let episodes = writer.as_ref().map_or(0, |w| w.episodes());
    let summary = serde_json::json!({
        "out": args.out,
        "source": "teleop",
        "episodes": episodes,
        "frames": frames,
        "fps": args.fps,
        "interrupted": caught.signal().is_some(),
        "wall_s": started.elapsed().as_secs_f64(),
    });
    if args.json {
        println!("{summary}");
    } else {
        eprintln!("{summary}");
    }
    Ok(match caught.exit_code() {
        Some(code) => ExitCode::from(code),
        None => ExitCode::SUCCESS,
    })
}
