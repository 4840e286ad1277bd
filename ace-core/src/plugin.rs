//! The plugin ABI: what a dynamic library exports so that `ace` can load its backends from
//! `[plugins] libraries = [...]`.
//!
//! A plugin is a `cdylib` that calls [`export_plugin!`](crate::export_plugin) once:
//!
//! ```
//! use ace_core::Registry;
//!
//! // The same function a static build calls (`ace_cli::run_with(register)`); it may also
//! // return `ace_core::Result<()>`.
//! pub fn register(r: &mut Registry) {
//!     // r.grounder("my-grounder", |cfg: MyConfig, _ctx| Ok(Box::new(MyGrounder::new(cfg))));
//!     let _ = r;
//! }
//!
//! ace_core::export_plugin!(register);
//! ```
//!
//! The macro writes two exports, and the plugin author writes no `unsafe` code:
//!
//! 1. [`METADATA_SYMBOL`], a `#[repr(C)]` static [`PluginMetadata`]: the plugin ABI version
//!    (first field, read before anything else), ace-core's version, the rustc version, the target
//!    triple, ace-core's enabled features and the panic strategy, and a fingerprint of the sizes of
//!    the types registration passes. Reading it runs no plugin code. The host compares every field
//!    with its own ([`check`]) and refuses a mismatch before it calls anything.
//! 2. [`REGISTER_SYMBOL`], an `extern "C"` function that fills a scratch registry the host
//!    passes in. It catches panics (a panic never unwinds into the host); the host merges the
//!    scratch registry into its own only when registration succeeded, so a failing plugin leaves
//!    nothing behind.
//!
//! **The registration is Rust ABI behind a C entry point.** What crosses the boundary after the
//! checks — the [`Registry`], `Box<dyn Grounder>`, futures, [`Frame`]s — are Rust
//! types with no stable layout, so host and plugin must be built by the same rustc, against the
//! same ace-core with the same features, for the same target; the metadata checks exactly that.
//! After the plugin's register function returns, the entry point (plugin-side code) wraps every
//! factory, config check, rule and built backend it registered, so that a panic inside one
//! becomes an [`ErrorKind::Unexpected`] error on the plugin's side of the boundary: each library
//! links its own copy of `std`, and a panic unwinding from one copy into the other would abort
//! the process. The guard is written once here, per trait ([`Guard`]), not by plugin authors.

use std::ffi::{CStr, c_char};
use std::future::Future;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::pin::Pin;
use std::task::{Context, Poll};

use async_trait::async_trait;

use crate::config::{SlotConfig, StackConfig};
use crate::error::{Error, ErrorKind, Result};
use crate::frame::{Channels, Frame};
use crate::joints::{ActionChunk, JointCommand, JointState};
use crate::mask::GoalMask;
use crate::memory::{ObjectRecord, Record, TaskId};
use crate::registry::{BuildContext, Checker, Entry, Factory, Registry, StackRule};
use crate::traits::{
    Approver, Arm, ArmInfo, BackendInfo, Camera, Candidate, GroundQuery, Grounder, MemoryStore,
    Plan, PlanRequest, Planner, PolicyInput, Proposal, ReplanRequest, Track, Tracker, VaPolicy,
    Verdict,
};

/// The version of this ABI: the layout of [`PluginMetadata`] and the signature of the
/// registration entry point. Bumped on any change to either.
pub const ABI_VERSION: u32 = 1;

/// The exported name of the [`PluginMetadata`] static.
pub const METADATA_SYMBOL: &str = "ACE_PLUGIN_METADATA";

/// The exported name of the registration function, an [`RegisterFn`].
pub const REGISTER_SYMBOL: &str = "ace_plugin_register";

/// `extern "C" fn(*mut RawRegistrar) -> u32`: the registration entry point; returns a
/// `STATUS_*` value.
pub type RegisterFn = unsafe extern "C" fn(*mut RawRegistrar) -> u32;

