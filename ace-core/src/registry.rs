//! The registry: an explicit value mapping `(slot, kind)` to typed factories.
//!
//! A factory takes its backend's typed config (decoded with `deny_unknown_fields` by the
//! backend's own struct) and a [`BuildContext`]. There is no life-before-main: whoever builds a
//! stack decides which factories exist (`ace_backends` registers the enabled cargo features;
//! labs add theirs through `ace_cli::run_with`).

use std::any::Any;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::de::DeserializeOwned;

use crate::approve::AutoApprover;
use crate::config::{EngineConfig, Slot, SlotConfig, StackConfig};
use crate::error::{Error, Result};
use crate::memory::{InMemoryStore, RunDirStore};
use crate::traits::{Approver, Arm, Camera, Grounder, MemoryStore, Planner, Tracker, VaPolicy};

/// What a factory may use while building: paths, the seed and resources shared across slots.
///
/// A simulator's arm and camera share one world: the first factory creates it with
/// [`BuildContext::shared`], the next gets the same value.
#[derive(Debug)]
pub struct BuildContext {
    base_dir: PathBuf,
    seed: u64,
    shared: Mutex<HashMap<String, Arc<dyn Any + Send + Sync>>>,
}

impl BuildContext {
    /// A context resolving paths against `base_dir`, with a run seed.
    pub fn new(base_dir: impl Into<PathBuf>, seed: u64) -> Self {
        BuildContext {
            base_dir: base_dir.into(),
            seed,
            shared: Mutex::new(HashMap::new()),
        }
    }

    /// Resolves a config path against the config file's directory.
    pub fn resolve(&self, p: impl AsRef<Path>) -> PathBuf {
        let p = p.as_ref();
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base_dir.join(p)
        }
    }

    /// The run's seed (for simulators and noisy test doubles).
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The shared value under `key`, created by `make` on first use.
    ///
    /// A value of another type under the same key is an error.
    pub fn shared<T: Any + Send + Sync>(
        &self,
        key: &str,
        make: impl FnOnce() -> Result<T>,
    ) -> Result<Arc<T>> {
        let mut map = self.shared.lock().unwrap();
        if let Some(v) = map.get(key) {
            return v.clone().downcast::<T>().map_err(|_| {
                Error::unexpected(format!("shared resource `{key}` has another type"))
            });
        }
        let v = Arc::new(make()?);
        map.insert(key.to_string(), v.clone());
        Ok(v)
    }

    /// The shared value under `key`, if one was created.
    pub fn get_shared<T: Any + Send + Sync>(&self, key: &str) -> Option<Arc<T>> {
        let map = self.shared.lock().unwrap();
        map.get(key).and_then(|v| v.clone().downcast::<T>().ok())
    }
}

type Factory<T> = Box<dyn Fn(&SlotConfig, &BuildContext) -> Result<Box<T>> + Send + Sync>;
type Checker = Box<dyn Fn(&SlotConfig) -> Result<()> + Send + Sync>;
type StackRule = Box<dyn Fn(&StackConfig) -> Result<()> + Send + Sync>;

struct Entry<T: ?Sized> {
    build: Factory<T>,
    check: Checker,
}

struct Factories<T: ?Sized> {
    by_kind: BTreeMap<String, Entry<T>>,
}

impl<T: ?Sized> Default for Factories<T> {
    fn default() -> Self {
        Factories {
            by_kind: BTreeMap::new(),
        }
    }
}

impl<T: ?Sized> Factories<T> {
    fn insert<C, F>(&mut self, kind: &str, f: F)
    where
        C: DeserializeOwned + 'static,
        F: Fn(C, &BuildContext) -> Result<Box<T>> + Send + Sync + 'static,
    {
        let build: Factory<T> = Box::new(move |cfg, ctx| f(cfg.decode::<C>()?, ctx));
        let check: Checker = Box::new(|cfg| cfg.decode::<C>().map(|_| ()));
        self.by_kind
            .insert(kind.to_string(), Entry { build, check });
    }

    fn entry(&self, cfg: &SlotConfig) -> Result<&Entry<T>> {
        self.by_kind.get(&cfg.kind).ok_or_else(|| {
            let kinds: Vec<&str> = self.by_kind.keys().map(String::as_str).collect();
            Error::config(format!(
                "{}: [{}] unknown kind \"{}\"; available kinds: {}",
                cfg.source,
                cfg.slot,
                cfg.kind,
                if kinds.is_empty() {
                    "none (no backend of this slot is built in; enable a cargo feature or register one)".to_string()
                } else {
                    kinds.join(", ")
                }
            ))
        })
    }
}

