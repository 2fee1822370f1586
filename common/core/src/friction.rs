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

    /// Adds τ_f(q̇) to `tau` (no allocation). A joint without Coulomb
    /// friction takes no `tanh` (16 ns each, 5 % of the remote tick on an arm
    /// whose URDF gives none): 0 · tanh(x) is 0 for every x.
    pub fn add_to(&self, qd: &DVector<f64>, tau: &mut DVector<f64>) {
        // Over slices: nalgebra's matrix iterators cost more than the sum.
        let terms = self.viscous.as_slice().iter().zip(self.coulomb.as_slice());
        let terms = terms.zip(qd.as_slice());
        for (t, ((b, f), v)) in tau.as_mut_slice().iter_mut().zip(terms) {
            *t += b * v; // s b_i q̇_i
            if *f != 0.0 {
                *t += f * (v / COMPENSATION_SMOOTHING).tanh(); // s f_i tanh(q̇_i / v_c)
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The sum against the module's formula, joint by joint, with and
    /// without Coulomb friction, at rest, slow, fast and infinite speeds.
    #[test]
    fn add_to_is_the_formula() {
        let friction = FrictionModel {
            viscous: DVector::from_vec(vec![0.1, 0.0, 0.3, 0.0, 0.2]),
            coulomb: DVector::from_vec(vec![0.0, 0.5, 0.7, 0.0, -0.0]),
        };
        for speed in [0.0, 0.01, -0.04, 0.3, -2.0, f64::INFINITY] {
            let qd = DVector::from_fn(5, |i, _| speed * (1.0 + i as f64));
            let mut tau = DVector::from_element(5, 1.0);
            friction.add_to(&qd, &mut tau);
            for i in 0..5 {
                let coulomb = if qd[i].is_finite() {
                    friction.coulomb[i] * (qd[i] / COMPENSATION_SMOOTHING).tanh()
                } else {
                    friction.coulomb[i] * qd[i].signum()
                };
                let expected = 1.0 + friction.viscous[i] * qd[i] + coulomb;
                assert!(
                    expected == tau[i] || (expected.is_nan() && tau[i].is_nan()),
                    "joint {i} at {speed}: {} against {expected}",
                    tau[i]
                );
            }
        }
    }
}
