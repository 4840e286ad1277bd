//! `Arm` over the MuJoCo world.

use ace_core::{Arm, ArmInfo, Error, ErrorKind, JointCommand, JointState, Result};
use async_trait::async_trait;

use super::world::WorldHandle;

/// The simulated SO-101: six position-controlled joints, lock-step.
#[derive(Debug)]
pub struct MujocoArm {
    world: WorldHandle,
    connected: bool,
}

impl MujocoArm {
    /// An arm on `world` (the world loads on `connect`).
    pub fn new(world: WorldHandle) -> Self {
        MujocoArm {
            world,
            connected: false,
        }
    }
}

#[async_trait]
impl Arm for MujocoArm {
    fn info(&self) -> ArmInfo {
        ArmInfo::new(
            "mujoco",
            self.world.joint_limits(),
            true,
            self.world.control_period(),
            false,
        )
    }

    async fn connect(&mut self) -> Result<()> {
        self.world.start().await?;
        self.connected = true;
        Ok(())
    }

    async fn observe(&mut self) -> Result<JointState> {
        if !self.connected {
            return Err(Error::new(
                ErrorKind::NotReady,
                "the MuJoCo arm is not connected",
            ));
        }
        self.world.observe().await
    }

    async fn send(&mut self, cmd: &JointCommand) -> Result<JointCommand> {
        if !self.connected {
            return Err(Error::new(
                ErrorKind::NotReady,
                "the MuJoCo arm is not connected",
            ));
        }
        self.world.send(cmd.clone()).await
    }

    async fn stop(&mut self) -> Result<()> {
        // Holding the measured pose is the simulated arm's safe state; the gripper keeps its
        // command so a held cube is not dropped.
        self.world.hold().await
    }
}
