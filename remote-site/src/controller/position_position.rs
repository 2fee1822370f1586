//! Position-position control (report eq. 4.2–4.3).
//!
//! ```text
//! q̇_D = J⁺(q_D) (ẋ_m + k_clik e_D) + (I − J⁺J)(q_D) K_q⁻¹ Γ₀,   e_D = x_m ⊖ x(q_D)
//! q_D = ∫ q̇_D dt                                                  (4.3b)
//! τ   = K_ps (q_D − q) + K_vs (q̇_D − q̇) + g                        (4.2)
//! steady state: J̄ᵀ K_ps (q_s − q_sᴰ) + F_ext = 0  — stiffness varies (4.5)
//! ```
//! Deviation from the printed 4.3a, stated: the pure integral of J⁺ẋ_m drifts
//! away from x_m (integration and linearisation error accumulate), so the
//! closed-loop inverse-kinematics term k_clik e_D keeps q_D on the master's
//! pose. The null-space term is a velocity here: Γ₀ divided by the joint
//! stiffness, so that a torque objective becomes the joint displacement
//! rate that would produce it. Null-motion damping is left to the joint PD.
//! Hold freezes q_D at the q of the tick the hold began (a held arm keeps
//! its joint stiffness against a load).

use nalgebra::DVector;
use teleop_core::jacobian::tip_jacobian;
use teleop_core::pose_error;
use teleop_core::Model;

use super::{pseudo_inverse, SlaveController, SlaveReference};

impl SlaveController {
    pub(crate) fn position_position_torque(
        &mut self,
        model: &Model,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        reference: &SlaveReference,
        dt: f64,
    ) {
        let n = model.nv();
        // q_D = q when the hold begins, then frozen while it lasts (and at the first tick).
        if !self.q_desired_ready || (self.status.holding && self.hold_began) {
            self.q_desired.copy_from(q);
            self.qd_desired.fill(0.0);
            self.q_desired_ready = true;
        }
        if !self.status.holding && !self.joint_target_held {
            tip_jacobian(model, &mut self.desired_data, &self.q_desired);
            let e_d = pose_error(&reference.pose, &self.desired_data.base_from_tip); // e_D = x_m ⊖ x(q_D)
            let v = reference.twist.to_vector() + e_d * self.config.joint.clik_gain; // ẋ_m + k_clik e_D
            pseudo_inverse(
                &self.desired_data.jacobian,
                self.config.controller.pinv_damping,
                &mut self.pinv,
            );
            // Null-space velocity (I − J⁺J) K⁻¹ Γ₀, without the damping term.
            for i in 0..n {
                self.vec_a[i] = self.redundancy.gamma[i] / self.joint_stiffness[i];
            }
            for r in 0..n {
                let mut s = 0.0;
                for k in 0..6 {
                    s += self.pinv[(r, k)] * v[k];
                }
                let mut null = self.vec_a[r];
                for c in 0..n {
                    let mut jpj = 0.0;
                    for k in 0..6 {
                        jpj += self.pinv[(r, k)] * self.desired_data.jacobian[(k, c)];
                    }
                    null -= jpj * self.vec_a[c];
                }
                self.qd_desired[r] = s + null; // q̇_D = J⁺ (ẋ_m + k_clik e_D) + (I − J⁺J) K_q⁻¹ Γ₀ (4.3a, amended)
            }
            for i in 0..n {
                self.q_desired[i] += self.qd_desired[i] * dt; // q_D = ∫ q̇_D dt (4.3b)
            }
        }
        for i in 0..n {
            // τ = K_ps (q_D − q) + K_vs (q̇_D − q̇) + g (4.2)
            self.tau[i] = self.joint_stiffness[i] * (self.q_desired[i] - q[i])
                + self.joint_damping[i] * (self.qd_desired[i] - qd[i])
                + self.data.gravity_torque[i];
        }
    }
}
