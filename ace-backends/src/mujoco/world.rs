//! The MuJoCo world: one thread owns the model, the data and the GL context (MuJoCo and GL
//! are not thread-safe); the arm, the camera and the oracles talk to it through a channel.
//!
//! Lock-step: each arm command advances physics by one control period, so runs are
//! deterministic for a seed and as fast as the CPU allows.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use ace_core::{
    Channels, DepthMap, Error, ErrorKind, Frame, Intrinsics, JointCommand, JointLimits, JointState,
    Result, SegmentationMap,
};
use async_trait::async_trait;
use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use tokio::sync::oneshot;

use super::config::{FaultConfig, MujocoArmConfig};
use super::render::Renderer;
use super::scene::{self, AssembledScene};
use super::variation;
use crate::kinematics::{ARM_JOINTS, JOINT_NAMES};
use crate::sim::{SimTruth, SimWorld, TruthObject, TruthZone};

/// Requests to the world thread.
pub(crate) enum Cmd {
    Observe(oneshot::Sender<Result<JointState>>),
    Send(JointCommand, oneshot::Sender<Result<JointCommand>>),
    Hold(oneshot::Sender<Result<()>>),
    Capture(CaptureRequest, oneshot::Sender<Result<Frame>>),
    Truth(oneshot::Sender<Result<SimTruth>>),
    CameraNames(oneshot::Sender<Vec<String>>),
}

/// What a camera asks for.
#[derive(Debug, Clone)]
pub(crate) struct CaptureRequest {
    pub(crate) camera: String,
    pub(crate) width: u32,
    pub(crate) height: u32,
    /// The images to render.
    pub(crate) want: Channels,
    /// Depth from the segmentation pass (a camera that renders segmentation): see
    /// `Renderer::render`.
    pub(crate) flat_depth: bool,
}

/// The running world thread. Dropping the last handle closes its channel and joins it, so the
/// process never exits while the thread is still freeing GL and MuJoCo state.
struct WorldThread {
    tx: Option<mpsc::Sender<Cmd>>,
    join: Option<std::thread::JoinHandle<()>>,
}

impl Drop for WorldThread {
    fn drop(&mut self) {
        self.tx.take();
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

/// A cheap, clonable handle on the world; the thread starts on first use.
#[derive(Clone)]
pub struct WorldHandle {
    inner: Arc<Mutex<Option<WorldThread>>>,
    config: Arc<MujocoArmConfig>,
    scene_path: PathBuf,
    seed: u64,
}

impl std::fmt::Debug for WorldHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldHandle")
            .field("scene", &self.scene_path)
            .field("seed", &self.seed)
            .finish()
    }
}

impl WorldHandle {
    /// A handle for the world described by `config` (nothing is loaded yet).
    pub(crate) fn new(config: MujocoArmConfig, scene_path: PathBuf, seed: u64) -> Self {
        WorldHandle {
            inner: Arc::new(Mutex::new(None)),
            config: Arc::new(config),
            scene_path,
            seed,
        }
    }

    /// The arm's joints and limits (known without loading the model).
    pub(crate) fn joint_limits(&self) -> Vec<JointLimits> {
        JOINT_NAMES
            .iter()
            .zip(crate::kinematics::JOINT_RANGES)
            .map(|(n, (lo, hi))| JointLimits {
                name: n.to_string(),
                min: lo,
                max: hi,
                max_step: Some(self.config.max_step_rad),
            })
            .collect()
    }

    /// The control period.
    pub(crate) fn control_period(&self) -> Duration {
        // Checked to (0, 1000] ms when the stack is validated.
        Duration::try_from_secs_f64(self.config.control_period_ms / 1000.0)
            .unwrap_or(Duration::from_millis(20))
    }

