//! The null space of the tool's Jacobian: the damped pseudo-inverse J⁺,
//! the velocity-space projector I − J⁺J, the report's null-space torque
//! (I − J⁺J)Γ₀ of the pp, hybrid and stiffness laws, and the inertia of
//! self-motion the null-space damping is scaled by.

use nalgebra::{DMatrix, DVector, Matrix6, MatrixXx6};
use teleop_core::{Data, Model};

use super::SlaveController;

/// Damped least-squares pseudo-inverse J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ into `out` (n×6).
pub(crate) fn pseudo_inverse(j: &nalgebra::Matrix6xX<f64>, damping: f64, out: &mut MatrixXx6<f64>) {
    let mut jjt: Matrix6<f64> = teleop_core::manipulability::jjt(j);
    for i in 0..6 {
        jjt[(i, i)] += damping * damping;
    }
    let inv = teleop_core::ldlt::inverse6(&jjt).unwrap_or_else(Matrix6::zeros);
    let n = j.ncols();
    for r in 0..n {
        for c in 0..6 {
            let mut s = 0.0;
            for k in 0..6 {
                s += j[(k, r)] * inv[(k, c)];
            }
            out[(r, c)] = s;
        }
    }
}

/// The largest inertia of self-motion at `q`: λ_max of P M P with
/// P = I − J⁺J (the joint inertia seen moving along the null space of J),
/// so that −k_v q̇ with k_v = k × it damps self-motion at rate k there as
/// −k M q̇ would. The mean joint inertia tr M/n for an arm without self-motion.
pub(super) fn self_motion_inertia(
    model: &Model,
    data: &mut Data,
    q: &DVector<f64>,
    damping: f64,
) -> f64 {
    let n = model.nv();
    let m = teleop_core::crba::crba(model, data, q).clone();
    if n <= 6 {
        return m.trace() / n as f64;
    }
    teleop_core::jacobian::tip_jacobian(model, data, q);
    let mut pinv = MatrixXx6::zeros(n);
    pseudo_inverse(&data.jacobian, damping, &mut pinv);
    let p = DMatrix::identity(n, n) - &pinv * &data.jacobian;
    let pmp = &p * &m * &p;
    let pmp = (&pmp + pmp.transpose()) * 0.5;
    pmp.symmetric_eigenvalues().max()
}

impl SlaveController {
    /// The velocity-space projector I − J⁺J into `self.projector`, after `pinv`.
    pub(crate) fn velocity_projector(&mut self) {
        let n = self.model.nv();
        for r in 0..n {
            for c in 0..n {
                let mut s = if r == c { 1.0 } else { 0.0 };
                for k in 0..6 {
                    s -= self.pinv[(r, k)] * self.data.jacobian[(k, c)];
                }
                self.projector[(r, c)] = s;
            }
        }
    }

    /// τ += P Γ₀ with P the projector of the report for pp/hybrid/stiffness
    /// (I − J⁺J), or N when `dynamically_consistent_everywhere` is set.
    pub(crate) fn add_report_nullspace_torque(&mut self) {
        if self.config.redundancy.dynamically_consistent_everywhere {
            // N needs Λ and J̄: compute them now.
            self.projector.copy_from(&self.data.nullspace);
        } else {
            pseudo_inverse(
                &self.data.jacobian,
                self.config.controller.pinv_damping,
                &mut self.pinv,
            );
            self.velocity_projector();
        }
        self.projector
            .mul_to(&self.redundancy.gamma, &mut self.vec_a);
        self.tau += &self.vec_a;
    }
}
