//! A number that may be NaN in a summary: JSON writes NaN as `null`, and
//! this reads `null` back as NaN (`#[serde(deserialize_with = "…")]`).

use serde::Deserialize;

/// Reads a number, `null` as NaN.
pub fn or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Option::<f64>::deserialize(d).map(|v| v.unwrap_or(f64::NAN))
}