/// Every backend a stack can be built from, by slot and kind.
pub struct Registry {
    planners: Factories<dyn Planner>,
    grounders: Factories<dyn Grounder>,
    trackers: Factories<dyn Tracker>,
    policies: Factories<dyn VaPolicy>,
    arms: Factories<dyn Arm>,
    cameras: Factories<dyn Camera>,
    approvers: Factories<dyn Approver>,
    memories: Factories<dyn MemoryStore>,
    rules: Vec<StackRule>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut d = f.debug_struct("Registry");
        for slot in Slot::ALL {
            d.field(slot.name(), &self.kinds(slot));
        }
        d.finish()
    }
}

/// Empty `[memory] kind = "in-memory"` and `[approval] kind = "auto"` configs.
#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoKeys {}

/// `[memory] kind = "run-dir"`.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunDirConfig {
    /// Root of the run directories, relative to the config file.
    #[serde(default = "default_runs")]
    pub path: PathBuf,
}

fn default_runs() -> PathBuf {
    PathBuf::from("runs")
}

macro_rules! slot_methods {
    ($($method:ident, $build:ident, $field:ident, $tr:ident, $variant:ident;)*) => {
        impl Registry {
            $(
                #[doc = concat!("Registers a `", stringify!($tr), "` factory under `kind`, with its typed config `C`.")]
                pub fn $method<C, F>(&mut self, kind: &str, factory: F) -> &mut Self
                where
                    C: DeserializeOwned + 'static,
                    F: Fn(C, &BuildContext) -> Result<Box<dyn $tr>> + Send + Sync + 'static,
                {
                    self.$field.insert(kind, factory);
                    self
                }

                #[doc = concat!("Builds one `", stringify!($tr), "` from its slot config (decoding its keys; no I/O).")]
                pub fn $build(&self, cfg: &SlotConfig, ctx: &BuildContext) -> Result<Box<dyn $tr>> {
                    (self.$field.entry(cfg)?.build)(cfg, ctx)
                }
            )*

            /// The kinds registered for a slot, sorted.
            pub fn kinds(&self, slot: Slot) -> Vec<String> {
                match slot {
                    $(Slot::$variant => self.$field.by_kind.keys().cloned().collect(),)*
                }
            }

            fn check_slot(&self, cfg: &SlotConfig) -> Result<()> {
                match cfg.slot {
                    $(Slot::$variant => (self.$field.entry(cfg)?.check)(cfg),)*
                }
            }
        }
    };
}

slot_methods! {
    planner, build_planner, planners, Planner, Planner;
    grounder, build_grounder, grounders, Grounder, Grounder;
    tracker, build_tracker, trackers, Tracker, Tracker;
    policy, build_policy, policies, VaPolicy, Policy;
    arm, build_arm, arms, Arm, Arm;
    camera, build_camera, cameras, Camera, Camera;
    approver, build_approver, approvers, Approver, Approval;
    memory, build_memory, memories, MemoryStore, Memory;
}

/// A built stack: one backend per slot plus the engine's config.
pub struct Stack {
    /// `[planner]`
    pub planner: Box<dyn Planner>,
    /// `[grounder]`
    pub grounder: Box<dyn Grounder>,
    /// `[tracker]`
    pub tracker: Box<dyn Tracker>,
    /// `[policy]`
    pub policy: Box<dyn VaPolicy>,
    /// `[arm]`
    pub arm: Box<dyn Arm>,
    /// `[camera]`
    pub camera: Box<dyn Camera>,
    /// `[approval]`
    pub approver: Box<dyn Approver>,
    /// `[memory]`
    pub memory: Box<dyn MemoryStore>,
    /// `[engine]`
    pub engine: EngineConfig,
}

impl std::fmt::Debug for Stack {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stack")
            .field("planner", &self.planner.info().kind)
            .field("grounder", &self.grounder.info().kind)
            .field("tracker", &self.tracker.info().kind)
            .field("policy", &self.policy.info().kind)
            .field("arm", &self.arm.info().kind)
            .field("camera", &self.camera.info().kind)
            .field("approval", &self.approver.info().kind)
            .field("memory", &self.memory.info().kind)
            .finish()
    }
}

impl Default for Registry {
    fn default() -> Self {
        Self::new()
    }
}

impl Registry {
    /// A registry with no kinds at all (not even ace-core's own): what a plugin registers into
    /// before the host [merges](Registry::merge) it.
    pub fn empty() -> Self {
        Registry {
            planners: Factories::default(),
            grounders: Factories::default(),
            trackers: Factories::default(),
            policies: Factories::default(),
            arms: Factories::default(),
            cameras: Factories::default(),
            approvers: Factories::default(),
            memories: Factories::default(),
            rules: Vec::new(),
        }
    }

    /// The first kind registered both here and in `other`, with its slot: what [`merge`]
    /// refuses.
    ///
    /// [`merge`]: Registry::merge
    pub fn clash(&self, other: &Registry) -> Option<(Slot, String)> {
        Slot::ALL.into_iter().find_map(|slot| {
            let mine = self.kinds(slot);
            other
                .kinds(slot)
                .into_iter()
                .find(|k| mine.contains(k))
                .map(|k| (slot, k))
        })
    }

