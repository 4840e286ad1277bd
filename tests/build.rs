//! Adds an rpath to MuJoCo's library so tests and binaries run without LD_LIBRARY_PATH.
//! (A build script's link args reach only its own package's targets, hence one per package.)

fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        let lib = std::path::Path::new(&dir).join("libmujoco.so");
        if lib.exists() {
            // The cache the link points to, so the rpath survives a re-created `.mujoco/`.
            let target = std::fs::canonicalize(&dir).unwrap_or_else(|_| dir.clone().into());
            println!("cargo:rustc-link-arg=-Wl,-rpath,{}", target.display());
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        }
    }
}
