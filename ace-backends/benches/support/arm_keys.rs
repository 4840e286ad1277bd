//! The MuJoCo arm's keys for speed measurements: the project's number-cube scene with the
//! first `n` cubes of its catalogue (12 at most) at 3.5 cm spacing, 20 ms control period.
//! Shared by `benches/sim.rs` and `examples/mujoco_bench.rs` (`#[path]`), so the criterion rows
//! and the side-by-side script time the same world.

use std::path::Path;

/// The catalogue's symbols, in the order the layout takes them.
const CUBES: [&str; 12] = ["0", "1", "2", "3", "4", "5", "6", "7", "+", "-", "×", "="];

/// The `[arm] kind = "mujoco"` table with the first `n` cubes.
pub fn arm_keys(n: usize) -> toml::Table {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes/number_cubes.xml");
    let cubes: Vec<toml::Value> = CUBES
        .iter()
        .take(n)
        .map(|s| toml::Value::String(s.to_string()))
        .collect();
    let mut layout = toml::Table::new();
    layout.insert("cubes".into(), toml::Value::Array(cubes));
    layout.insert("min_spacing".into(), toml::Value::Float(0.035));
    let mut t = toml::Table::new();
    t.insert(
        "scene".into(),
        toml::Value::String(scene.display().to_string()),
    );
    t.insert("control_period_ms".into(), toml::Value::Float(20.0));
    t.insert("layout".into(), toml::Value::Table(layout));
    t
}
