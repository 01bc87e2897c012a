//! Rust errors as the exceptions of `ipl.errors` (python/ipl/errors.py): each
//! [`IplError`] variant has its class, and an `anyhow` chain takes the class of the first ipl
//! or I/O error inside it. The message is the whole chain, as `ipl train` prints it.

use ipl_core::IplError;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The exception classes of `ipl.errors`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Config,
    Data,
    File,
    MissingFile,
    Checkpoint,
    Diverged,
    Unsupported,
    Simulator,
    Backend,
}

impl Kind {
    fn class_name(self) -> &'static str {
        match self {
            Kind::Config => "ConfigError",
            Kind::Data => "DataError",
            Kind::File => "FileError",
            Kind::MissingFile => "MissingFileError",
            Kind::Checkpoint => "CheckpointError",
            Kind::Diverged => "DivergedError",
            Kind::Unsupported => "UnsupportedError",
            Kind::Simulator => "SimulatorError",
            Kind::Backend => "BackendError",
        }
    }

    /// The class of an ipl error.
    fn of(e: &IplError) -> Kind {
        match e {
            IplError::InvalidConfig { .. } => Kind::Config,
            IplError::Shape { .. } | IplError::InvalidValue { .. } | IplError::Format { .. } => {
                Kind::Data
            }
            IplError::Io { source, .. } => Kind::of_io(source),
            IplError::Checkpoint { .. } => Kind::Checkpoint,
            IplError::Diverged { .. } => Kind::Diverged,
            IplError::Unsupported { .. } => Kind::Unsupported,
            IplError::Simulator { .. } => Kind::Simulator,
            IplError::Backend(_) => Kind::Backend,
        }
    }

    fn of_io(e: &std::io::Error) -> Kind {
        match e.kind() {
            std::io::ErrorKind::NotFound => Kind::MissingFile,
            _ => Kind::File,
        }
    }
}

/// The exception `kind` with `message`.
pub fn raise(kind: Kind, message: impl Into<String>) -> PyErr {
    let message = message.into();
    Python::attach(|py| {
        let class = py
            .import("ipl.errors")
            .and_then(|m| m.getattr(kind.class_name()));
        match class.and_then(|c| c.call1((message.clone(),))) {
            Ok(exc) => PyErr::from_value(exc),
            // the extension imported on its own, without the package around it
            Err(_) => PyValueError::new_err(message),
        }
    })
}

/// An ipl error as its exception.
pub fn ipl_err(e: IplError) -> PyErr {
    raise(Kind::of(&e), e.to_string())
}

/// An error chain as the exception of the first ipl or I/O error in it, else `default`.
pub fn chain_err(e: anyhow::Error, default: Kind) -> PyErr {
    let kind = e
        .chain()
        .find_map(|c| {
            c.downcast_ref::<IplError>()
                .map(Kind::of)
                .or_else(|| c.downcast_ref::<std::io::Error>().map(Kind::of_io))
        })
        .unwrap_or(default);
    raise(kind, format!("{e:#}"))
}

/// `?` on ipl results inside `#[pymethods]`.
pub trait OrRaise<T> {
    /// The error as its exception.
    fn or_raise(self) -> PyResult<T>;
}

impl<T> OrRaise<T> for ipl_core::Result<T> {
    fn or_raise(self) -> PyResult<T> {
        self.map_err(ipl_err)
    }
}
