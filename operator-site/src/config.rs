//! Configuration of the operator site (`config/operator.toml`), parsed once
//! into validated types; every field states its unit and default.

use std::path::Path;

use serde::{Deserialize, Serialize};
use teleop_core::Invalid;
pub use teleop_link::passivity::PassivitySettings;

/// `[master]`: the probe-method master controller (report §3.2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MasterGains {
    /// α of eq. 3.15. When set (> 0), K_pm = α s² K_ps and K_vm = α s² K_vs are
    /// taken from the slave's gains (see `check_coupling`) [0.004].
    /// In contact at steady state the operator feels (σ + α s) F_s: the
    /// reflected wrench plus the coupling spring stretched by the slave's
    /// deflection F_s/K. A small α keeps that within a few per cent of σ F_s.
    /// It also keeps the master's rotational coupling damping K_vm = α K_vs
    /// small against the handle's tiny rotational inertia: with α = 0.012 the
    /// sampled loop chattered at the Nyquist rate (measured), at 0.004 it does not.
    pub alpha: f64,
    /// K_pm (N/m ×3, N·m/rad ×3), used when `alpha` = 0 [30 ×3, 0.9 ×3].
    pub stiffness: [f64; 6],
    /// K_vm (N·s/m ×3, N·m·s/rad ×3), used when `alpha` = 0 [3.3 ×3, 0.23 ×3].
    pub damping: [f64; 6],
    /// Damping while the clutch is open or the slave is silent (N·s/m ×3, N·m·s/rad ×3) [3 ×3, 0.05 ×3].
    pub free_damping: [f64; 6],
    /// Light damping of the handle's own velocity, always on (N·s/m ×3, N·m·s/rad ×3) [1.5 ×3, 0.02 ×3].
    /// The coupling damps only ẋ_s − ẋ_m; without this term a master and
    /// slave released while moving coast on together (the report's eq. 3.11
    /// damps ẋ_m itself). It only adds −ẋ_mᵀ D ẋ_m to L̇.
    pub handle_damping: [f64; 6],
    /// Largest force at the handle (N) [10].
    pub force_limit: f64,
    /// Largest force or moment per axis (N ×3, N·m ×3) [8 ×3, 0.8 ×3].
    pub axis_limit: [f64; 6],
    /// Time over which the reflected force ramps to zero when the slave falls silent (s) [0.2].
    pub reflection_ramp: f64,
    /// Fraction of the URDF's joint friction the master cancels, in [0, 1]
    /// [1]: a master with geared joints then moves under the operator's hand.
    pub friction_compensation: f64,
    /// A master whose driver reports no dead-man switch is never enabled
    /// (the slave holds) [true]; false says it has none on purpose.
    pub require_deadman: bool,
}

impl Default for MasterGains {
    fn default() -> Self {
        Self {
            alpha: 0.004,
            stiffness: [30.0, 30.0, 30.0, 0.9, 0.9, 0.9],
            damping: [3.3, 3.3, 3.3, 0.23, 0.23, 0.23],
            free_damping: [3.0, 3.0, 3.0, 0.05, 0.05, 0.05],
            handle_damping: [1.5, 1.5, 1.5, 0.02, 0.02, 0.02],
            force_limit: 10.0,
            axis_limit: [8.0, 8.0, 8.0, 0.8, 0.8, 0.8],
            reflection_ramp: 0.2,
            friction_compensation: 1.0,
            require_deadman: true,
        }
    }
}

/// `[mapping]`: task = s R_map · master + offset (positions), and force scale σ.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MappingConfig {
    /// R_map as roll, pitch, yaw (rad): the master base axes in the task frame [0, 0, 0].
    pub rotation_rpy: [f64; 3],
    /// Position scale s (task metres per master metre), > 0 [the slave's
    /// reach over the master's, from the remote site's session-start
    /// answer; 1.5 when the slave's reach is not known].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_scale: Option<f64>,
    /// Force scale σ of eq. 3.1 (master newtons per slave newton), > 0 [0.5].
    pub force_scale: f64,
}

/// s when neither the configuration nor the slave says it.
pub const FALLBACK_POSITION_SCALE: f64 = 1.5;

impl MappingConfig {
    /// s in use: the configuration's or the one resolved at session start.
    pub fn scale(&self) -> f64 {
        self.position_scale.unwrap_or(FALLBACK_POSITION_SCALE)
    }
}

impl Default for MappingConfig {
    fn default() -> Self {
        Self {
            rotation_rpy: [0.0, 0.0, 0.0],
            position_scale: None,
            force_scale: 0.5,
        }
    }
}

