//! Impedance control (report eq. 4.14, with errata 2 and 3 of docs/REPORT.md).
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

use nalgebra::{DVector, Matrix3, Vector3, Vector6};
use teleop_core::opspace::j_minv_times;
use teleop_core::spatial::{skew, Inertia, Motion};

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
        let tool = &self.tool_about_tip;
        let a = solve_less_tool(&g.inertia, tool, &rhs)
            .unwrap_or_else(|| Vector6::from_fn(|i, _| rhs[i] / g.inertia[i])); // (M_d − I_t) a* = …
        let i_a = tool
            .mul_motion(&Motion::from_task_vector(&a))
            .to_task_vector(); // I_t a*
        let f_hat = w_s + i_a + self.tool_bias; // F̂_s = W_s + I_t a* + b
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

/// Solves (M_d − I_t) x = r, M_d = diag(`inertia`), I_t the tool's spatial
/// inertia about the tool point in task order, by the Schur complement of
/// its linear block:
/// ```text
/// M_d − I_t = [ A    H   ]    A = diag(d_lin) − m 1,  H = [m r]×  (Hᵀ = −H)
///             [ −H   C   ]    C = diag(d_ang) − I_p
/// S = C + H A⁻¹ H,   x_ang = S⁻¹ (r_ang + H A⁻¹ r_lin),   x_lin = A⁻¹ (r_lin − H x_ang)
/// ```
/// A 3×3 factorisation where the 6×6 one was 3 % of the remote tick. None
/// when A or S is not positive definite (M_d − I_t is not).
fn solve_less_tool(inertia: &[f64; 6], tool: &Inertia, r: &Vector6<f64>) -> Option<Vector6<f64>> {
    let a = Vector3::new(inertia[0], inertia[1], inertia[2]).add_scalar(-tool.mass);
    if !a.iter().all(|x| *x > 0.0) {
        return None;
    }
    let a_inv = a.map(|x| 1.0 / x);
    let h = skew(&tool.first_moment);
    let s = Matrix3::from_diagonal(&Vector3::new(inertia[3], inertia[4], inertia[5]))
        - tool.rotational
        + h * Matrix3::from_diagonal(&a_inv) * h; // S = C + H A⁻¹ H
    let (r_lin, r_ang): (Vector3<f64>, Vector3<f64>) =
        (r.fixed_rows::<3>(0).into(), r.fixed_rows::<3>(3).into());
    let x_ang = teleop_core::ldlt::solve::<3>(&s, &(r_ang + h * a_inv.component_mul(&r_lin)))?;
    let x_lin = a_inv.component_mul(&(r_lin - h * x_ang));
    Some(Vector6::new(
        x_lin.x, x_lin.y, x_lin.z, x_ang.x, x_ang.y, x_ang.z,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix6;

    /// The block solve against the 6×6 L D Lᵀ of M_d − I_t formed whole,
    /// for tools of different masses, offsets and inertias; and None where
    /// M_d − I_t is not positive definite.
    #[test]
    fn solve_less_tool_is_the_whole_solve() {
        let mut solved = 0;
        for k in 0..20 {
            let f = k as f64;
            let about_com =
                Matrix3::new(2.0, 0.3, -0.1, 0.3, 1.5, 0.2, -0.1, 0.2, 1.0) * (0.01 + 0.002 * f);
            let offset = Vector3::new((0.7 * f).sin(), (1.3 * f).cos(), 0.5 - 0.05 * f) * 0.08;
            let tool = Inertia::from_com(0.2 + 0.1 * f, &offset, &about_com);
            let inertia = [4.0, 3.0 + 0.1 * f, 5.0, 0.2, 0.15 + 0.01 * f, 0.3];
            let r = Vector6::from_fn(|i, _| ((i as f64) * 1.7 + f).sin() * 10.0);
            // I_t from the spatial algebra's (angular, linear) matrix, blocks swapped.
            let spatial = tool.to_matrix();
            let tool_task = Matrix6::from_fn(|r, c| spatial[((r + 3) % 6, (c + 3) % 6)]);
            let m = Matrix6::from_diagonal(&Vector6::from_row_slice(&inertia)) - tool_task;
            let whole = teleop_core::ldlt::solve6(&m, &r);
            let blocks = solve_less_tool(&inertia, &tool, &r);
            match (whole, blocks) {
                (Some(x), Some(y)) => {
                    assert!((x - y).amax() < 1e-10 * (1.0 + x.amax()), "{k}: {x} {y}");
                    assert!((m * y - r).amax() < 1e-10 * r.amax(), "{k}: residual");
                    solved += 1;
                }
                (None, None) => {}
                (x, y) => panic!("{k}: the whole solve {x:?}, the blocks {y:?}"),
            }
        }
        assert!(solved >= 10, "{solved} of 20 positive definite");
        // A tool heavier than the target inertia: refused.
        let tool = Inertia::from_com(5.0, &Vector3::new(0.0, 0.0, 0.1), &Matrix3::identity());
        let r = Vector6::from_element(1.0);
        assert!(solve_less_tool(&[4.0, 6.0, 6.0, 2.0, 2.0, 2.0], &tool, &r).is_none());
    }
}
