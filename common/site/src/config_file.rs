//! Loading TOML configuration files: one error type for every site, naming
//! the file, the field and the allowed range.

use std::path::Path;

/// A configuration error: file, field and what is allowed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error(transparent)]
    Read(#[from] crate::shipped::ShippedError),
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

/// Reads a configuration file, from the working folder, the repository or
/// the shipped copies ([`crate::shipped::read`]), or an error naming it.
pub fn read(path: &Path) -> Result<crate::shipped::Source, ConfigError> {
    Ok(crate::shipped::read(path)?)
}

/// Which arm a site drives (`[arm] driver`): the loop talks to it through
/// `teleop_core::arm_io::ArmIo` and does not know which.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmDriver {
    /// The simulated arm of `teleop-sim` (at the operator site with the
    /// simulated operator's hand on it).
    #[default]
    Sim,
    /// The slave in MuJoCo (remote site; a build with the `mujoco` feature).
    Mujoco,
}

/// `[arm]`: the driver, and what is otherwise chosen from the arm's URDF.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmSection {
    /// The arm's driver: sim, or mujoco (the remote site's slave in MuJoCo) [sim].
    pub driver: ArmDriver,
    /// Start configuration, one entry per joint (rad or m) [empty: chosen
    /// from the arm, well-conditioned and inside its limits with margin].
    pub start: Vec<f64>,
    /// Link of the wrist force/torque sensor (remote site) [a link named
    /// `*ft_sensor*` on the chain, else the tip].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_frame: Option<String>,
}