/// Registration succeeded.
pub const STATUS_OK: u32 = 0;
/// The plugin's register function returned an error (the message is in the registrar).
pub const STATUS_ERROR: u32 = 1;
/// The plugin's register function panicked (the message is in the registrar).
pub const STATUS_PANIC: u32 = 2;
/// The host passed a null registrar.
pub const STATUS_NULL: u32 = 3;

/// `rustc -V` of the compiler that built this copy of ace-core.
pub const RUSTC_VERSION: &str = env!("ACE_RUSTC_VERSION");

/// The target triple this copy of ace-core was built for.
pub const TARGET: &str = env!("ACE_TARGET");

/// ace-core's enabled cargo features and the panic strategy, space-separated and sorted, e.g.
/// `"panic=unwind"` (ace-core has no cargo features today; the test doubles live in the
/// `ace-testkit` crate, so a test host and a plugin build ace-core alike).
pub const FEATURES: &str = FEATURES_C.split_at(FEATURES_C.len() - 1).0;

/// A fingerprint of the sizes and alignments of the types that cross the boundary (including
/// those of ace-core's dependencies that appear in them, such as `toml::Table`) and of
/// ace-core's public API listing (`public-api.txt`, which `cargo xtask api` keeps current), so
/// a host and plugin that resolved different dependency versions or features, or were built
/// from ace-cores whose traits differ under the same version number (a new method moves every
/// vtable slot after it), are refused.
pub const LAYOUT: u64 = layout(PUBLIC_API);

/// The public API listing folded into [`LAYOUT`].
const PUBLIC_API: &[u8] = include_bytes!("../public-api.txt");

