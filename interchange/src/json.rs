//! Reading our JSON files with errors that name the field: one serde type per format, read through
//! `serde_path_to_error`, so a missing, mistyped or unknown field comes back with its dotted path.

use serde::de::DeserializeOwned;

/// A JSON document that does not fit its type: the dotted path of the field at fault (`depth_camera.fx_px`,
/// `color_from_depth_row_major_m[3]`; `(document)` for the whole file) and what is wrong with it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldError {
    /// The field's dotted path, `(document)` for the document itself.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl std::fmt::Display for FieldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "field {}: {}", self.field, self.reason)
    }
}

impl std::error::Error for FieldError {}

/// The path `(document)` names the whole document by.
pub const DOCUMENT: &str = "(document)";

/// Parses `text` as a `T`, naming the field of the first error.
///
/// # Errors
/// [`FieldError`] for text that is not JSON, or JSON that does not fit `T`.
pub fn from_json<T: DeserializeOwned>(text: &str) -> Result<T, FieldError> {
    let mut deserializer = serde_json::Deserializer::from_str(text);
    let value = serde_path_to_error::deserialize(&mut deserializer).map_err(field_error)?;
    deserializer.end().map_err(|e| FieldError { field: DOCUMENT.to_string(), reason: e.to_string() })?;
    Ok(value)
}

/// [`from_json`] of an already parsed value (a part of a larger document).
///
/// # Errors
/// [`FieldError`] for a value that does not fit `T`.
pub fn from_value<T: DeserializeOwned>(value: &serde_json::Value) -> Result<T, FieldError> {
    serde_path_to_error::deserialize(value).map_err(field_error)
}

/// The field error of a serde error at `e.path()` (the root, `.`, is [`DOCUMENT`]).
fn field_error(e: serde_path_to_error::Error<serde_json::Error>) -> FieldError {
    let path = e.path().to_string();
    let field = if path == "." || path.is_empty() { DOCUMENT.to_string() } else { path };
    FieldError { field, reason: e.into_inner().to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        inner: Inner,
        rows: [[f64; 2]; 2],
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        x: u32,
    }

    #[test]
    fn errors_name_the_field() {
        let field = |text: &str| from_json::<Outer>(text).expect_err(text).field;
        assert_eq!(field(r#"{"inner": {"x": -1}, "rows": [[1, 2], [3, 4]]}"#), "inner.x");
        assert_eq!(field(r#"{"inner": {"x": 1}, "rows": [[1, 2], [3, "4"]]}"#), "rows[1][1]");
        assert_eq!(field(r#"7"#), DOCUMENT);
        assert_eq!(field(r#"{"inner": {"x": 1}, "rows": [[1, 2], [3, 4]]} trailing"#), DOCUMENT);
        let unknown = from_json::<Outer>(r#"{"inner": {"x": 1, "y": 2}, "rows": [[1, 2], [3, 4]]}"#).expect_err("y");
        assert!(unknown.to_string().contains("unknown field `y`"), "{unknown}");
        assert!(from_json::<Outer>(r#"{"inner": {"x": 1}, "rows": [[1, 2], [3, 4]]}"#).is_ok());
    }
}
