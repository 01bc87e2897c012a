//! The commit the program is built from (`IPL_GIT_REV`, written to each run's `git_rev.txt`), and
//! rpaths for the simulator libraries, so that the examples, tests and the `ipl` program run without
//! `LD_LIBRARY_PATH`: with the Python features the embedded interpreter's libpython (pyo3's own
//! helper), with `mujoco` the `MUJOCO_DYNAMIC_LINK_DIR` that mujoco-rs linked against.
//!
//! The same folders are exported to crates that depend on `ipl` as `DEP_IPL_RPATH`
//! (colon-separated; `links = "ipl"`), so their build script can add them to their own
//! binaries in one line (README, "Using it as a library"; `examples/plugin/build.rs`).
fn main() {
    git_revision();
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

/// `IPL_GIT_REV`: `git rev-parse HEAD` of this checkout, or `unknown` where this package is not
/// the top of a git checkout (a crates.io source, or one vendored into another repository).
/// Rebuilt when HEAD or the branch it names moves; only files that exist are watched, since cargo
/// reruns a script on every build for a watched path that is missing.
fn git_revision() {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8(o.stdout).ok())
            .map(|s| s.trim().to_string())
            .filter(|s| !s.is_empty())
    };
    let canonical = |p: Option<std::path::PathBuf>| p.and_then(|p| p.canonicalize().ok());
    let top = canonical(git(&["rev-parse", "--show-toplevel"]).map(Into::into));
    let ours =
        top.is_some() && top == canonical(std::env::var_os("CARGO_MANIFEST_DIR").map(Into::into));
    let rev = ours.then(|| git(&["rev-parse", "HEAD"])).flatten();
    println!(
        "cargo:rustc-env=IPL_GIT_REV={}",
        rev.as_deref().unwrap_or("unknown")
    );
    if !ours {
        return;
    }
    let branch = git(&["symbolic-ref", "-q", "HEAD"]);
    let watched = ["HEAD", "packed-refs"]
        .into_iter()
        .map(String::from)
        .chain(branch)
        .filter_map(|name| git(&["rev-parse", "--git-path", &name]))
        .filter(|path| std::path::Path::new(path).exists());
    for path in watched {
        println!("cargo:rerun-if-changed={path}");
    }
}