    /// Starts the world thread (loads the scene); idempotent. Errors name the scene file.
    pub(crate) async fn start(&self) -> Result<mpsc::Sender<Cmd>> {
        if let Some(t) = self.inner.lock().unwrap().as_ref()
            && let Some(tx) = &t.tx
        {
            return Ok(tx.clone());
        }
        let (ready_tx, ready_rx) = oneshot::channel();
        let (tx, rx) = mpsc::channel::<Cmd>();
        let config = self.config.clone();
        let path = self.scene_path.clone();
        let seed = self.seed;
        let join = std::thread::Builder::new()
            .name("ace-mujoco-world".into())
            .spawn(move || match World::load(&config, &path, seed) {
                Ok(mut world) => {
                    let _ = ready_tx.send(Ok(()));
                    world.serve(rx);
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            })
            .map_err(|e| Error::backend("cannot start the MuJoCo thread").with_source(e))?;
        ready_rx
            .await
            .map_err(|_| Error::unexpected("the MuJoCo thread died while loading"))??;
        let mut guard = self.inner.lock().unwrap();
        // Another task may have started it meanwhile: keep the first (this one's thread ends
        // when its channel drops here).
        let t = guard.get_or_insert(WorldThread {
            tx: Some(tx),
            join: Some(join),
        });
        t.tx.clone()
            .ok_or_else(|| Error::unexpected("the MuJoCo world thread has stopped"))
    }

    async fn ask<T>(&self, make: impl FnOnce(oneshot::Sender<T>) -> Cmd) -> Result<T> {
        let tx = self.start().await?;
        let (reply, rx) = oneshot::channel();
        tx.send(make(reply)).map_err(|_| {
            Error::new(
                ErrorKind::HardwareFault,
                "the MuJoCo world thread has stopped",
            )
        })?;
        rx.await.map_err(|_| {
            Error::new(
                ErrorKind::HardwareFault,
                "the MuJoCo world thread has stopped",
            )
        })
    }

    pub(crate) async fn observe(&self) -> Result<JointState> {
        self.ask(Cmd::Observe).await?
    }

    pub(crate) async fn send(&self, cmd: JointCommand) -> Result<JointCommand> {
        self.ask(|r| Cmd::Send(cmd, r)).await?
    }

    pub(crate) async fn hold(&self) -> Result<()> {
        if self.inner.lock().unwrap().is_none() {
            return Ok(()); // never started: nothing moves
        }
        self.ask(Cmd::Hold).await?
    }

    pub(crate) async fn capture(&self, req: CaptureRequest) -> Result<Frame> {
        self.ask(|r| Cmd::Capture(req, r)).await?
    }

    /// The scene's camera names.
    pub async fn camera_names(&self) -> Result<Vec<String>> {
        self.ask(Cmd::CameraNames).await
    }
}

#[async_trait]
impl SimWorld for WorldHandle {
    async fn truth(&self) -> Result<SimTruth> {
        self.ask(Cmd::Truth).await?
    }

