//! Property tests (proptest) over random configurations and velocities of the 7-DOF slave.

mod support;

use nalgebra::DVector;
use proptest::prelude::*;
use support::*;
use teleop_core::{aba::aba, crba::crba, pose::pose_error, rnea::rnea, Data, Model};

fn state(model: &Model) -> impl Strategy<Value = (Vec<f64>, Vec<f64>, Vec<f64>)> {
    let n = model.nv();
    let q: Vec<_> = model
        .joints
        .iter()
        .map(|j| j.limits.lower..=j.limits.upper)
        .collect();
    (
        q,
        prop::collection::vec(-3.0..3.0f64, n),
        prop::collection::vec(-10.0..10.0f64, n),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn mass_matrix_spd_and_aba_inverts_rnea((q, qd, qdd) in state(&slave())) {
        let model = slave();
        let mut data = Data::new(&model);
        let (q, qd, qdd) = (DVector::from_vec(q), DVector::from_vec(qd), DVector::from_vec(qdd));
        let m = crba(&model, &mut data, &q).clone();
        prop_assert!((&m - m.transpose()).amax() < 1e-12);
        prop_assert!(m.clone().cholesky().is_some());
        let tau = rnea(&model, &mut data, &q, &qd, &qdd).clone();
        let back = aba(&model, &mut data, &q, &qd, &tau).clone();
        prop_assert!((&back - &qdd).amax() < 1e-9 * (1.0 + qdd.amax()));
        // Kinetic energy is positive for any nonzero velocity.
        prop_assert!(qd.dot(&(&m * &qd)) > 0.0 || qd.amax() == 0.0);
    }

    #[test]
    fn pose_error_of_a_pose_with_itself_is_zero((q, _, _) in state(&slave())) {
        let model = slave();
        let mut data = Data::new(&model);
        teleop_core::kinematics::forward_kinematics(&model, &mut data, &DVector::from_vec(q));
        let e = pose_error(&data.base_from_tip, &data.base_from_tip);
        prop_assert!(e.amax() < 1e-12);
    }
}