/// `[boundary]`: a soft sphere the slave target must stay in (task frame).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoundaryConfig {
    /// Centre (m, task frame) [the slave's shoulder, from its session-start
    /// answer; 0, 0, 0.333 when not known].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub center: Option<[f64; 3]>,
    /// Radius (m) [0.75 × the slave's reach; 0.78 when not known].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// Stiffness of the virtual wall felt at the handle (N/m of master motion) [300].
    pub stiffness: f64,
}

/// The boundary radius over the slave's reach (slave7: 0.78 m of 1.05 m).
pub const BOUNDARY_REACH_FRACTION: f64 = 0.75;

impl BoundaryConfig {
    /// The centre in use.
    pub fn center(&self) -> [f64; 3] {
        self.center.unwrap_or([0.0, 0.0, 0.333])
    }
    /// The radius in use.
    pub fn radius(&self) -> f64 {
        self.radius.unwrap_or(0.78)
    }
}

impl Default for BoundaryConfig {
    fn default() -> Self {
        Self {
            center: None,
            radius: None,
            stiffness: 300.0,
        }
    }
}

/// The whole operator-site configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorConfig {
    /// The master arm's driver.
    pub arm: ArmSection,
    pub master: MasterGains,
    pub mapping: MappingConfig,
    pub boundary: BoundaryConfig,
    /// Control period (s) [0.001].
    pub period: Period,
    /// Scenario the simulated operator runs (a file under config/scenarios/) [none: a hand at rest].
    pub scenario: Option<String>,
    /// The master port of the passivity layer (see teleop_link::passivity).
    pub passivity: PassivitySettings,
    /// TLS, login and access control of the link (see teleop_link::security).
    pub security: teleop_link::security::SecuritySettings,
    /// Adaptive impedance (report §3.3; see [`crate::master::adaptive`]) [off].
    pub adaptive: crate::master::adaptive::AdaptiveConfig,
    /// ROS 2 topics from this site (see teleop_site::ros2) [off].
    pub ros2: teleop_site::ros2::Ros2Settings,
    /// A Cartesian haptic device as the master (`--device ros2`).
    pub device: DeviceConfig,
}

/// `[device]`: a Cartesian haptic device as the master (`operator-site run
/// --device ros2`; defaults of a 3D Systems Touch: 3.3 N, no moments, a
/// workspace of 160 × 120 × 70 mm).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeviceConfig {
    /// The device's topics under the `[ros2]` namespace: `<topics>/pose`,
    /// `<topics>/twist`, `<topics>/enable` in, `<topics>/wrench_command` out ["device"].
    pub topics: String,
    /// The watchdog: a device whose pose or twist is older than this (s) is
    /// silent, and the slave is disengaged until it speaks again [0.05].
    pub timeout: f64,
    /// Largest force the device is sent (N) [3.3].
    pub force_limit: f64,
    /// Largest moment the device is sent (N·m); 0 for a device that renders
    /// force only, which is then sent none [0].
    pub torque_limit: f64,
    /// The handle's workspace, a sphere in the device's base frame: centre
    /// (m) [0, 0, 0] and radius (m) [0.08]. The position scale is the
    /// slave's reach over this radius; a pose more than 1 cm outside it is
    /// refused (a wrong frame or a broken driver) and counts as silence.
    pub workspace_center: [f64; 3],
    pub workspace_radius: f64,
    /// The handle's apparent mass (kg) [0.05] and rotational inertia (kg·m²)
    /// [1e-4]: α is lowered until the coupling's gains fit them (as the
    /// arm's apparent inertia bounds an arm master's).
    pub mass: f64,
    pub rotational_inertia: f64,
    /// How often the wrench is sent (Hz), at most the control rate [1000].
    pub rate_hz: f64,
    /// What `<topics>/enable` is ["heartbeat"]: `heartbeat`, it must have
    /// said `true` within `enable_timeout`; `latched`, it holds the last
    /// value said (a driver that publishes it transient local, on change),
    /// while the pose and twist streams are live (`timeout`) and from the
    /// driver whose poses are taken (see docs/ROS2.md).
    pub enable: EnableMode,
    /// The heartbeat's window: `<topics>/enable` must have said `true`
    /// within this (s), else the device counts as released [0.2]. A driver
    /// republishes it at 20 Hz or more.
    pub enable_timeout: f64,
    /// Stamps (`header.stamp`, system time) further than this from this
    /// machine's clock are refused (s): a driver on another machine needs
    /// its clock within this of ours (NTP) [1].
    pub max_clock_offset: f64,
    /// The handle's fastest motion (m/s) [2]: a pose further from the last
    /// than this allows over the time between their stamps is a glitch,
    /// refused; the device counts as silent and the map is re-indexed when
    /// it speaks steadily again.
    pub max_speed: f64,
    /// The frame the device's poses and twists must be in (`header.frame_id`)
    /// [the first heard is kept; a different one is refused]. At most 64 bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<String>,
    /// A publisher other than the one a topic is bound to (the attachment's
    /// gid) takes it over only after the bound one was silent this long (s)
    /// [1]; until then its messages are refused and counted.
    pub rebind_after: f64,
    /// The identity (certificate common name or user name) the device's
    /// driver connects with, under access control (`--peer-identity`): the
    /// only one allowed to publish the device's topics [none: with access
    /// control on, a device is refused at start].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub identity: Option<String>,
}

