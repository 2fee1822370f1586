//! Partial derivatives ∂J/∂q_i of a point Jacobian, analytically
//! [Bruyninckx and De Schutter 1996; the "Jacobian Hessian" of a serial chain].
//!
//! With S_k = (ω_k, v_k) the motion subspaces in base coordinates at the base
//! origin, the columns of the point Jacobian at p are J_k = [v_k + ω_k × p; ω_k],
//! ∂S_k/∂q_i = S_i × S_k for i < k (0 otherwise) and ∂p/∂q_i = J_lin,i, so
//! ```text
//! ∂J_k,ang/∂q_i = [i < k] (S_i × S_k)_ang
//! ∂J_k,lin/∂q_i = [i < k] ((S_i × S_k)_lin + (S_i × S_k)_ang × p) + ω_k × J_lin,i
//! ```
//! The redundancy objectives of report eq. 2.20–2.21 need these.

use nalgebra::{Matrix6xX, Vector3};

use crate::spatial::Motion;

/// ∂J/∂q_i of the point Jacobian `jacobian` (of the point `p` on the last body
/// of the chain whose subspaces are `motion_subspace`), into `out` (6×n).
pub fn point_jacobian_partial(
    motion_subspace: &[Motion],
    jacobian: &Matrix6xX<f64>,
    p: &Vector3<f64>,
    i: usize,
    out: &mut Matrix6xX<f64>,
) {
    let si = &motion_subspace[i];
    let dp = Vector3::new(jacobian[(0, i)], jacobian[(1, i)], jacobian[(2, i)]);
    for (k, sk) in motion_subspace.iter().enumerate() {
        let mut lin = sk.angular.cross(&dp);
        let mut ang = Vector3::zeros();
        if i < k {
            let c = si.cross_motion(sk);
            lin += c.linear + c.angular.cross(p);
            ang = c.angular;
        }
        let mut col = out.column_mut(k);
        col[0] = lin.x;
        col[1] = lin.y;
        col[2] = lin.z;
        col[3] = ang.x;
        col[4] = ang.y;
        col[5] = ang.z;
    }
}
