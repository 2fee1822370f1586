//! Joint-limit avoidance (report eq. 2.16–2.17, the potential made continuous).
//!
//! The printed potential 0.5 η / (q_i − q_iᵈ)² jumps at the threshold; this
//! uses the continuous form (a design change; docs/REPORT.md, errata 7)
//! ```text
//! U_i = 0.5 η (1/d_i − 1/t)²   for d_i ≤ t,  0 otherwise
//! d_i = q_i − lower_i (near the lower limit) or upper_i − q_i (near the upper)
//! Γ_i = −∂U/∂q_i = η (1/d_i − 1/t) / d_i² · ∂d_i/∂q_i      (∂d/∂q = +1 or −1)
//! ```
//! U and its gradient are zero at d = t (continuous, no torque step), and
//! d is floored at t/100 so the torque stays finite beyond a limit.

use nalgebra::DVector;
use teleop_core::Model;

/// Adds `scale`·∇U to `out` (scale = −weight gives Γ₀ = −weight ∇U) and returns U.
pub fn add_gradient(
    model: &Model,
    q: &DVector<f64>,
    eta: f64,
    threshold: f64,
    scale: f64,
    out: &mut DVector<f64>,
) -> f64 {
    let mut u = 0.0;
    let floor = threshold * 0.01;
    for (i, j) in model.joints.iter().enumerate() {
        let l = j.limits;
        for (d, dd_dq) in [(q[i] - l.lower, 1.0), (l.upper - q[i], -1.0)] {
            if !d.is_finite() || d > threshold {
                continue;
            }
            let d = d.max(floor);
            let s = 1.0 / d - 1.0 / threshold;
            u += 0.5 * eta * s * s;
            // dU/dq = η s · (−1/d²) · ∂d/∂q
            out[i] += scale * (-eta * s / (d * d) * dd_dq);
        }
    }
    u
}

/// The potential alone (for finite-difference tests).
pub fn potential(model: &Model, q: &DVector<f64>, eta: f64, threshold: f64) -> f64 {
    let mut scratch = DVector::zeros(q.len());
    add_gradient(model, q, eta, threshold, 0.0, &mut scratch)
}