    async fn labels(&self, frame: &Frame) -> Result<ace_core::SegmentationMap> {
        let (width, height) = frame.size();
        self.capture(CaptureRequest {
            camera: frame.camera.clone(),
            width,
            height,
            want: Channels::SEGMENTATION,
            flat_depth: true,
        })
        .await?
        .segmentation
        .ok_or_else(|| Error::unexpected("a segmentation capture returned no segmentation"))
    }
}

struct World {
    // Declared first so it drops (frees GL resources) while the model is alive.
    renderers: HashMap<(u32, u32), Renderer>,
    data: MjData<Arc<MjModel>>,
    model: Arc<MjModel>,
    config: Arc<MujocoArmConfig>,
    scene: AssembledScene,
    arm_qpos: [usize; ARM_JOINTS],
    gripper_qpos: usize,
    arm_ctrl: [usize; ARM_JOINTS],
    gripper_ctrl: usize,
    grasp_site: usize,
    cube_bodies: Vec<(usize, usize, usize)>, // (body, qpos address, dof address) of each cube
    /// Segmentation id (body id + 1) → body name, for every named body but the world's.
    labels: BTreeMap<u32, String>,
    arm_dof: [usize; ARM_JOINTS],
    ticks: u64,
    captures: u64,
    faults: FaultState,
}

#[derive(Default)]
struct FaultState {
    held_ticks: u32,
    slips_done: u32,
    releases: u32,
    was_closed: bool,
    last_held: Option<usize>,
    nudge_at: Option<u64>,
}

fn id(
    model: &MjModel,
    kind: MjtObjBase,
    name: &str,
    what: &str,
    scene: &std::path::Path,
) -> Result<usize> {
    model.name_to_id(kind, name).ok_or_else(|| {
        Error::config(format!(
            "{}: the model has no {what} named `{name}`",
            scene.display()
        ))
    })
}

impl World {
    fn load(config: &Arc<MujocoArmConfig>, path: &std::path::Path, seed: u64) -> Result<Self> {
        let (scene, mut looks) = scene::episode(config, path, seed)?;
        let mut model = MjModel::from_xml_string(&scene.xml).map_err(|e| {
            Error::config(format!(
                "{}: MuJoCo could not load the scene: {e}",
                path.display()
            ))
        })?;
        variation::apply(&config.variation, &mut model, &mut looks);
        let model = Arc::new(model);
        let mut data = MjData::new(model.clone());
        let jnt = MjtObjBase::mjOBJ_JOINT;
        let act = MjtObjBase::mjOBJ_ACTUATOR;
        let qposadr = model.jnt_qposadr();
        let dofadr = model.jnt_dofadr();
        let mut arm_qpos = [0; ARM_JOINTS];
        let mut arm_dof = [0; ARM_JOINTS];
        let mut arm_ctrl = [0; ARM_JOINTS];
        for (i, name) in JOINT_NAMES.iter().enumerate() {
            let j = id(&model, jnt, name, "joint", path)?;
            arm_qpos[i] = qposadr[j] as usize;
            arm_dof[i] = dofadr[j] as usize;
            arm_ctrl[i] = id(&model, act, name, "actuator", path)?;
        }
        let gripper_qpos = qposadr[id(&model, jnt, "gripper", "joint", path)?] as usize;
        let gripper_ctrl = id(&model, act, "gripper", "actuator", path)?;
        let grasp_site = id(&model, MjtObjBase::mjOBJ_SITE, "grasp_center", "site", path)?;
        let mut cube_bodies = Vec::new();
        for c in &scene.cubes {
            let b = id(&model, MjtObjBase::mjOBJ_BODY, &c.spec.id, "body", path)?;
            let j = id(&model, jnt, &format!("{}_joint", c.spec.id), "joint", path)?;
            cube_bodies.push((b, qposadr[j] as usize, dofadr[j] as usize));
        }
        // The model's names do not change: the segmentation's id → name table is made once.
        let labels = (1..model.ffi().nbody as usize)
            .filter_map(|b| {
                let name = model.id_to_name(MjtObjBase::mjOBJ_BODY, b)?;
                Some((b as u32 + 1, name.to_string()))
            })
            .collect();
        // Start at the rest pose (or the variation's pose near it), holding it, gripper open.
        let start = variation::start_pose(&config.variation, &config.rest_pose, seed);
        {
            let qpos = data.qpos_mut();
            for (i, &a) in arm_qpos.iter().enumerate() {
                qpos[a] = start[i];
            }
            qpos[gripper_qpos] = config.gripper_open_rad;
        }
        {
            let ctrl = data.ctrl_mut();
            for (i, &c) in arm_ctrl.iter().enumerate() {
                ctrl[c] = start[i];
            }
            ctrl[gripper_ctrl] = config.gripper_open_rad;
        }
        data.forward();
        let mut world = World {
            renderers: HashMap::new(),
            data,
            model,
            config: config.clone(),
            scene,
            arm_qpos,
            gripper_qpos,
            arm_ctrl,
            arm_dof,
            gripper_ctrl,
            grasp_site,
            cube_bodies,
            labels,
            ticks: 0,
            captures: 0,
            faults: FaultState::default(),
        };
        // Let the cubes settle on the table before anyone looks.
        for _ in 0..100 {
            world.data.step();
        }
        Ok(world)
    }

