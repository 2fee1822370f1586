//! The simulation's one error shape: a setting outside what is allowed.

/// A simulated part that cannot be built as configured: the field, its
/// value and what is allowed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field} = {value}: {allowed}")]
pub struct SimError {
    pub field: String,
    pub value: String,
    pub allowed: String,
}

impl SimError {
    pub fn new(field: impl Into<String>, value: impl std::fmt::Display, allowed: &str) -> Self {
        Self {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}
