//! Hybrid control (report eq. 4.7).
//!
//! ```text
//! τ = K_ps J⁺ e + K_vs J⁺ ė + (I − J⁺J) Γ₀ + g        K_ps, K_vs joint-space (diagonal)
//! steady state: J̄ᵀ K_ps J⁺ (x_s − x_m) = F_s          (4.9): stiffness varies with q
//! ```
//! J⁺ is the damped least-squares inverse Jᵀ(JJᵀ + λ²I)⁻¹; Γ₀ carries the
//! null damping −k_v q̇ of eq. 5.33.
//!
//! Local analysis (eq. 5.34–5.37): linearised at rest, M δq̈ = −K_ps J⁺J δq
//! − (K_vs J⁺J + k_v (I − J⁺J)) δq̇ (the report's 5.35 prints δq in the
//! damping term: δq̇ is meant). The report's step to 5.37 treats K_ps Q
//! (Q = J⁺J) as if it acted like K_ps on range(Q); with K_ps diagonal and not
//! uniform, K_ps Q is not symmetric, so 5.37 does not follow and the proof
//! is incomplete: M⁻¹ K_ps Q could have eigenvalues off the positive reals.
//! The measured spectrum (`table2::report_local_matrix`, equal to the
//! finite-difference linearisation) has every eigenvalue in the left
//! half-plane at every configuration tried on the shipped slave.
//! Erratum: +J̄ᵀ τ_null on the left of 4.8 is −J̄ᵀ τ_null (see stiffness).

use nalgebra::Vector6;

use super::{pseudo_inverse, SlaveController};

impl SlaveController {
    pub(crate) fn hybrid_torque(&mut self, e: &Vector6<f64>, ed: &Vector6<f64>) {
        pseudo_inverse(
            &self.data.jacobian,
            self.config.controller.pinv_damping,
            &mut self.pinv,
        );
        let n = self.model.nv();
        for i in 0..n {
            let mut dq = 0.0;
            let mut dqd = 0.0;
            for k in 0..6 {
                dq += self.pinv[(i, k)] * e[k];
                dqd += self.pinv[(i, k)] * ed[k];
            }
            // τ = K_ps J⁺ e + K_vs J⁺ ė + g (4.7)
            self.tau[i] = self.joint_stiffness[i] * dq
                + self.joint_damping[i] * dqd
                + self.data.gravity_torque[i];
        }
        self.add_report_nullspace_torque(); // + (I − J⁺J) Γ₀ (4.7)
    }
}
