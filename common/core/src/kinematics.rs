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
    // Columns are chosen and turned by value, never through an index into an
    // array just written: such a load stalls on store forwarding (a third of
    // the pass in `perf` when it was written that way). The origin's signs
    // are carried beside the columns and applied with the joint's turn.
    let ([u0, u1, u2], signs) = match j.origin_axes {
        Some(axes) => {
            let (r0, r1, r2) = (
                r.column(0).into_owned(),
                r.column(1).into_owned(),
                r.column(2).into_owned(),
            );
            let pick = |index: usize| match index {
                0 => r0,
                1 => r1,
                _ => r2,
            };
            (
                axes.map(|(index, _)| pick(index)),
                axes.map(|(_, sign)| sign),
            )
        }
        None => {
            let m = r * j.parent_from_joint.rotation.matrix();
            ([0, 1, 2].map(|k| m.column(k).into_owned()), [1.0; 3])
        }
    };
    // R·Rk(θ): column a → c·a + s·b, column b → −s·a + c·b (k, a, b cyclic),
    // with a = σ_a u_a and b = σ_b u_b.
    let turn = |ua: Vector3<f64>, sa: f64, ub: Vector3<f64>, sb: f64| {
        let (s, c) = libm::sincos(j.axis_sign * q);
        (ua * (c * sa) + ub * (s * sb), ub * (c * sb) - ua * (s * sa))
    };
    let [s0, s1, s2] = signs;
    let (c0, c1, c2) = match (j.kind, j.axis_kind) {
        (JointKind::Prismatic, _) => {
            let (c0, c1, c2) = (u0 * s0, u1 * s1, u2 * s2);
            let a = j.axis.into_inner();
            t += (c0 * a.x + c1 * a.y + c2 * a.z) * q;
            (c0, c1, c2)
        }
        (_, AxisKind::X) => {
            let (c1, c2) = turn(u1, s1, u2, s2);
            (u0 * s0, c1, c2)
        }
        (_, AxisKind::Y) => {
            let (c2, c0) = turn(u2, s2, u0, s0);
            (c0, u1 * s1, c2)
        }
        (_, AxisKind::Z) => {
            let (c0, c1) = turn(u0, s0, u1, s1);
            (c0, c1, u2 * s2)
        }
        (_, AxisKind::General) => {
            let base_from_joint = IsometryMatrix3::from_parts(
                Translation3::from(t),
                Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
                    u0 * s0,
                    u1 * s1,
                    u2 * s2,
                ])),
            );
            return base_from_joint * joint_motion(model, joint, q);
        }
    };
    IsometryMatrix3::from_parts(
        Translation3::from(t),
        Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[c0, c1, c2])),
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
        let mass = body.inertia.mass;
        let h = com * mass;
        // R I_c Rᵀ + m (|c|² 1 − c cᵀ) (parallel axes), the upper triangle
        // only and mirrored. With I_c = L Lᵀ (L lower triangular) and
        // B = R L, entry (i, j) = B_i · B_j − h_i c_j, plus h·c on the
        // diagonal.
        let l = &body.inertia_factor;
        let (r0, r1, r2) = (r.column(0), r.column(1), r.column(2));
        let b0 = r0 * l[(0, 0)] + r1 * l[(1, 0)] + r2 * l[(2, 0)];
        let b1 = r1 * l[(1, 1)] + r2 * l[(2, 1)];
        let b2 = r2 * l[(2, 2)];
        let hc = h.dot(&com);
        let e = |i: usize, j: usize| b0[i] * b0[j] + b1[i] * b1[j] + b2[i] * b2[j] - h[i] * com[j];
        let (xx, xy, xz, yy, yz, zz) = (
            e(0, 0) + hc,
            e(0, 1),
            e(0, 2),
            e(1, 1) + hc,
            e(1, 2),
            e(2, 2) + hc,
        );
        data.body_inertia[i] = Inertia {
            mass,
            first_moment: h,
            rotational: nalgebra::Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz),
        };
    }
}
