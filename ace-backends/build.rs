//! Adds an rpath to MuJoCo's library so tests and binaries run without LD_LIBRARY_PATH, and
//! says how to get the library when the `mujoco` feature is on and it is missing.
//! (A build script's link args reach only its own package's targets, hence one per package.)

fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let dir = std::env::var("MUJOCO_DYNAMIC_LINK_DIR").ok();
    let lib = dir
        .as_ref()
        .map(|d| std::path::Path::new(d).join("libmujoco.so"));
    if let (Some(dir), Some(lib)) = (&dir, &lib)
        && lib.exists()
    {
        // The cache the link points to, so the rpath survives a re-created `.mujoco/`.
        let target = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.into());
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", target.display());
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    } else if std::env::var_os("CARGO_FEATURE_MUJOCO").is_some() {
        panic!(
            "the `mujoco` feature links MuJoCo 3.17.0, but {} does not exist.\n\
             Run `cargo xtask setup` (or `bash tools/setup-mujoco.sh`): it takes libmujoco from \
             the official `mujoco==3.17.0` PyPI wheel into ~/.cache/ace and links it at \
             .mujoco/lib. Debian's libmujoco (2.2.2) does not fit.",
            lib.map(|l| l.display().to_string())
                .unwrap_or_else(|| "MUJOCO_DYNAMIC_LINK_DIR".into())
        );
    }
}
