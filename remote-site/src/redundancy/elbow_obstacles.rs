//! Keeping the elbow out of configured regions (report §2, "if the elbow of
//! the arm has to avoid a certain region"), with the same continuous barrier
//! as the joint limits:
//! ```text
//! d  = |x_e − c| − R                     distance of the elbow to a sphere's surface
//! U  = 0.5 η (1/d − 1/ρ)²  for d ≤ ρ      ρ: influence distance
//! Γ₀ = −J_e,vᵀ ∇U = J_e,vᵀ η (1/d − 1/ρ)/d² n,   n = (x_e − c)/|x_e − c|
//! ```

use nalgebra::{DVector, Matrix6xX, Vector3};

use crate::config::Region;

/// Adds `weight`·Γ₀ to `out` and returns U (summed over regions).
pub fn add_torque(
    elbow_jacobian: &Matrix6xX<f64>,
    elbow: &Vector3<f64>,
    regions: &[Region],
    eta: f64,
    influence: f64,
    weight: f64,
    out: &mut DVector<f64>,
) -> f64 {
    let mut u = 0.0;
    for r in regions {
        let rel = elbow - Vector3::from(r.center);
        let dist = rel.norm();
        let d = (dist - r.radius).max(influence * 0.01);
        if d > influence || dist < 1e-12 {
            continue;
        }
        let s = 1.0 / d - 1.0 / influence;
        u += 0.5 * eta * s * s;
        let f = rel / dist * (weight * eta * s / (d * d));
        teleop_core::jacobian::add_linear_transpose_times(elbow_jacobian, &f, out);
        // J_e,vᵀ f
    }
    u
}
