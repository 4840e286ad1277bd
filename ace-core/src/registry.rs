//! The registry: an explicit value mapping `(slot, kind)` to typed factories.
//!
//! A factory takes its backend's typed config (decoded with `deny_unknown_fields` by the
//! backend's own struct) and a [`BuildContext`]. There is no life-before-main: whoever builds a
//! stack decides which factories exist (`ace_backends` registers the enabled cargo features;
//! labs add theirs through `ace_cli::run_with`).

use std::any::Any;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::de::DeserializeOwned;

use crate::approve::{AutoApprover, CALIBRATED, CalibratedApprover, CalibratedConfig, Estimator};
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
    /// Two keys of different types with the same name are an error (name keys after their
    /// crate, e.g. `mujoco-world`).
    pub fn shared<T: Any + Send + Sync>(
        &self,
        key: &SharedKey<T>,
        make: impl FnOnce() -> Result<T>,
    ) -> Result<Arc<T>> {
        let mut map = self.shared.lock().unwrap();
        if let Some(v) = map.get(key.name) {
            return v.clone().downcast::<T>().map_err(|_| {
                Error::unexpected(format!(
                    "shared resource `{}` was created with another type",
                    key.name
                ))
            });
        }
        let v = Arc::new(make()?);
        map.insert(key.name.to_string(), v.clone());
        Ok(v)
    }

    /// The shared value under `key`, if a factory built before this one created it.
    pub fn get_shared<T: Any + Send + Sync>(&self, key: &SharedKey<T>) -> Option<Arc<T>> {
        let map = self.shared.lock().unwrap();
        map.get(key.name)
            .and_then(|v| v.clone().downcast::<T>().ok())
    }
}

/// The typed name of a value the factories of one stack share through [`BuildContext`]
/// (a simulator's world that its arm creates and its camera and oracles read): a `const` in
/// the crate that owns the value, so every reader gets the type the writer put.
pub struct SharedKey<T> {
    name: &'static str,
    _type: PhantomData<fn() -> T>,
}

impl<T> SharedKey<T> {
    /// A key; `name` is unique per stack (prefix it with the crate or kind).
    pub const fn new(name: &'static str) -> Self {
        SharedKey {
            name,
            _type: PhantomData,
        }
    }

    /// The key's name.
    pub fn name(&self) -> &'static str {
        self.name
    }
}

impl<T> std::fmt::Debug for SharedKey<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SharedKey({})", self.name)
    }
}

/// What `[approval] kind = "calibrated"` builds around: the approver it asks, and how it
/// estimates and decides.
struct CalibratedPlan {
    ask: SlotConfig,
    estimator: Estimator,
    threshold: Option<f64>,
}

pub(crate) type Factory<T> =
    Box<dyn Fn(&SlotConfig, &BuildContext) -> Result<Box<T>> + Send + Sync>;
pub(crate) type Checker = Box<dyn Fn(&SlotConfig) -> Result<()> + Send + Sync>;
pub(crate) type StackRule = Box<dyn Fn(&StackConfig) -> Result<()> + Send + Sync>;

pub(crate) struct Entry<T: ?Sized> {
    pub(crate) build: Factory<T>,
    pub(crate) check: Checker,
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

    fn guard_all(&mut self)
    where
        T: crate::plugin::Guard + 'static,
    {
        self.by_kind = std::mem::take(&mut self.by_kind)
            .into_iter()
            .map(|(kind, e)| {
                let e = crate::plugin::guard_entry(&kind, e);
                (kind, e)
            })
            .collect();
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

macro_rules! define_registry {
    ($($variant:ident, $name:literal, $tr:ident, $method:ident, $build:ident;)*) => {
        /// Every backend a stack can be built from, by slot and kind.
        pub struct Registry {
            $($method: Factories<dyn $tr>,)*
            rules: Vec<StackRule>,
            /// `(slot, kind)`s whose factory creates a shared value other slots read.
            providers: BTreeSet<(Slot, String)>,
        }

        impl Registry {
            /// A registry with no kinds at all (not even ace-core's own): what a plugin registers
            /// into before the host [merges](Registry::merge) it.
            pub fn empty() -> Self {
                Registry {
                    $($method: Factories::default(),)*
                    rules: Vec::new(),
                    providers: BTreeSet::new(),
                }
            }

            $(
                #[doc = concat!("Registers a `", stringify!($tr), "` factory for `[", $name, "]` under `kind`, with its typed config `C`.")]
                pub fn $method<C, F>(&mut self, kind: &str, factory: F) -> &mut Self
                where
                    C: DeserializeOwned + 'static,
                    F: Fn(C, &BuildContext) -> Result<Box<dyn $tr>> + Send + Sync + 'static,
                {
                    self.$method.insert(kind, factory);
                    self
                }

                #[doc = concat!("Builds one `", stringify!($tr), "` from its slot config (decoding its keys; no I/O).")]
                pub fn $build(&self, cfg: &SlotConfig, ctx: &BuildContext) -> Result<Box<dyn $tr>> {
                    (self.$method.entry(cfg)?.build)(cfg, ctx)
                }
            )*

            /// The kinds registered for a slot, sorted.
            pub fn kinds(&self, slot: Slot) -> Vec<String> {
                match slot {
                    $(Slot::$variant => self.$method.by_kind.keys().cloned().collect(),)*
                }
            }

            fn check_slot(&self, cfg: &SlotConfig) -> Result<()> {
                match cfg.slot {
                    $(Slot::$variant => (self.$method.entry(cfg)?.check)(cfg),)*
                }
            }

            fn take_all(&mut self, other: Registry) {
                $(self.$method.by_kind.extend(other.$method.by_kind);)*
                self.rules.extend(other.rules);
                self.providers.extend(other.providers);
            }

            /// Wraps every factory, check and rule so a panic in it, or in a backend it builds,
            /// becomes an error (what a plugin's registration does on its side of the boundary).
            pub(crate) fn guard_all(&mut self) {
                $(self.$method.guard_all();)*
                self.rules = std::mem::take(&mut self.rules)
                    .into_iter()
                    .map(crate::plugin::guard_rule)
                    .collect();
            }

            /// Builds one slot into the stack being assembled.
            fn build_into(&self, parts: &mut Parts, cfg: &SlotConfig, ctx: &BuildContext) -> Result<()> {
                match cfg.slot {
                    $(Slot::$variant => parts.$method = Some(self.$build(cfg, ctx)?),)*
                }
                Ok(())
            }
        }

        /// A built stack: one backend per slot plus the engine's config.
        pub struct Stack {
            $(
                #[doc = concat!("`[", $name, "]`")]
                pub $method: Box<dyn $tr>,
            )*
            /// `[engine]`
            pub engine: EngineConfig,
        }

        impl std::fmt::Debug for Stack {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.debug_struct("Stack")
                    $(.field($name, &self.$method.info().kind))*
                    .finish()
            }
        }

        /// The slots of a stack while [`Registry::build`] fills them.
        #[derive(Default)]
        struct Parts {
            $($method: Option<Box<dyn $tr>>,)*
        }

        impl Parts {
            fn finish(self, engine: EngineConfig) -> Stack {
                Stack {
                    $($method: self.$method.expect("every slot is built"),)*
                    engine,
                }
            }
        }
    };
}

with_slots!(define_registry);

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mut d = f.debug_struct("Registry");
        for slot in Slot::ALL {
            d.field(slot.name(), &self.kinds(slot));
        }
        d.finish()
    }
}