    fn serve(&mut self, rx: mpsc::Receiver<Cmd>) {
        while let Ok(cmd) = rx.recv() {
            match cmd {
                Cmd::Observe(r) => {
                    let _ = r.send(Ok(self.observe()));
                }
                Cmd::Send(c, r) => {
                    let _ = r.send(self.apply(&c));
                }
                Cmd::Hold(r) => {
                    self.hold();
                    let _ = r.send(Ok(()));
                }
                Cmd::Capture(req, r) => {
                    let _ = r.send(self.capture(&req));
                }
                Cmd::Truth(r) => {
                    let _ = r.send(Ok(self.truth()));
                }
                Cmd::CameraNames(r) => {
                    let _ = r.send(self.camera_names());
                }
            }
        }
    }

    fn gripper_norm(&self, q: f64) -> f64 {
        let (closed, open) = (
            crate::kinematics::GRIPPER_RANGE.0,
            self.config.gripper_open_rad,
        );
        ((q - closed) / (open - closed)).clamp(0.0, 1.0)
    }

    fn observe(&self) -> JointState {
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        JointState {
            positions: self.arm_qpos.iter().map(|&a| qpos[a]).collect(),
            gripper: Some(self.gripper_norm(qpos[self.gripper_qpos])),
            velocities: Some(self.arm_dof.iter().map(|&d| qvel[d]).collect()),
            timestamp: Duration::from_secs_f64(self.data.time()),
        }
    }

    /// Clamps, sets the servo targets and steps one control period.
    fn apply(&mut self, cmd: &JointCommand) -> Result<JointCommand> {
        if cmd.positions.len() != ARM_JOINTS {
            return Err(Error::new(
                ErrorKind::SafetyLimit,
                format!(
                    "command has {} joints, the SO-101 arm {ARM_JOINTS}",
                    cmd.positions.len()
                ),
            )
            .with_operation("Arm::send"));
        }
        if let Some(bad) = cmd.positions.iter().position(|v| !v.is_finite()) {
            return Err(
                Error::new(ErrorKind::SafetyLimit, "command holds a non-finite target")
                    .with_operation("Arm::send")
                    .with_context("joint", JOINT_NAMES[bad]),
            );
        }
        let limits = crate::kinematics::JOINT_RANGES;
        let step = self.config.max_step_rad;
        let qpos = self.data.qpos().to_vec();
        let mut sent = Vec::with_capacity(ARM_JOINTS);
        for (i, &t) in cmd.positions.iter().enumerate() {
            let cur = qpos[self.arm_qpos[i]];
            let v = t
                .clamp(limits[i].0, limits[i].1)
                .clamp(cur - step, cur + step);
            sent.push(v);
        }
        let gripper = cmd.gripper.map(|g| {
            if g.is_finite() {
                g.clamp(0.0, 1.0)
            } else {
                0.0
            }
        });
        {
            let ctrl = self.data.ctrl_mut();
            for (i, &v) in sent.iter().enumerate() {
                ctrl[self.arm_ctrl[i]] = v;
            }
            if let Some(g) = gripper {
                let (closed, open) = (
                    crate::kinematics::GRIPPER_RANGE.0,
                    self.config.gripper_open_rad,
                );
                ctrl[self.gripper_ctrl] = closed + g * (open - closed);
            }
        }
        for _ in 0..self.substeps() {
            self.data.step();
        }
        self.ticks += 1;
        self.inject_faults(gripper);
        Ok(JointCommand {
            positions: sent,
            gripper,
        })
    }

    fn substeps(&self) -> usize {
        let dt = self.model.opt().timestep;
        ((self.config.control_period_ms / 1000.0) / dt)
            .round()
            .max(1.0) as usize
    }

    fn hold(&mut self) {
        let qpos = self.data.qpos().to_vec();
        let ctrl = self.data.ctrl_mut();
        for (i, &a) in self.arm_qpos.iter().enumerate() {
            ctrl[self.arm_ctrl[i]] = qpos[a];
        }
    }

