//! Dynamic plugins and the out-of-tree example, end to end: the example packages under
//! `examples/` are built as an outside project would build them (their own workspace and lock
//! file) into a target directory under the system temp dir, then loaded by `ace`.
//!
//! The first run builds them from scratch (minutes on a small machine); later runs reuse
//! `$TMPDIR/ace-examples-target`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;

use ace_core::{Registry, Slot, StackConfig};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn examples_target() -> PathBuf {
    std::env::temp_dir().join("ace-examples-target")
}

static BUILD: Mutex<()> = Mutex::new(());

/// `cargo <args>` on the examples workspace; panics with cargo's output when it fails.
fn cargo_examples(args: &[&str]) {
    let _one_at_a_time = BUILD.lock().unwrap_or_else(|e| e.into_inner());
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(&cargo)
        .args(args)
        .arg("--manifest-path")
        .arg(root().join("examples/Cargo.toml"))
        .arg("--target-dir")
        .arg(examples_target())
        .current_dir(root())
        .env_remove("CARGO_TARGET_DIR")
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cargo}: {e}"));
    assert!(
        out.status.success(),
        "building the example packages failed (`{cargo} {} --manifest-path examples/Cargo.toml`); \
         they depend on ace-core, ace-backends and ace-cli by path, so a change there that breaks \
         an outside user breaks this too:\n{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

const PLUGINS: [&str; 6] = [
    "ace-example-plugin",
    "ace-plugin-test-no-metadata",
    "ace-plugin-test-wrong-abi",
    "ace-plugin-test-wrong-version",
    "ace-plugin-test-wrong-toolchain",
    "ace-plugin-test-panics",
];

/// Builds every plugin once per test binary and returns the directory holding them.
fn plugins() -> PathBuf {
    static BUILT: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    BUILT.get_or_init(|| {
        let mut args = vec!["build"];
        for p in PLUGINS {
            args.extend(["-p", p]);
        }
        cargo_examples(&args);
    });
    examples_target().join("debug")
}

fn lib(name: &str) -> PathBuf {
    plugins().join(format!(
        "{}{}{}",
        std::env::consts::DLL_PREFIX,
        name.replace('-', "_"),
        std::env::consts::DLL_SUFFIX
    ))
}

/// The example's fast MuJoCo stack, with `[plugins]` naming `libraries` (TOML strings).
fn stack_with_plugins(dir: &Path, libraries: &[String]) -> PathBuf {
    let fast = std::fs::read_to_string(root().join("examples/custom-backend/configs/fast.toml"))
        .unwrap()
        .replace(
            "../../../assets/scenes/number_cubes.xml",
            &root()
                .join("assets/scenes/number_cubes.xml")
                .display()
                .to_string(),
        );
    let list: Vec<String> = libraries.iter().map(|l| format!("{l:?}")).collect();
    let text = format!("{fast}\n[plugins]\nlibraries = [{}]\n", list.join(", "));
    let path = dir.join("stack.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn ace(args: &[&str], config: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ace"))
        .args(args)
        .arg(config)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn ace_run_loads_the_example_plugin_and_uses_its_backends() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = stack_with_plugins(
        dir.path(),
        &[lib("ace-example-plugin").display().to_string()],
    );
    // Without the plugin the kinds do not exist.
    let plain = dir.path().join("plain.toml");
    let without = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&plain, without.split("\n[plugins]").next().unwrap()).unwrap();
    let o = ace(&["check"], &plain);
    assert!(
        !o.status.success() && text(&o).contains("unknown kind \"colour-cubes\""),
        "{}",
        text(&o)
    );

    let o = ace(&["check"], &cfg);
    assert!(o.status.success(), "{}", text(&o));
    let o = Command::new(env!("CARGO_BIN_EXE_ace"))
        .args(["-v", "run", "--config"])
        .env("NO_COLOR", "1")
        .arg(&cfg)
        .arg("put the cubes smaller than 4 on the left and the others on the right")
        .output()
        .unwrap();
    let all = text(&o);
    assert!(o.status.success(), "ace run with the plugin failed:\n{all}");
    // The kinds exist only through the plugin (checked above), the loop succeeded with them,
    // and the load was logged with the path and versions.
    assert!(
        all.contains("loaded plugin")
            && all.contains("libace_example_plugin")
            && all.contains("ace_core=0.1.0")
            && all.contains("rustc=rustc "),
        "{all}"
    );
}