impl Default for Registry {
    fn default() -> Self {
        Self::new()
    }
}

impl Registry {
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
        self.take_all(other);
        Ok(())
    }

    /// A registry with ace-core's own backends: `[approval] auto`, `[memory] in-memory | run-dir`.
    pub fn new() -> Self {
        let mut r = Registry::empty();
        r.approver("auto", |_: NoKeys, _| Ok(Box::new(AutoApprover)));
        // Wraps the approver of `[approval.ask]`, which only the registry can build: `build`
        // builds it (`calibrated_plan`); this entry lists the kind and checks its keys.
        r.approver(CALIBRATED, |_: CalibratedConfig, _| {
            Err(Error::unexpected(
                "a calibrated approver is built by Registry::build, around its [approval.ask]",
            ))
        });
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
            if let Some(plan) = self.calibrated_plan(slot, &cfg.base_dir)? {
                self.check_slot(&plan.ask)?;
            }
        }
        for rule in &self.rules {
            rule(cfg)?;
        }
        Ok(())
    }

    /// Declares that `kind` of `slot` creates the shared value under `key` (with
    /// [`BuildContext::shared`]) that other slots' factories read: [`Registry::build`] builds
    /// the slots whose kind provides something first, then the rest, each group in slot order.
    pub fn provides<T>(&mut self, slot: Slot, kind: &str, key: &SharedKey<T>) -> &mut Self {
        let _ = key;
        self.providers.insert((slot, kind.to_string()));
        self
    }

    /// Validates, then builds every backend (factories do no I/O; `connect` comes later).
    ///
    /// Slots whose kind [provides](Registry::provides) a shared value are built first.
    pub fn build(&self, cfg: &StackConfig, ctx: &BuildContext) -> Result<Stack> {
        self.validate(cfg)?;
        let provides = |s: &SlotConfig| self.providers.contains(&(s.slot, s.kind.clone()));
        let (first, rest): (Vec<&SlotConfig>, Vec<&SlotConfig>) =
            cfg.slots.iter().partition(|s| provides(s));
        let mut parts = Parts::default();
        for s in first.into_iter().chain(rest) {
            match self.calibrated_plan(s, &cfg.base_dir)? {
                Some(p) => {
                    let asked = self.build_approver(&p.ask, ctx)?;
                    parts.approver = Some(Box::new(CalibratedApprover::new(
                        asked,
                        p.estimator,
                        p.threshold,
                    )));
                }
                None => self.build_into(&mut parts, s, ctx)?,
            }
        }
        Ok(parts.finish(cfg.engine.clone()))
    }

    /// For `[approval] kind = "calibrated"`: the approver it asks (`[approval.ask]`), its
    /// estimator and threshold, after checking the calibrated keys (the fit file included).
    fn calibrated_plan(
        &self,
        slot: &SlotConfig,
        base_dir: &Path,
    ) -> Result<Option<CalibratedPlan>> {
        if slot.slot != Slot::Approval || slot.kind != CALIBRATED {
            return Ok(None);
        }
        let c: CalibratedConfig = slot.decode()?;
        let (estimator, threshold) = CalibratedApprover::plan(&c, |p| base_dir.join(p))
            .map_err(|e| Error::config(format!("{}: [approval]: {}", slot.source, e.message())))?;
        let (kind, keys) = c.ask_slot()?;
        Ok(Some(CalibratedPlan {
            ask: SlotConfig {
                slot: Slot::Approval,
                kind,
                keys,
                source: format!("{} ([approval.ask])", slot.source),
            },
            estimator,
            threshold,
        }))
    }
}
