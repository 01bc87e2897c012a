//! `ipl`: command-line tools for inverse preference learning (the program lives in
//! `ipl::experiment::command`, so a crate that registers its own backends builds the same
//! program with one line). HDF5 formats (D4RL, robomimic, Minari) need the `hdf5` feature:
//! `cargo build --features hdf5 --bin ipl`.

fn main() -> std::process::ExitCode {
    ipl::experiment::command::main()
}
