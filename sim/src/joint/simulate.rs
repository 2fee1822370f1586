//! Time-domain simulation of the joint: semi-implicit Euler at a fixed step
//! (default 10 µs, 100× below the joint's fastest linear mode of the shipped
//! example), deterministic. Backlash is a state (its output position).

use super::model::{backlash, friction, gearbox, saturation, JointParams, Sensor};

/// The joint's state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointState {
    /// Motor angle θ_m and speed θ̇_m (motor side).
    pub motor_angle: f64,
    pub motor_speed: f64,
    /// Load angle θ_L and speed θ̇_L (joint side).
    pub load_angle: f64,
    pub load_speed: f64,
    /// Backlash output θ'_m/n (joint side).
    pub gear_output: f64,
    /// Torque-feedback signal after the compensator (if any).
    pub feedback: f64,
    /// Compensator state.
    pub compensator: f64,
}

/// A first-order lead/lag on the torque-feedback path, C(s) = (τ_z s + 1)/(τ_p s + 1).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LeadLag {
    /// Zero time constant τ_z (s).
    pub zero: f64,
    /// Pole time constant τ_p (s).
    pub pole: f64,
}

/// What one step computes besides the state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointSignals {
    /// Gear output torque T_s (joint side, N·m).
    pub spring_torque: f64,
    /// Motor current i (A).
    pub current: f64,
    /// Motor torque after saturation τ_e (N·m).
    pub motor_torque: f64,
}

/// Advances the joint by `dt` with desired angle `theta_d` (joint side) and load torque `t_load`.
pub fn step(
    p: &JointParams,
    s: &mut JointState,
    compensator: Option<&LeadLag>,
    theta_d: f64,
    t_load: f64,
    dt: f64,
) -> JointSignals {
    let n = p.gear_ratio;
    let t_s = p.stiffness * (s.gear_output - s.load_angle);
    let raw = match p.sensor {
        Sensor::JointTorque => t_s,
        Sensor::Wrist => t_load,
    };
    // Lead/lag on the measured torque: τ_p ẏ + y = τ_z ẋ + x, as y = x_c + (τ_z/τ_p) x with τ_p ẋ_c = −x_c + (1 − τ_z/τ_p) x.
    let fb = match compensator {
        Some(c) if c.pole > 0.0 => {
            let r = c.zero / c.pole;
            s.compensator += dt * (-s.compensator + (1.0 - r) * raw) / c.pole;
            s.compensator + r * raw
        }
        _ => raw,
    };
    s.feedback = fb;
    let current = p.kp * (theta_d - s.gear_output) - p.kv * s.motor_speed - p.ktor * fb;
    let tau_e = saturation(p.torque_constant * current, &p.saturation);
    let motor_acc = (tau_e
        - p.motor_damping * s.motor_speed
        - friction(s.motor_speed, &p.motor_friction)
        - gearbox(t_s / n, s.motor_speed, &p.gearbox))
        / p.motor_inertia;
    let load_acc =
        (t_s - p.load_damping * s.load_speed - friction(s.load_speed, &p.load_friction) - t_load)
            / p.load_inertia;
    s.motor_speed += dt * motor_acc;
    s.motor_angle += dt * s.motor_speed;
    s.load_speed += dt * load_acc;
    s.load_angle += dt * s.load_speed;
    s.gear_output = backlash(s.motor_angle / n, s.gear_output, &p.backlash);
    JointSignals {
        spring_torque: t_s,
        current,
        motor_torque: tau_e,
    }
}

/// Runs `seconds` and returns the load speed sampled every `every` steps.
pub fn run(
    p: &JointParams,
    start: JointState,
    compensator: Option<&LeadLag>,
    mut input: impl FnMut(f64) -> (f64, f64),
    seconds: f64,
    dt: f64,
    mut observe: impl FnMut(f64, &JointState, &JointSignals),
) -> JointState {
    let mut s = start;
    let steps = (seconds / dt).round() as usize;
    for k in 0..steps {
        let t = k as f64 * dt;
        let (theta_d, t_load) = input(t);
        let sig = step(p, &mut s, compensator, theta_d, t_load, dt);
        observe(t, &s, &sig);
    }
    s
}
