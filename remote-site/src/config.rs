//! Configuration of the remote site (`config/remote.toml`), parsed once into
//! validated types. Every field states its unit and default; a wrong value is
//! refused with the file, the field and the allowed range.

use std::path::Path;

use serde::{Deserialize, Serialize};
pub use teleop_link::passivity::PassivitySettings;

/// Which slave controller runs (report §4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Report eq. 4.2–4.3.
    PositionPosition,
    /// Report eq. 4.7.
    Hybrid,
    /// Report eq. 4.10.
    Stiffness,
    /// Report eq. 4.14 with errata 3 (the default).
    Impedance,
    /// Reduced-order impedance controller, report eq. 4.17–4.22.
    Roic,
}

impl ControllerKind {
    pub const ALL: [ControllerKind; 5] = [
        ControllerKind::PositionPosition,
        ControllerKind::Hybrid,
        ControllerKind::Stiffness,
        ControllerKind::Impedance,
        ControllerKind::Roic,
    ];
    pub fn name(self) -> &'static str {
        match self {
            ControllerKind::PositionPosition => "position_position",
            ControllerKind::Hybrid => "hybrid",
            ControllerKind::Stiffness => "stiffness",
            ControllerKind::Impedance => "impedance",
            ControllerKind::Roic => "roic",
        }
    }
}

/// Task-space impedance: M_d ë + D ė + K e = F_s (impedance and ROIC).
/// Gains left out are derived from the arm at its start configuration
/// ([`crate::arm_setup`]): M_d from the apparent inertia Λ, K for the
/// shipped slave's bandwidth within the torque limits, D for ζ = 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImpedanceGains {
    /// K, translation then rotation (N/m ×3, N·m/rad ×3) [derived; 1000 ×3, 30 ×3 for slave7].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<[f64; 6]>,
    /// D (N·s/m ×3, N·m·s/rad ×3) [derived: 2√(K M_d), critical damping].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damping: Option<[f64; 6]>,
    /// Desired inertia M_d (kg ×3, kg·m² ×3) [derived; 3 ×3, 0.5 ×3 for
    /// slave7]. Close to the arm's own apparent inertia, so that a step of
    /// the master does not call for more torque than the joints have
    /// (saturation breaks the decoupled closed loop).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inertia: Option<[f64; 6]>,
    /// Feed the wrist F/T measurement back (errata 3) [true].
    pub wrench_feedback: bool,
}

impl Default for ImpedanceGains {
    fn default() -> Self {
        Self {
            stiffness: None,
            damping: None,
            inertia: None,
            wrench_feedback: true,
        }
    }
}

/// Task-space stiffness control gains K_ps, K_vs (report eq. 4.10); left
/// out: the impedance gains' K and D.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskGains {
    /// K_ps (N/m ×3, N·m/rad ×3) [the impedance K].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<[f64; 6]>,
    /// K_vs (N·s/m ×3, N·m·s/rad ×3) [the impedance D].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damping: Option<[f64; 6]>,
}

/// Joint-space gains of position-position (eq. 4.2) and hybrid (eq. 4.7).
/// Empty lists: derived at start from the task gains as diag(Jᵀ K J) and
/// diag(Jᵀ D J) at the start configuration, scaled down where needed so
/// that λ(M⁻¹D)·period ≤ 0.5 and λ(M⁻¹K)·period² ≤ 0.1 at the start
/// (a sampled joint PD on a mode of small inertia would otherwise chatter).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JointGains {
    /// K_ps per joint (N·m/rad) [derived].
    pub stiffness: Vec<f64>,
    /// K_vs per joint (N·m·s/rad) [derived].
    pub damping: Vec<f64>,
    /// Task-error feedback that keeps q_D on the master pose (1/s) [20].
    pub clik_gain: f64,
}

impl Default for JointGains {
    fn default() -> Self {
        Self {
            stiffness: Vec::new(),
            damping: Vec::new(),
            clik_gain: 20.0,
        }
    }
}

/// A spherical region the elbow must stay out of (base frame).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// Centre (m).
    pub center: [f64; 3],
    /// Radius (m).
    pub radius: f64,
}

