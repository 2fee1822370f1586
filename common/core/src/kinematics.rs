//! Forward kinematics of every body frame, the tip and any link frame.
//!
//! ```text
//! base_from_body_i = base_from_body_{i−1} · parent_from_joint_i · motion_i(q_i)
//! S_i (revolute)  = (z_i, p_i × z_i),  z_i = R_i axis_i, p_i = body origin
//! S_i (prismatic) = (0, z_i)
//! ```
//! S_i is the joint's motion subspace in base coordinates at the base origin
//! [Featherstone 2008, §4.4 and table 4.1].

use nalgebra::{DVector, IsometryMatrix3, Rotation3, Translation3, Vector3};

use crate::model::{AxisKind, JointKind};
use crate::spatial::{Inertia, Motion};
use crate::{Data, Model};

/// The joint's own motion: rotation about or translation along its axis.
#[inline]
pub fn joint_motion(model: &Model, joint: usize, q: f64) -> IsometryMatrix3<f64> {
    let j = &model.joints[joint];
    match j.kind {
        JointKind::Prismatic => IsometryMatrix3::from_parts(
            Translation3::from(j.axis.into_inner() * q),
            Rotation3::identity(),
        ),
        _ => IsometryMatrix3::from_parts(
            Translation3::identity(),
            Rotation3::from_axis_angle(&j.axis, q),
        ),
    }
}

/// `base_from_parent · parent_from_joint · motion(q)`, built column by
/// column: the origin's rotation is a choice of signed columns when it is a
/// signed permutation ([`crate::model::Joint::origin_axes`]), and a rotation
/// about a coordinate axis changes two columns only.
#[inline]
fn body_pose(
    model: &Model,
    joint: usize,
    base_from_parent: &IsometryMatrix3<f64>,
    q: f64,
) -> IsometryMatrix3<f64> {
    let j = &model.joints[joint];
    let r = base_from_parent.rotation.matrix();
    let mut t = r * j.parent_from_joint.translation.vector + base_from_parent.translation.vector;
    let mut cols: [Vector3<f64>; 3] = match j.origin_axes {
        Some(axes) => [0, 1, 2].map(|k| r.column(axes[k].0) * axes[k].1),
        None => {
            let m = r * j.parent_from_joint.rotation.matrix();
            [0, 1, 2].map(|k| m.column(k).into_owned())
        }
    };
    if j.kind == JointKind::Prismatic {
        let a = j.axis.into_inner();
        t += (cols[0] * a.x + cols[1] * a.y + cols[2] * a.z) * q;
    } else {
        let (a, b) = match j.axis_kind {
            AxisKind::X => (1, 2),
            AxisKind::Y => (2, 0),
            AxisKind::Z => (0, 1),
            AxisKind::General => {
                let base_from_joint = IsometryMatrix3::from_parts(
                    Translation3::from(t),
                    Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&cols)),
                );
                return base_from_joint * joint_motion(model, joint, q);
            }
        };
        // R·Rk(θ): column a → c·a + s·b, column b → −s·a + c·b (k, a, b cyclic).
        let (s, c) = libm::sincos(j.axis_sign * q);
        let (col_a, col_b) = (cols[a], cols[b]);
        cols[a] = col_a * c + col_b * s;
        cols[b] = col_b * c - col_a * s;
    }
    IsometryMatrix3::from_parts(
        Translation3::from(t),
        Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&cols)),
    )
}

/// Poses of every body and of the tip, and the joint motion subspaces.
/// Results: `data.base_from_body`, `data.base_from_tip`, `data.motion_subspace`.
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &DVector<f64>) {
    debug_assert_eq!(q.len(), model.nv());
    let mut base_from_parent = IsometryMatrix3::identity();
    for (i, joint) in model.joints.iter().enumerate() {
        let base_from_body = body_pose(model, i, &base_from_parent, q[i]);
        // The axis in base coordinates: a column of the body's rotation when it is a coordinate axis.
        let r = base_from_body.rotation.matrix();
        let z = match joint.axis_kind {
            AxisKind::X => r.column(0) * joint.axis_sign,
            AxisKind::Y => r.column(1) * joint.axis_sign,
            AxisKind::Z => r.column(2) * joint.axis_sign,
            AxisKind::General => r * joint.axis.into_inner(),
        };
        data.motion_subspace[i] = match joint.kind {
            JointKind::Prismatic => Motion::new(Vector3::zeros(), z),
            _ => Motion::new(z, base_from_body.translation.vector.cross(&z)),
        };
        data.base_from_body[i] = base_from_body;
        base_from_parent = base_from_body;
    }
    data.base_from_tip = base_from_parent * model.body_from_tip;
}

/// Pose of a model frame (see [`Model::frame_index`]) after [`forward_kinematics`].
pub fn frame_pose(model: &Model, data: &Data, frame: usize) -> IsometryMatrix3<f64> {
    let f = &model.frames[frame];
    match f.body {
        Some(b) => data.base_from_body[b] * f.body_from_frame,
        None => f.body_from_frame,
    }
}

/// Recomputes each body's spatial inertia in base coordinates
/// (`data.body_inertia`), after [`forward_kinematics`].
pub fn update_body_inertias(model: &Model, data: &mut Data) {
    for (i, body) in model.bodies.iter().enumerate() {
        let x = &data.base_from_body[i];
        let r = x.rotation.matrix();
        let com = r * body.com + x.translation.vector;
        let i_com = rotate_symmetric(r, &body.inertia_about_com);
        data.body_inertia[i] = Inertia::from_com(body.inertia.mass, &com, &i_com);
    }
}

/// R S Rᵀ for a symmetric S: the upper triangle of (R S) Rᵀ, mirrored.
#[inline]
fn rotate_symmetric(
    r: &nalgebra::Matrix3<f64>,
    s: &nalgebra::Matrix3<f64>,
) -> nalgebra::Matrix3<f64> {
    let a = r * s;
    let e =
        |i: usize, j: usize| a[(i, 0)] * r[(j, 0)] + a[(i, 1)] * r[(j, 1)] + a[(i, 2)] * r[(j, 2)];
    let (xx, xy, xz, yy, yz, zz) = (e(0, 0), e(0, 1), e(0, 2), e(1, 1), e(1, 2), e(2, 2));
    nalgebra::Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
}
