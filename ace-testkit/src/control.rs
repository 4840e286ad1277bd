//! Test doubles for the policy and the arm.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use async_trait::async_trait;

use super::world::{FakeWorld, Transfer};
use ace_core::error::{Error, ErrorKind, Result};
use ace_core::joints::{ActionChunk, JointCommand, JointLimits, JointState};
use ace_core::mask::MaskRole;
use ace_core::traits::{Arm, ArmInfo, BackendInfo, PolicyInput, VaPolicy};

/// A policy that emits a fixed-length chunk per primitive and tells the fake world what the
/// pick-and-place should do; the fake arm carries it out on the chunk's last command.
#[derive(Debug)]
pub struct ScriptedPolicy {
    world: Option<FakeWorld>,
    chunk_len: usize,
    chunks: usize,
    emitted: usize,
    serial: u64,
}

impl ScriptedPolicy {
    /// `chunks` chunks of `chunk_len` actions per primitive; with a world, the last action
    /// triggers the transfer.
    pub fn new(world: Option<FakeWorld>, chunks: usize, chunk_len: usize) -> Self {
        ScriptedPolicy {
            world,
            chunk_len: chunk_len.max(1),
            chunks: chunks.max(1),
            emitted: 0,
            serial: 0,
        }
    }
}

#[async_trait]
impl VaPolicy for ScriptedPolicy {
    fn info(&self) -> BackendInfo {
        BackendInfo::new("scripted", "fixed chunks; moves fake-world objects", [])
    }

    /// Nothing from the frame: the chunks are fixed.
    fn reads(&self) -> ace_core::Channels {
        ace_core::Channels::NONE
    }

    async fn reset(&mut self) -> Result<()> {
        self.emitted = 0;
        Ok(())
    }

    async fn act(&mut self, input: &PolicyInput<'_>) -> Result<ActionChunk> {
        let n = input.arm.joints.len();
        if self.emitted >= self.chunks {
            return Ok(ActionChunk {
                actions: Vec::new(),
                dt: Duration::from_millis(33),
                done_hint: true,
            });
        }
        self.emitted += 1;
        let last_chunk = self.emitted == self.chunks;
        let mut actions = Vec::with_capacity(self.chunk_len);
        for i in 0..self.chunk_len {
            self.serial += 1;
            // Distinct, in-range targets so the trigger command is unambiguous.
            let mut positions: Vec<f64> = input.joints.positions.clone();
            positions.resize(n, 0.0);
            positions[0] = ((self.serial % 1000) as f64) * 1e-4;
            let gripper = if i + 1 == self.chunk_len && last_chunk {
                Some(1.0)
            } else {
                Some(0.0)
            };
            actions.push(JointCommand { positions, gripper });
        }
        if last_chunk && let (Some(world), Some(last)) = (&self.world, actions.last()) {
            let object = world.object_under(&input.mask.pick());
            let to = input.mask.centroid(MaskRole::Place);
            if let (Some(object), Some(to)) = (object, to) {
                world.plan_transfer(Transfer {
                    object,
                    to,
                    trigger: last.positions.clone(),
                });
            }
        }
        Ok(ActionChunk {
            actions,
            dt: Duration::from_millis(33),
            done_hint: last_chunk,
        })
    }
}

/// Shared record of what a [`RecordingArm`] did.
#[derive(Debug, Default, Clone)]
pub struct ArmRecord {
    /// Commands as sent (after clamping).
    pub sent: Vec<JointCommand>,
    /// Calls to `stop`.
    pub stops: u32,
    /// Calls to `connect`.
    pub connects: u32,
}

/// An arm that clamps like a real driver, records everything and can inject faults.
#[derive(Debug)]
pub struct RecordingArm {
    info: ArmInfo,
    state: JointState,
    connected: bool,
    record: Arc<Mutex<ArmRecord>>,
    world: Option<FakeWorld>,
    fail_at: Option<(usize, ErrorKind)>,
}

impl RecordingArm {
    /// A 5-joint arm with a gripper, ±2 rad ranges and a 0.5 rad step limit.
    pub fn new(world: Option<FakeWorld>) -> Self {
        let joints = [
            "shoulder_pan",
            "shoulder_lift",
            "elbow_flex",
            "wrist_flex",
            "wrist_roll",
        ]
        .iter()
        .map(|n| JointLimits {
            name: n.to_string(),
            min: -2.0,
            max: 2.0,
            max_step: Some(0.5),
        })
        .collect::<Vec<_>>();
        RecordingArm {
            state: JointState {
                positions: vec![0.0; joints.len()],
                gripper: Some(1.0),
                velocities: None,
                timestamp: Duration::ZERO,
            },
            info: ArmInfo::new("recording", joints, true, Duration::from_millis(33), false),
            connected: false,
            record: Arc::new(Mutex::new(ArmRecord::default())),
            world,
            fail_at: None,
        }
    }

    /// Makes send number `n` (1-based) fail with an error of `kind`.
    pub fn fail_on_send(mut self, n: usize, kind: ErrorKind) -> Self {
        self.fail_at = Some((n, kind));
        self
    }

    /// The shared record (clone it before moving the arm into a stack).
    pub fn record(&self) -> Arc<Mutex<ArmRecord>> {
        self.record.clone()
    }
}

#[async_trait]
impl Arm for RecordingArm {
    fn info(&self) -> ArmInfo {
        self.info.clone()
    }

    async fn connect(&mut self) -> Result<()> {
        self.connected = true;
        self.record.lock().unwrap().connects += 1;
        Ok(())
    }

    async fn observe(&mut self) -> Result<JointState> {
        if !self.connected {
            return Err(Error::new(ErrorKind::NotReady, "arm not connected"));
        }
        Ok(self.state.clone())
    }

    async fn send(&mut self, cmd: &JointCommand) -> Result<JointCommand> {
        if !self.connected {
            return Err(Error::new(ErrorKind::NotReady, "arm not connected"));
        }
        if cmd.positions.len() != self.info.joints.len() {
            return Err(Error::new(
                ErrorKind::SafetyLimit,
                format!(
                    "command has {} joints, the arm {}",
                    cmd.positions.len(),
                    self.info.joints.len()
                ),
            )
            .with_operation("Arm::send"));
        }
        let n = self.record.lock().unwrap().sent.len() + 1;
        if let Some((at, kind)) = self.fail_at
            && n == at
        {
            return Err(Error::new(kind, "injected fault")
                .with_operation("Arm::send")
                .with_context("joint", &self.info.joints[1].name));
        }
        let positions: Vec<f64> = cmd
            .positions
            .iter()
            .zip(&self.info.joints)
            .zip(&self.state.positions)
            .map(|((t, l), c)| l.clamp(*c, *t))
            .collect();
        let sent = JointCommand {
            positions,
            gripper: cmd.gripper.map(|g| g.clamp(0.0, 1.0)),
        };
        self.state.positions = sent.positions.clone();
        if let Some(g) = sent.gripper {
            self.state.gripper = Some(g);
        }
        self.state.timestamp += self.info.control_period;
        self.record.lock().unwrap().sent.push(sent.clone());
        if let Some(w) = &self.world {
            w.log("send");
            w.on_command(&cmd.positions);
        }
        Ok(sent)
    }

    async fn stop(&mut self) -> Result<()> {
        self.record.lock().unwrap().stops += 1;
        if let Some(w) = &self.world {
            w.log("stop");
        }
        Ok(())
    }
}
