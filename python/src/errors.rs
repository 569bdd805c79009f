//! Library errors as Python exceptions, with the message the command line prints
//! (`cycomatch::error_chain`: file, line, key). The classes live in `cycomatch/_errors.py`, so
//! they can derive from both `CycomatchError` and the built-in a Python caller expects
//! (`FileNotFoundError`, `ValueError`).

use cycomatch::io::IoError;
use cycomatch::pipeline::PipelineError;
use pyo3::prelude::*;

/// Which class of `cycomatch._errors` an error is.
fn class_of(e: &anyhow::Error) -> &'static str {
    for cause in e.chain() {
        if let Some(io) = cause.downcast_ref::<IoError>() {
            return match io {
                IoError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
                    "MissingFileError"
                }
                IoError::Io { .. } => "CycomatchError",
                IoError::Parse { .. } | IoError::UnknownFormat { .. } => "FormatError",
                IoError::Mesh { .. } => "MeshError",
            };
        }
        if let Some(p) = cause.downcast_ref::<PipelineError>() {
            return match p {
                PipelineError::Read { source, .. }
                    if source.kind() == std::io::ErrorKind::NotFound =>
                {
                    "MissingFileError"
                }
                PipelineError::Read { .. } => "CycomatchError",
                PipelineError::Invalid { .. } | PipelineError::Override { .. } => "ConfigError",
            };
        }
        if cause
            .downcast_ref::<cycomatch::stages::MeshError>()
            .is_some()
        {
            return "MeshError";
        }
        if let Some(io) = cause.downcast_ref::<std::io::Error>() {
            if io.kind() == std::io::ErrorKind::NotFound {
                return "MissingFileError";
            }
        }
    }
    "CycomatchError"
}

/// The Python exception for a library error.
pub fn to_py(e: anyhow::Error) -> PyErr {
    let message = cycomatch::error_chain(&e).trim_end().to_string();
    let class = class_of(&e);
    Python::attach(|py| {
        match py
            .import("cycomatch._errors")
            .and_then(|m| m.getattr(class))
            .and_then(|c| c.call1((message.clone(),)))
        {
            Ok(instance) => PyErr::from_value(instance),
            Err(_) => pyo3::exceptions::PyRuntimeError::new_err(message),
        }
    })
}

/// `?` for library results in the bindings.
pub trait OrPy<T> {
    fn or_py(self) -> PyResult<T>;
}

impl<T, E: Into<anyhow::Error>> OrPy<T> for Result<T, E> {
    fn or_py(self) -> PyResult<T> {
        self.map_err(|e| to_py(e.into()))
    }
}
