//! One ONNX graph in an ONNX Runtime session, with its declared inputs checked at load time.

use std::path::{Path, PathBuf};

use ort::session::Session;
use ort::value::{TensorElementType, TensorRef, ValueType};

use super::runtime::{RuntimeError, environment};

/// Why a graph could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("{file}: ONNX Runtime rejected the graph: {message}")]
    Load { file: PathBuf, message: String },
    #[error("{file}: has no {kind} named `{name}` (it has: {available})")]
    MissingName {
        file: PathBuf,
        kind: &'static str,
        name: String,
        available: String,
    },
    #[error("{file}: {kind} `{name}` must be a {expected}, the graph declares {found}")]
    Signature {
        file: PathBuf,
        kind: &'static str,
        name: String,
        /// Element type and shape, e.g. "float32 tensor of shape [-1, 8, 6]".
        expected: String,
        found: String,
    },
    #[error("{file}: running the graph failed: {message}")]
    Run { file: PathBuf, message: String },
    #[error("{file}: output `{name}` has {got} numbers, expected {expected}")]
    OutputSize {
        file: PathBuf,
        name: String,
        got: usize,
        expected: usize,
    },
}

/// A loaded graph: a session plus the file it came from, for messages.
#[derive(Debug)]
pub struct Graph {
    file: PathBuf,
    session: Session,
}

/// A tensor a graph is given or must return: a name, its element type and its shape, -1 for the
/// batch dimension.
#[derive(Debug, Clone)]
pub struct Port<'a> {
    pub name: &'a str,
    pub element: Element,
    pub shape: Vec<i64>,
}

impl<'a> Port<'a> {
    /// A float32 tensor.
    pub fn f32(name: &'a str, shape: Vec<i64>) -> Self {
        Self {
            name,
            element: Element::F32,
            shape,
        }
    }

    /// An int64 tensor (token ids).
    pub fn i64(name: &'a str, shape: Vec<i64>) -> Self {
        Self {
            name,
            element: Element::I64,
            shape,
        }
    }
}

/// The element types a policy's graphs exchange.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Element {
    F32,
    I64,
}

impl Element {
    fn name(self) -> &'static str {
        match self {
            Element::F32 => "float32",
            Element::I64 => "int64",
        }
    }

    fn ort(self) -> TensorElementType {
        match self {
            Element::F32 => TensorElementType::Float32,
            Element::I64 => TensorElementType::Int64,
        }
    }
}

/// One input's numbers for [`Graph::run`].
#[derive(Debug, Clone, Copy)]
pub enum Data<'a> {
    F32(&'a [f32]),
    I64(&'a [i64]),
}

impl Graph {
    /// Loads `file` and checks that `inputs` and `outputs` exist as tensors of their element type
    /// whose static dimensions agree with the given shapes (-1 matches anything).
    pub fn load(
        file: &Path,
        inputs: &[Port<'_>],
        outputs: &[Port<'_>],
    ) -> Result<Self, GraphError> {
        let env = environment()?;
        let load = |e: ort::Error| GraphError::Load {
            file: file.to_path_buf(),
            message: e.to_string(),
        };
        let bytes = std::fs::read(file).map_err(|e| GraphError::Load {
            file: file.to_path_buf(),
            message: e.to_string(),
        })?;
        let session = Session::builder(env)
            .map_err(load)?
            .with_intra_threads(1)
            .map_err(|e| load(e.into()))?
            .commit_from_memory(&bytes)
            .map_err(load)?;
        let graph = Self {
            file: file.to_path_buf(),
            session,
        };
        for port in inputs {
            graph.check("input", port, graph.session.inputs())?;
        }
        for port in outputs {
            graph.check("output", port, graph.session.outputs())?;
        }
        Ok(graph)
    }

    fn check(
        &self,
        kind: &'static str,
        port: &Port<'_>,
        outlets: &[ort::value::Outlet],
    ) -> Result<(), GraphError> {
        let Some(outlet) = outlets.iter().find(|o| o.name() == port.name) else {
            return Err(GraphError::MissingName {
                file: self.file.clone(),
                kind,
                name: port.name.to_string(),
                available: outlets
                    .iter()
                    .map(|o| o.name().to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        };
        let signature = |found: String| GraphError::Signature {
            file: self.file.clone(),
            kind,
            name: port.name.to_string(),
            expected: format!("{} tensor of shape {:?}", port.element.name(), port.shape),
            found,
        };
        match outlet.dtype() {
            ValueType::Tensor { ty, shape, .. } if *ty == port.element.ort() => {
                let ok = shape.len() == port.shape.len()
                    && shape
                        .iter()
                        .zip(&port.shape)
                        .all(|(&got, &want)| got < 0 || want < 0 || got == want);
                if ok {
                    Ok(())
                } else {
                    Err(signature(format!("{:?}", &shape[..])))
                }
            }
            other => Err(signature(format!("{other:?}"))),
        }
    }

    /// Runs the graph on named inputs `(name, shape, data)` and copies its float32 output
    /// `output` (exactly `out.len()` numbers) into `out`.
    pub fn run(
        &mut self,
        inputs: &[(&str, Vec<i64>, Data<'_>)],
        output: &str,
        out: &mut [f32],
    ) -> Result<(), GraphError> {
        let file = self.file.clone();
        let run_err = |e: ort::Error| GraphError::Run {
            file: file.clone(),
            message: e.to_string(),
        };
        let mut values = Vec::with_capacity(inputs.len());
        for (name, shape, data) in inputs {
            let value = match data {
                Data::F32(data) => ort::session::SessionInputValue::from(
                    TensorRef::from_array_view((shape.clone(), *data)).map_err(run_err)?,
                ),
                Data::I64(data) => ort::session::SessionInputValue::from(
                    TensorRef::from_array_view((shape.clone(), *data)).map_err(run_err)?,
                ),
            };
            values.push((std::borrow::Cow::Borrowed(*name), value));
        }
        let outputs = self.session.run(values).map_err(run_err)?;
        let value = outputs.get(output).ok_or_else(|| GraphError::MissingName {
            file: file.clone(),
            kind: "output",
            name: output.to_string(),
            available: String::new(),
        })?;
        let (_, data) = value.try_extract_tensor::<f32>().map_err(run_err)?;
        if data.len() != out.len() {
            return Err(GraphError::OutputSize {
                file,
                name: output.to_string(),
                got: data.len(),
                expected: out.len(),
            });
        }
        out.copy_from_slice(data);
        Ok(())
    }
}
