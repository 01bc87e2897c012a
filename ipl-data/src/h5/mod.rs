//! Native HDF5 formats (feature `hdf5`, against the system HDF5 library): D4RL, robomimic and
//! Minari. No Python at run time; every reader checks the content before returning it.

pub mod d4rl;
pub mod minari;
pub mod robomimic;
pub(crate) mod util;