const fn layout(api: &[u8]) -> u64 {
    use std::mem::{align_of, size_of};
    macro_rules! sizes {
        ($($t:ty),* $(,)?) => { [$(size_of::<$t>() as u64 * 64 + align_of::<$t>() as u64),*] };
    }
    let parts = sizes![
        Registry,
        BuildContext,
        crate::config::SlotConfig,
        StackConfig,
        Error,
        Frame,
        GoalMask,
        crate::mask::BinaryMask,
        JointState,
        JointCommand,
        ActionChunk,
        PolicyInput<'static>,
        ArmInfo,
        BackendInfo,
        GroundQuery,
        Candidate,
        ObjectRecord,
        Record,
        Plan,
        PlanRequest,
        ReplanRequest,
        Proposal,
        Verdict,
        Track,
        toml::Table,
        toml::Value,
        serde_json::Value,
        tracing::Dispatch,
        Box<dyn Grounder>,
        RawRegistrar,
    ];
    // FNV-1a over the numbers.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut i = 0;
    while i < parts.len() {
        h ^= parts[i];
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    let mut i = 0;
    while i < api.len() {
        h ^= api[i] as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
        i += 1;
    }
    h
}

/// Concatenates `s` and a NUL at compile time (for the metadata's C strings).
#[doc(hidden)]
#[macro_export]
macro_rules! __plugin_cstr {
    ($s:expr) => {
        concat!($s, "\0").as_ptr().cast::<::std::ffi::c_char>()
    };
}

// NUL-terminated copies of the build facts, for the metadata static ([`FEATURES`] is this
// one without its NUL, so the two cannot disagree).
const VERSION_C: &str = concat!(env!("CARGO_PKG_VERSION"), "\0");
const RUSTC_C: &str = concat!(env!("ACE_RUSTC_VERSION"), "\0");
const TARGET_C: &str = concat!(env!("ACE_TARGET"), "\0");
const FEATURES_C: &str = if cfg!(panic = "unwind") {
    "panic=unwind\0"
} else {
    "panic=abort\0"
};

/// What a plugin says about itself, exported as the C static [`METADATA_SYMBOL`].
///
/// `abi_version` is the first field and keeps its place in every ABI version, so a host can read
/// it from any plugin; the rest is read only when it matches [`ABI_VERSION`]. Strings are
/// NUL-terminated UTF-8 with static lifetime.
#[repr(C)]
#[derive(Debug)]
pub struct PluginMetadata {
    /// [`ABI_VERSION`] of the ace-core the plugin was built against.
    pub abi_version: u32,
    /// [`LAYOUT`] of that ace-core.
    pub layout: u64,
    /// `ace_core::VERSION`.
    pub ace_core_version: *const c_char,
    /// [`RUSTC_VERSION`].
    pub rustc_version: *const c_char,
    /// [`TARGET`].
    pub target: *const c_char,
    /// [`FEATURES`].
    pub features: *const c_char,
    /// The plugin's package name.
    pub name: *const c_char,
    /// The plugin's package version.
    pub version: *const c_char,
}

// SAFETY: the pointers point at immutable NUL-terminated string literals with static lifetime.
unsafe impl Sync for PluginMetadata {}

impl PluginMetadata {
    /// The metadata of a plugin built against this ace-core; `name` and `version` must end in a
    /// NUL (the [`export_plugin!`](crate::export_plugin) macro passes the package's).
    pub const fn current(name: &'static str, version: &'static str) -> Self {
        assert!(
            !name.is_empty() && name.as_bytes()[name.len() - 1] == 0,
            "name must end in NUL"
        );
        assert!(
            !version.is_empty() && version.as_bytes()[version.len() - 1] == 0,
            "version must end in NUL"
        );
        PluginMetadata {
            abi_version: ABI_VERSION,
            layout: LAYOUT,
            ace_core_version: VERSION_C.as_ptr().cast(),
            rustc_version: RUSTC_C.as_ptr().cast(),
            target: TARGET_C.as_ptr().cast(),
            features: FEATURES_C.as_ptr().cast(),
            name: name.as_ptr().cast(),
            version: version.as_ptr().cast(),
        }
    }

    /// Copies the strings out.
    ///
    /// # Safety
    /// Every pointer must be null or point at a NUL-terminated string that lives as long as the
    /// call (true for metadata written by [`PluginMetadata::current`]).
    pub unsafe fn decode(&self) -> PluginInfo {
        let s = |p: *const c_char| {
            if p.is_null() {
                String::new()
            } else {
                // SAFETY: the caller promises a NUL-terminated string.
                unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
            }
        };
        PluginInfo {
            abi_version: self.abi_version,
            layout: self.layout,
            ace_core_version: s(self.ace_core_version),
            rustc_version: s(self.rustc_version),
            target: s(self.target),
            features: s(self.features),
            name: s(self.name),
            version: s(self.version),
        }
    }
}

/// [`PluginMetadata`] as owned Rust values.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PluginInfo {
    /// The plugin ABI version.
    pub abi_version: u32,
    /// The layout fingerprint.
    pub layout: u64,
    /// ace-core's version.
    pub ace_core_version: String,
    /// rustc's version.
    pub rustc_version: String,
    /// The target triple.
    pub target: String,
    /// ace-core's features and the panic strategy.
    pub features: String,
    /// The plugin's name.
    pub name: String,
    /// The plugin's version.
    pub version: String,
}

impl PluginInfo {
    /// What this host (this copy of ace-core) would write.
    pub fn host() -> Self {
        PluginInfo {
            abi_version: ABI_VERSION,
            layout: LAYOUT,
            ace_core_version: crate::VERSION.into(),
            rustc_version: RUSTC_VERSION.into(),
            target: TARGET.into(),
            features: FEATURES.into(),
            name: "ace".into(),
            version: crate::VERSION.into(),
        }
    }
}

fn abi_features(s: &str) -> Vec<&str> {
    let mut v: Vec<&str> = s.split_whitespace().collect();
    v.sort_unstable();
    v
}

