//! Rpaths for the simulator libraries, so that the examples, tests and the `ipl` program run without
//! `LD_LIBRARY_PATH`: with the Python features the embedded interpreter's libpython (pyo3's own
//! helper), with `mujoco` the `MUJOCO_DYNAMIC_LINK_DIR` that mujoco-rs linked against.
fn main() {
    #[cfg(feature = "python")]
    pyo3_build_config::add_libpython_rpath_link_args();
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_some() {
        if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
        }
    }
}
