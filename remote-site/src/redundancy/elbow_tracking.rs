//! Elbow tracking (report eq. 2.18–2.19).
//!
//! ```text
//! U  = 0.5 (x_e − x_eᴰ)ᵀ K_s (x_e − x_eᴰ)          K_s = k I
//! Γ₀ = −J_e,vᵀ K_s (x_e − x_eᴰ)                     J_e,v: linear rows of the elbow Jacobian
//! ```

use nalgebra::{Matrix6xX, Vector3};

/// Adds Γ₀ to `out`; returns (U, |x_e − x_eᴰ|).
pub fn add_torque(
    elbow_jacobian: &Matrix6xX<f64>,
    elbow: &Vector3<f64>,
    target: &Vector3<f64>,
    stiffness: f64,
    out: &mut nalgebra::DVector<f64>,
) -> (f64, f64) {
    let e = elbow - target;
    let f = e * (-stiffness);
    teleop_core::jacobian::add_linear_transpose_times(elbow_jacobian, &f, out); // J_e,vᵀ f
    (0.5 * stiffness * e.norm_squared(), e.norm())
}
