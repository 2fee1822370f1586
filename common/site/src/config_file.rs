//! Loading TOML configuration files: one error type for every site, naming
//! the file, the field and the allowed range.

use std::path::Path;

/// A configuration error: file, field and what is allowed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {path:?}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: field `{field}` = {value}: {allowed}")]
    Invalid {
        path: String,
        field: String,
        value: String,
        allowed: String,
    },
}

/// Parses TOML text into `T` (unknown fields are refused by `T`'s serde
/// attributes); `origin` names the text in errors.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    origin: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        path: origin.to_string(),
        message: e.to_string(),
    })
}

/// Reads a file to a string, or an error naming it.
pub fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })
}
