//! Renders the board pictures `ace camera calibrate` needs, in the MuJoCo scene: eight views
//! of the board held at different tilts (`<out>/held/`) and one of it lying flat on the table
//! (`<out>/flat.png`), then prints the `ace camera calibrate` command for them.
//!
//! ```sh
//! cargo run --release -p ace-backends --features mujoco,calibration --example sim_board_views -- /tmp/views 640 480
//! ```

use std::path::PathBuf;

use ace_backends::calibrate::{Board, sim_views};

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(
        args.next()
            .ok_or("usage: sim_board_views <out dir> [width height]")?,
    );
    let w: u32 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(640);
    let h: u32 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(480);
    let scene = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../assets/scenes/number_cubes.xml"
    ));
    let board = Board::default();
    std::fs::create_dir_all(out.join("held"))?;
    let print = out.join("board.png");
    board.render(8)?.save(&print)?;
    for (i, view) in sim_views::HELD.into_iter().enumerate() {
        let f = sim_views::picture(&scene, &print, &board, view, "front", (w, h)).await?;
        f.colour()?.save(out.join(format!("held/{i:02}.png")))?;
    }
    let flat = sim_views::picture(
        &scene,
        &print,
        &board,
        (sim_views::FLAT_CENTRE, [0.0; 3]),
        "front",
        (w, h),
    )
    .await?;
    flat.colour()?.save(out.join("flat.png"))?;
    let p = sim_views::flat_placement(&board);
    println!(
        "ace camera calibrate --images {} --reference {} --board-at {:.5},{:.5},{:.5},{} --out calibration.json",
        out.join("held").display(),
        out.join("flat.png").display(),
        p.x,
        p.y,
        p.z,
        p.yaw_deg
    );
    Ok(())
}
