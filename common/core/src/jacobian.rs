//! Frame Jacobians: the tip, any link frame, any point fixed in a link.
//!
//! ```text
//! J = [ J_v ]  rows 0–2: linear velocity of the point p, base frame
//!     [ J_ω ]  rows 3–5: angular velocity, base frame
//! column k (k ≤ body):  J_v,k = v_k + ω_k × p,  J_ω,k = ω_k   with S_k = (ω_k, v_k)
//! column k (k > body):  0
//! ```
//! (revolute: ω_k = z_k, v_k + ω_k × p = z_k × (p − o_k); prismatic: (z_k, 0)).

use nalgebra::{DVector, Matrix6xX, Vector3, Vector6};

use crate::kinematics::{forward_kinematics, frame_pose};
use crate::spatial::Motion;
use crate::{Data, Model};

/// Jacobian of the point `p_in_base` rigidly attached to `body` (None: the
/// base, an all-zero Jacobian), from the motion subspaces of forward
/// kinematics. Writes `out` (6×n).
pub fn point_jacobian(
    motion_subspace: &[Motion],
    body: Option<usize>,
    p_in_base: &Vector3<f64>,
    out: &mut Matrix6xX<f64>,
) {
    let last = body.map_or(0, |b| b + 1);
    for (k, s) in motion_subspace.iter().enumerate() {
        let mut col = out.column_mut(k);
        if k < last {
            let v = s.velocity_at(p_in_base);
            col[0] = v.x;
            col[1] = v.y;
            col[2] = v.z;
            col[3] = s.angular.x;
            col[4] = s.angular.y;
            col[5] = s.angular.z;
        } else {
            col.fill(0.0);
        }
    }
}

/// Tip Jacobian into `data.jacobian`, after forward kinematics.
pub fn compute_tip_jacobian(model: &Model, data: &mut Data) {
    let p = data.base_from_tip.translation.vector;
    point_jacobian(
        &data.motion_subspace,
        Some(model.nv() - 1),
        &p,
        &mut data.jacobian,
    );
}

/// Forward kinematics then the tip Jacobian, into `data.jacobian`.
pub fn tip_jacobian(model: &Model, data: &mut Data, q: &DVector<f64>) {
    forward_kinematics(model, data, q);
    compute_tip_jacobian(model, data);
}

/// Jacobian of a model frame's origin, or of a point given in that frame,
/// after forward kinematics. Writes `out` (6×n).
pub fn frame_jacobian(
    model: &Model,
    data: &Data,
    frame: usize,
    point_in_frame: &Vector3<f64>,
    out: &mut Matrix6xX<f64>,
) {
    let base_from_frame = frame_pose(model, data, frame);
    let p = base_from_frame * nalgebra::Point3::from(*point_in_frame);
    point_jacobian(
        &data.motion_subspace,
        model.frames[frame].body,
        &p.coords,
        out,
    );
}

/// ẋ = J q̇ into a Vector6 without allocating.
pub fn jacobian_times(j: &Matrix6xX<f64>, v: &DVector<f64>) -> Vector6<f64> {
    debug_assert_eq!(v.len(), j.ncols());
    let mut out = Vector6::zeros();
    for (column, vk) in j.as_slice().chunks_exact(6).zip(v.as_slice()) {
        for (o, c) in out.iter_mut().zip(column) {
            *o += c * vk;
        }
    }
    out
}

/// out += J_vᵀ f for the linear rows J_v of a 6×n Jacobian and a force f
/// (a point's Jacobian-transpose torque), over J's contiguous columns.
pub fn add_linear_transpose_times(j: &Matrix6xX<f64>, f: &Vector3<f64>, out: &mut DVector<f64>) {
    debug_assert_eq!(out.len(), j.ncols());
    for (o, column) in out
        .as_mut_slice()
        .iter_mut()
        .zip(j.as_slice().chunks_exact(6))
    {
        *o += column[0] * f.x + column[1] * f.y + column[2] * f.z;
    }
}

/// out = Jᵀ f (n) without allocating; `add` accumulates.
pub fn jacobian_transpose_times(
    j: &Matrix6xX<f64>,
    f: &Vector6<f64>,
    out: &mut DVector<f64>,
    add: bool,
) {
    debug_assert_eq!(out.len(), j.ncols());
    for (o, column) in out
        .as_mut_slice()
        .iter_mut()
        .zip(j.as_slice().chunks_exact(6))
    {
        let s: f64 = column.iter().zip(f.iter()).map(|(c, fr)| c * fr).sum();
        *o = if add { *o + s } else { s };
    }
}
