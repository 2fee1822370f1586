//! Kinetic energy of an arm, T = ½ q̇ᵀ M(q) q̇ (M from the CRBA, report
//! eq. 2.1). For a non-redundant arm away from singularities it equals the
//! task-space form ½ ẋᵀ Λ ẋ with ẋ = J q̇ (eq. 2.4) that the Liapunov
//! function of eq. 3.12 is written with; the joint-space form needs no
//! inverse and holds for redundant arms and at singularities too.

use nalgebra::DVector;

use crate::crba::crba;
use crate::{Data, Model};

/// T = ½ q̇ᵀ M(q) q̇ (J); leaves M(q) in `data.mass_matrix` and the forward
/// kinematics at q in `data`. Allocation-free.
pub fn kinetic_energy(model: &Model, data: &mut Data, q: &DVector<f64>, qd: &DVector<f64>) -> f64 {
    let m = crba(model, data, q);
    let n = model.nv();
    let mut t = 0.0;
    for i in 0..n {
        let mut row = 0.0;
        for j in 0..n {
            row += m[(i, j)] * qd[j];
        }
        t += qd[i] * row;
    }
    0.5 * t
}