/// Whether a plugin's metadata matches this host; the error names every field that differs,
/// with both values, and says how to fix it.
pub fn check(plugin: &PluginInfo) -> Result<()> {
    let host = PluginInfo::host();
    if plugin.abi_version != host.abi_version {
        return Err(Error::config(format!(
            "plugin ABI version {} but this ace speaks {}; rebuild the plugin against this ace-core",
            plugin.abi_version, host.abi_version
        )));
    }
    let mut diffs = Vec::new();
    if plugin.ace_core_version != host.ace_core_version {
        diffs.push(format!(
            "ace-core {} (plugin) vs {} (host)",
            plugin.ace_core_version, host.ace_core_version
        ));
    }
    if plugin.rustc_version != host.rustc_version {
        diffs.push(format!(
            "compiler `{}` (plugin) vs `{}` (host)",
            plugin.rustc_version, host.rustc_version
        ));
    }
    if plugin.target != host.target {
        diffs.push(format!(
            "target {} (plugin) vs {} (host)",
            plugin.target, host.target
        ));
    }
    if abi_features(&plugin.features) != abi_features(&host.features) {
        diffs.push(format!(
            "features `{}` (plugin) vs `{}` (host)",
            plugin.features, host.features
        ));
    }
    if diffs.is_empty() && plugin.layout != host.layout {
        diffs.push(format!(
            "type layouts or ace-core's API differ (fingerprint {:016x} vs {:016x}): the two \
             builds come from different ace-core sources, or resolved different versions or \
             features of its dependencies; build the plugin from the host's ace-core and \
             Cargo.lock",
            plugin.layout, host.layout
        ));
    }
    if diffs.is_empty() {
        Ok(())
    } else {
        Err(Error::config(format!(
            "plugin `{}` {} was built differently from this ace: {}; rebuild it with the same \
             toolchain against the same ace-core",
            plugin.name,
            plugin.version,
            diffs.join("; ")
        )))
    }
}

// ---------------------------------------------------------------------------------------------
// Registration

/// What the host hands the registration entry point: a scratch registry to fill, its log
/// dispatcher, and room for an error message. Built and read by the host; plugins see only the
/// [`Registry`] inside it.
pub struct RawRegistrar {
    registry: Registry,
    dispatch: tracing::Dispatch,
    message: Option<String>,
}

impl std::fmt::Debug for RawRegistrar {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawRegistrar")
            .field("registry", &self.registry)
            .field("message", &self.message)
            .finish()
    }
}

impl RawRegistrar {
    /// An empty scratch registry; the plugin's log events go to `dispatch`.
    pub fn new(dispatch: tracing::Dispatch) -> Self {
        RawRegistrar {
            registry: Registry::empty(),
            dispatch,
            message: None,
        }
    }

    /// The error or panic message the plugin left, if any.
    pub fn message(&self) -> Option<&str> {
        self.message.as_deref()
    }

    /// The registry the plugin filled.
    pub fn into_registry(self) -> Registry {
        self.registry
    }
}

/// What a register function may return: nothing, or a [`Result`] whose error refuses the plugin.
pub trait RegisterOutcome {
    /// As a result.
    fn into_result(self) -> Result<()>;
}

impl RegisterOutcome for () {
    fn into_result(self) -> Result<()> {
        Ok(())
    }
}

impl RegisterOutcome for Result<()> {
    fn into_result(self) -> Result<()> {
        self
    }
}

/// Runs a plugin's register function inside `catch_unwind`, then guards what it registered;
/// what the macro's export calls.
///
/// # Safety
/// `raw` must be null or point at a live [`RawRegistrar`] built by the same ace-core (checked
/// through the metadata before the host calls this).
#[doc(hidden)]
pub unsafe fn __register<R: RegisterOutcome>(
    raw: *mut RawRegistrar,
    register: fn(&mut Registry) -> R,
) -> u32 {
    if raw.is_null() {
        return STATUS_NULL;
    }
    // SAFETY: the caller promises a live, exclusive RawRegistrar.
    let raw = unsafe { &mut *raw };
    let dispatch = raw.dispatch.clone();
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        // Best effort: hand the host's subscriber to this library's copy of `tracing` (the
        // plugin's events do not reach the host's log yet; see docs/custom-backends.md).
        let _ = tracing::dispatcher::set_global_default(dispatch);
        register(&mut raw.registry).into_result()
    }));
    match outcome {
        Ok(Ok(())) => {
            // Here, in the plugin's copy of ace-core, so the guards catch with its `std`.
            raw.registry.guard_all();
            STATUS_OK
        }
        Ok(Err(e)) => {
            raw.message = Some(e.to_string());
            STATUS_ERROR
        }
        Err(payload) => {
            raw.message = Some(crate::spawn::panic_message(payload.as_ref()));
            STATUS_PANIC
        }
    }
}

