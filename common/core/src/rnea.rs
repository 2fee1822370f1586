//! Recursive Newton–Euler algorithm in base coordinates
//! [Featherstone 2008, §5.3 and table 5.1; Luh, Walker, Paul 1980].
//!
//! ```text
//! forward,  i = 0..n−1:   V_i = V_{i−1} + S_i q̇_i                 V_{−1} = 0
//!                         A_i = A_{i−1} + S_i q̈_i + V_i × S_i q̇_i   A_{−1} = (0, −g)
//!                         F_i = I_i A_i + V_i ×* I_i V_i
//! backward, i = n−1..0:   τ_i = S_iᵀ F_i,   F_{i−1} += F_i
//! ```
//! Gravity enters as a fictitious upward acceleration of the base, so
//! τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (report eq. 2.1 without F_ext, plus gravity).

use nalgebra::DVector;

use crate::kinematics::{forward_kinematics, update_body_inertias};
use crate::spatial::Motion;
use crate::{Data, Model};

/// The recursion itself, after forward kinematics and body inertias.
/// `qd`/`qdd` of `None` mean zero; result in `data.tau`; velocities and
/// accelerations stay in `data.velocity` / `data.acceleration`.
pub fn rnea_pass(
    model: &Model,
    data: &mut Data,
    qd: Option<&DVector<f64>>,
    qdd: Option<&DVector<f64>>,
    with_gravity: bool,
) {
    let n = model.nv();
    let mut v = Motion::ZERO;
    let mut a = if with_gravity {
        Motion::new(nalgebra::Vector3::zeros(), -model.gravity)
    } else {
        Motion::ZERO
    };
    for i in 0..n {
        let s = data.motion_subspace[i];
        if let Some(qd) = qd {
            let vj = s.scaled(qd[i]);
            v = v.add(&vj);
            a = a.add(&v.cross_motion(&vj));
        }
        if let Some(qdd) = qdd {
            a = a.add(&s.scaled(qdd[i]));
        }
        let inertia = &data.body_inertia[i];
        let mut f = inertia.mul_motion(&a);
        if qd.is_some() {
            f.add_assign(&v.cross_force(&inertia.mul_motion(&v)));
        }
        data.velocity[i] = v;
        data.acceleration[i] = a;
        data.force[i] = f;
    }
    for i in (0..n).rev() {
        let f = data.force[i];
        data.tau[i] = data.motion_subspace[i].dot(&f);
        if i > 0 {
            data.force[i - 1].add_assign(&f);
        }
    }
}

/// Inverse dynamics τ = M(q) q̈ + C(q, q̇) q̇ + g(q), into `data.tau`.
pub fn rnea<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    qd: &DVector<f64>,
    qdd: &DVector<f64>,
) -> &'a DVector<f64> {
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    rnea_pass(model, data, Some(qd), Some(qdd), true);
    &data.tau
}

/// Gravity torque g(q), into `data.gravity_torque`.
pub fn gravity_torque<'a>(model: &Model, data: &'a mut Data, q: &DVector<f64>) -> &'a DVector<f64> {
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    rnea_pass(model, data, None, None, true);
    data.gravity_torque.copy_from(&data.tau);
    &data.gravity_torque
}

/// Nonlinear effects h = C(q, q̇) q̇ + g(q), into `data.nonlinear_effects`.
pub fn nonlinear_effects<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    qd: &DVector<f64>,
) -> &'a DVector<f64> {
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    rnea_pass(model, data, Some(qd), None, true);
    data.nonlinear_effects.copy_from(&data.tau);
    &data.nonlinear_effects
}

/// Coriolis and centrifugal torque C(q, q̇) q̇ (no gravity), into `data.coriolis_torque`.
pub fn coriolis_torque<'a>(
    model: &Model,
    data: &'a mut Data,
    q: &DVector<f64>,
    qd: &DVector<f64>,
) -> &'a DVector<f64> {
    forward_kinematics(model, data, q);
    update_body_inertias(model, data);
    rnea_pass(model, data, Some(qd), None, false);
    data.coriolis_torque.copy_from(&data.tau);
    &data.coriolis_torque
}
