//! Native HDF5 formats (feature `hdf5`, HDF5 2.2 built from source and linked in): D4RL,
//! robomimic and Minari. No Python at run time; every reader checks the content before
//! returning it.
//!
//! One thing no reader can check first: on some corrupt files HDF5 2.2 itself allocates
//! without bound while it opens a group (fuzz/README.md). The `ipl` program therefore reads in
//! a child process under a memory limit (`ipl::experiment::isolate`); a program that reads
//! untrusted files in-process can limit its own address space the same way.

pub mod d4rl;
pub mod minari;
pub mod robomimic;
pub(crate) mod util;
