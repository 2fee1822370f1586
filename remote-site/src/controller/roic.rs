//! Reduced-order impedance controller (report eq. 4.17–4.22, errata 5–6).
//!
//! The impedance law without the Coriolis, centrifugal and J̇ terms, and with
//! the diagonal M̃ = diag(M) in place of the inertia:
//! ```text
//! b  = a* − J M̃⁻¹ Γ₀,   a* = M_d⁻¹ (K e + D ė + F_s)             (4.18)
//! z  = arg min zᵀ M̃ z  subject to J z = b  = J̄_M̃ b                 (4.19)
//!    = q̇_p + k q̇_h,  k = −(q̇_pᵀ M̃ q̇_h)/(q̇_hᵀ M̃ q̇_h)                (4.20–4.21, errata 5)
//! τ  = M̃ z + g + Γ₀ − Jᵀ F_s                                        (4.22, errata 6: M z, not M⁻¹ z)
//! ```
//! q̇_p = J⁺ b is a particular solution and q̇_h spans the null space of J; for
//! one degree of redundancy that is the report's scheme; for more the same
//! minimiser is J̄_M̃ b = M̃⁻¹Jᵀ(J M̃⁻¹ Jᵀ)⁻¹ b (equal for one, tested).
//! At rest Jᵀ F_s cancels the environment and the task obeys K e + F_s = 0:
//! constant stiffness; in motion the closed loop is only approximately the
//! impedance (M̃ ≠ M, no Coriolis), which is Table 2's "approximately decoupled".

use nalgebra::{Matrix6, Vector6};

use super::{jacobian_transpose_times, pseudo_inverse, SlaveController};

impl SlaveController {
    pub(crate) fn roic_torque(&mut self, e: &Vector6<f64>, ed: &Vector6<f64>, f_s: &Vector6<f64>) {
        let n = self.model.nv();
        // a* with the sensor reading fed back as it is: the ROIC's actual
        // acceleration is not a* (M̃ ≠ M), so the impedance law's algebraic
        // removal of the tool's inertia does not apply (measured: it makes
        // the ROIC worse).
        let feedback = self.config.impedance.wrench_feedback;
        let (mut b, f_hat) = self.desired_acceleration(e, ed, f_s, false); // a* = M_d⁻¹ (K e + D ė + F_s)
                                                                           // b = a* − J M̃⁻¹ Γ₀ (4.18)
        let j = &self.data.jacobian;
        for k in 0..n {
            let w = self.redundancy.gamma[k] / self.mass_diag[(k, k)];
            for r in 0..6 {
                b[r] -= j[(r, k)] * w;
            }
        }
        // z = arg min zᵀ M̃ z subject to J z = b (4.19–4.21, errata 5)
        minimum_inertia_solution(
            j,
            &self.mass_diag,
            &b,
            self.config.controller.pinv_damping,
            &mut self.pinv,
            &mut self.vec_a,
            &mut self.vec_b,
        );
        for i in 0..n {
            // τ = M̃ z + g + Γ₀ (4.22, errata 6)
            self.tau[i] = self.mass_diag[(i, i)] * self.vec_a[i]
                + self.data.gravity_torque[i]
                + self.redundancy.gamma[i];
        }
        if feedback {
            jacobian_transpose_times(j, &(-f_hat), &mut self.tau, true); // − Jᵀ F_s (4.22)
        }
    }
}

/// z = arg min zᵀ M̃ z s.t. J z = b for diagonal M̃, into `z`.
/// One degree of redundancy: the particular + homogeneous scheme of eq. 4.19–4.21;
/// otherwise J̄_M̃ b. `pinv` and `scratch` are buffers.
pub fn minimum_inertia_solution(
    j: &nalgebra::Matrix6xX<f64>,
    mass_diag: &nalgebra::DMatrix<f64>,
    b: &Vector6<f64>,
    pinv_damping: f64,
    pinv: &mut nalgebra::MatrixXx6<f64>,
    z: &mut nalgebra::DVector<f64>,
    scratch: &mut nalgebra::DVector<f64>,
) {
    let n = j.ncols();
    if n == 7 {
        // q̇_p = J⁺ b (undamped least squares for an exact particular solution).
        pseudo_inverse(j, 0.0, pinv);
        for r in 0..n {
            z[r] = (0..6).map(|k| pinv[(r, k)] * b[k]).sum();
        }
        // q̇_h: the column of I − J⁺J with the largest diagonal entry spans the null space.
        let mut best = (0, -1.0);
        for c in 0..n {
            let d = 1.0 - (0..6).map(|k| pinv[(c, k)] * j[(k, c)]).sum::<f64>();
            if d > best.1 {
                best = (c, d);
            }
        }
        let c = best.0;
        for r in 0..n {
            let jpj: f64 = (0..6).map(|k| pinv[(r, k)] * j[(k, c)]).sum();
            scratch[r] = if r == c { 1.0 } else { 0.0 } - jpj;
        }
        let mut num = 0.0;
        let mut den = 0.0;
        for r in 0..n {
            num += z[r] * mass_diag[(r, r)] * scratch[r];
            den += scratch[r] * mass_diag[(r, r)] * scratch[r];
        }
        let k = if den > 0.0 { -num / den } else { 0.0 };
        for r in 0..n {
            z[r] += k * scratch[r];
        }
        let _ = pinv_damping;
    } else {
        // J̄_M̃ b = M̃⁻¹ Jᵀ (J M̃⁻¹ Jᵀ)⁻¹ b
        let mut a = Matrix6::zeros();
        for r in 0..6 {
            for c in 0..6 {
                a[(r, c)] = (0..n)
                    .map(|k| j[(r, k)] * j[(c, k)] / mass_diag[(k, k)])
                    .sum();
            }
        }
        for i in 0..6 {
            a[(i, i)] += pinv_damping * pinv_damping;
        }
        let y = teleop_core::ldlt::solve6(&a, b).unwrap_or_else(Vector6::zeros);
        for k in 0..n {
            z[k] = (0..6).map(|r| j[(r, k)] * y[r]).sum::<f64>() / mass_diag[(k, k)];
        }
    }
}
