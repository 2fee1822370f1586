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
//!
//! **The tool inside the sensor.** A wrist sensor does not measure F_s: it
//! measures W_s = F_s − (I_t ẍ + b), the environment's wrench minus the
//! inertial wrench of the tool below it (gravity removed statically). Feeding
//! W_s back as if it were F_s closes a loop on the tool's acceleration,
//! delayed by one sample, with gain (M_d⁻¹ − Λ⁻¹) I_t: where the arm is light
//! (Λ small, near singular directions) that gain exceeds one and the arm
//! goes unstable — seen in coupled runs as a runaway self-motion. Using
//! F̂_s = W_s + I_t a* + b with the same a* solves the loop algebraically:
//! ```text
//! (M_d − I_t) a* = K e + D ė + W_s + b,     F̂_s = W_s + I_t a* + b
//! ```
//! which is the closed loop above exactly when ẍ = a* (the tool's inertia is
//! part of the controlled inertia). M_d must exceed the tool's inertia.

use nalgebra::{DVector, Matrix6, Vector6};
use teleop_core::opspace::j_minv_times;

use super::{jacobian_transpose_times, SlaveController};

impl SlaveController {
    /// a* and F̂_s (see the module docs); `w_s` is the sensor reading with the
    /// tool's weight removed (zero without a sensor).
    pub(crate) fn desired_acceleration(
        &self,
        e: &Vector6<f64>,
        ed: &Vector6<f64>,
        w_s: &Vector6<f64>,
        compensate_tool: bool,
    ) -> (Vector6<f64>, Vector6<f64>) {
        let g = &self.setup.gains.impedance;
        let feedback = self.config.impedance.wrench_feedback;
        let mut rhs = Vector6::zeros();
        for i in 0..6 {
            rhs[i] = g.stiffness[i] * e[i] + g.damping[i] * ed[i]; // K e + D ė (4.14)
        }
        if !feedback {
            let a = Vector6::from_fn(|i, _| rhs[i] / g.inertia[i]); // a* = M_d⁻¹ (K e + D ė)
            return (a, Vector6::zeros());
        }
        if !compensate_tool {
            let a = Vector6::from_fn(|i, _| (rhs[i] + w_s[i]) / g.inertia[i]); // a* = M_d⁻¹ (K e + D ė + F_s) (4.14)
            return (a, *w_s);
        }
        rhs += w_s + self.tool_bias; // K e + D ė + W_s + b
        let m =
            Matrix6::from_diagonal(&Vector6::from_row_slice(&g.inertia)) - self.tool_inertia_task;
        let a = teleop_core::ldlt::solve6(&m, &rhs)
            .unwrap_or_else(|| Vector6::from_fn(|i, _| rhs[i] / g.inertia[i])); // (M_d − I_t) a* = …
        let f_hat = w_s + self.tool_inertia_task * a + self.tool_bias; // F̂_s = W_s + I_t a* + b
        (a, f_hat)
    }

    pub(crate) fn impedance_torque(
        &mut self,
        e: &Vector6<f64>,
        ed: &Vector6<f64>,
        f_s: &Vector6<f64>,
        _qd: &DVector<f64>,
    ) {
        let (a, f_hat) = self.desired_acceleration(e, ed, f_s, true);
        let d = &self.data;
        // F = Λ (a* − J̇ q̇) − F̂_s (4.14 with errata 3; the bias term is −Jᵀ Λ J̇ q̇ below).
        // τ = Jᵀ F + N Γ₀ + C q̇ + g with N Γ₀ = Γ₀ − Jᵀ J̄ᵀ Γ₀ (2.11, errata 4) and
        // J̄ᵀ Γ₀ = Λ J M⁻¹ Γ₀: one product with Λ, of a* − J̇ q̇ − J M⁻¹ Γ₀, one
        // with Jᵀ, and N never formed.
        let j_minv_gamma = j_minv_times(d, &self.redundancy.gamma, &mut self.vec_b);
        let mut force = d.lambda * (a - d.bias_acceleration - j_minv_gamma); // F − J̄ᵀ Γ₀
        if self.config.impedance.wrench_feedback {
            force -= f_hat;
        }
        jacobian_transpose_times(&d.jacobian, &force, &mut self.tau, false); // Jᵀ (F − J̄ᵀ Γ₀)
        self.tau += &self.redundancy.gamma; // + Γ₀
        self.tau += &d.coriolis_torque; // + C q̇
        self.tau += &d.gravity_torque; // + g
    }
}