/// `[device] enable`: how the dead-man topic is read.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EnableMode {
    /// `true` must be repeated within `enable_timeout`.
    #[default]
    Heartbeat,
    /// The last value holds (a transient-local topic, said on change).
    Latched,
}

/// Longest `header.frame_id` a device may send (bytes).
pub const MAX_FRAME_ID: usize = 64;

impl Default for DeviceConfig {
    fn default() -> Self {
        Self {
            topics: "device".into(),
            timeout: 0.05,
            force_limit: 3.3,
            torque_limit: 0.0,
            workspace_center: [0.0; 3],
            workspace_radius: 0.08,
            mass: 0.05,
            rotational_inertia: 1e-4,
            rate_hz: 1000.0,
            enable: EnableMode::Heartbeat,
            enable_timeout: 0.2,
            max_clock_offset: 1.0,
            max_speed: 2.0,
            frame: None,
            rebind_after: 1.0,
            identity: None,
        }
    }
}

/// How far outside its workspace a device's pose may be (m) before it is refused.
pub const WORKSPACE_MARGIN: f64 = 0.01;

impl DeviceConfig {
    /// Limits `w` to what the device may be sent: the force's norm to
    /// `force_limit`, the moment's to `torque_limit` (none at all when 0:
    /// not counted as clipping); a non-finite wrench becomes zero. True
    /// when it clipped.
    pub fn limit(&self, w: &mut teleop_core::Wrench) -> bool {
        if !(w.force.iter().chain(w.torque.iter()).all(|x| x.is_finite())) {
            *w = teleop_core::Wrench::default();
            return true;
        }
        let mut clipped = false;
        let n = w.force.norm();
        if n > self.force_limit {
            w.force *= self.force_limit / n;
            clipped = true;
        }
        let n = w.torque.norm();
        if self.torque_limit == 0.0 {
            w.torque = nalgebra::Vector3::zeros();
        } else if n > self.torque_limit {
            w.torque *= self.torque_limit / n;
            clipped = true;
        }
        clipped
    }

    /// Whether a handle position (device base frame, m) is one to trust.
    pub fn holds(&self, p: &nalgebra::Vector3<f64>) -> bool {
        p.iter().all(|x| x.is_finite())
            && (p - nalgebra::Vector3::from(self.workspace_center)).norm()
                <= self.workspace_radius + WORKSPACE_MARGIN
    }

    fn validate(&self, period: f64) -> Result<(), Invalid> {
        let positive = |f: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Invalid::new(
                    format!("device.{f}"),
                    v,
                    "must be finite and > 0",
                ))
            }
        };
        positive("timeout", self.timeout)?;
        positive("enable_timeout", self.enable_timeout)?;
        positive("max_clock_offset", self.max_clock_offset)?;
        positive("max_speed", self.max_speed)?;
        positive("rebind_after", self.rebind_after)?;
        if let Some(f) = &self.frame {
            if f.is_empty() || f.len() > MAX_FRAME_ID {
                return Err(Invalid::new(
                    "device.frame",
                    f.len() as f64,
                    format!("must be 1 to {MAX_FRAME_ID} bytes long"),
                ));
            }
        }
        positive("force_limit", self.force_limit)?;
        positive("workspace_radius", self.workspace_radius)?;
        positive("mass", self.mass)?;
        positive("rotational_inertia", self.rotational_inertia)?;
        if !(self.torque_limit.is_finite() && self.torque_limit >= 0.0) {
            return Err(Invalid::new(
                "device.torque_limit",
                self.torque_limit,
                "must be finite and ≥ 0 (0: the device renders no moment)",
            ));
        }
        for (i, v) in self.workspace_center.iter().enumerate() {
            if !v.is_finite() {
                return Err(Invalid::new(
                    format!("device.workspace_center[{i}]"),
                    *v,
                    "must be finite (m)",
                ));
            }
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1.0 / period + 1e-9)
        {
            return Err(Invalid::new(
                "device.rate_hz",
                self.rate_hz,
                format!("must be in (0, {}] Hz (the control rate)", 1.0 / period),
            ));
        }
        Ok(())
    }
}

/// A control period in seconds (newtype for the default).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Period(pub f64);

impl Default for Period {
    fn default() -> Self {
        Period(0.001)
    }
}

pub use teleop_site::config_file::{ArmDriver, ArmSection, ConfigError};