fn panicked(kind: &str, op: &'static str, payload: &(dyn std::any::Any + Send)) -> Error {
    Error::new(
        ErrorKind::Unexpected,
        format!(
            "plugin backend `{kind}` panicked in {op}: {}",
            crate::spawn::panic_message(payload)
        ),
    )
    .with_operation(op)
}

/// Writes a plugin's two exports (see the [module docs](crate::plugin)):
/// `ace_core::export_plugin!(register);` where `register` is a `fn(&mut Registry)`, or a
/// `fn(&mut Registry) -> ace_core::Result<()>` — the same function a static build calls.
#[macro_export]
macro_rules! export_plugin {
    ($register:path) => {
        /// This plugin's metadata, read by the host before anything else.
        #[unsafe(no_mangle)]
        pub static ACE_PLUGIN_METADATA: $crate::plugin::PluginMetadata =
            $crate::plugin::PluginMetadata::current(
                concat!(env!("CARGO_PKG_NAME"), "\0"),
                concat!(env!("CARGO_PKG_VERSION"), "\0"),
            );

        /// This plugin's registration entry point; catches panics.
        ///
        /// # Safety
        /// Called by the host with a registrar of the same ace-core, after the metadata check.
        #[unsafe(no_mangle)]
        pub unsafe extern "C" fn ace_plugin_register(
            raw: *mut $crate::plugin::RawRegistrar,
        ) -> u32 {
            const _: $crate::plugin::RegisterFn = ace_plugin_register;
            // SAFETY: forwarded from the host's promise.
            unsafe { $crate::plugin::__register(raw, $register) }
        }
    };
}

/// A future that turns a panic while polling into `Err(payload)`.
struct CatchUnwind<F>(Pin<Box<F>>);

impl<F: Future> Future for CatchUnwind<F> {
    type Output = std::thread::Result<F::Output>;
    fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let inner = self.0.as_mut();
        match catch_unwind(AssertUnwindSafe(move || inner.poll(cx))) {
            Ok(Poll::Pending) => Poll::Pending,
            Ok(Poll::Ready(v)) => Poll::Ready(Ok(v)),
            Err(p) => Poll::Ready(Err(p)),
        }
    }
}

async fn guard<T>(kind: &str, op: &'static str, fut: impl Future<Output = Result<T>>) -> Result<T> {
    match CatchUnwind(Box::pin(fut)).await {
        Ok(r) => r,
        Err(p) => Err(panicked(kind, op, p.as_ref())),
    }
}

/// A plugin's backend, with its constant info cached at build time and every call guarded.
struct Guarded<T: ?Sized> {
    inner: Option<Box<T>>,
    kind: String,
}

impl<T: ?Sized> Guarded<T> {
    fn get(&self) -> &T {
        self.inner.as_deref().expect("present until drop")
    }
    fn get_mut(&mut self) -> &mut T {
        self.inner.as_deref_mut().expect("present until drop")
    }
}

impl<T: ?Sized> Drop for Guarded<T> {
    fn drop(&mut self) {
        let inner = self.inner.take();
        if catch_unwind(AssertUnwindSafe(move || drop(inner))).is_err() {
            tracing::error!(kind = %self.kind, "a plugin backend panicked while being dropped");
        }
    }
}

