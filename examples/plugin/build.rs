//! The simulator libraries' folders that `ipl` exports (`DEP_IPL_RPATH`: libmujoco with the
//! `mujoco` feature, libpython with the Python ones) become this crate's rpath, so its program
//! and tests run without `LD_LIBRARY_PATH` or `.sim/env.sh`. A dependent of `ipl` copies this.
fn main() {
    for dir in std::env::var("DEP_IPL_RPATH")
        .unwrap_or_default()
        .split(':')
    {
        if !dir.is_empty() {
            println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        }
    }
}
