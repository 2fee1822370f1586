//! Null-motion stabilisation (report eq. 2.22): Γ₀ = −k_null M q̇, required
//! for every redundant arm (self-motion is otherwise undamped).

use nalgebra::{DMatrix, DVector};

/// Adds −k M q̇ to `out`, using `scratch` (n) for M q̇.
pub fn add_torque(
    mass: &DMatrix<f64>,
    qd: &DVector<f64>,
    k: f64,
    scratch: &mut DVector<f64>,
    out: &mut DVector<f64>,
) {
    mass.mul_to(qd, scratch);
    out.axpy(-k, scratch, 1.0);
}