struct GuardedPlanner(Guarded<dyn Planner>, BackendInfo);
struct GuardedGrounder(Guarded<dyn Grounder>, BackendInfo);
// Trackers and policies keep what they read too, asked once like their info.
struct GuardedTracker(Guarded<dyn Tracker>, BackendInfo, Channels);
struct GuardedPolicy(Guarded<dyn VaPolicy>, BackendInfo, Channels);
struct GuardedArm(Guarded<dyn Arm>, ArmInfo);
struct GuardedCamera(Guarded<dyn Camera>, BackendInfo);
struct GuardedApprover(Guarded<dyn Approver>, BackendInfo, bool);
struct GuardedMemory(Guarded<dyn MemoryStore>, BackendInfo);

#[async_trait]
impl Planner for GuardedPlanner {
    fn info(&self) -> BackendInfo {
        self.1.clone()
    }
    async fn plan(&self, req: &PlanRequest) -> Result<Plan> {
        guard(&self.0.kind, "Planner::plan", self.0.get().plan(req)).await
    }
    async fn replan(&self, req: &ReplanRequest) -> Result<Plan> {
        guard(&self.0.kind, "Planner::replan", self.0.get().replan(req)).await
    }
}

#[async_trait]
impl Grounder for GuardedGrounder {
    fn info(&self) -> BackendInfo {
        self.1.clone()
    }
    async fn connect(&self) -> Result<()> {
        guard(&self.0.kind, "Grounder::connect", self.0.get().connect()).await
    }
    async fn segment(&self, frame: &Frame, query: &GroundQuery) -> Result<Vec<Candidate>> {
        guard(
            &self.0.kind,
            "Grounder::segment",
            self.0.get().segment(frame, query),
        )
        .await
    }
    async fn survey(&self, frame: &Frame) -> Result<Vec<ObjectRecord>> {
        guard(&self.0.kind, "Grounder::survey", self.0.get().survey(frame)).await
    }
}

#[async_trait]
impl Tracker for GuardedTracker {
    fn info(&self) -> BackendInfo {
        self.1.clone()
    }
    async fn start(&mut self, frame: &Frame, mask: &GoalMask) -> Result<()> {
        let kind = self.0.kind.clone();
        guard(&kind, "Tracker::start", self.0.get_mut().start(frame, mask)).await
    }
    async fn step(&mut self, frame: &Frame) -> Result<Track> {
        let kind = self.0.kind.clone();
        guard(&kind, "Tracker::step", self.0.get_mut().step(frame)).await
    }
    fn reads(&self) -> Channels {
        self.2
    }
}

#[async_trait]
impl VaPolicy for GuardedPolicy {
    fn info(&self) -> BackendInfo {
        self.1.clone()
    }
    async fn reset(&mut self) -> Result<()> {
        let kind = self.0.kind.clone();
        guard(&kind, "VaPolicy::reset", self.0.get_mut().reset()).await
    }
    async fn act(&mut self, input: &PolicyInput<'_>) -> Result<ActionChunk> {
        let kind = self.0.kind.clone();
        guard(&kind, "VaPolicy::act", self.0.get_mut().act(input)).await
    }
    fn reads(&self) -> Channels {
        self.2
    }
}

#[async_trait]
impl Arm for GuardedArm {
    fn info(&self) -> ArmInfo {
        self.1.clone()
    }
    async fn connect(&mut self) -> Result<()> {
        let kind = self.0.kind.clone();
        guard(&kind, "Arm::connect", self.0.get_mut().connect()).await
    }
    async fn observe(&mut self) -> Result<JointState> {
        let kind = self.0.kind.clone();
        guard(&kind, "Arm::observe", self.0.get_mut().observe()).await
    }
    async fn send(&mut self, cmd: &JointCommand) -> Result<JointCommand> {
        let kind = self.0.kind.clone();
        guard(&kind, "Arm::send", self.0.get_mut().send(cmd)).await
    }
    async fn stop(&mut self) -> Result<()> {
        let kind = self.0.kind.clone();
        guard(&kind, "Arm::stop", self.0.get_mut().stop()).await
    }
}

