//! Rpaths for the simulator libraries, so that the examples, tests and the `ipl` program run without
//! `LD_LIBRARY_PATH`: with the Python features the embedded interpreter's libpython (pyo3's own
//! helper), with `mujoco` the `MUJOCO_DYNAMIC_LINK_DIR` that mujoco-rs linked against.
//!
//! The same folders are exported to crates that depend on `ipl` as `DEP_IPL_RPATH`
//! (colon-separated; `links = "ipl"`), so their build script can add them to their own
//! binaries in one line (README, "Using it as a library"; `examples/plugin/build.rs`).
fn main() {
    let mut rpath: Vec<String> = Vec::new();
    #[cfg(feature = "python")]
    {
        pyo3_build_config::add_libpython_rpath_link_args();
        if let Some(dir) = pyo3_build_config::get().lib_dir() {
            rpath.push(dir.to_string());
        }
    }
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_some() {
        if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
            let dir = dir.to_string_lossy().into_owned();
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
            rpath.push(dir);
        }
    }
    println!("cargo:rpath={}", rpath.join(":"));
}
