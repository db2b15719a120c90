//! The crate's error type.

use detector::DetectorError;

/// Everything that can go wrong in the learned models; bad input returns one of these, never a panic.
#[derive(Debug, thiserror::Error)]
pub enum LearnedError {
    /// A model, training or inference parameter is out of its valid range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The value given, formatted.
        value: String,
        /// The valid range or why it was refused.
        reason: &'static str,
    },
    /// A sparse-tensor operation got inconsistent input: coordinates off the tensor stride, shapes that do not
    /// match the coordinates or the kernel, tensors on different strides.
    #[error("{operation}: {reason}")]
    Sparse {
        /// The operation that refused it (e.g. "sparse_conv", "SparseCoords::new").
        operation: &'static str,
        /// What is wrong, with the shapes or strides involved.
        reason: String,
    },
    /// A candle tensor operation failed.
    #[error("{operation}: tensor error: {source}")]
    Tensor {
        /// The operation during which candle failed (e.g. "sparse_conv", "union_add").
        operation: &'static str,
        /// The underlying candle error.
        source: candle_core::Error,
    },
    /// A weights or training-state file is unreadable, or does not fit the model (missing tensor, wrong shape).
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong, naming the tensor or field.
        reason: String,
    },
    /// Reading or writing a weights or config file failed at the operating-system level.
    #[error("{path}: {error}")]
    Io {
        /// The file or folder.
        path: String,
        /// The underlying error (in the message, not chained as a source, so it is printed once).
        error: std::io::Error,
    },
    /// Writing or reading a model config as JSON failed.
    #[error("model config JSON: {source}")]
    Json {
        /// The underlying serde_json error.
        #[from]
        source: serde_json::Error,
    },
    /// The perception stack refused the input cloud (non-finite points, an empty sample, a cloud too large).
    #[error(transparent)]
    Detector(#[from] DetectorError),
}

impl From<interchange::AtomicWriteError> for LearnedError {
    fn from(e: interchange::AtomicWriteError) -> Self {
        Self::Io { path: e.path, error: e.error }
    }
}
