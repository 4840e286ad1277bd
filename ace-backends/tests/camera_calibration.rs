//! `ace camera calibrate`'s estimate against MuJoCo's truth: the board is rendered at known
//! poses in the project's scene, calibrated from the pictures alone, and the estimated camera
//! model compared with the simulator's exact one.
#![cfg(all(feature = "mujoco", feature = "calibration"))]

use std::path::PathBuf;

use ace_backends::calibrate::{self, Board, sim_views};

fn scene() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/scenes/number_cubes.xml"
    ))
}

#[tokio::test(flavor = "multi_thread")]
async fn the_estimated_camera_matches_the_simulators_within_5_mm_and_half_a_degree() {
    let board = Board::default();
    let dir = tempfile::tempdir().unwrap();
    let print = dir.path().join("board.png");
    board.render(8).unwrap().save(&print).unwrap();
    let size = (640, 480);
    let mut images = Vec::new();
    let mut truth = None;
    for view in sim_views::HELD {
        let f = sim_views::picture(&scene(), &print, &board, view, "front", size)
            .await
            .unwrap();
        truth = Some((f.intrinsics, f.extrinsics.unwrap()));
        images.push(f.rgb.unwrap());
    }
    let flat = sim_views::picture(
        &scene(),
        &print,
        &board,
        (sim_views::FLAT_CENTRE, [0.0; 3]),
        "front",
        size,
    )
    .await
    .unwrap();
    let placed = sim_views::flat_placement(&board);
    let (cal, report) = calibrate::calibrate(
        &board,
        &images,
        Some((flat.colour().unwrap(), placed)),
        true,
    )
    .unwrap();
    let (k, ext) = truth.unwrap();
    let est = cal.base_from_camera.unwrap().isometry();
    let dt = (est.translation.vector - ext.translation.vector).norm();
    let da = est.rotation.angle_to(&ext.rotation).to_degrees();
    eprintln!(
        "{report:?}\nestimate {:?}\ntruth {k:?}\ncamera pose error {:.2} mm, {da:.3}°",
        cal.intrinsics,
        dt * 1000.0
    );
    assert_eq!(
        report.tags_per_image.iter().filter(|n| **n >= 18).count(),
        8,
        "every view sees the board"
    );
    assert!(report.rms_px < 0.5, "rms {}", report.rms_px);
    assert!(
        (cal.intrinsics.fx - k.fx).abs() / k.fx < 0.01,
        "fx {} vs {}",
        cal.intrinsics.fx,
        k.fx
    );
    assert!(
        (cal.intrinsics.cx - k.cx).abs() < 1.0 && (cal.intrinsics.cy - k.cy).abs() < 1.0,
        "principal point {:?}",
        cal.intrinsics
    );
    assert!(dt < 0.005, "camera position off by {:.1} mm", dt * 1000.0);
    assert!(da < 0.5, "camera rotation off by {da:.2}°");

    // Without the board flat on the table there is no base frame, and too few views are refused.
    let (only_k, _) = calibrate::calibrate(&board, &images, None, true).unwrap();
    assert!(only_k.base_from_camera.is_none());
    let e = calibrate::calibrate(&board, &images[..2], None, true)
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least 3"), "{e}");
}
