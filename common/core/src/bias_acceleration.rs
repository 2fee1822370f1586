//! Bias acceleration J̇(q, q̇) q̇ of the tip (or of any point of a body).
//!
//! With q̈ = 0 and no gravity, the spatial acceleration of body b is
//! A_b = Σ_{k ≤ b} V_k × S_k q̇_k (the RNEA forward pass). The classical
//! acceleration of a point p fixed in b is then
//! ```text
//! a_p = A_b,lin + A_b,ang × p + ω_b × v_p,   v_p = V_b,lin + ω_b × p
//! J̇ q̇ = (a_p, A_b,ang)   (linear, angular), base frame
//! ```
//! which is ẍ − J q̈ with q̈ = 0 (report eq. 2.6, errata 1).

use nalgebra::{DVector, Vector3, Vector6};

use crate::kinematics::forward_kinematics;
use crate::spatial::Motion;
use crate::{Data, Model};

/// Velocities and q̈ = 0 accelerations of every body into `data.velocity` /
/// `data.acceleration`, after forward kinematics.
pub fn velocity_pass(model: &Model, data: &mut Data, qd: &DVector<f64>) {
    let mut v = Motion::ZERO;
    let mut a = Motion::ZERO;
    for i in 0..model.nv() {
        let vj = data.motion_subspace[i].scaled(qd[i]);
        v = v.add(&vj);
        a = a.add(&v.cross_motion(&vj));
        data.velocity[i] = v;
        data.acceleration[i] = a;
    }
}

/// J̇q̇ of the point `p` (base frame) of `body`, from `data.velocity` and
/// `data.acceleration` filled with q̈ = 0 and no gravity.
pub fn point_bias_acceleration(data: &Data, body: usize, p: &Vector3<f64>) -> Vector6<f64> {
    let v = &data.velocity[body];
    let a = &data.acceleration[body];
    let vp = v.velocity_at(p);
    let ap = a.velocity_at(p) + v.angular.cross(&vp);
    Vector6::new(ap.x, ap.y, ap.z, a.angular.x, a.angular.y, a.angular.z)
}

/// Tip J̇q̇ into `data.bias_acceleration`.
pub fn bias_acceleration<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    qd: &DVector<f64>,
) -> &'a Vector6<f64> {
    forward_kinematics(model, data, q);
    velocity_pass(model, data, qd);
    let p = data.base_from_tip.translation.vector;
    data.bias_acceleration = point_bias_acceleration(data, model.nv() - 1, &p);
    &data.bias_acceleration
}
