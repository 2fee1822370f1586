//! Impedance control (report eq. 4.14, with DESIGN.md errata 2 and 3).
//!
//! ```text
//! a* = M_d⁻¹ (K e + D ė + F_s)                    (ẍ_m = 0: the master sends pose and twist)
//! F  = Λ a* − F_s                                 (wrench feedback on)
//! F  = Λ a*                                       (wrench feedback off, the report's 4.14 with M_d = I)
//! τ  = Jᵀ F − Jᵀ Λ J̇ q̇ + C q̇ + g + N Γ₀           N = I − Jᵀ J̄ᵀ
//! ```
//! Substituting into Λ ẍ + μ + p = J̄ᵀ τ + F_s (task-space dynamics, report
//! eq. 2.9 with the environment's wrench F_s) gives, with feedback,
//! ```text
//! closed loop:  M_d ë + D ė + K e = −F_s,   e = x_m − x_s      (4.15 with F_ext = −F_s)
//! ```
//! a constant, decoupled impedance; N Γ₀ does not appear because J̄ᵀ N = 0.
//! Without feedback, ẍ = a* + Λ⁻¹ F_s: the steady-state stiffness is Λ M_d⁻¹ K,
//! which depends on the configuration (errata 3).

use nalgebra::{DVector, Vector6};

use super::{jacobian_transpose_times, SlaveController};

impl SlaveController {
    pub(crate) fn impedance_torque(
        &mut self,
        e: &Vector6<f64>,
        ed: &Vector6<f64>,
        f_s: &Vector6<f64>,
        _qd: &DVector<f64>,
    ) {
        let g = &self.config.impedance;
        let feedback = g.wrench_feedback;
        let mut a = Vector6::zeros();
        for i in 0..6 {
            let f = if feedback { f_s[i] } else { 0.0 };
            a[i] = (g.stiffness[i] * e[i] + g.damping[i] * ed[i] + f) / g.inertia[i];
        }
        let d = &self.data;
        let mut force = d.lambda * (a - d.bias_acceleration);
        if feedback {
            force -= f_s;
        }
        jacobian_transpose_times(&d.jacobian, &force, &mut self.tau, false);
        self.tau += &d.coriolis_torque;
        self.tau += &d.gravity_torque;
        d.nullspace.mul_to(&self.redundancy.gamma, &mut self.vec_b);
        self.tau += &self.vec_b;
    }
}