#[async_trait]
impl Camera for GuardedCamera {
    fn info(&self) -> BackendInfo {
        self.1.clone()
    }
    async fn capture(&mut self) -> Result<Frame> {
        let kind = self.0.kind.clone();
        guard(&kind, "Camera::capture", self.0.get_mut().capture()).await
    }
    async fn capture_channels(&mut self, want: Channels) -> Result<Frame> {
        let kind = self.0.kind.clone();
        let inner = self.0.get_mut().capture_channels(want);
        guard(&kind, "Camera::capture_channels", inner).await
    }
}

#[async_trait]
impl Approver for GuardedApprover {
    fn info(&self) -> BackendInfo {
        self.1.clone()
    }
    fn is_human(&self) -> bool {
        self.2
    }
    async fn review(&self, proposal: &Proposal) -> Result<Verdict> {
        guard(
            &self.0.kind,
            "Approver::review",
            self.0.get().review(proposal),
        )
        .await
    }
}

#[async_trait]
impl MemoryStore for GuardedMemory {
    fn info(&self) -> BackendInfo {
        self.1.clone()
    }
    async fn append(&self, task: &TaskId, record: &Record) -> Result<()> {
        guard(
            &self.0.kind,
            "MemoryStore::append",
            self.0.get().append(task, record),
        )
        .await
    }
    async fn load(&self, task: &TaskId) -> Result<Vec<Record>> {
        guard(&self.0.kind, "MemoryStore::load", self.0.get().load(task)).await
    }
    async fn put_artifact(
        &self,
        task: &TaskId,
        name: &str,
        bytes: &[u8],
    ) -> Result<Option<String>> {
        guard(
            &self.0.kind,
            "MemoryStore::put_artifact",
            self.0.get().put_artifact(task, name, bytes),
        )
        .await
    }
}

/// Runs `f` inside `catch_unwind`, a panic becoming an error naming `kind` and `op`.
fn sync_guard<T>(kind: &str, op: &'static str, f: impl FnOnce() -> Result<T>) -> Result<T> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(p) => Err(panicked(kind, op, p.as_ref())),
    }
}

/// A backend trait whose objects the plugin boundary can wrap: every call of the wrapper
/// catches a panic of the inner backend and returns it as an error naming the kind and method.
pub trait Guard {
    /// `backend`, wrapped.
    fn guard(backend: Box<Self>, kind: &str) -> Box<Self>;
}

macro_rules! guard_impls {
    ($($tr:ident => |$b:ident, $k:ident| $make:expr;)*) => {
        $(
            impl Guard for dyn $tr {
                fn guard($b: Box<Self>, kind: &str) -> Box<Self> {
                    let $k = kind.to_string();
                    Box::new($make)
                }
            }
        )*
    };
}

guard_impls! {
    Planner => |b, k| {
        let info = b.info();
        GuardedPlanner(Guarded { inner: Some(b), kind: k }, info)
    };
    Grounder => |b, k| {
        let info = b.info();
        GuardedGrounder(Guarded { inner: Some(b), kind: k }, info)
    };
    Tracker => |b, k| {
        let (info, reads) = (b.info(), b.reads());
        GuardedTracker(Guarded { inner: Some(b), kind: k }, info, reads)
    };
    VaPolicy => |b, k| {
        let (info, reads) = (b.info(), b.reads());
        GuardedPolicy(Guarded { inner: Some(b), kind: k }, info, reads)
    };
    Arm => |b, k| {
        let info = b.info();
        GuardedArm(Guarded { inner: Some(b), kind: k }, info)
    };
    Camera => |b, k| {
        let info = b.info();
        GuardedCamera(Guarded { inner: Some(b), kind: k }, info)
    };
    Approver => |b, k| {
        let (info, human) = (b.info(), b.is_human());
        GuardedApprover(Guarded { inner: Some(b), kind: k }, info, human)
    };
    MemoryStore => |b, k| {
        let info = b.info();
        GuardedMemory(Guarded { inner: Some(b), kind: k }, info)
    };
}

