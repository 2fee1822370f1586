//! Manipulability measures of a 6×n Jacobian (report eq. 2.20–2.21)
//! [Yoshikawa 1985; Chiu 1988, "Task compatibility of manipulator postures"].
//!
//! ```text
//! w   = √det(J Jᵀ)                          Yoshikawa's manipulability
//! α_u = (uᵀ J Jᵀ u)^(−1/2)                  force transmission ratio along unit u
//! β_u = (uᵀ (J Jᵀ)⁻¹ u)^(−1/2)              velocity transmission ratio along unit u
//! ```
//! α_u is the force the tip exerts along u per unit joint-torque norm
//! (mechanical advantage); β_u the tip speed along u per unit joint-speed
//! norm. Weighted forms (report's J_m = W_f^−½ J W_r^½, J_v = W_x^½ J W_e^−½)
//! are obtained by passing the weighted Jacobian.

use nalgebra::{Matrix6, Matrix6xX, Vector6};

/// J Jᵀ of a 6×n Jacobian, without allocating.
pub fn jjt(jacobian: &Matrix6xX<f64>) -> Matrix6<f64> {
    // Σ_k J_k J_kᵀ over the contiguous columns (the rows of a column-major
    // J are strided: their 21 dot products were 3 % of the remote tick).
    // Summing the 21 entries of the upper triangle only measured slower:
    // 21 accumulators do not stay in registers.
    let mut out = Matrix6::zeros();
    for c in jacobian.column_iter() {
        let c = c.fixed_rows::<6>(0);
        out += c * c.transpose();
    }
    out
}

/// Yoshikawa's manipulability w = √det(J Jᵀ) (0 at a singularity or when n < 6).
pub fn yoshikawa(jacobian: &Matrix6xX<f64>) -> f64 {
    jjt(jacobian).determinant().max(0.0).sqrt()
}

/// Force transmission ratio α along the unit direction `u` (∞ if Jᵀu = 0).
pub fn force_transmission_ratio(jacobian: &Matrix6xX<f64>, u: &Vector6<f64>) -> f64 {
    let s = u.dot(&(jjt(jacobian) * u));
    if s > 0.0 {
        1.0 / s.sqrt()
    } else {
        f64::INFINITY
    }
}

/// Velocity transmission ratio β along the unit direction `u` (0 at a
/// singularity that blocks u).
pub fn velocity_transmission_ratio(jacobian: &Matrix6xX<f64>, u: &Vector6<f64>) -> f64 {
    velocity_ratio_with_direction(jacobian, u).map_or(0.0, |(_, beta)| beta)
}

/// z = (J Jᵀ)⁻¹ u and β = (uᵀ z)^(−1/2) (0 if uᵀ z ≤ 0), or None when J Jᵀ
/// is singular: the velocity ratio with the direction its gradient (report
/// eq. 2.21) is taken along.
pub fn velocity_ratio_with_direction(
    jacobian: &Matrix6xX<f64>,
    u: &Vector6<f64>,
) -> Option<(Vector6<f64>, f64)> {
    let z = crate::ldlt::solve6(&jjt(jacobian), u)?;
    let s = u.dot(&z);
    Some((z, if s > 0.0 { 1.0 / s.sqrt() } else { 0.0 }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against nalgebra's product, for arms with fewer and more joints than six.
    #[test]
    fn jjt_is_j_times_j_transpose() {
        for n in [1, 3, 6, 7, 9] {
            let j = Matrix6xX::from_fn(n, |r, c| ((r * 7 + c * 3) as f64 * 0.37).sin());
            let expected: Matrix6<f64> = &j * j.transpose();
            assert!((jjt(&j) - expected).amax() < 1e-14, "n = {n}");
        }
    }
}