    /// Moves every factory and rule of `other` into this registry. A kind registered in both
    /// is an error naming the slot and kind, and then nothing moves.
    pub fn merge(&mut self, other: Registry) -> Result<()> {
        if let Some((slot, k)) = self.clash(&other) {
            return Err(Error::config(format!(
                "[{slot}] kind \"{k}\" is already registered; a plugin may add kinds, not replace them"
            )));
        }
        let Registry {
            planners,
            grounders,
            trackers,
            policies,
            arms,
            cameras,
            approvers,
            memories,
            rules,
        } = other;
        self.planners.by_kind.extend(planners.by_kind);
        self.grounders.by_kind.extend(grounders.by_kind);
        self.trackers.by_kind.extend(trackers.by_kind);
        self.policies.by_kind.extend(policies.by_kind);
        self.arms.by_kind.extend(arms.by_kind);
        self.cameras.by_kind.extend(cameras.by_kind);
        self.approvers.by_kind.extend(approvers.by_kind);
        self.memories.by_kind.extend(memories.by_kind);
        self.rules.extend(rules);
        Ok(())
    }

    /// A registry with ace-core's own backends: `[approval] auto`, `[memory] in-memory | run-dir`.
    pub fn new() -> Self {
        let mut r = Registry::empty();
        r.approver("auto", |_: NoKeys, _| Ok(Box::new(AutoApprover)));
        r.memory("in-memory", |_: NoKeys, _| {
            Ok(Box::new(InMemoryStore::new()))
        });
        r.memory("run-dir", |c: RunDirConfig, ctx| {
            Ok(Box::new(RunDirStore::new(ctx.resolve(c.path))))
        });
        r.check_kind(Slot::Memory, "run-dir", |c: &RunDirConfig, stack| {
            RunDirStore::new(stack.base_dir.join(&c.path))
                .check_root()
                .map_err(|e| {
                    Error::config(format!(
                        "{}: [memory] key `path`: {}",
                        stack.source,
                        e.message()
                    ))
                })
        });
        r
    }

    /// Adds a cross-slot rule checked by [`Registry::validate`] (e.g. "this camera needs that arm").
    pub fn rule(
        &mut self,
        rule: impl Fn(&StackConfig) -> Result<()> + Send + Sync + 'static,
    ) -> &mut Self {
        self.rules.push(Box::new(rule));
        self
    }

    /// Adds a check of one kind's typed config (ranges, files it names) that serde cannot do.
    /// It runs in [`Registry::validate`] — so in `ace check`, and before every build — when
    /// `slot` has `kind`.
    pub fn check_kind<C: DeserializeOwned + 'static>(
        &mut self,
        slot: Slot,
        kind: &str,
        check: impl Fn(&C, &StackConfig) -> Result<()> + Send + Sync + 'static,
    ) -> &mut Self {
        let kind = kind.to_string();
        self.rule(move |stack| {
            let cfg = stack.slot(slot);
            if cfg.kind != kind {
                return Ok(());
            }
            check(&cfg.decode::<C>()?, stack)
        })
    }

    /// Checks a parsed stack without building it: every kind known, every slot's keys decode
    /// into its typed config, every cross-slot rule holds.
    pub fn validate(&self, cfg: &StackConfig) -> Result<()> {
        for slot in &cfg.slots {
            self.check_slot(slot)?;
        }
        for rule in &self.rules {
            rule(cfg)?;
        }
        Ok(())
    }

    /// Validates, then builds every backend (factories do no I/O; `connect` comes later).
    pub fn build(&self, cfg: &StackConfig, ctx: &BuildContext) -> Result<Stack> {
        self.validate(cfg)?;
        let s = |slot| cfg.slot(slot);
        // The arm and camera go first: simulators create the shared world there.
        let arm = (self.arms.entry(s(Slot::Arm))?.build)(s(Slot::Arm), ctx)?;
        let camera = (self.cameras.entry(s(Slot::Camera))?.build)(s(Slot::Camera), ctx)?;
        Ok(Stack {
            planner: (self.planners.entry(s(Slot::Planner))?.build)(s(Slot::Planner), ctx)?,
            grounder: (self.grounders.entry(s(Slot::Grounder))?.build)(s(Slot::Grounder), ctx)?,
            tracker: (self.trackers.entry(s(Slot::Tracker))?.build)(s(Slot::Tracker), ctx)?,
            policy: (self.policies.entry(s(Slot::Policy))?.build)(s(Slot::Policy), ctx)?,
            arm,
            camera,
            approver: (self.approvers.entry(s(Slot::Approval))?.build)(s(Slot::Approval), ctx)?,
            memory: (self.memories.entry(s(Slot::Memory))?.build)(s(Slot::Memory), ctx)?,
            engine: cfg.engine.clone(),
        })
    }
}
