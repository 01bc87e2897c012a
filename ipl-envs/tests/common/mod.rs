//! Shared by the simulator tests: which virtual environment to use, or why the test is skipped.

/// The venv of `var` (`IPL_SIM_VENV` or `IPL_MJ317_VENV`), selected for the embedded
/// interpreter; `None`, with a message on stderr naming the test, when the variable is unset.
/// CI sets it (`.ci/run` sources `scripts/setup-python.sh`'s env.sh), so there a missing venv
/// fails loudly in the setup step rather than being skipped here.
pub fn venv(var: &str, test: &str) -> Option<String> {
    match std::env::var(var) {
        Ok(v) if !v.is_empty() => {
            ipl_envs::python::use_venv(&v);
            Some(v)
        }
        _ => {
            eprintln!(
                "SKIPPED {test}: {var} is unset (run scripts/setup-python.sh and source .sim/env.sh)"
            );
            None
        }
    }
}