/// A factory and its config check, each wrapped: a panic becomes an error, and what the
/// factory builds is [guarded](Guard).
pub(crate) fn guard_entry<T: ?Sized + Guard + 'static>(kind: &str, entry: Entry<T>) -> Entry<T> {
    let Entry { build, check } = entry;
    let k = kind.to_string();
    let build: Factory<T> = Box::new(move |cfg: &SlotConfig, ctx: &BuildContext| {
        sync_guard(&k, "a plugin's factory", || {
            let b = build(cfg, ctx)?;
            // Asking for the info (in `guard`) runs plugin code too.
            Ok(T::guard(b, &k))
        })
    });
    let k = kind.to_string();
    let check: Checker =
        Box::new(move |cfg: &SlotConfig| sync_guard(&k, "a plugin's config check", || check(cfg)));
    Entry { build, check }
}

/// A cross-slot rule, wrapped so a panic in it becomes an error.
pub(crate) fn guard_rule(rule: StackRule) -> StackRule {
    Box::new(move |cfg: &StackConfig| {
        sync_guard("plugin rule", "a plugin's stack rule", || rule(cfg))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_metadata_passes_its_own_check() {
        let m = PluginMetadata::current("p\0", "1.0\0");
        // SAFETY: written by `current`.
        let info = unsafe { m.decode() };
        assert_eq!(info.name, "p");
        assert_eq!(info.ace_core_version, crate::VERSION);
        check(&info).unwrap();
    }

    #[test]
    fn mismatches_are_named() {
        let host = PluginInfo::host();
        let e = check(&PluginInfo {
            abi_version: 99,
            ..host.clone()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("ABI version 99"), "{e}");
        let e = check(&PluginInfo {
            ace_core_version: "9.9.9".into(),
            rustc_version: "rustc 0.1".into(),
            ..host.clone()
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("ace-core 9.9.9 (plugin)") && e.contains("rustc 0.1"),
            "{e}"
        );
        let e = check(&PluginInfo {
            features: "panic=abort".into(),
            ..host.clone()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("features"), "{e}");
        let e = check(&PluginInfo {
            layout: host.layout ^ 1,
            ..host
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("API differ"), "{e}");
        // One more provided trait method is another fingerprint.
        assert_eq!(LAYOUT, layout(PUBLIC_API));
        let mut more = PUBLIC_API.to_vec();
        more.extend_from_slice(
            b"trait-fn ace_core::traits::Camera::new_method(&self) (provided)\n",
        );
        assert_ne!(layout(&more), LAYOUT);
    }

    fn reg_ok(r: &mut Registry) {
        r.approver("p-auto", |_: crate::registry::NoKeys, _| {
            Ok(Box::new(crate::approve::AutoApprover))
        });
    }

    fn reg_panics(r: &mut Registry) -> Result<()> {
        reg_ok(r);
        panic!("boom in registration")
    }

    fn reg_fails(r: &mut Registry) -> Result<()> {
        reg_ok(r);
        Err(Error::config("no licence file"))
    }

    #[test]
    fn register_catches_panics_and_reports() {
        let mut raw = RawRegistrar::new(tracing::Dispatch::none());
        // SAFETY: a live registrar.
        assert_eq!(unsafe { __register(&mut raw, reg_ok) }, STATUS_OK);
        assert_eq!(
            raw.into_registry().kinds(crate::Slot::Approval),
            vec!["p-auto".to_string()]
        );
        let mut raw = RawRegistrar::new(tracing::Dispatch::none());
        // SAFETY: a live registrar.
        assert_eq!(unsafe { __register(&mut raw, reg_panics) }, STATUS_PANIC);
        assert_eq!(raw.message(), Some("boom in registration"));
        let mut raw = RawRegistrar::new(tracing::Dispatch::none());
        // SAFETY: a live registrar.
        assert_eq!(unsafe { __register(&mut raw, reg_fails) }, STATUS_ERROR);
        assert!(raw.message().unwrap().contains("no licence file"));
        // SAFETY: null is allowed.
        assert_eq!(
            unsafe { __register(std::ptr::null_mut(), reg_ok) },
            STATUS_NULL
        );
    }
}