/// Redundancy resolution (report §2, Table 1). Each Γ₀ term is weighted and
/// projected into the null space.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RedundancyConfig {
    /// Link whose origin is the elbow [chosen from the arm: the body
    /// farthest from the base–tip line at the start].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub elbow_frame: Option<String>,
    /// Null-motion damping k_null of eq. 2.22 (1/s) [5]; always on for a
    /// redundant arm. Impedance and ROIC apply −k M q̇ under N; stiffness
    /// and hybrid −k_v q̇ under I − J⁺J (eq. 5.2, 5.33) with k_v = k × the
    /// self-motion inertia at the start (both dissipative, both damping
    /// self-motion at k there).
    pub null_damping: f64,
    /// k_v of stiffness and hybrid control's −k_v q̇ (N·m·s/rad) [chosen:
    /// `null_damping` × λ_max(P M P) at the start, P = I − J⁺J].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub null_joint_damping: Option<f64>,
    /// Joint-limit avoidance (eq. 2.17, continuous form): weight [1].
    pub joint_limit_weight: f64,
    /// η of eq. 2.17 (N·m·rad) [0.05].
    pub joint_limit_eta: f64,
    /// Threshold distance to a limit where the potential starts (rad or m) [0.3].
    pub joint_limit_threshold: f64,
    /// Elbow tracking (eq. 2.19): weight [0, off].
    pub elbow_tracking_weight: f64,
    /// K_s of eq. 2.18 (N/m) [200].
    pub elbow_tracking_stiffness: f64,
    /// Elbow obstacle avoidance: weight [0, off].
    pub elbow_obstacle_weight: f64,
    /// η of the obstacle potential (N·m) [0.02].
    pub elbow_obstacle_eta: f64,
    /// Distance from a region's surface where the potential starts (m) [0.1].
    pub elbow_obstacle_influence: f64,
    /// Regions the elbow must avoid [none].
    pub elbow_obstacles: Vec<Region>,
    /// Mechanical advantage (eq. 2.20): weight [0, off].
    pub mechanical_advantage_weight: f64,
    /// k of eq. 2.20 [1].
    pub mechanical_advantage_gain: f64,
    /// Unit force direction u_m (task space, 6) [0,0,−1,0,0,0].
    pub mechanical_advantage_direction: [f64; 6],
    /// Velocity ratio (eq. 2.21): weight [0, off].
    pub velocity_ratio_weight: f64,
    /// k of eq. 2.21 [1].
    pub velocity_ratio_gain: f64,
    /// Unit velocity direction u_v (task space, 6) [1,0,0,0,0,0].
    pub velocity_ratio_direction: [f64; 6],
    /// Use the dynamically consistent projector N = I − Jᵀ J̄ᵀ for
    /// position-position, hybrid and stiffness too (the report uses
    /// I − J⁺J there) [false]. Impedance and ROIC always use N.
    pub dynamically_consistent_everywhere: bool,
}

impl Default for RedundancyConfig {
    fn default() -> Self {
        Self {
            elbow_frame: None,
            null_damping: 5.0,
            null_joint_damping: None,
            joint_limit_weight: 1.0,
            joint_limit_eta: 0.05,
            joint_limit_threshold: 0.3,
            elbow_tracking_weight: 0.0,
            elbow_tracking_stiffness: 200.0,
            elbow_obstacle_weight: 0.0,
            elbow_obstacle_eta: 0.02,
            elbow_obstacle_influence: 0.1,
            elbow_obstacles: Vec::new(),
            mechanical_advantage_weight: 0.0,
            mechanical_advantage_gain: 1.0,
            mechanical_advantage_direction: [0.0, 0.0, -1.0, 0.0, 0.0, 0.0],
            velocity_ratio_weight: 0.0,
            velocity_ratio_gain: 1.0,
            velocity_ratio_direction: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            dynamically_consistent_everywhere: false,
        }
    }
}

