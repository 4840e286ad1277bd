//! # ace-core
//!
//! Types, traits and the closed-loop workflow engine of ACE (Agentic Control for Embodied
//! manipulation). A planner turns an instruction into a workflow of sub-goals; each sub-goal is
//! grounded into one unified 8-bit [`GoalMask`] (127 pick, 255 place), shown to a human, tracked
//! and executed by a task-agnostic vision-action policy on an arm; the outcome is verified by mask
//! overlap and the engine advances, retries, repairs the mask or replans.
//!
//! Labs depend on this crate to write backends: implement a trait from [`traits`], register a
//! factory in a [`Registry`], and name its `kind` in the stack TOML. The `ace-testkit` crate has
//! test doubles for every trait and the behavior suites the built-in backends pass.
#![deny(missing_docs)]

// First: the slot table's macro is used by the modules below.
#[macro_use]
mod slots;

pub mod approve;
pub mod config;
pub mod engine;
pub mod error;
pub mod frame;
pub mod joints;
pub mod mask;
pub mod memory;
pub mod outcome;
pub mod picture;
pub mod plugin;
pub mod registry;
pub mod spawn;
pub mod traits;
pub mod workflow;
pub mod zone;

/// Crates whose types appear in ace-core's public API, re-exported so a lab pins one version
/// through ace-core instead of matching it by hand: `ace_core::image::RgbImage` (frames),
/// `ace_core::nalgebra` (camera poses, world points), `ace_core::toml::Table` (slot keys),
/// `ace_core::async_trait` (the backend traits), `ace_core::serde_json::Value` (candidate
/// metadata).
pub use {async_trait, image, nalgebra, serde_json, toml};

/// The tokio types in ace-core's signatures: the event stream, spawned tasks and the engine's
/// cancellation token.
pub mod rt {
    pub use tokio::sync::broadcast;
    pub use tokio::task::JoinHandle;
    pub use tokio_util::sync::CancellationToken;
}

pub use config::{EngineConfig, Secret, Slot, SlotConfig, StackConfig, SyncMode};
pub use engine::{Engine, EngineHandle, Event, EventKind, LiveView, RunSummary};
pub use error::{Error, ErrorKind, ErrorReport, ErrorStatus, Recovery, Result};
pub use frame::{Channels, DepthMap, Frame, Intrinsics, SegmentationMap};
pub use joints::{ActionChunk, JointCommand, JointLimits, JointState};
pub use mask::{BBox, BinaryMask, GoalMask, MaskRole, PixelPoint, Provenance};
pub use memory::{
    Memory, ObjectKind, ObjectRecord, Placement, Record, RunOrigin, TaskId, TaskStatus,
};
pub use outcome::{Decision, Outcome, ReplanScope, StepReport};
pub use registry::{BuildContext, Registry, SharedKey, Stack};
pub use traits::{
    Approver, Arm, ArmInfo, BackendInfo, Camera, Candidate, Capability, Correction, Delta,
    GroundQuery, Grounder, Mark, MemoryStore, Plan, PlanRequest, Planner, PolicyInput, Proposal,
    ReplanRequest, TargetKind, Track, Tracker, VaPolicy, Verdict,
};
pub use workflow::{ObjectId, ObjectQuery, PlaceSpec, Relation, SubGoal, Workflow};

/// The version of this crate, checked by dynamic plugins before they register.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