    fn held_cube(&self) -> Option<usize> {
        let site = self.data.site_xpos()[self.grasp_site];
        let xpos = self.data.xpos();
        self.cube_bodies.iter().position(|&(b, _, _)| {
            let p = xpos[b];
            let d =
                ((p[0] - site[0]).powi(2) + (p[1] - site[1]).powi(2) + (p[2] - site[2]).powi(2))
                    .sqrt();
            d < 0.02 && p[2] > scene::CUBE_SIZE
        })
    }

    fn inject_faults(&mut self, gripper: Option<f64>) {
        let f: FaultConfig = self.config.faults.clone();
        match self.held_cube() {
            Some(i) => {
                self.faults.last_held = Some(i);
                self.faults.held_ticks += 1;
                if f.slip_after_ticks == Some(self.faults.held_ticks)
                    && self.faults.slips_done < f.slip_times
                {
                    self.faults.slips_done += 1;
                    // The cube leaves the jaws sideways and falls from where it was.
                    self.displace_cube(i, 0.035, 0.0, -0.01);
                }
            }
            None => self.faults.held_ticks = 0,
        }
        if let Some(g) = gripper {
            let closed = g < 0.5;
            if self.faults.was_closed && !closed {
                self.faults.releases += 1;
                if f.nudge_after_release == Some(self.faults.releases) {
                    self.faults.nudge_at = Some(self.ticks + f.nudge_delay_ticks as u64);
                }
            }
            self.faults.was_closed = closed;
        }
        if self.faults.nudge_at == Some(self.ticks) {
            self.faults.nudge_at = None;
            if let Some(i) = self.faults.last_held {
                // "Someone" pushes the cube just placed along the table.
                self.displace_cube(i, f.nudge_m[0], f.nudge_m[1], 0.0);
            }
        }
    }

    fn displace_cube(&mut self, i: usize, dx: f64, dy: f64, dz: f64) {
        let (_, adr, dof) = self.cube_bodies[i];
        {
            let qpos = self.data.qpos_mut();
            qpos[adr] += dx;
            qpos[adr + 1] += dy;
            qpos[adr + 2] += dz;
        }
        let qvel = self.data.qvel_mut();
        for v in &mut qvel[dof..dof + 6] {
            *v = 0.0;
        }
        self.data.forward();
    }

    fn camera_names(&self) -> Vec<String> {
        (0..self.model.ffi().ncam as usize)
            .filter_map(|i| {
                self.model
                    .id_to_name(MjtObjBase::mjOBJ_CAMERA, i)
                    .map(str::to_string)
            })
            .collect()
    }

