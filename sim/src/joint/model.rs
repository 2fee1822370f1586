//! Joint parameters (TOML, `config/joints/*.toml`) and the five nonlinearities.

use serde::{Deserialize, Serialize};
use teleop_core::Invalid;

/// A joint file that cannot be used: unreadable, not the format, or a
/// value out of range (named with its field).
#[derive(Debug, thiserror::Error)]
pub enum JointParamsError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{origin}: {source}")]
    Parse {
        origin: String,
        source: toml::de::Error,
    },
    #[error("{origin}: {source}")]
    Invalid { origin: String, source: Invalid },
}

/// Which torque the torque-feedback gain K_tor acts on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sensor {
    /// Case 1: a joint torque sensor measures the gear's output torque T_s.
    JointTorque,
    /// Case 2: a wrist force/torque sensor measures the load torque T_L.
    Wrist,
}

/// Motor saturation NLSat: |τ_e| ≤ T_max.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Saturation {
    pub enabled: bool,
    /// T_max (N·m, motor side).
    pub t_max: f64,
}

/// Motor Coulomb friction with stiction NLF_m:
/// y = sign(v) (F_c + F_s e^{−|v|/v_s}) for |v| > v_0, linear inside (smoothing).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    pub enabled: bool,
    /// Coulomb level F_c (N·m).
    pub coulomb: f64,
    /// Stiction excess F_s at zero speed (N·m).
    pub stiction: f64,
    /// Stribeck speed v_s (rad/s).
    pub stribeck_speed: f64,
}

/// Backlash NLB, friction-controlled model (the output holds until the input
/// has crossed the gap), total width b (rad, joint side).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Backlash {
    pub enabled: bool,
    pub width: f64,
}

/// Gearbox power-flow nonlinearity NLGB (eq. 6.38–6.41): efficiency 1 − μ and offset c.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gearbox {
    pub enabled: bool,
    /// Offset c (N·m, motor side).
    pub offset: f64,
    /// Loss coefficient μ in [0, 1).
    pub mu: f64,
}

/// Everything about one joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointParams {
    pub name: String,
    /// Motor inertia J_m (kg·m²).
    pub motor_inertia: f64,
    /// Motor viscous friction K_vm (N·m·s/rad).
    pub motor_damping: f64,
    /// Gear ratio n (motor turns per joint turn).
    pub gear_ratio: f64,
    /// Torsional stiffness K_s (N·m/rad, joint side).
    pub stiffness: f64,
    /// Load inertia J_L (kg·m²).
    pub load_inertia: f64,
    /// Load viscous friction K_vL (N·m·s/rad).
    pub load_damping: f64,
    /// Torque constant K_T (N·m/A).
    pub torque_constant: f64,
    /// Position gain K_p (A/rad, on θ'_m/n).
    pub kp: f64,
    /// Velocity gain K_v (A·s/rad, on θ̇_m).
    pub kv: f64,
    /// Torque feedback gain K_tor (A/(N·m)).
    pub ktor: f64,
    pub sensor: Sensor,
    pub saturation: Saturation,
    pub motor_friction: Friction,
    pub backlash: Backlash,
    pub gearbox: Gearbox,
    /// Load Coulomb friction NLF_L (same form as the motor's).
    pub load_friction: Friction,
}

impl JointParams {
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, JointParamsError> {
        let p: JointParams = toml::from_str(text).map_err(|source| JointParamsError::Parse {
            origin: origin.into(),
            source,
        })?;
        p.validate().map_err(|source| JointParamsError::Invalid {
            origin: origin.into(),
            source,
        })?;
        Ok(p)
    }

