//! Why a report could not be made.

use std::path::PathBuf;

/// Why [`crate::generate`] (or the load-experiment renderer) failed.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The log could not be read at all (missing, not MCAP, nothing decodable).
    #[error(transparent)]
    Read(#[from] octopus_telemetry::ReadError),
    /// The log is readable but holds no control cycle.
    #[error("{file}: the log holds no control cycle to report on")]
    Empty {
        /// The log file.
        file: PathBuf,
    },
    /// An option is out of range.
    #[error("report option {option}: {rule}")]
    InvalidOption {
        /// The option, e.g. `legs`.
        option: &'static str,
        /// The rule broken.
        rule: String,
    },
    /// Writing an output file failed.
    #[error("{path}: cannot write: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A figure could not be drawn or encoded.
    #[error("figure {figure}: cannot render: {reason}")]
    Render {
        /// The figure's file name.
        figure: String,
        /// What went wrong.
        reason: String,
    },
    /// A load-experiment CSV is malformed.
    #[error("{file}: line {line}: {reason}")]
    Csv {
        /// The CSV file.
        file: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// The estimation crate refused to render the load experiment.
    #[error("{file}: {source}")]
    LoadReport {
        /// The CSV file.
        file: PathBuf,
        /// The renderer's error.
        source: octopus_estimation::report::ReportError,
    },
}