    fn capture(&mut self, req: &CaptureRequest) -> Result<Frame> {
        self.captures += 1;
        if self.config.faults.drop_frames.contains(&self.captures) {
            return Err(Error::perception(format!(
                "frame {} dropped (injected fault)",
                self.captures
            ))
            .temporary());
        }
        let cam = self
            .model
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, &req.camera)
            .ok_or_else(|| {
                Error::config(format!(
                    "[camera] name = \"{}\": the scene has no such camera; it has: {}",
                    req.camera,
                    self.camera_names().join(", ")
                ))
            })?;
        let key = (req.width, req.height);
        if !self.renderers.contains_key(&key) {
            let r = Renderer::new(&self.model, req.width, req.height)?;
            self.renderers.insert(key, r);
        }
        let renderer = self
            .renderers
            .get_mut(&key)
            .ok_or_else(|| Error::unexpected("renderer"))?;
        let images = renderer.render(&mut self.data, cam, req.want, req.flat_depth)?;
        let rgb = images
            .rgb
            .map(|px| {
                image::RgbImage::from_raw(req.width, req.height, px)
                    .ok_or_else(|| Error::unexpected("rendered RGB has the wrong size"))
            })
            .transpose()?;
        let depth = images
            .depth
            .map(|d| DepthMap::new(req.width, req.height, d))
            .transpose()?;
        let segmentation = match images.segmentation {
            Some(ids) => {
                let labels = self.labels.clone();
                Some(SegmentationMap::new(req.width, req.height, ids, labels)?)
            }
            None => None,
        };
        let fovy = self.model.cam_fovy()[cam];
        let p = self.data.cam_xpos()[cam];
        let m = self.data.cam_xmat()[cam];
        let r_mj = Matrix3::new(m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8]);
        // MuJoCo cameras look along −z with y up; OpenCV's look along +z with y down.
        let r_cv = r_mj * Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, -1.0, -1.0));
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_cv));
        let extrinsics = Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rot);
        Ok(Frame {
            camera: req.camera.clone(),
            sequence: self.captures,
            timestamp: Duration::from_secs_f64(self.data.time()),
            rgb,
            depth,
            segmentation,
            intrinsics: Intrinsics::from_fovy(req.width, req.height, fovy),
            extrinsics: Some(extrinsics),
        })
    }

    fn truth(&self) -> SimTruth {
        let xpos = self.data.xpos();
        let xquat = self.data.xquat();
        let held = self.held_cube();
        let objects = self
            .scene
            .cubes
            .iter()
            .zip(&self.cube_bodies)
            .enumerate()
            .map(|(i, (c, &(b, _, _)))| TruthObject {
                id: c.spec.id.clone(),
                symbol: c.spec.symbol.clone(),
                kind: c.spec.kind.to_string(),
                position: xpos[b],
                yaw: {
                    let q = xquat[b];
                    (2.0 * (q[0] * q[3] + q[1] * q[2]))
                        .atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
                },
                held: held == Some(i),
            })
            .collect();
        let mut zones = Vec::new();
        let body_of = self.model.geom_bodyid();
        let group = self.model.geom_group();
        let size = self.model.geom_size();
        let gpos = self.data.geom_xpos();
        for g in 0..self.model.ffi().ngeom as usize {
            if body_of[g] == 0
                && group[g] == 1
                && let Some(name) = self.model.id_to_name(MjtObjBase::mjOBJ_GEOM, g)
            {
                {
                    zones.push(TruthZone {
                        name: name.to_string(),
                        centre: [gpos[g][0], gpos[g][1], 0.0],
                        half: [size[g][0], size[g][1]],
                    });
                }
            }
        }
        SimTruth {
            objects,
            zones,
            grasp_point: Some(self.data.site_xpos()[self.grasp_site]),
        }
    }
}

#[cfg(test)]
mod arm_model {
    use mujoco_rs::prelude::*;

    use crate::kinematics::{ARM_JOINTS, JOINT_NAMES, JOINT_RANGES, ToolFrame, tool_point};

    /// The MJCF the simulator runs and the one arm model the policy, the layout and the real
    /// arm's workspace check use are the same chain: every named tool frame's site sits where
    /// the model puts it, over poses across the joint ranges.
    #[test]
    fn the_mjcf_sites_are_where_the_arm_model_puts_them() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/so101/so101.xml");
        let model = std::sync::Arc::new(MjModel::from_xml(path).expect("arm MJCF loads"));
        let mut data = MjData::new(model.clone());
        let qadr: Vec<usize> = JOINT_NAMES
            .iter()
            .map(|n| {
                let j = model.name_to_id(MjtObjBase::mjOBJ_JOINT, n).expect(n);
                model.jnt_qposadr()[j] as usize
            })
            .collect();
        let mut rng = crate::rng::SeededRng::new(11);
        for _ in 0..50 {
            let q: [f64; ARM_JOINTS] =
                std::array::from_fn(|i| rng.range(JOINT_RANGES[i].0, JOINT_RANGES[i].1));
            for (a, v) in qadr.iter().zip(q) {
                data.qpos_mut()[*a] = v;
            }
            data.forward();
            for frame in [ToolFrame::GraspCenter, ToolFrame::JawTip] {
                let name = frame.site();
                let s = model.name_to_id(MjtObjBase::mjOBJ_SITE, name).expect(name);
                let site = data.site_xpos()[s];
                let p = tool_point(&q, frame);
                let d =
                    ((site[0] - p.x).powi(2) + (site[1] - p.y).powi(2) + (site[2] - p.z).powi(2))
                        .sqrt();
                assert!(
                    d < 1e-4,
                    "{frame:?} at {q:?}: MJCF {site:?}, model {p}, {d} m apart"
                );
            }
        }
    }
}
