//! The library's errors. Each names the file, the flag or the thing that is wrong.

use std::path::PathBuf;

/// Why learning could not go on (a candidate's own failures are verdicts, not errors).
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    #[error("{}: cannot {action}: {source}", .path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    #[error("{}: {reason}", .path.display())]
    Manifest { path: PathBuf, reason: String },
    #[error("{flag}: {reason}")]
    Setting { flag: &'static str, reason: String },
    #[error("{}: {reason}", .path.display())]
    State { path: PathBuf, reason: String },
    #[error("evaluation failed: {0}")]
    Evaluation(String),
    #[error("validation failed: {0}")]
    Validate(#[from] hymes_eval::EvalError),
    #[error("cannot pack the artifact: {0}")]
    Artifact(#[from] hymes_artifact::ArtifactError),
    #[error("cannot draw {}: {reason}", .path.display())]
    Chart { path: PathBuf, reason: String },
}

impl LearnError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, action: &'static str, source: std::io::Error) -> Self {
        LearnError::Io {
            path: path.into(),
            action,
            source,
        }
    }
}

/// Read a file, naming it in the error.
pub(crate) fn read_to_string(path: &std::path::Path) -> Result<String, LearnError> {
    std::fs::read_to_string(path).map_err(|e| LearnError::io(path, "read", e))
}

/// Write a file (creating its folder), naming it in the error.
pub(crate) fn write(path: &std::path::Path, bytes: impl AsRef<[u8]>) -> Result<(), LearnError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| LearnError::io(parent, "create", e))?;
    }
    std::fs::write(path, bytes).map_err(|e| LearnError::io(path, "write", e))
}

/// Write a file so that a crash leaves the old one or the new one, never half of either.
pub(crate) fn write_atomic(
    path: &std::path::Path,
    bytes: impl AsRef<[u8]>,
) -> Result<(), LearnError> {
    let tmp = path.with_extension("tmp");
    write(&tmp, bytes)?;
    std::fs::rename(&tmp, path).map_err(|e| LearnError::io(path, "replace", e))
}
