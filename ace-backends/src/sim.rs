//! Simulator ground truth, kept apart from the traits real robots implement: oracles and the
//! bench read it; real-robot backends never see it.

use std::sync::Arc;

use ace_core::{BuildContext, Error, Frame, Result, SharedKey};
use async_trait::async_trait;

/// One object's true state.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthObject {
    /// Identity, e.g. `cube_7` (also its label in the frame's segmentation).
    pub id: String,
    /// What is printed on it (`7`, `+`, …).
    pub symbol: String,
    /// `digit` or `operator`.
    pub kind: String,
    /// Centre in the world, metres.
    pub position: [f64; 3],
    /// Rotation about the world z axis, radians.
    pub yaw: f64,
    /// Whether it is between the gripper's jaws.
    pub held: bool,
}

/// A named rectangular zone on the table.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthZone {
    /// Its name as the scene spells it (`slot_1`, `left_area`).
    pub name: String,
    /// Centre on the table, metres.
    pub centre: [f64; 3],
    /// Half extents along x and y, metres.
    pub half: [f64; 2],
}

impl TruthZone {
    /// Whether a point's x, y lies inside.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (p[0] - self.centre[0]).abs() <= self.half[0]
            && (p[1] - self.centre[1]).abs() <= self.half[1]
    }
}

/// Everything the simulator knows that a real robot would not.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimTruth {
    /// Movable objects.
    pub objects: Vec<TruthObject>,
    /// Zones.
    pub zones: Vec<TruthZone>,
    /// The point between the gripper's jaws, world frame, metres (`None` where a world has no
    /// gripper): how close a policy's approach comes to its object.
    pub grasp_point: Option<[f64; 3]>,
}

impl SimTruth {
    /// The object with this id.
    pub fn object(&self, id: &str) -> Option<&TruthObject> {
        self.objects.iter().find(|o| o.id == id)
    }

    /// The zone with this name, comparing names with spaces and underscores alike.
    pub fn zone(&self, name: &str) -> Option<&TruthZone> {
        let n = normalise_zone(name);
        self.zones.iter().find(|z| normalise_zone(&z.name) == n)
    }
}

/// `"Slot 1"`, `"slot_1"` and `"slot-1"` are the same zone: [`ace_core::zone::zone_key`].
pub fn normalise_zone(name: &str) -> String {
    ace_core::zone::zone_key(name)
}

/// A simulated world that oracles can query.
#[async_trait]
pub trait SimWorld: Send + Sync {
    /// The current ground truth.
    async fn truth(&self) -> Result<SimTruth>;

    /// The simulator's segmentation of what `frame` shows, rendered now from the frame's camera
    /// at its size: for oracles and metrics when the loop's camera renders none (a pixel stack
    /// turns it off so that nothing in the loop can read it).
    ///
    /// # Errors
    /// `Unsupported` for a world that cannot render one.
    async fn labels(&self, frame: &Frame) -> Result<ace_core::SegmentationMap> {
        let _ = frame;
        Err(ace_core::Error::unsupported(
            "this simulated world renders no segmentation",
        ))
    }

    /// Projects world points into a frame's image (through its intrinsics and extrinsics).
    fn project(&self, frame: &Frame, p: [f64; 3]) -> Option<ace_core::PixelPoint> {
        let t = frame.extrinsics?;
        let cam = t.inverse() * nalgebra::Point3::new(p[0], p[1], p[2]);
        frame.intrinsics.project(&cam)
    }
}

/// How a simulated world is shared between the backends of one stack. It remembers who asked
/// for it, so a test can show that a stack's loop never reads the simulator's ground truth.
#[derive(Clone)]
pub struct SharedSim {
    world: Arc<dyn SimWorld>,
    readers: Arc<std::sync::Mutex<Vec<String>>>,
}

impl SharedSim {
    /// Shares `world`.
    pub fn new(world: Arc<dyn SimWorld>) -> Self {
        SharedSim {
            world,
            readers: Arc::default(),
        }
    }
}

impl std::fmt::Debug for SharedSim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SharedSim")
    }
}

/// The key under which a simulator registers its world in the [`BuildContext`].
pub const SIM_WORLD_KEY: SharedKey<SharedSim> = SharedKey::new("sim-world");

/// The simulated world of this stack, for backends that need ground truth.
pub fn sim_world(ctx: &BuildContext, who: &str) -> Result<Arc<dyn SimWorld>> {
    ctx.get_shared(&SIM_WORLD_KEY)
        .map(|s| {
            s.readers
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push(who.to_string());
            s.world.clone()
        })
        .ok_or_else(|| {
            Error::config(format!(
                "{who} reads simulator ground truth: it needs a simulated arm (e.g. [arm] kind = \"mujoco\")"
            ))
        })
}

/// Everyone who asked this stack's simulated world for ground truth so far ([`sim_world`]'s
/// `who`), in order; empty without a simulated world.
pub fn ground_truth_readers(ctx: &BuildContext) -> Vec<String> {
    ctx.get_shared(&SIM_WORLD_KEY)
        .map(|s| s.readers.lock().unwrap_or_else(|p| p.into_inner()).clone())
        .unwrap_or_default()
}
