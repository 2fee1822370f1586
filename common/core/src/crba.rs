//! Composite rigid-body algorithm: the joint-space inertia M(q)
//! [Featherstone 2008, §6.2 and table 6.2; Walker and Orin 1982].
//!
//! In base coordinates the composite inertia of the subtree from body i to
//! the tip is a plain sum, and
//! ```text
//! Ic_i = I_i + Ic_{i+1},   F = Ic_i S_i,   M_ji = M_ij = S_jᵀ F   (j ≤ i)
//! ```

use nalgebra::DVector;
use wide::f64x2;

use crate::kinematics::{forward_kinematics, update_body_inertias};
use crate::spatial::Inertia;
use crate::{Data, Model};

/// M(q) from body inertias and motion subspaces already in `data`.
pub fn crba_pass(model: &Model, data: &mut Data) {
    let n = model.nv();
    // The running composite stays a local: reading back the one just stored
    // would stall on store forwarding.
    let mut ic = Inertia::ZERO;
    for i in (0..n).rev() {
        ic.add_assign(&data.body_inertia[i]);
        data.composite_inertia[i] = ic;
        let f = ic.mul_motion(&data.motion_subspace[i]);
        // Column i down to the diagonal and row i up to it, together
        // (nalgebra's `fill_lower_triangle_with_upper_triangle` afterwards
        // was a fifth of CRBA).
        let m = data.mass_matrix.as_mut_slice();
        // S_j · F in two-lane SIMD (`wide`: SSE2 on x86-64, NEON on
        // aarch64); scalar, these dot products were a third of the pass.
        let f = [
            f64x2::new([f.angular.x, f.angular.y]),
            f64x2::new([f.angular.z, f.linear.x]),
            f64x2::new([f.linear.y, f.linear.z]),
        ];
        for (j, s) in data.motion_subspace[..=i].iter().enumerate() {
            let v = (f64x2::new([s.angular.x, s.angular.y]) * f[0]
                + f64x2::new([s.angular.z, s.linear.x]) * f[1]
                + f64x2::new([s.linear.y, s.linear.z]) * f[2])
                .reduce_add();
            m[i * n + j] = v;
            m[j * n + i] = v;
        }
    }
}

/// Gravity torque g(q) into `data.gravity_torque` from the composite
/// inertias [`crba_pass`] leaves: with q̇ = q̈ = 0 every body's spatial
/// acceleration in the RNEA is the base's a_g = (0, −g), so the force
/// carried across joint i is Ic_i a_g and
/// ```text
/// g_i = S_iᵀ Ic_i a_g = ω_i · (−h_i × g) − v_i · (m_i g)     (S_i = (ω_i, v_i))
/// ```
/// with m_i and h_i the mass and first moment of the subtree from body i:
/// n steps of a dozen products, in place of a second RNEA pass.
pub fn gravity_from_composites(model: &Model, data: &mut Data) {
    let g = model.gravity;
    for (i, (ic, s)) in data
        .composite_inertia
        .iter()
        .zip(&data.motion_subspace)
        .enumerate()
    {
        data.gravity_torque[i] =
            -s.angular.dot(&ic.first_moment.cross(&g)) - s.linear.dot(&g) * ic.mass;
    }
}

/// Joint-space inertia M(q) (report eq. 2.1), into `data.mass_matrix`.
pub fn crba<'a>(model: &Model, data: &'a mut Data, q: &DVector<f64>) -> &'a nalgebra::DMatrix<f64> {
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    crba_pass(model, data);
    &data.mass_matrix
}
