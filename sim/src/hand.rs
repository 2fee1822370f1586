//! A model of the operator's hand on the master handle.
//!
//! ```text
//! hand point p_h (mass m_h) pulled along the intent p_i(t) by the arm's impedance:
//!   m_h p̈_h = K_a (p_i − p_h) + B_a (ṗ_i − ṗ_h) − F_grip
//! grip, while grasped:  F_grip = K_g (p_h − p_handle) + B_g (ṗ_h − ṗ_handle)
//!                       τ_grip = K_r log(R_0 R_handleᵀ) − B_r ω_handle   (holds the start orientation)
//! ```
//! F_grip and τ_grip act on the handle (master base frame). The operator
//! "changes at will the setting of his arm stiffness" (report §3.3): an event
//! changes K_a and B_a. Semi-implicit Euler at the control period.

use nalgebra::{IsometryMatrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use teleop_core::pose::rotation_log;
use teleop_core::{Twist, Wrench};

/// Hand and arm parameters (SI units).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HandSettings {
    /// Hand mass m_h (kg) [0.5].
    pub mass: f64,
    /// Arm stiffness K_a (N/m) [200].
    pub arm_stiffness: f64,
    /// Arm damping B_a (N·s/m) [20].
    pub arm_damping: f64,
    /// Grip stiffness K_g (N/m) [1500].
    pub grip_stiffness: f64,
    /// Grip damping B_g (N·s/m) [12].
    pub grip_damping: f64,
    /// Rotational grip stiffness K_r (N·m/rad) [0.5].
    pub grip_rotational_stiffness: f64,
    /// Rotational grip damping B_r (N·m·s/rad) [0.02].
    pub grip_rotational_damping: f64,
}

impl Default for HandSettings {
    fn default() -> Self {
        Self {
            mass: 0.5,
            arm_stiffness: 200.0,
            arm_damping: 20.0,
            grip_stiffness: 1500.0,
            grip_damping: 12.0,
            grip_rotational_stiffness: 0.5,
            grip_rotational_damping: 0.02,
        }
    }
}

/// The hand's state and intent.
#[derive(Clone, Debug)]
pub struct Hand {
    pub settings: HandSettings,
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub grasped: bool,
    start_rotation: Rotation3<f64>,
    last_intent: Option<Vector3<f64>>,
}

impl Hand {
    /// A hand holding the handle at `handle`, at rest.
    pub fn new(settings: HandSettings, handle: &IsometryMatrix3<f64>) -> Self {
        Self {
            settings,
            position: handle.translation.vector,
            velocity: Vector3::zeros(),
            grasped: true,
            start_rotation: handle.rotation,
            last_intent: None,
        }
    }

    /// Advances the hand by `dt` towards the intent point `intent` and returns
    /// the wrench it puts on the handle (about the handle point, master frame).
    pub fn step(
        &mut self,
        dt: f64,
        intent: &Vector3<f64>,
        handle: &IsometryMatrix3<f64>,
        handle_twist: &Twist,
    ) -> Wrench {
        let s = &self.settings;
        let intent_velocity = self
            .last_intent
            .map(|p| (intent - p) / dt)
            .unwrap_or_else(Vector3::zeros);
        self.last_intent = Some(*intent);
        let p_handle = handle.translation.vector;
        let (grip_force, grip_torque) = if self.grasped {
            let f = (self.position - p_handle) * s.grip_stiffness
                + (self.velocity - handle_twist.linear) * s.grip_damping;
            let rot = rotation_log((self.start_rotation * handle.rotation.inverse()).matrix());
            let t = rot * s.grip_rotational_stiffness
                - handle_twist.angular * s.grip_rotational_damping;
            (f, t)
        } else {
            (Vector3::zeros(), Vector3::zeros())
        };
        let accel = ((intent - self.position) * s.arm_stiffness
            + (intent_velocity - self.velocity) * s.arm_damping
            - grip_force)
            / s.mass;
        self.velocity += accel * dt;
        self.position += self.velocity * dt;
        Wrench::new(grip_force, grip_torque)
    }

    /// Releases the handle: no more force on it.
    pub fn release(&mut self) {
        self.grasped = false;
    }

    /// Grasps the handle again, the hand placed on it.
    pub fn grasp(&mut self, handle: &IsometryMatrix3<f64>) {
        self.grasped = true;
        self.position = handle.translation.vector;
        self.velocity = Vector3::zeros();
    }
}
