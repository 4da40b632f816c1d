//! Errors of loading a robot description.

use std::path::PathBuf;

/// Why a robot description could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum DescriptionError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Read {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not fit the schema (unknown or
    /// missing key, wrong type); the message carries line and column.
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message, with position and key.
        message: String,
    },
    /// A value breaks a rule.
    #[error("{file}: {key}: {rule}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// Key path, e.g. `legs[2].u2_m`.
        key: String,
        /// The rule that was broken.
        rule: String,
    },
}

impl DescriptionError {
    /// The key path of an [`DescriptionError::Invalid`] error.
    pub fn key(&self) -> Option<&str> {
        match self {
            DescriptionError::Invalid { key, .. } => Some(key),
            _ => None,
        }
    }
}