    pub fn from_file(path: &std::path::Path) -> Result<Self, JointParamsError> {
        let text = std::fs::read_to_string(path).map_err(|source| JointParamsError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Checks the ranges; the error names the field, its value and what is allowed.
    pub fn validate(&self) -> Result<(), Invalid> {
        let positive = [
            ("motor_inertia", self.motor_inertia),
            ("gear_ratio", self.gear_ratio),
            ("stiffness", self.stiffness),
            ("load_inertia", self.load_inertia),
            ("torque_constant", self.torque_constant),
        ];
        for (f, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Invalid::new(f, v, "must be finite and > 0"));
            }
        }
        for (f, v) in [
            ("motor_damping", self.motor_damping),
            ("load_damping", self.load_damping),
            ("saturation.t_max", self.saturation.t_max),
            ("motor_friction.coulomb", self.motor_friction.coulomb),
            ("motor_friction.stiction", self.motor_friction.stiction),
            ("backlash.width", self.backlash.width),
            ("gearbox.offset", self.gearbox.offset),
            ("load_friction.coulomb", self.load_friction.coulomb),
            ("load_friction.stiction", self.load_friction.stiction),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Invalid::new(f, v, "must be finite and ≥ 0"));
            }
        }
        for (f, v) in [("kp", self.kp), ("kv", self.kv), ("ktor", self.ktor)] {
            if !v.is_finite() {
                return Err(Invalid::new(f, v, "must be finite"));
            }
        }
        if !(0.0..1.0).contains(&self.gearbox.mu) {
            return Err(Invalid::new(
                "gearbox.mu",
                self.gearbox.mu,
                "must be in [0, 1)",
            ));
        }
        if self.saturation.enabled && self.saturation.t_max <= 0.0 {
            return Err(Invalid::new(
                "saturation.t_max",
                self.saturation.t_max,
                "must be > 0 when saturation is enabled",
            ));
        }
        for (f, fr) in [
            ("motor_friction.stribeck_speed", &self.motor_friction),
            ("load_friction.stribeck_speed", &self.load_friction),
        ] {
            if fr.enabled && !(fr.stribeck_speed.is_finite() && fr.stribeck_speed > 0.0) {
                return Err(Invalid::new(
                    f,
                    fr.stribeck_speed,
                    "must be finite and > 0 when the friction is enabled",
                ));
            }
        }
        Ok(())
    }

    /// The same joint with every nonlinearity off.
    pub fn linear(&self) -> Self {
        let mut p = self.clone();
        p.saturation.enabled = false;
        p.motor_friction.enabled = false;
        p.backlash.enabled = false;
        p.gearbox.enabled = false;
        p.load_friction.enabled = false;
        p
    }
}

/// NLSat.
pub fn saturation(x: f64, s: &Saturation) -> f64 {
    if s.enabled {
        x.clamp(-s.t_max, s.t_max)
    } else {
        x
    }
}

/// Speed below which Coulomb friction is linear (rad/s): keeps the fixed-step
/// simulation well-posed at v = 0 (a sticking joint).
pub const FRICTION_LINEAR_SPEED: f64 = 1e-4;

/// NLF: Coulomb friction plus stiction (Stribeck), odd in v.
pub fn friction(v: f64, f: &Friction) -> f64 {
    if !f.enabled {
        return 0.0;
    }
    let level = |s: f64| f.coulomb + f.stiction * (-s / f.stribeck_speed).exp();
    let a = v.abs();
    if a < FRICTION_LINEAR_SPEED {
        level(FRICTION_LINEAR_SPEED) * v / FRICTION_LINEAR_SPEED
    } else {
        v.signum() * level(a)
    }
}

/// NLB, friction-controlled: the new output for input `u` given the previous output `y`.
pub fn backlash(u: f64, y: f64, b: &Backlash) -> f64 {
    if !b.enabled {
        return u;
    }
    let half = 0.5 * b.width;
    if u - y > half {
        u - half
    } else if u - y < -half {
        u + half
    } else {
        y
    }
}

/// NLGB (eq. 6.38–6.41): the torque at the gear's input for an output
/// torque `t_out` (motor side) and motor speed `v`: losses add when the motor
/// drives the load, are taken away when the load drives the motor.
///
/// Assumption (the report's Fig. 6.4, which would fix it, is lost): the
/// threshold torque T_NL of eq. 6.38–6.41 is taken equal to the offset c.
/// With that choice the map jumps by c μ/(1 − μ) at t_out = ∓c; continuity
/// would need T_NL = c (2 − μ)/(1 − μ). The describing function is computed
/// from this map as it stands (numerical Fourier integration).
pub fn gearbox(t_out: f64, v: f64, g: &Gearbox) -> f64 {
    if !g.enabled {
        return t_out;
    }
    let (mu, c) = (g.mu, g.offset);
    if v >= 0.0 {
        if t_out > -c {
            t_out / (1.0 - mu) + c
        } else {
            (1.0 - mu) * (t_out + c)
        }
    } else if t_out < c {
        t_out / (1.0 - mu) - c
    } else {
        (1.0 - mu) * (t_out - c)
    }
}