#[test]
fn refusals_are_clear_errors_and_nothing_loads_half_way() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(String, &str); 6] = [
        (
            lib("ace-plugin-test-no-metadata").display().to_string(),
            "not an ACE plugin: it exports no `ACE_PLUGIN_METADATA` symbol",
        ),
        (
            lib("ace-plugin-test-wrong-abi").display().to_string(),
            "plugin ABI version 999, but this ace speaks 1",
        ),
        (
            lib("ace-plugin-test-wrong-version").display().to_string(),
            "ace-core 0.0.1-other (plugin) vs 0.1.0 (host)",
        ),
        // Same-toolchain only: the registration is Rust ABI behind the C symbol.
        (
            lib("ace-plugin-test-wrong-toolchain").display().to_string(),
            "compiler `rustc 0.0.0-other (another toolchain)` (plugin)",
        ),
        (
            lib("ace-plugin-test-panics").display().to_string(),
            "its registration panicked: the panics test plugin fails during registration on purpose; nothing it registered was kept",
        ),
        // Relative to the config file's directory.
        ("missing/libnothing.so".into(), "no such file"),
    ];
    for (library, expected) in &cases {
        // The good plugin first: it must not stay loaded when a later one is refused.
        let cfg = stack_with_plugins(
            dir.path(),
            &[
                lib("ace-example-plugin").display().to_string(),
                library.clone(),
            ],
        );
        let o = ace(&["check"], &cfg);
        let all = text(&o);
        assert_eq!(
            o.status.code(),
            Some(2),
            "a clean error exit, not a crash:\n{all}"
        );
        let resolved = if Path::new(library).is_absolute() {
            library.clone()
        } else {
            dir.path().join(library).display().to_string()
        };
        assert!(
            all.contains(&format!("plugin {resolved} refused")) && all.contains(expected),
            "expected `{expected}` for {library}:\n{all}"
        );

        // In process: the registry is untouched, not even the good plugin's kinds.
        let parsed = StackConfig::from_file(&cfg).unwrap();
        let mut registry = Registry::new();
        let before: Vec<Vec<String>> = Slot::ALL.iter().map(|&s| registry.kinds(s)).collect();
        let e = ace_cli::plugins::load(&parsed, &mut registry).unwrap_err();
        assert!(e.to_string().contains(expected), "{e}");
        let after: Vec<Vec<String>> = Slot::ALL.iter().map(|&s| registry.kinds(s)).collect();
        assert_eq!(
            before, after,
            "a refused batch must leave the registry as it was"
        );
    }
}

#[test]
fn plugins_list_shows_kinds_or_why_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut libs: Vec<String> = PLUGINS
        .iter()
        .map(|p| lib(p).display().to_string())
        .collect();
    libs.push("missing/libnothing.so".into());
    let cfg = stack_with_plugins(dir.path(), &libs);
    let o = Command::new(env!("CARGO_BIN_EXE_ace"))
        .args(["plugins", "list", "--config"])
        .arg(&cfg)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "some were refused:\n{}", text(&o));
    assert!(out.contains("plugin   ace-example-plugin 0.1.0"), "{out}");
    assert!(
        out.contains("[grounder] colour-cubes") && out.contains("[policy] reach-ik"),
        "{out}"
    );
    assert_eq!(out.matches("  refused  ").count(), 6, "{out}");
}

#[test]
fn the_out_of_tree_example_builds_and_its_tests_run_the_loop() {
    // The example's own tests: the behavior suites on its backends and the MuJoCo loop through
    // its `custom-ace` binary (configs/fast.toml: two cubes, auto approval).
    cargo_examples(&["test", "-p", "custom-backend"]);
}
