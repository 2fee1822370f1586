//! Composite rigid-body algorithm: the joint-space inertia M(q)
//! [Featherstone 2008, §6.2 and table 6.2; Walker and Orin 1982].
//!
//! In base coordinates the composite inertia of the subtree from body i to
//! the tip is a plain sum, and
//! ```text
//! Ic_i = I_i + Ic_{i+1},   F = Ic_i S_i,   M_ji = M_ij = S_jᵀ F   (j ≤ i)
//! ```

use nalgebra::DVector;

use crate::kinematics::{forward_kinematics, update_body_inertias};
use crate::{Data, Model};

/// M(q) from body inertias and motion subspaces already in `data`.
pub fn crba_pass(model: &Model, data: &mut Data) {
    let n = model.nv();
    for i in (0..n).rev() {
        let mut ic = data.body_inertia[i];
        if i + 1 < n {
            ic.add_assign(&data.composite_inertia[i + 1]);
        }
        data.composite_inertia[i] = ic;
        let f = ic.mul_motion(&data.motion_subspace[i]);
        // Column i down to the diagonal (contiguous); the lower triangle is mirrored below.
        let column = &mut data.mass_matrix.as_mut_slice()[i * n..i * n + i + 1];
        for (m, s) in column.iter_mut().zip(&data.motion_subspace[..=i]) {
            *m = s.dot(&f);
        }
    }
    data.mass_matrix.fill_lower_triangle_with_upper_triangle();
}

/// Joint-space inertia M(q) (report eq. 2.1), into `data.mass_matrix`.
pub fn crba<'a>(model: &Model, data: &'a mut Data, q: &DVector<f64>) -> &'a nalgebra::DMatrix<f64> {
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    crba_pass(model, data);
    &data.mass_matrix
}
