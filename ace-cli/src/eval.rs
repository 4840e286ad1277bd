//! `ace eval`: the configured grounder scored against the simulator's segmentation on seeded
//! random scenes (#15): mask IoU, identity accuracy (survey, query, click) and calibration.
//!
//! The scenes come from [`perception_scenes`]: cubes at the tasks' start and end spots, turned
//! by any angle, with `--looks` varied. Seeds are `seed × 1 000 003 + i`; the tabletop
//! classifier trains on seeds 1–4, so evaluate with `--seed 5` or above.

use std::path::PathBuf;
use std::process::ExitCode;

use ace_backends::mujoco::perception_scenes::{self, Looks};
use ace_core::{
    BinaryMask, BuildContext, GroundQuery, Grounder, Registry, Slot, SlotConfig, TargetKind,
};
use anyhow::Context;
use clap::Args;
use serde::Serialize;

/// `ace eval` arguments.
#[derive(Debug, Args)]
pub(crate) struct EvalArgs {
    /// The stack file: its grounder, arm scene and camera are evaluated.
    #[arg(short, long)]
    pub(crate) config: PathBuf,
    /// How many scenes.
    #[arg(long, default_value_t = 200)]
    pub(crate) scenes: u64,
    /// Seed of the run (scene i has seed `seed × 1 000 003 + i`).
    #[arg(long, default_value_t = 5)]
    pub(crate) seed: u64,
    /// The scenes' looks: `none`, `train` (the classifier's training ranges) or `heldout`.
    #[arg(long, default_value = "train")]
    pub(crate) looks: String,
    /// Write the report as JSON here (`-` for stdout).
    #[arg(long)]
    pub(crate) json: Option<PathBuf>,
}

/// A cube showing fewer pixels than this is mostly hidden: no fair test of identity.
const VISIBLE_PX: usize = 80;

/// The grounder against the truth.
#[derive(Debug, Default, Serialize)]
pub(crate) struct Report {
    scenes: u64,
    skipped_scenes: u64,
    visible_cubes: u64,
    /// Cubes the survey named, with the named region on them (IoU ≥ 0.5).
    named_by_survey: u64,
    /// Survey records on no cube of their name (IoU < 0.5 with it, or it is not in view).
    misnamed_by_survey: u64,
    /// Cubes whose query by symbol found them first (IoU ≥ 0.5).
    found_by_query: u64,
    /// Cubes a click on their centre named.
    named_by_click: u64,
    /// Mean IoU of the first query candidate with the true mask, over found cubes.
    mean_mask_iou: f64,
    /// Expected calibration error of the first query candidate's score (10 bins).
    ece: f64,
    /// Reliability curve: per score bin, (count, mean score, accuracy).
    reliability: Vec<(u64, f64, f64)>,
    /// Per symbol: (visible, found by query).
    by_symbol: std::collections::BTreeMap<String, (u64, u64)>,
    wall_s: f64,
}

fn ece(pairs: &[(f32, bool)]) -> (f64, Vec<(u64, f64, f64)>) {
    let mut bins = vec![(0u64, 0.0f64, 0.0f64); 10];
    for &(p, ok) in pairs {
        let b = ((p * 10.0) as usize).min(9);
        bins[b].0 += 1;
        bins[b].1 += f64::from(p);
        bins[b].2 += f64::from(u8::from(ok));
    }
    let n = pairs.len().max(1) as f64;
    let mut e = 0.0;
    let curve = bins
        .into_iter()
        .map(|(c, s, a)| {
            if c == 0 {
                return (0, 0.0, 0.0);
            }
            let (conf, acc) = (s / c as f64, a / c as f64);
            e += c as f64 / n * (conf - acc).abs();
            (c, conf, acc)
        })
        .collect();
    (e, curve)
}

