//! The crate's error type.

/// Everything that can go wrong in the perception stack; bad input returns one of these, never a panic.
#[derive(Debug, thiserror::Error)]
pub enum DetectorError {
    /// An image buffer does not have the size its lens says.
    #[error("{image} has {found} values, expected {expected} ({width}x{height}x{channels})")]
    ImageSizeMismatch {
        /// Which image (e.g. "depth_mm", "color_rgb").
        image: &'static str,
        /// Values expected: width × height × channels.
        expected: usize,
        /// Values found in the buffer.
        found: usize,
        /// Image width in pixels, from the lens.
        width: u32,
        /// Image height in pixels, from the lens.
        height: u32,
        /// Values per pixel.
        channels: usize,
    },
    /// A lens has an unusable parameter (zero size, non-positive focal length, non-finite value, ...).
    #[error("invalid {lens}: {reason}")]
    InvalidLens {
        /// Which lens (e.g. "depth_lens", "color_lens").
        lens: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A transform holds a non-finite value.
    #[error("transform {name} is not finite")]
    NonFiniteTransform {
        /// The transform's `a_from_b` name.
        name: &'static str,
    },
    /// A parameter is out of its valid range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// The value given, formatted.
        value: String,
        /// The valid range or why it was refused.
        reason: &'static str,
    },
    /// A point cloud's positions and colours differ in length.
    #[error("point cloud has {positions} positions but {colors} colours")]
    CloudLengthMismatch {
        /// Number of positions.
        positions: usize,
        /// Number of colours.
        colors: usize,
    },
    /// A point cloud holds a NaN or infinite coordinate.
    #[error("point {index} of the cloud is not finite")]
    NonFinitePoint {
        /// Index of the first offending point.
        index: usize,
    },
    /// A point cloud is too large for the operation (index overflow).
    #[error("{operation}: cloud too large ({reason})")]
    CloudTooLarge {
        /// The operation that refused it.
        operation: &'static str,
        /// Why.
        reason: String,
    },
    /// A point cloud's optional per-point array (normals, labels, instances) differs in length from its positions.
    #[error("point cloud has {positions} positions but {found} {attribute}")]
    AttributeLengthMismatch {
        /// Which array: "normals", "labels" or "instances".
        attribute: &'static str,
        /// Number of positions.
        positions: usize,
        /// Length of the array.
        found: usize,
    },
    /// A PLY file is not a PLY, is malformed, or uses something this reader does not support.
    #[error("PLY {path}: {reason}")]
    Ply {
        /// The file (or the origin name given to the reader).
        path: String,
        /// What is wrong, naming the element, property or header line.
        reason: String,
    },
    /// A PLY file ends before the data its header announces.
    #[error("PLY {path}: truncated {element} data: expected {expected} {unit}, found {found}")]
    PlyTruncated {
        /// The file (or the origin name given to the reader).
        path: String,
        /// The element being read (e.g. "vertex", "face").
        element: String,
        /// Bytes (binary) or values (ASCII) the header implies.
        expected: usize,
        /// Bytes or values actually present.
        found: usize,
        /// "bytes" or "values".
        unit: &'static str,
    },
    /// Reading or writing a file failed at the operating-system level.
    #[error("{path}: {error}")]
    Io {
        /// The file or folder.
        path: String,
        /// The underlying error (in the message, not chained as a source, so it is printed once).
        error: std::io::Error,
    },
    /// An image file cannot be decoded or has the wrong size or pixel type.
    #[error("image {path}: {reason}")]
    Image {
        /// The image file.
        path: String,
        /// What is wrong (decoder message, or expected vs found size/type).
        reason: String,
    },
    /// A calibration or pose JSON file is unreadable or has a missing or invalid field.
    #[error("{path}: field {field}: {reason}")]
    CalibrationFile {
        /// The JSON file.
        path: String,
        /// The field, as a dotted path (e.g. "depth_camera.fx_px"); "(document)" for the whole file.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The pipeline was given no capture.
    #[error("no capture frames given")]
    NoFrames,
    /// An input that must hold points is empty.
    #[error("{operation}: {input} is empty")]
    EmptyCloud {
        /// The operation that refused it (e.g. "registration_icp").
        operation: &'static str,
        /// Which input (e.g. "source", "target").
        input: &'static str,
    },
    /// One of several inputs holds a NaN or infinite value.
    #[error("{operation}: {input}[{index}] is not finite")]
    NonFiniteInput {
        /// The operation that refused it (e.g. "registration_icp").
        operation: &'static str,
        /// Which input (e.g. "source", "target", "target_normals").
        input: &'static str,
        /// Index of the first offending element.
        index: usize,
    },
    /// Reading or writing detections as JSON failed.
    #[error("detections JSON: {source}")]
    Json {
        /// The underlying serde_json error.
        #[from]
        source: serde_json::Error,
    },
}

impl From<interchange::AtomicWriteError> for DetectorError {
    fn from(e: interchange::AtomicWriteError) -> Self {
        Self::Io { path: e.path, error: e.error }
    }
}

/// Checks `lens` ([`interchange::RationalLens::validate`]); `name` names it in the error.
pub(crate) fn check_lens(lens: &interchange::RationalLens, name: &'static str) -> Result<(), DetectorError> {
    lens.validate().map_err(|reason| DetectorError::InvalidLens { lens: name, reason })
}