/// Safety limits and the reaction to bad input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Workspace box the target must lie in, base frame (m) [±1.2, ±1.2, −0.5..1.5].
    pub workspace_min: [f64; 3],
    pub workspace_max: [f64; 3],
    /// The target must also lie within this distance (m) of this centre
    /// (base frame, m) [none: chosen from the arm, 2 cm inside where it
    /// stretches into a joint limit or a singularity holding the tool's
    /// start orientation, around the shoulder or the centre the stretch is
    /// nearest to equidistant from; `teleop_core::reach`]. A radius alone
    /// is taken around the shoulder.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub follow_radius: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub follow_center: Option<[f64; 3]>,
    /// Within 0.1 rad of a joint limit, no torque drives the joint towards
    /// it (`SlaveController::hold_limits`) [true]. Off only to study the
    /// laws alone (Table 2, the null-space potential's tests).
    pub limit_hold: bool,
    /// Largest accepted distance between target and current tool position (m) [0.3].
    pub max_target_distance: f64,
    /// Largest accepted reference speed (m/s) [3].
    pub max_reference_speed: f64,
    /// Largest accepted reference angular speed (rad/s) [6].
    pub max_reference_angular_speed: f64,
    /// Largest accepted angle between the target's and the tool's orientation (rad) [0.5].
    pub max_target_angle: f64,
    /// The first reference after a hold must lie this close to the tool (m) [0.02] …
    pub max_engage_distance: f64,
    /// … and its orientation this close to the tool's (rad) [0.1].
    pub max_engage_angle: f64,
    /// Largest accepted wrist force (N) [500]; above it the reading is rejected.
    pub max_wrench_force: f64,
    /// Largest accepted wrist torque (N·m) [50]; above it the reading is rejected.
    pub max_wrench_torque: f64,
    /// Fraction of each joint's URDF effort limit the controller may command [1.0].
    pub torque_limit_scale: f64,
    /// Fraction of each joint's URDF velocity limit beyond which the slave holds [1.0].
    pub joint_velocity_scale: f64,
    /// How long the last good gravity torque is held when the arm gives no
    /// valid state, before the arm is stopped (s) [0.02].
    pub invalid_state_grace: f64,
    /// Joint damping used with gravity compensation when no finite control
    /// torque could be computed (N·m·s/rad) [5].
    pub fault_damping: f64,
    /// The step between two references is bounded by the speed limits over
    /// the time between their commands: the sender's times, advancing no
    /// faster than ours plus the stream filter's future bound, at least one
    /// tick and at most this (s) [0.005] …
    pub max_reference_gap: f64,
    /// … and never more than this per tick (m) [0.01] …
    pub max_reference_step: f64,
    /// … or this (rad) [0.05].
    pub max_reference_step_angle: f64,
    /// An operator's gain request (adaptive impedance) may set stiffness down
    /// to this fraction of the site's own, per axis [0.02] …
    pub min_gain_fraction: f64,
    /// … with damping no lower than ζ = this: D ≥ 2 ζ √(K M_d), M_d the
    /// inertia the site's gains were chosen for [0.5] …
    pub min_damping_ratio: f64,
    /// … changing the gains by at most this fraction of the site's own per
    /// second since the last change (at most a tenth per request) [1].
    pub max_gain_rate: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            workspace_min: [-1.2, -1.2, -0.5],
            workspace_max: [1.2, 1.2, 1.5],
            follow_radius: None,
            follow_center: None,
            limit_hold: true,
            max_target_distance: 0.3,
            max_reference_speed: 3.0,
            max_reference_angular_speed: 6.0,
            max_target_angle: 0.5,
            max_engage_distance: 0.02,
            max_engage_angle: 0.1,
            max_wrench_force: 500.0,
            max_wrench_torque: 50.0,
            torque_limit_scale: 1.0,
            joint_velocity_scale: 1.0,
            invalid_state_grace: 0.02,
            fault_damping: 5.0,
            max_reference_gap: 0.005,
            max_reference_step: 0.01,
            max_reference_step_angle: 0.05,
            min_gain_fraction: 0.02,
            min_damping_ratio: 0.5,
            max_gain_rate: 1.0,
        }
    }
}

/// The whole remote-site configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RemoteConfig {
    /// The slave arm's driver.
    pub arm: ArmSection,
    pub controller: ControllerSection,
    pub impedance: ImpedanceGains,
    pub stiffness: TaskGains,
    pub joint: JointGains,
    pub redundancy: RedundancyConfig,
    pub safety: SafetyConfig,
    /// The slave port of the passivity layer (see teleop_link::passivity).
    pub passivity: PassivitySettings,
    /// The tick locked to the commands' arrival (see teleop_site::phase_lock).
    pub phase_lock: teleop_site::phase_lock::PhaseLockSettings,
    /// TLS, login and access control of the link (see teleop_link::security).
    pub security: teleop_link::security::SecuritySettings,
    /// ROS 2 topics from this site (see teleop_site::ros2) [off].
    pub ros2: teleop_site::ros2::Ros2Settings,
}

impl Default for RemoteConfig {
    fn default() -> Self {
        Self {
            arm: Default::default(),
            controller: Default::default(),
            impedance: Default::default(),
            stiffness: Default::default(),
            joint: Default::default(),
            redundancy: Default::default(),
            safety: Default::default(),
            passivity: PassivitySettings::slave(),
            phase_lock: Default::default(),
            security: Default::default(),
            ros2: Default::default(),
        }
    }
}

