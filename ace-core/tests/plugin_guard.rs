//! A plugin's registration seen from outside: the entry point guards every factory, backend
//! and rule it registered, so panics become errors (ace-core's `plugin` module, with the
//! test doubles of `ace-testkit`).

use ace_core::plugin::{__register, RawRegistrar, STATUS_OK};
use ace_core::registry::NoKeys;
use ace_core::{
    BackendInfo, BuildContext, Camera, Candidate, ErrorKind, Frame, GroundQuery, Grounder,
    Registry, Result, Slot, SlotConfig, StackConfig,
};
use async_trait::async_trait;

struct Bomb;
#[async_trait]
impl Grounder for Bomb {
    fn info(&self) -> BackendInfo {
        BackendInfo::new("bomb", "panics", [])
    }
    async fn connect(&self) -> Result<()> {
        panic!("connect exploded")
    }
    async fn segment(&self, _: &Frame, _: &GroundQuery) -> Result<Vec<Candidate>> {
        panic!("segment exploded")
    }
}

#[tokio::test]
async fn backend_panics_become_errors() {
    let mut raw = RawRegistrar::new(tracing::Dispatch::none());
    fn reg(r: &mut Registry) {
        r.grounder("bomb", |_: NoKeys, _| Ok(Box::new(Bomb)));
        r.grounder("bad-factory", |_: NoKeys, _| panic!("factory exploded"));
        r.rule(|_| panic!("rule exploded"));
    }
    // SAFETY: a live registrar.
    assert_eq!(unsafe { __register(&mut raw, reg) }, STATUS_OK);
    let reg = raw.into_registry();
    let ctx = BuildContext::new(".", 0);
    let cfg = SlotConfig::new(Slot::Grounder, "bomb", toml::Table::new());
    let g = reg.build_grounder(&cfg, &ctx).unwrap();
    assert_eq!(g.info().kind, "bomb");
    let mut cam = ace_testkit::FakeCamera::new(ace_testkit::FakeWorld::number_cubes());
    let frame = cam.capture().await.unwrap();
    let e = g
        .segment(&frame, &GroundQuery::default())
        .await
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unexpected);
    assert!(e.to_string().contains("segment exploded"), "{e}");
    // The guard forwards `connect` (a default method) to the plugin's own.
    let e = g.connect().await.unwrap_err();
    assert!(e.to_string().contains("connect exploded"), "{e}");
    let cfg = SlotConfig::new(Slot::Grounder, "bad-factory", toml::Table::new());
    let e = reg.build_grounder(&cfg, &ctx).err().unwrap();
    assert!(e.to_string().contains("factory exploded"), "{e}");
    let mut full = Registry::new();
    ace_testkit::register(&mut full);
    full.merge(reg).unwrap();
    let stack = StackConfig::parse(
        "[planner]\nkind = \"scripted\"\nsteps = []\n[grounder]\nkind = \"bomb\"\n[tracker]\nkind = \"fake\"\n[policy]\nkind = \"scripted\"\n[arm]\nkind = \"recording\"\n[camera]\nkind = \"fake\"\n",
        "t.toml",
        std::path::PathBuf::from("."),
    )
    .unwrap();
    let e = full.validate(&stack).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unexpected);
    assert!(e.to_string().contains("rule exploded"), "{e}");
}
