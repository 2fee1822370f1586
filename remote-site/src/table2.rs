//! Table 2 of the report by measurement (see [`run`]).

use std::sync::Arc;

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use teleop_common::{jacobian::tip_jacobian, opspace::sigma_min_from_transpose, Data, Model};

/// `count` configurations spread over the workspace of `model`, deterministic
/// in `seed`: inside the joint limits with a margin of 0.3 rad, the tool above
/// the base plane (z > 0.15 m) and in front of nothing singular
/// (σ_min(J) > 0.05).
pub fn spread_configurations(model: &Arc<Model>, count: usize, seed: u64) -> Vec<DVector<f64>> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut data = Data::new(model);
    let mut out = Vec::new();
    let mut tries = 0;
    while out.len() < count && tries < 100_000 {
        tries += 1;
        let q = DVector::from_iterator(
            model.nv(),
            model.joints.iter().map(|j| {
                let (lo, hi) = teleop_common::model::finite_range(&j.limits, std::f64::consts::PI);
                let margin = (0.3f64).min(0.25 * (hi - lo));
                rng.random_range(lo + margin..=hi - margin)
            }),
        );
        tip_jacobian(model, &mut data, &q);
        let z = data.base_from_tip.translation.z;
        let jt = data.jacobian.transpose();
        if z > 0.15 && sigma_min_from_transpose(&jt) > 0.05 {
            out.push(q);
        }
    }
    out
}