pub(crate) async fn eval(args: EvalArgs, registry: Registry) -> anyhow::Result<ExitCode> {
    let looks: Looks = args.looks.parse()?;
    let cfg = crate::cli::load_config(&args.config, &registry)?;
    let t0 = std::time::Instant::now();
    let mut report = Report::default();
    let (mut iou_sum, mut pairs) = (0.0, Vec::new());
    for i in 0..args.scenes {
        let s = args.seed * 1_000_003 + i;
        let ctx = BuildContext::new(cfg.base_dir.clone(), s);
        let mut keys = cfg.slot(Slot::Arm).keys.clone();
        keys.extend(perception_scenes::arm_keys(s, looks));
        let mut arm = registry.build_arm(
            &SlotConfig::new(Slot::Arm, cfg.slot(Slot::Arm).kind.clone(), keys),
            &ctx,
        )?;
        // The evaluation reads the truth; the camera renders the labels for it.
        let mut cam_keys = cfg.slot(Slot::Camera).keys.clone();
        cam_keys.insert("segmentation".into(), toml::Value::Boolean(true));
        let mut camera = registry.build_camera(
            &SlotConfig::new(Slot::Camera, cfg.slot(Slot::Camera).kind.clone(), cam_keys),
            &ctx,
        )?;
        if arm.connect().await.is_err() {
            report.skipped_scenes += 1; // a spot the arm cannot reach: the layout is refused
            continue;
        }
        report.scenes += 1;
        // Built per scene: an oracle grounder needs the scene's world in its context.
        let grounder: Box<dyn Grounder> = registry
            .build_grounder(cfg.slot(Slot::Grounder), &ctx)
            .context("the grounder")?;
        grounder.connect().await?;
        let frame = camera.capture().await?;
        let seg = frame
            .segmentation
            .clone()
            .context("the camera rendered no segmentation")?;
        let truth_of = |name: &str| -> Option<BinaryMask> {
            let id = seg.labels.iter().find(|(_, n)| n.as_str() == name)?.0;
            Some(seg.mask_of(*id))
        };
        let records = grounder.survey(&frame).await.unwrap_or_default();
        for r in records.iter().filter(|r| !r.is_zone()) {
            // On its cube; a mostly hidden cube counts when the record touches it at all.
            let ok = truth_of(r.id.as_str())
                .zip(r.last_mask.as_ref())
                .is_some_and(|(t, m)| {
                    m.iou(&t).unwrap_or(0.0) >= 0.5
                        || t.area() < VISIBLE_PX && m.intersection_area(&t).unwrap_or(0) > 0
                });
            report.misnamed_by_survey += u64::from(!ok);
        }
        for name in seg.labels.values().filter(|n| n.starts_with("cube_")) {
            let Some(truth) = truth_of(name).filter(|t| t.area() >= VISIBLE_PX) else {
                continue;
            };
            report.visible_cubes += 1;
            if records.iter().any(|r| {
                r.id.as_str() == name
                    && r.last_mask
                        .as_ref()
                        .is_some_and(|m| m.iou(&truth).unwrap_or(0.0) >= 0.5)
            }) {
                report.named_by_survey += 1;
            }
            let symbol = ace_backends::names::symbol_of_cube(name).unwrap_or(name);
            let q = GroundQuery::new(format!("the {symbol} cube"), TargetKind::Object);
            let first = grounder.segment(&frame, &q).await?.into_iter().next();
            let mut found = false;
            if let Some(c) = &first {
                let iou = c.mask.iou(&truth)?;
                let ok = iou >= 0.5 && c.object_id.as_deref() == Some(name.as_str());
                pairs.push((c.score, ok));
                found = ok;
                if ok {
                    report.found_by_query += 1;
                    iou_sum += f64::from(iou);
                }
            }
            let e = report.by_symbol.entry(symbol.to_string()).or_default();
            e.0 += 1;
            e.1 += u64::from(found);
            if let Some(at) = truth.eroded(1).centroid().or(truth.centroid()) {
                let q = GroundQuery::new("that one", TargetKind::Object).with_points(vec![at]);
                let c = grounder.segment(&frame, &q).await?;
                report.named_by_click +=
                    u64::from(c.first().and_then(|c| c.object_id.as_deref()) == Some(name));
            }
        }
    }
    report.mean_mask_iou = iou_sum / report.found_by_query.max(1) as f64;
    (report.ece, report.reliability) = ece(&pairs);
    report.wall_s = t0.elapsed().as_secs_f64();
    let v = report.visible_cubes.max(1) as f64;
    println!(
        "grounder `{}` on {} scenes (looks {}, seed {}; {} skipped): {} visible cubes\n  named by survey {:.1} % (misnamed records {}), found by query {:.1} % (mean mask IoU {:.3}), named by click {:.1} %, ECE of the query score {:.2} %",
        cfg.slot(Slot::Grounder).kind,
        report.scenes,
        args.looks,
        args.seed,
        report.skipped_scenes,
        report.visible_cubes,
        100.0 * report.named_by_survey as f64 / v,
        report.misnamed_by_survey,
        100.0 * report.found_by_query as f64 / v,
        report.mean_mask_iou,
        100.0 * report.named_by_click as f64 / v,
        100.0 * report.ece,
    );
    let (mut v69, mut f69, mut vo, mut fo) = (0, 0, 0, 0);
    for (sym, (v, f)) in &report.by_symbol {
        if sym == "6" || sym == "9" {
            (v69, f69) = (v69 + v, f69 + f);
        } else {
            (vo, fo) = (vo + v, fo + f);
        }
    }
    println!(
        "  found by query: 6 and 9 {f69}/{v69}, every other symbol {fo}/{vo} (a 6 turned half a turn is a 9)"
    );
    if let Some(path) = &args.json {
        let json = serde_json::to_string_pretty(&serde_json::json!({
            "config": args.config,
            "grounder": cfg.slot(Slot::Grounder).kind,
            "looks": args.looks,
            "seed": args.seed,
            "report": report,
        }))?;
        if path.as_os_str() == "-" {
            println!("{json}");
        } else {
            std::fs::write(path, json)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    #[test]
    fn ece_of_a_calibrated_and_an_overconfident_score() {
        let calibrated: Vec<(f32, bool)> = (0..100).map(|i| (0.75, i % 4 != 0)).collect();
        assert!(super::ece(&calibrated).0 < 1e-9);
        let over: Vec<(f32, bool)> = (0..100).map(|i| (0.95, i % 2 == 0)).collect();
        assert!((super::ece(&over).0 - 0.45).abs() < 1e-6);
    }
}
