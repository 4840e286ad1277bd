//! Loading ONNX Runtime from a file that is not a library: an error, not a panic, and the
//! process can still load the real library afterwards. Its own test binary, because the
//! runtime is process-wide and nothing may load it before this test does.
#![cfg(feature = "onnx")]

use ace_backends::onnx::runtime;
use ace_core::ErrorKind;

#[test]
fn a_broken_library_is_an_error_and_leaves_the_process_able_to_load_the_real_one() {
    assert!(
        runtime::loaded().is_none(),
        "nothing may load ONNX Runtime before this test"
    );
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("libonnxruntime.so");
    std::fs::write(&fake, b"not a shared library").unwrap();
    let e = runtime::runtime(Some(&fake)).unwrap_err();
    let s = e.to_string();
    assert_eq!(e.kind(), ErrorKind::ConfigInvalid, "{s}");
    assert!(s.contains("cannot load the ONNX Runtime library"), "{s}");
    assert!(s.contains(&fake.display().to_string()), "{s}");
    assert!(runtime::loaded().is_none());

    // The library `cargo xtask setup` installs (ORT_DYLIB_PATH from .cargo/config.toml).
    let rt = runtime::runtime(None).expect("the real library loads after a failed attempt");
    assert!(rt.library().is_file());
    // One library per process: naming another one now is refused, naming the same one is fine.
    let e = runtime::runtime(Some(&fake)).unwrap_err();
    assert!(e.to_string().contains("already loaded"), "{e}");
    let same = runtime::runtime(Some(rt.library())).unwrap();
    assert_eq!(same.library(), rt.library());
}
