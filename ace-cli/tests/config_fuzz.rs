//! Property test: 10⁵ mutated stack files through everything `ace check` and `ace run` do
//! before anything moves (parse, validate, build). Every one must end in `Ok` or a clear
//! error; none may panic.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;

use ace_core::{BuildContext, StackConfig};

fn root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// A small seeded generator, so a failure names the case that reproduces it.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 17
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Every leaf key path of a table (`["arm", "layout", "radius"]`).
fn leaves(t: &toml::Table, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    for (k, v) in t {
        prefix.push(k.clone());
        match v {
            toml::Value::Table(inner) => leaves(inner, prefix, out),
            _ => out.push(prefix.clone()),
        }
        prefix.pop();
    }
}

fn hostile(rng: &mut Lcg) -> Option<toml::Value> {
    use toml::Value as V;
    let pick = [
        V::Float(f64::NAN),
        V::Float(f64::INFINITY),
        V::Float(f64::NEG_INFINITY),
        V::Float(-1.0),
        V::Float(0.0),
        V::Float(1e300),
        V::Float(-1e-300),
        V::Float(0.5),
        V::Integer(0),
        V::Integer(-1),
        V::Integer(i64::MAX),
        V::Integer(i64::MIN),
        V::Integer(100_000),
        V::String(String::new()),
        V::String("../../../../etc/passwd".into()),
        V::String("nan".into()),
        V::Boolean(true),
        V::Array(vec![]),
        V::Array(vec![V::Float(f64::NAN), V::Float(f64::NAN)]),
        V::Array(vec![V::Float(0.3), V::Float(0.1)]),
        V::Array(vec![V::String("12".into())]),
    ];
    let i = rng.below(pick.len() + 1);
    pick.get(i).cloned() // the extra index deletes the key
}

fn set(t: &mut toml::Table, path: &[String], v: Option<toml::Value>) {
    let (last, parents) = path.split_last().unwrap();
    let mut cur = t;
    for p in parents {
        cur = match cur
            .entry(p.clone())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        {
            toml::Value::Table(inner) => inner,
            _ => return,
        };
    }
    match v {
        Some(v) => {
            cur.insert(last.clone(), v);
        }
        None => {
            cur.remove(last);
        }
    }
}

#[test]
fn a_hundred_thousand_mutated_stacks_never_panic() {
    let registry = ace_cli::builtin_registry();
    let base_dir = root().join("configs");
    let mut bases = Vec::new();
    for file in ["sim-formula.toml", "reference.toml"] {
        let text = std::fs::read_to_string(base_dir.join(file)).unwrap();
        let mut table: toml::Table = toml::from_str(&text).unwrap();
        // Keys a stack may have but these files leave out.
        for (k, v) in [
            ("planner_timeout_s", toml::Value::Float(120.0)),
            ("dialogue_turns", toml::Value::Integer(20)),
            ("max_reopens", toml::Value::Integer(2)),
        ] {
            set(&mut table, &["engine".into(), k.into()], Some(v));
        }
        let mut paths = Vec::new();
        leaves(&table, &mut Vec::new(), &mut paths);
        // Numbers of the arm and camera the files do not spell out.
        for extra in [
            "arm.max_step_rad",
            "arm.gripper_open_rad",
            "arm.layout.radius",
            "arm.layout.min_spacing",
            "arm.layout.max_azimuth_deg",
            "arm.layout.count",
            "arm.faults.nudge_m",
            "camera.width",
            "camera.height",
        ] {
            paths.push(extra.split('.').map(String::from).collect());
        }
        bases.push((table, paths));
    }
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let mut rng = Lcg(0x5eed);
    let (mut ok, mut refused, mut panics) = (0usize, 0usize, Vec::new());
    for case in 0..100_000usize {
        let (base, paths) = &bases[case % bases.len()];
        let mut t = base.clone();
        for _ in 0..1 + rng.below(3) {
            let path = &paths[rng.below(paths.len())];
            set(&mut t, path, hostile(&mut rng));
        }
        let text = toml::to_string(&t).unwrap_or_default();
        let r = catch_unwind(AssertUnwindSafe(|| {
            let cfg = StackConfig::parse(&text, "fuzz.toml", base_dir.clone())?;
            registry.validate(&cfg)?;
            // The build path too (factories do no I/O), for a share of the valid ones.
            if case % 8 == 0 {
                registry.build(&cfg, &BuildContext::new(cfg.base_dir.clone(), case as u64))?;
            }
            Ok::<(), ace_core::Error>(())
        }));
        match r {
            Ok(Ok(())) => ok += 1,
            Ok(Err(e)) => {
                refused += 1;
                assert!(!e.to_string().is_empty());
            }
            Err(_) => panics.push((case, text)),
        }
    }
    std::panic::set_hook(previous);
    eprintln!(
        "{ok} accepted, {refused} refused with an error, {} panics",
        panics.len()
    );
    assert!(
        panics.is_empty(),
        "{} panics; first, case {}:\n{}",
        panics.len(),
        panics[0].0,
        panics[0].1
    );
    assert!(
        ok > 0 && refused > 0,
        "the mutations exercise both outcomes"
    );
}
