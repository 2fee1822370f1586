//! The physics step comes from the arm: a light, damped distal link that the
//! fixed 0.25 ms step cannot integrate simulates, and a diverged state stops
//! the arm with an error that names the joint.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};
use teleop_core::{arm_io::ArmIo, crba::crba, ChainSpec, Data, Model};
use teleop_sim::{Environment, SimArm, SimArmSettings, StepLimit};

/// Two links; the second is a 20 g, 1 cm wrist with the URDF damping of a
/// geared joint (0.5 N·m·s/rad): b / I = 0.5 / 2.5e-6 = 2·10⁵ s⁻¹.
const LIGHT_WRIST: &str = r#"<robot name="light_wrist">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0 0 0.2"/><mass value="2.0"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.004"/></inertial>
  </link>
  <link name="wrist">
    <inertial><origin xyz="0 0 0.005"/><mass value="0.02"/>
      <inertia ixx="2.5e-6" ixy="0" ixz="0" iyy="2.5e-6" iyz="0" izz="2.5e-6"/></inertial>
  </link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="50" velocity="2"/>
    <dynamics damping="0.1"/></joint>
  <joint name="wrist_joint" type="revolute"><parent link="arm"/><child link="wrist"/>
    <origin xyz="0 0 0.4"/><axis xyz="1 0 0"/><limit lower="-2" upper="2" effort="1" velocity="3"/>
    <dynamics damping="0.5"/></joint>
</robot>"#;

fn light_wrist() -> Arc<Model> {
    Arc::new(Model::from_urdf_str(LIGHT_WRIST, &ChainSpec::default(), None).unwrap())
}

#[test]
fn a_light_damped_wrist_gets_a_step_it_can_integrate() {
    let model = light_wrist();
    let q0 = DVector::from_vec(vec![0.3, 0.5]);
    // The explicit damping update is unstable when h·λ(M⁻¹B) > 2: at the
    // default 0.25 ms this arm is far beyond it (what diverged before).
    let mut data = Data::new(&model);
    let m: DMatrix<f64> = crba(&model, &mut data, &q0).clone();
    let b = DMatrix::from_diagonal(&DVector::from_vec(vec![0.1, 0.5]));
    let lambda = (m.clone().try_inverse().unwrap() * b)
        .complex_eigenvalues()
        .iter()
        .map(|c| c.re)
        .fold(0.0, f64::max);
    assert!(
        2.5e-4 * lambda > 2.0,
        "the stress case: h λ = {}",
        2.5e-4 * lambda
    );
    let mut arm = SimArm::new(
        model,
        SimArmSettings::default(),
        Environment::default(),
        &q0,
    )
    .unwrap();
    let (h, why) = arm.physics_step_limit();
    assert_eq!(why, StepLimit::JointDamping);
    assert!(h * lambda <= 1.0 + 1e-9, "h λ = {}", h * lambda);
    // Two seconds falling under gravity with no torque: bounded, no failure.
    for _ in 0..2000 {
        arm.write_torques(&DVector::zeros(2)).unwrap();
        arm.finish_tick(1e-3);
    }
    assert!(arm.failure().is_none(), "{:?}", arm.failure());
    assert!(arm.state.qd.iter().all(|v| v.is_finite() && v.abs() < 20.0));
}

#[test]
fn the_shipped_arms_keep_the_default_step_at_their_starts() {
    for (urdf, home) in [
        ("slave7", vec![0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]),
        ("master6", vec![0.0; 6]),
    ] {
        let p = format!("{}/../robots/{urdf}.urdf", env!("CARGO_MANIFEST_DIR"));
        let model = Arc::new(Model::from_urdf_file(&p, &ChainSpec::default()).unwrap());
        let chosen = teleop_core::arm_defaults::start_configuration(&model).q;
        for q0 in [DVector::from_vec(home), chosen] {
            let arm = SimArm::new(
                model.clone(),
                SimArmSettings::default(),
                Environment::default(),
                &q0,
            )
            .unwrap();
            println!(
                "{urdf} at {:.2?}: {:?}",
                q0.as_slice(),
                arm.physics_step_limit()
            );
            assert_eq!(
                arm.physics_step_limit(),
                (2.5e-4, StepLimit::Setting),
                "{urdf}"
            );
        }
    }
}

#[test]
fn a_diverged_state_stops_the_arm_and_names_the_joint() {
    let model = light_wrist();
    let q0 = DVector::from_vec(vec![0.3, 0.5]);
    let mut arm = SimArm::new(
        model,
        SimArmSettings::default(),
        Environment::default(),
        &q0,
    )
    .unwrap();
    // A shoulder spun to 10⁴ rad/s (as a blown-up integration would leave it).
    arm.reset(&q0, &DVector::from_vec(vec![1e4, 0.0]));
    arm.write_torques(&DVector::zeros(2)).unwrap();
    arm.finish_tick(1e-3);
    let why = arm.failure().expect("diverged").to_string();
    assert!(
        why.contains("joint shoulder") && why.contains("diverged"),
        "{why}"
    );
    // Stopped where the last good step left it, and refusing commands.
    assert!(arm.stopped);
    assert!(arm.state.q.iter().all(|x| x.is_finite()));
    assert!(arm.write_torques(&DVector::zeros(2)).is_err());
    // A healthy arm reports nothing.
    let ok = SimArm::new(
        light_wrist(),
        SimArmSettings::default(),
        Environment::default(),
        &q0,
    )
    .unwrap();
    assert!(ok.failure().is_none());
}