impl OperatorConfig {
    /// Reads (from the working folder, the repository or the shipped
    /// copies), parses and validates a file; relative paths in `[security]`
    /// are taken from the file's folder.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let file = teleop_site::config_file::read(path)?;
        let mut cfg: OperatorConfig =
            teleop_site::config_file::parse_toml(&file.text, &file.origin)?;
        teleop_link::security::resolve_paths(&mut cfg.security, &file.dir);
        cfg.validate(&file.origin)?;
        Ok(cfg)
    }

    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: OperatorConfig = teleop_site::config_file::parse_toml(text, origin)?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let err = |field: String, value: f64, allowed: &str| ConfigError::Invalid {
            path: origin.to_string(),
            field,
            value: value.to_string(),
            allowed: allowed.to_string(),
        };
        let positive = |field: String, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(field, v, "must be finite and > 0"))
            }
        };
        let m = &self.master;
        if !(m.alpha.is_finite() && m.alpha >= 0.0) {
            return Err(err(
                "master.alpha".into(),
                m.alpha,
                "must be ≥ 0 (0: use master.stiffness and master.damping)",
            ));
        }
        for i in 0..6 {
            positive(format!("master.stiffness[{i}]"), m.stiffness[i])?;
            positive(format!("master.damping[{i}]"), m.damping[i])?;
            positive(format!("master.free_damping[{i}]"), m.free_damping[i])?;
            if !(m.handle_damping[i].is_finite() && m.handle_damping[i] >= 0.0) {
                return Err(err(
                    format!("master.handle_damping[{i}]"),
                    m.handle_damping[i],
                    "must be finite and ≥ 0",
                ));
            }
            positive(format!("master.axis_limit[{i}]"), m.axis_limit[i])?;
        }
        positive("master.force_limit".into(), m.force_limit)?;
        positive("master.reflection_ramp".into(), m.reflection_ramp)?;
        if !(m.friction_compensation.is_finite() && (0.0..=1.0).contains(&m.friction_compensation))
        {
            return Err(err(
                "master.friction_compensation".into(),
                m.friction_compensation,
                "must be in [0, 1]",
            ));
        }
        for (i, v) in self.mapping.rotation_rpy.iter().enumerate() {
            if !v.is_finite() {
                return Err(err(
                    format!("mapping.rotation_rpy[{i}]"),
                    *v,
                    "must be finite (rad)",
                ));
            }
        }
        if let Some(s) = self.mapping.position_scale {
            positive("mapping.position_scale".into(), s)?;
        }
        positive("mapping.force_scale".into(), self.mapping.force_scale)?;
        if let Some(r) = self.boundary.radius {
            positive("boundary.radius".into(), r)?;
        }
        positive("boundary.stiffness".into(), self.boundary.stiffness)?;
        for (i, v) in self.arm.start.iter().enumerate() {
            if !v.is_finite() {
                return Err(err(format!("arm.start[{i}]"), *v, "must be finite"));
            }
        }
        if let Some(f) = &self.arm.sensor_frame {
            return Err(ConfigError::Invalid {
                path: origin.to_string(),
                field: "arm.sensor_frame".into(),
                value: format!("`{f}`"),
                allowed: "the master has no wrist sensor: leave it out".into(),
            });
        }
        for (i, v) in self.boundary.center.iter().flatten().enumerate() {
            if !v.is_finite() {
                return Err(err(
                    format!("boundary.center[{i}]"),
                    *v,
                    "must be finite (m)",
                ));
            }
        }
        let p = self.period.0;
        if !(p.is_finite() && (1e-5..=0.1).contains(&p)) {
            return Err(err("period".into(), p, "must be in [1e-5, 0.1] s"));
        }
        let invalid = |field: String, value: String, allowed: String| ConfigError::Invalid {
            path: origin.to_string(),
            field,
            value,
            allowed,
        };
        self.passivity
            .validate("passivity")
            .map_err(|e| invalid(e.field, e.value, e.allowed))?;
        self.security
            .validate("security")
            .map_err(|e| invalid(e.field, e.value, e.allowed))?;
        self.adaptive
            .validate(self.period.0)
            .map_err(|e| invalid(e.field, e.value, e.allowed))?;
        self.ros2
            .validate("ros2")
            .map_err(|e| invalid(e.field, e.value, e.allowed))?;
        self.device
            .validate(self.period.0)
            .map_err(|e| invalid(e.field, e.value, e.allowed))?;
        if let Err(e) = teleop_link::ros2::validate_name("topic", &self.device.topics) {
            return Err(invalid(
                "device.topics".into(),
                format!("{:?}", self.device.topics),
                format!("a ROS 2 topic name: {e}"),
            ));
        }
        Ok(())
    }
}

pub use crate::master::coupling::{check_coupling, gains_from_alpha, Coupling, CouplingError};
