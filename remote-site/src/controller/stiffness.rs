//! Stiffness control (report eq. 4.10).
//!
//! ```text
//! τ = Jᵀ [K_ps e + K_vs ė] + (I − J⁺J) Γ₀ + g
//! closed loop: Λ ẍ_s + K_vs ė̃ + K_ps ẽ − J̄ᵀ τ_null + μ = F_s,  ẽ = x_s − x_m      (4.11)
//! steady state: K_ps (x_s − x_m) = F_s   — stiffness K_ps everywhere (4.12)
//! ```
//! The transient is coupled through Λ, and the null-space torque reaches the
//! task through J̄ᵀ (I − J⁺J) ≠ 0, as the report notes. Erratum: the report
//! prints +J̄ᵀ τ_null on the left of 4.8 and 4.11; multiplying
//! M q̈ + C q̇ + g = τ + Jᵀ F_s by J̄ᵀ puts it on the right, so it is −J̄ᵀ τ_null
//! on the left. Null damping: Γ₀ ∋ −k_v q̇ (eq. 5.2), under which V of eq. 5.3
//! has V̇ = −ẋᵀ K_vs ẋ − k_v q̇ᵀ (I − J⁺J) q̇ ≤ 0 (5.14; tests/liapunov.rs).

use nalgebra::Vector6;

use super::{jacobian_transpose_times, SlaveController};

impl SlaveController {
    pub(crate) fn stiffness_torque(&mut self, e: &Vector6<f64>, ed: &Vector6<f64>) {
        let g = &self.setup.gains;
        let f = Vector6::from_fn(|i, _| g.task_stiffness[i] * e[i] + g.task_damping[i] * ed[i]); // K_ps e + K_vs ė
        jacobian_transpose_times(&self.data.jacobian, &f, &mut self.tau, false); // τ = Jᵀ [K_ps e + K_vs ė] (4.10)
        self.tau += &self.data.gravity_torque; // + g (4.10)
        self.add_report_nullspace_torque();
    }
}
