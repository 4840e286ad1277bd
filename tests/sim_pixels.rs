//! The pixel stack end to end (#15): `configs/sim-*-pixels.toml` run whole episodes in MuJoCo
//! with perception from the camera alone. Nothing in the loop reads the simulator's ground
//! truth: no backend declares it, none asks the world for it, the camera renders no labels.
//! Only this test reads the truth, after the run, to judge what the loop reported.

mod common;

use ace_backends::sim::{ground_truth_readers, sim_world};
use ace_core::{BuildContext, Capability, Engine, Registry, TaskId};
use common::{config, equation, symbol_in};

/// Runs one episode; returns whether the engine reported success and the truth after it.
async fn episode(
    name: &str,
    instruction: &str,
    seed: u64,
) -> (ace_core::RunSummary, ace_backends::sim::SimTruth) {
    let cfg = config(name);
    let mut r = Registry::new();
    ace_backends::register_builtin(&mut r);
    let ctx = BuildContext::new(cfg.base_dir.clone(), seed);
    let stack = r.build(&cfg, &ctx).unwrap();
    let infos = [
        stack.planner.info(),
        stack.grounder.info(),
        stack.tracker.info(),
        stack.policy.info(),
        stack.camera.info(),
        stack.approver.info(),
    ];
    for i in &infos {
        assert!(
            !i.has(Capability::GroundTruth) && !i.has(Capability::Segmentation),
            "{name}: `{}` reads the simulator ({i:?})",
            i.kind
        );
    }
    assert_eq!(
        (infos[1].kind.as_str(), infos[2].kind.as_str()),
        ("tabletop", "tabletop")
    );
    let mut engine = Engine::new(stack);
    let summary = engine
        .run(TaskId::new("pixels"), instruction)
        .await
        .unwrap();
    assert!(
        ground_truth_readers(&ctx).is_empty(),
        "{name}: the loop read ground truth: {:?}",
        ground_truth_readers(&ctx)
    );
    let truth = sim_world(&ctx, "the test, after the run")
        .unwrap()
        .truth()
        .await
        .unwrap();
    (summary, truth)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn formula_assembly_from_pixels_reports_what_the_table_shows() {
    let (summary, truth) = episode(
        "sim-formula-pixels.toml",
        "make an equation that equals 7",
        1,
    )
    .await;
    let reported = summary.success();
    let value = equation(&truth);
    assert_eq!(
        reported,
        value == Some(7),
        "the engine said {:?}; the slots hold {value:?}",
        summary.status
    );
    assert!(
        reported,
        "the pixel stack did not assemble 7 (slots: {value:?})"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn constraint_retrieval_from_pixels_reports_what_the_table_shows() {
    let (summary, truth) = episode(
        "sim-retrieval-pixels.toml",
        "put the cubes smaller than 4 on the left and the others on the right",
        1,
    )
    .await;
    let reported = summary.success();
    let sorted = truth.objects.iter().all(|o| {
        let v: i64 = o.symbol.parse().unwrap();
        let side = if v < 4 { "left area" } else { "right area" };
        symbol_in(&truth, side).contains(&o.symbol)
    });
    assert_eq!(
        reported, sorted,
        "the engine said {:?}; sorted by the truth: {sorted}",
        summary.status
    );
    assert!(reported, "the pixel stack did not sort the cubes");
}
