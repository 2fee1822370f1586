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

/// Which arm a site drives (`[arm] driver`, `--driver`): the one type both
/// programs, their configuration files and the demo name a driver by. The
/// loop talks to it through `teleop_core::arm_io::ArmIo` (a Cartesian
/// device through `HapticDevice`) and does not know which. Each site refuses
/// the drivers it has no use for, naming them ([`ArmDriver::check_for`]).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum ArmDriver {
    /// The simulated arm of `teleop-sim` (at the operator site with the
    /// simulated operator's hand on it).
    #[default]
    Sim,
    /// The slave in MuJoCo (remote site; a build with the `mujoco` feature).
    Mujoco,
    /// A Cartesian haptic device run by its own ROS 2 driver (operator
    /// site: `device/pose`, `twist`, `enable` in, `device/wrench_command` out).
    #[value(name = "haptic-ros2")]
    HapticRos2,
    /// A Franka FR3 over the Franka Control Interface (remote site: torque
    /// control at the robot's 1 kHz, `[arm] robot` its address).
    Franka,
}

/// Which site a driver is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// The operator site's master.
    Master,
    /// The remote site's slave.
    Slave,
}

impl ArmDriver {
    /// Its name in the configuration file (`[arm] driver = "…"`).
    pub fn name(self) -> &'static str {
        match self {
            ArmDriver::Sim => "sim",
            ArmDriver::Mujoco => "mujoco",
            ArmDriver::HapticRos2 => "haptic_ros2",
            ArmDriver::Franka => "franka",
        }
    }

    /// Its name on the command line (`--driver …`).
    pub fn cli_name(self) -> &'static str {
        match self {
            ArmDriver::Sim => "sim",
            ArmDriver::Mujoco => "mujoco",
            ArmDriver::HapticRos2 => "haptic-ros2",
            ArmDriver::Franka => "franka",
        }
    }

    /// Whether a site in `role` can drive it; the error says which can.
    pub fn check_for(self, role: Role) -> Result<(), teleop_core::Invalid> {
        match (role, self) {
            (_, ArmDriver::Sim)
            | (Role::Slave, ArmDriver::Mujoco | ArmDriver::Franka)
            | (Role::Master, ArmDriver::HapticRos2) => Ok(()),
            (Role::Master, d) => Err(teleop_core::Invalid::new(
                "arm.driver",
                format!("\"{}\"", d.name()),
                "a slave's (the remote site's); the master is `sim` or `haptic_ros2`",
            )),
            (Role::Slave, d) => Err(teleop_core::Invalid::new(
                "arm.driver",
                format!("\"{}\"", d.name()),
                "a master's (the operator site's); the slave is `sim`, `mujoco` or `franka`",
            )),
        }
    }
}

/// `[arm]`: the driver, and what is otherwise chosen from the arm's URDF.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmSection {
    /// The arm's driver: sim; mujoco (the remote site's slave in MuJoCo);
    /// franka (the remote site's slave, an FR3 over FCI); haptic_ros2 (the
    /// operator site's master, a Cartesian device) [sim].
    pub driver: ArmDriver,
    /// The robot's address, `HOST[:PORT]`, for `driver = "franka"` (the FCI
    /// command port; 1337 without one) [none: `--robot` gives it].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// `driver = "franka"`: after a reflex (a limit, a collision, a torque
    /// discontinuity, lost packets) run the robot's automatic error recovery
    /// and go on in hold, once per second at most [false: the run ends].
    pub error_recovery: bool,
    /// `driver = "franka"`: the robot's collision thresholds, set at start:
    /// joint torques (N·m, 7) and the Cartesian wrench (N, N·m; 6) above
    /// which it stops with a reflex, the same as lower and upper bounds
    /// [libfranka's examples: 20, 20, 18, 18, 16, 14, 12 N·m and 20, 20,
    /// 20, 25, 25, 25].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collision_torque: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collision_wrench: Option<Vec<f64>>,
    /// Start configuration, one entry per joint (rad or m) [empty: chosen
    /// from the arm, well-conditioned and inside its limits with margin].
    pub start: Vec<f64>,
    /// Link of the wrist force/torque sensor (remote site) [a link named
    /// `*ft_sensor*` on the chain, else the tip].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor_frame: Option<String>,
}
