//! A model of the operator's hand on the master handle.
//!
//! ```text
//! hand point p_h (mass m_h) pulled along the intent p_i(t) by the arm's impedance:
//!   m_h p̈_h = A [(1 − r) Z_a(p_h(t)) + r Z_a(p_h(t − τ))] − F_grip,
//!   Z_a(p) = K_a (p_i − p) + B_a (ṗ_i − ṗ)
//!   A = diag(arm_axes) (an arm stiffer along some axes); r the share that
//!   acts through the stretch reflex, τ its delay (the rest is the muscles'
//!   own viscoelasticity, at once: a whole arm delayed by 30 ms or more
//!   is unstable on the grip)
//! grip, while grasped:  F_grip = K_g (p_h − p_handle) + B_g (ṗ_h − ṗ_handle)
//!                       τ_grip = K_r log(R_0 R_handleᵀ) − B_r ω_handle   (holds the start orientation)
//! ```
//! F_grip and τ_grip act on the handle (master base frame). The operator
//! "changes at will the setting of his arm stiffness" (report §3.3): an event
//! changes K_a and B_a. Semi-implicit Euler at the control period.
//! [`HandSettings::impedance`] is the closed form of the hand's impedance at
//! the handle, F = −Z_h(jω) x, that the simulation is checked against.

use nalgebra::{Complex, IsometryMatrix3, Rotation3, Vector3};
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
    /// The arm's stiffness and damping along the master's x, y, z as
    /// multiples of K_a and B_a [1, 1, 1].
    pub arm_axes: [f64; 3],
    /// Reflex delay τ (s) [0]: the reflex share of the arm's spring and
    /// damper acts on where the hand was this long ago.
    pub reflex_delay: f64,
    /// The share r of the arm's impedance that acts through the reflex [0.5].
    pub reflex_share: f64,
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
            arm_axes: [1.0; 3],
            reflex_delay: 0.0,
            reflex_share: 0.5,
        }
    }
}

impl HandSettings {
    /// The hand's impedance at the handle along each axis at ω (rad/s), the
    /// intent held: F_grip = −Z_h x with
    /// Z_a = a_i (K_a + jω B_a)(1 − r + r e^{−jωτ}), Z_g = K_g + jω B_g,
    /// Z_h = Z_g (Z_a − m_h ω²) / (Z_a − m_h ω² + Z_g)
    /// (the hand point's equation solved for p_h, then the grip's force).
    pub fn impedance(&self, omega: f64) -> [Complex<f64>; 3] {
        let r = self.reflex_share;
        let delay = Complex::from_polar(r, -omega * self.reflex_delay) + (1.0 - r);
        let grip = Complex::new(self.grip_stiffness, omega * self.grip_damping);
        self.arm_axes.map(|a| {
            let arm = Complex::new(a * self.arm_stiffness, a * omega * self.arm_damping) * delay;
            let inner = arm - self.mass * omega * omega;
            grip * inner / (inner + grip)
        })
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
    /// The hand point's past (position, velocity), one per step, for the
    /// reflex delay (sized at the first step; `next` the oldest).
    past: Vec<(Vector3<f64>, Vector3<f64>)>,
    next: usize,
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
            past: Vec::new(),
            next: 0,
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
        // Where the reflex sees the hand: τ ago (now with no delay).
        let delay = (s.reflex_delay / dt).round() as usize;
        if self.past.len() != delay {
            self.past = vec![(self.position, self.velocity); delay];
            self.next = 0;
        }
        let (seen_p, seen_v) = match self.past.get_mut(self.next) {
            Some(slot) => {
                let seen = *slot;
                *slot = (self.position, self.velocity);
                self.next = (self.next + 1) % delay;
                seen
            }
            None => (self.position, self.velocity),
        };
        let axes = Vector3::from(s.arm_axes);
        let pull = |p: Vector3<f64>, v: Vector3<f64>| {
            (intent - p) * s.arm_stiffness + (intent_velocity - v) * s.arm_damping
        };
        let r = s.reflex_share;
        let arm = (pull(self.position, self.velocity) * (1.0 - r) + pull(seen_p, seen_v) * r)
            .component_mul(&axes);
        let accel = (arm - grip_force) / s.mass;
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The simulated hand against its closed form: the handle driven at
    /// x = A sin ωt on each axis (an anisotropic arm with a reflex delay),
    /// the grip force's phasor over whole periods matches −Z_h(jω) A to
    /// 2 % at the dither's tones and below (semi-implicit Euler at 1 kHz;
    /// at 5 Hz, near the hand-on-grip mode, it is 3.9 % off).
    #[test]
    fn grip_force_matches_the_closed_form_impedance() {
        let settings = HandSettings {
            arm_axes: [1.0, 2.5, 0.4],
            reflex_delay: 0.06,
            ..Default::default()
        };
        let dt = 0.001;
        for hz in [0.3, 0.9, 2.1] {
            let w = std::f64::consts::TAU * hz;
            let amp = 0.002;
            let start = IsometryMatrix3::identity();
            let mut hand = Hand::new(settings.clone(), &start);
            let intent = Vector3::zeros();
            let periods = 20.0;
            let n = (periods / hz / dt).round() as usize;
            let mut phasor = [Complex::new(0.0, 0.0); 3];
            for i in 0..4 * n {
                let t = i as f64 * dt;
                let mut handle = start;
                handle.translation.vector = Vector3::repeat(amp * (w * t).sin());
                let twist = Twist::new(Vector3::repeat(amp * w * (w * t).cos()), Vector3::zeros());
                let f = hand.step(dt, &intent, &handle, &twist).force;
                if i >= 3 * n {
                    // The last n ticks: transients gone.
                    let e = Complex::from_polar(2.0 / n as f64, -w * t);
                    for axis in 0..3 {
                        phasor[axis] += e * f[axis];
                    }
                }
            }
            let z = settings.impedance(w);
            for axis in 0..3 {
                // x = A sin ωt has the phasor −jA; F = −Z x.
                let want = -z[axis] * Complex::new(0.0, -amp);
                let rel = (phasor[axis] - want).norm() / want.norm();
                assert!(
                    rel < 0.02,
                    "{hz} Hz axis {axis}: {} against {want} ({:.1} %)",
                    phasor[axis],
                    100.0 * rel
                );
            }
        }
    }
}
