//! Finding and starting ONNX Runtime.
//!
//! `ort` is built with `load-dynamic`: the library is loaded at run time with `ort::init_from`.
//! Where it comes from, first match wins:
//!
//! 1. `ORT_DYLIB_PATH`, a path to `libonnxruntime.so*`;
//! 2. `target/onnxruntime/onnxruntime/capi/libonnxruntime.so.1.31.1`, which
//!    `scripts/setup-onnxruntime` installs from the PyPI wheel, looked up above the running
//!    executable and above the current directory (so tests, benches and `hymes` find it).
//!
//! One ONNX Runtime environment serves the whole process; it is created on first use.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The ONNX Runtime version the project installs (ort 2.0.0-rc.15 targets 1.31).
pub const ORT_VERSION: &str = "1.31.1";
/// Where `scripts/setup-onnxruntime` puts the library, relative to the workspace root.
pub const SETUP_RELATIVE_PATH: &str =
    "target/onnxruntime/onnxruntime/capi/libonnxruntime.so.1.31.1";

/// Why ONNX Runtime is not available.
#[derive(Debug, Clone, thiserror::Error)]
pub enum RuntimeError {
    #[error(
        "ONNX Runtime {ORT_VERSION} not found (looked in: {}); run scripts/setup-onnxruntime \
         from the hymes workspace, or set ORT_DYLIB_PATH to libonnxruntime",
        .searched.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    NotFound { searched: Vec<PathBuf> },
    #[error("ORT_DYLIB_PATH points at {0}, which does not exist")]
    EnvPathMissing(PathBuf),
    #[error("cannot load ONNX Runtime from {path}: {message}")]
    Load { path: PathBuf, message: String },
    #[error("cannot create the ONNX Runtime environment: {0}")]
    Environment(String),
}

/// The library `ort` should load, following the order in the module docs.
pub fn locate_library() -> Result<PathBuf, RuntimeError> {
    if let Some(env) = std::env::var_os("ORT_DYLIB_PATH") {
        let path = PathBuf::from(env);
        return if path.is_file() {
            Ok(path)
        } else {
            Err(RuntimeError::EnvPathMissing(path))
        };
    }
    let mut searched = Vec::new();
    let starts = [
        std::env::current_exe()
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf)),
        std::env::current_dir().ok(),
    ];
    for start in starts.into_iter().flatten() {
        for dir in start.ancestors() {
            let candidate = dir.join(SETUP_RELATIVE_PATH);
            if candidate.is_file() {
                return Ok(candidate);
            }
            if !searched.contains(&candidate) {
                searched.push(candidate);
            }
        }
    }
    Err(RuntimeError::NotFound { searched })
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, RuntimeError>> = OnceLock::new();

/// The process's ONNX Runtime environment, loading the library on first use.
pub fn environment() -> Result<&'static ort::environment::Environment, RuntimeError> {
    ENVIRONMENT.get_or_init(init).as_ref().map_err(Clone::clone)
}

fn init() -> Result<ort::environment::Environment, RuntimeError> {
    let path = locate_library()?;
    let builder = ort::init_from(&path).map_err(|e| RuntimeError::Load {
        path: path.clone(),
        message: e.to_string(),
    })?;
    builder
        .with_name("hymes")
        .build()
        .map_err(|e| RuntimeError::Environment(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_library_says_how_to_get_it() {
        let err = RuntimeError::NotFound {
            searched: vec![PathBuf::from("a").join(SETUP_RELATIVE_PATH)],
        };
        let text = err.to_string();
        assert!(
            text.contains("scripts/setup-onnxruntime") && text.contains("ORT_DYLIB_PATH"),
            "{text}"
        );
        assert!(text.contains(ORT_VERSION), "{text}");
    }

    #[test]
    fn the_setup_location_is_found_from_this_test_binary() {
        // The test binary lives under <workspace>/target; scripts/setup-onnxruntime installs
        // into <workspace>/target/onnxruntime (scripts/test runs it first).
        if std::env::var_os("ORT_DYLIB_PATH").is_none() {
            let path = locate_library().unwrap_or_else(|e| panic!("{e}"));
            assert!(path.ends_with(SETUP_RELATIVE_PATH), "{}", path.display());
        }
    }
}
