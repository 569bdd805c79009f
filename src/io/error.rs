//! The one error type of mesh and map I/O: it always names the file, and where it can,
//! the line (text formats) or the byte offset (binary formats) and what was expected there.

use std::path::PathBuf;
use thiserror::Error;

/// Where in a file a problem was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    Line(usize),
    Byte(u64),
    Whole,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::Line(l) => write!(f, "line {l}"),
            Location::Byte(b) => write!(f, "byte {b}"),
            Location::Whole => write!(f, "file"),
        }
    }
}

#[derive(Debug, Error)]
pub enum IoError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}, {at}: {message}")]
    Parse {
        path: PathBuf,
        at: Location,
        message: String,
    },
    #[error("{path}: not a valid mesh: {source}")]
    Mesh {
        path: PathBuf,
        #[source]
        source: cycomatch_stages::MeshError,
    },
    #[error("{path}: unsupported mesh format {extension:?} (expected .off, .obj or .ply)")]
    UnknownFormat { path: PathBuf, extension: String },
}

impl IoError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        IoError::Io {
            path: path.into(),
            source,
        }
    }

    pub fn parse(path: impl Into<PathBuf>, at: Location, message: impl Into<String>) -> Self {
        IoError::Parse {
            path: path.into(),
            at,
            message: message.into(),
        }
    }
}

/// A parse failure before the file name is attached (the parsers work on bytes).
#[derive(Debug, Clone, PartialEq)]
pub struct ParseError {
    pub at: Location,
    pub message: String,
}

impl ParseError {
    pub fn line(line: usize, message: impl Into<String>) -> Self {
        ParseError {
            at: Location::Line(line),
            message: message.into(),
        }
    }

    pub fn byte(offset: u64, message: impl Into<String>) -> Self {
        ParseError {
            at: Location::Byte(offset),
            message: message.into(),
        }
    }

    pub fn whole(message: impl Into<String>) -> Self {
        ParseError {
            at: Location::Whole,
            message: message.into(),
        }
    }

    pub fn in_file(self, path: impl Into<PathBuf>) -> IoError {
        IoError::parse(path, self.at, self.message)
    }
}
