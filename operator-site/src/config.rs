//! Configuration of the operator site (`config/operator.toml`), parsed once
//! into validated types; every field states its unit and default.

use std::path::Path;

use serde::{Deserialize, Serialize};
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
        }
    }
}

/// `[mapping]`: task = s R_map · master + offset (positions), and force scale σ.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MappingConfig {
    /// R_map as roll, pitch, yaw (rad): the master base axes in the task frame [0, 0, 0].
    pub rotation_rpy: [f64; 3],
    /// Position scale s (task metres per master metre), > 0 [1.5].
    pub position_scale: f64,
    /// Force scale σ of eq. 3.1 (master newtons per slave newton), > 0 [0.5].
    pub force_scale: f64,
}

impl Default for MappingConfig {
    fn default() -> Self {
        Self {
            rotation_rpy: [0.0, 0.0, 0.0],
            position_scale: 1.5,
            force_scale: 0.5,
        }
    }
}

/// `[boundary]`: a soft sphere the slave target must stay in (task frame).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoundaryConfig {
    /// Centre (m, task frame) [0, 0, 0.333]: the slave's shoulder.
    pub center: [f64; 3],
    /// Radius (m) [0.78]: inside the slave's reach.
    pub radius: f64,
    /// Stiffness of the virtual wall felt at the handle (N/m of master motion) [300].
    pub stiffness: f64,
}

impl Default for BoundaryConfig {
    fn default() -> Self {
        Self {
            center: [0.0, 0.0, 0.333],
            radius: 0.78,
            stiffness: 300.0,
        }
    }
}

/// The whole operator-site configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OperatorConfig {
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

pub use teleop_site::config_file::ConfigError;

impl OperatorConfig {
    /// Reads, parses and validates a file; relative paths in `[security]` are
    /// taken from the file's folder.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = teleop_site::config_file::read(path)?;
        let origin = path.display().to_string();
        let mut cfg: OperatorConfig = teleop_site::config_file::parse_toml(&text, &origin)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        teleop_link::security::resolve_paths(&mut cfg.security, dir);
        cfg.validate(&origin)?;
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
        for (i, v) in self.mapping.rotation_rpy.iter().enumerate() {
            if !v.is_finite() {
                return Err(err(
                    format!("mapping.rotation_rpy[{i}]"),
                    *v,
                    "must be finite (rad)",
                ));
            }
        }
        positive("mapping.position_scale".into(), self.mapping.position_scale)?;
        positive("mapping.force_scale".into(), self.mapping.force_scale)?;
        positive("boundary.radius".into(), self.boundary.radius)?;
        positive("boundary.stiffness".into(), self.boundary.stiffness)?;
        for (i, v) in self.boundary.center.iter().enumerate() {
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
        self.passivity
            .validate("passivity")
            .map_err(|(field, v, allowed)| err(field, v, allowed))?;
        self.security
            .validate("security")
            .map_err(|e| ConfigError::Invalid {
                path: origin.to_string(),
                field: e.field,
                value: e.value,
                allowed: e.allowed,
            })?;
        Ok(())
    }
}

/// The outcome of the coupling check of report eq. 3.15.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coupling {
    /// α (same on every axis).
    pub alpha: f64,
    /// K_pm in use.
    pub stiffness: [f64; 6],
    /// K_vm in use.
    pub damping: [f64; 6],
}

/// Checks K_pm = α K_ps (eq. 3.15) and K_vm = α K_vs given both gain sets.
///
/// Derivation (stated here because the report's proof uses absolute
/// damping, eq. 3.10–3.11, while the laws 3.4 and 4.14 damp relative
/// velocity): with L = ½α ẋ_sᵀ M_d ẋ_s + ½ ẋ_mᵀ M_m ẋ_m + ½ eᵀ K_pm e and both
/// damping terms on ẋ_m − ẋ_s, the position terms of L̇ cancel when
/// K_pm = α K_ps, and the damping terms are
/// −[ẋ_s; ẋ_m]ᵀ [[αD, −(αD + K_vm)/2], [·, K_vm]] [ẋ_s; ẋ_m], which is ≤ 0 for
/// every velocity only when K_vm = α D, giving L̇ = −α ėᵀ D ė ≤ 0.
/// Translational gains compare in the task frame: K_pm/s² against K_ps
/// (s the position scale). Errors name the offending axes.
pub fn check_coupling(
    master_stiffness: &[f64; 6],
    master_damping: &[f64; 6],
    slave_stiffness: &[f64; 6],
    slave_damping: &[f64; 6],
    position_scale: f64,
) -> Result<Coupling, String> {
    const AXES: [&str; 6] = ["x", "y", "z", "rx", "ry", "rz"];
    let scale = |i: usize| {
        if i < 3 {
            position_scale * position_scale
        } else {
            1.0
        }
    };
    let ratios: Vec<f64> = (0..6)
        .map(|i| master_stiffness[i] / scale(i) / slave_stiffness[i])
        .collect();
    let alpha = ratios[0];
    let bad: Vec<String> = (0..6)
        .filter(|&i| !(ratios[i] > 0.0 && ((ratios[i] - alpha) / alpha).abs() < 1e-6))
        .map(|i| format!("{} (K_pm/K_ps = {:.5})", AXES[i], ratios[i]))
        .collect();
    if !bad.is_empty() || alpha.is_nan() || alpha <= 0.0 {
        return Err(format!(
            "master stiffness is not a positive multiple of the slave's (report eq. 3.15, α = {alpha:.5} on x): offending axes {}",
            bad.join(", ")
        ));
    }
    let bad_d: Vec<String> = (0..6)
        .filter(|&i| {
            let r = master_damping[i] / scale(i) / slave_damping[i];
            ((r - alpha) / alpha).abs() >= 1e-6 || r.is_nan()
        })
        .map(|i| {
            format!(
                "{} (K_vm/K_vs = {:.5})",
                AXES[i],
                master_damping[i] / scale(i) / slave_damping[i]
            )
        })
        .collect();
    if !bad_d.is_empty() {
        return Err(format!(
            "master damping is not α = {alpha:.5} times the slave's (needed for L̇ ≤ 0 with relative damping): offending axes {}",
            bad_d.join(", ")
        ));
    }
    Ok(Coupling {
        alpha,
        stiffness: *master_stiffness,
        damping: *master_damping,
    })
}

/// K_pm and K_vm from α and the slave's gains (the inverse of [`check_coupling`]).
pub fn gains_from_alpha(
    alpha: f64,
    slave_stiffness: &[f64; 6],
    slave_damping: &[f64; 6],
    position_scale: f64,
) -> ([f64; 6], [f64; 6]) {
    let scale = |i: usize| {
        if i < 3 {
            position_scale * position_scale
        } else {
            1.0
        }
    };
    (
        std::array::from_fn(|i| alpha * slave_stiffness[i] * scale(i)),
        std::array::from_fn(|i| alpha * slave_damping[i] * scale(i)),
    )
}