/// `[controller]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// One of position_position, hybrid, stiffness, impedance, roic [impedance].
    pub kind: ControllerKind,
    /// Control period (s) [0.001].
    pub period: f64,
    /// Regularisation threshold of Λ (see teleop_core::opspace) [1e-4].
    pub lambda_threshold: f64,
    /// Damping of the least-squares pseudo-inverse J⁺ (m) [0.01].
    pub pinv_damping: f64,
    /// Fraction of the URDF's joint friction (`<dynamics damping friction>`)
    /// the controller cancels, in [0, 1] [1].
    pub friction_compensation: f64,
}

impl Default for ControllerSection {
    fn default() -> Self {
        Self {
            kind: ControllerKind::Impedance,
            period: 0.001,
            lambda_threshold: 1e-4,
            pinv_damping: 0.01,
            friction_compensation: 1.0,
        }
    }
}

pub use teleop_site::config_file::{ArmDriver, ArmSection, ConfigError};

impl RemoteConfig {
    /// Reads (from the working folder, the repository or the shipped
    /// copies), parses and validates a file; relative paths in `[security]`
    /// are taken from the file's folder.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let file = teleop_site::config_file::read(path)?;
        let mut cfg: RemoteConfig = teleop_site::config_file::parse_toml(&file.text, &file.origin)?;
        teleop_link::security::resolve_paths(&mut cfg.security, &file.dir);
        cfg.validate(&file.origin)?;
        Ok(cfg)
    }

    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: RemoteConfig = teleop_site::config_file::parse_toml(text, origin)?;
        cfg.validate(origin)?;
        Ok(cfg)
    }

    /// Checks every field's range.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let err = |field: &str, value: String, allowed: &str| ConfigError::Invalid {
            path: origin.to_string(),
            field: field.to_string(),
            value,
            allowed: allowed.to_string(),
        };
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(err(field, v.to_string(), "must be finite and > 0"))
            }
        };
        let non_negative = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(err(field, v.to_string(), "must be finite and ≥ 0"))
            }
        };
        let c = &self.controller;
        if !(c.period.is_finite() && (1e-5..=0.1).contains(&c.period)) {
            return Err(err(
                "controller.period",
                c.period.to_string(),
                "must be in [1e-5, 0.1] s",
            ));
        }
        positive("controller.lambda_threshold", c.lambda_threshold)?;
        non_negative("controller.pinv_damping", c.pinv_damping)?;
        if !(c.friction_compensation.is_finite() && (0.0..=1.0).contains(&c.friction_compensation))
        {
            return Err(err(
                "controller.friction_compensation",
                c.friction_compensation.to_string(),
                "must be in [0, 1]",
            ));
        }
        for (name, gains) in [
            ("impedance.stiffness", &self.impedance.stiffness),
            ("impedance.damping", &self.impedance.damping),
            ("impedance.inertia", &self.impedance.inertia),
            ("stiffness.stiffness", &self.stiffness.stiffness),
            ("stiffness.damping", &self.stiffness.damping),
        ] {
            for (i, v) in gains.iter().flatten().enumerate() {
                positive(&format!("{name}[{i}]"), *v)?;
            }
        }
        for (i, v) in self.arm.start.iter().enumerate() {
            if !v.is_finite() {
                return Err(err(
                    &format!("arm.start[{i}]"),
                    v.to_string(),
                    "must be finite",
                ));
            }
        }
        for (i, v) in self.joint.stiffness.iter().enumerate() {
            positive(&format!("joint.stiffness[{i}]"), *v)?;
        }
        for (i, v) in self.joint.damping.iter().enumerate() {
            positive(&format!("joint.damping[{i}]"), *v)?;
        }
        if self.joint.stiffness.len() != self.joint.damping.len() {
            return Err(err(
                "joint.damping",
                format!("{} entries", self.joint.damping.len()),
                "must have as many entries as joint.stiffness (or both empty: derived)",
            ));
        }
        non_negative("joint.clik_gain", self.joint.clik_gain)?;
        let r = &self.redundancy;
        for (f, v) in [
            ("redundancy.null_damping", r.null_damping),
            (
                "redundancy.null_joint_damping",
                r.null_joint_damping.unwrap_or(0.0),
            ),
            ("redundancy.joint_limit_weight", r.joint_limit_weight),
            ("redundancy.joint_limit_eta", r.joint_limit_eta),
            ("redundancy.elbow_tracking_weight", r.elbow_tracking_weight),
            (
                "redundancy.elbow_tracking_stiffness",
                r.elbow_tracking_stiffness,
            ),
            ("redundancy.elbow_obstacle_weight", r.elbow_obstacle_weight),
            ("redundancy.elbow_obstacle_eta", r.elbow_obstacle_eta),
            (
                "redundancy.mechanical_advantage_weight",
                r.mechanical_advantage_weight,
            ),
            (
                "redundancy.mechanical_advantage_gain",
                r.mechanical_advantage_gain,
            ),
            ("redundancy.velocity_ratio_weight", r.velocity_ratio_weight),
            ("redundancy.velocity_ratio_gain", r.velocity_ratio_gain),
        ] {
            non_negative(f, v)?;
        }
        positive("redundancy.joint_limit_threshold", r.joint_limit_threshold)?;
        positive(
            "redundancy.elbow_obstacle_influence",
            r.elbow_obstacle_influence,
        )?;
        for (i, o) in r.elbow_obstacles.iter().enumerate() {
            if !o.center.iter().all(|x| x.is_finite()) {
                return Err(err(
                    &format!("redundancy.elbow_obstacles[{i}].center"),
                    format!("{:?}", o.center),
                    "must be finite",
                ));
            }
            positive(&format!("redundancy.elbow_obstacles[{i}].radius"), o.radius)?;
        }
        for (f, d) in [
            (
                "redundancy.mechanical_advantage_direction",
                r.mechanical_advantage_direction,
            ),
            (
                "redundancy.velocity_ratio_direction",
                r.velocity_ratio_direction,
            ),
        ] {
            let norm = d.iter().map(|x| x * x).sum::<f64>().sqrt();
            if !(norm.is_finite() && (norm - 1.0).abs() < 1e-6) {
                return Err(err(f, format!("{d:?}"), "must be a unit 6-vector"));
            }
        }
        let s = &self.safety;
        for i in 0..3 {
            if !(s.workspace_min[i].is_finite()
                && s.workspace_max[i].is_finite()
                && s.workspace_min[i] < s.workspace_max[i])
            {
                return Err(err(
                    &format!("safety.workspace_min[{i}]"),
                    format!("{} / max {}", s.workspace_min[i], s.workspace_max[i]),
                    "must be finite and below safety.workspace_max",
                ));
            }
        }
        if let Some(r) = s.follow_radius {
            positive("safety.follow_radius", r)?;
        }
        if let Some(c) = s.follow_center {
            if !c.iter().all(|x| x.is_finite()) {
                return Err(err(
                    "safety.follow_center",
                    format!("{c:?}"),
                    "must be finite",
                ));
            }
        }
        positive("safety.max_target_distance", s.max_target_distance)?;
        positive("safety.max_reference_speed", s.max_reference_speed)?;
        positive("safety.max_wrench_force", s.max_wrench_force)?;
        positive("safety.max_wrench_torque", s.max_wrench_torque)?;
        positive(
            "safety.max_reference_angular_speed",
            s.max_reference_angular_speed,
        )?;
        positive("safety.max_target_angle", s.max_target_angle)?;
        positive("safety.max_engage_distance", s.max_engage_distance)?;
        positive("safety.max_engage_angle", s.max_engage_angle)?;
        positive("safety.joint_velocity_scale", s.joint_velocity_scale)?;
        positive("safety.invalid_state_grace", s.invalid_state_grace)?;
        positive("safety.fault_damping", s.fault_damping)?;
        positive("safety.max_reference_gap", s.max_reference_gap)?;
        positive("safety.max_reference_step", s.max_reference_step)?;
        positive(
            "safety.max_reference_step_angle",
            s.max_reference_step_angle,
        )?;
        positive("safety.max_gain_rate", s.max_gain_rate)?;
        for (field, v) in [
            ("safety.min_gain_fraction", s.min_gain_fraction),
            ("safety.min_damping_ratio", s.min_damping_ratio),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(err(field, v.to_string(), "must be in (0, 1]"));
            }
        }
        if !(s.torque_limit_scale.is_finite()
            && s.torque_limit_scale > 0.0
            && s.torque_limit_scale <= 1.0)
        {
            return Err(err(
                "safety.torque_limit_scale",
                s.torque_limit_scale.to_string(),
                "must be in (0, 1]",
            ));
        }
        self.passivity
            .validate("passivity")
            .map_err(|e| err(&e.field, e.value, &e.allowed))?;
        self.phase_lock
            .validate("phase_lock", c.period)
            .map_err(|e| err(&e.field, e.value, &e.allowed))?;
        self.security
            .validate("security")
            .map_err(|e| err(&e.field, e.value, &e.allowed))?;
        self.ros2
            .validate("ros2")
            .map_err(|e| err(&e.field, e.value, &e.allowed))?;
        Ok(())
    }
}
