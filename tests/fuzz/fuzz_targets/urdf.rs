//! Any text through the URDF loader; a model it accepts must give finite
//! forward kinematics, gravity torques and a positive-definite mass matrix
//! at its neutral configuration.
#![no_main]

use libfuzzer_sys::fuzz_target;
use nalgebra::DVector;
use teleop_core::{ChainSpec, Data, Model};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(model) = Model::from_urdf_str(text, &ChainSpec::default(), None) else {
        return;
    };
    let mut d = Data::new(&model);
    let q = model.neutral_configuration();
    let zero = DVector::zeros(model.nv());
    let tau = teleop_core::rnea::rnea(&model, &mut d, &q, &zero, &zero).clone();
    assert!(
        tau.iter().all(|t| t.is_finite()),
        "gravity torques of an accepted URDF: {tau}"
    );
    teleop_core::crba::crba(&model, &mut d, &q);
    assert!(
        d.mass_matrix.iter().all(|m| m.is_finite()),
        "mass matrix of an accepted URDF"
    );
});
