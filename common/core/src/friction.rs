//! Joint friction as the URDF states it (`<dynamics damping friction>`),
//! for controllers that compensate it:
//!
//! ```text
//! τ_f,i = s (b_i q̇_i + f_i tanh(q̇_i / v_c))
//! ```
//! b viscous (N·m·s/rad), f Coulomb (N·m), s the compensated fraction.
//! The smoothing speed v_c is wider than a simulation's or a drive's own, so
//! that near rest the compensation stays below the friction it cancels (it
//! never pushes a joint that is not moving).
//!
//! **Sampled.** The compensation uses the q̇ of the tick and holds it for
//! the period: against the plant's continuous friction that is a delayed
//! negative damping. A slave cancels all of it (the pair matrix, docs/PAIRS.md);
//! a haptic master keeps some viscous friction ([`FrictionModel::keeping_viscous`]),
//! because the sampled coupling leaks a little energy that the joints' own
//! friction absorbs (measured: master6's 0.002 N·m·s/rad cancelled, the
//! Liapunov function rose by a fifth after the operator let go).

use nalgebra::DVector;

use crate::Model;

/// Smoothing speed of the Coulomb term (rad/s or m/s).
pub const COMPENSATION_SMOOTHING: f64 = 0.05;

/// A joint friction model to compensate, sized once.
#[derive(Clone, Debug, PartialEq)]
pub struct FrictionModel {
    pub viscous: DVector<f64>,
    pub coulomb: DVector<f64>,
}

impl FrictionModel {
    /// `fraction` (in [0, 1]) of the URDF's friction.
    pub fn from_urdf(model: &Model, fraction: f64) -> Self {
        Self {
            viscous: DVector::from_iterator(
                model.nv(),
                model.joints.iter().map(|j| fraction * j.damping),
            ),
            coulomb: DVector::from_iterator(
                model.nv(),
                model.joints.iter().map(|j| fraction * j.friction),
            ),
        }
    }

    /// Leaves `keep` (N·m·s/rad) of each joint's viscous friction
    /// uncompensated: a haptic master keeps it as passivity margin.
    pub fn keeping_viscous(mut self, keep: f64) -> Self {
        for b in self.viscous.iter_mut() {
            *b = (*b - keep).max(0.0);
        }
        self
    }

    /// Adds τ_f(q̇) to `tau` (no allocation).
    pub fn add_to(&self, qd: &DVector<f64>, tau: &mut DVector<f64>) {
        for i in 0..tau.len() {
            tau[i] +=
                self.viscous[i] * qd[i] + self.coulomb[i] * (qd[i] / COMPENSATION_SMOOTHING).tanh();
        }
    }

    /// Whether there is anything to compensate.
    pub fn is_zero(&self) -> bool {
        self.viscous
            .iter()
            .chain(self.coulomb.iter())
            .all(|x| *x == 0.0)
    }
}
