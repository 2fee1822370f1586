//! The simulated arm: sensor statics, saturation, determinism, energy.

use std::sync::Arc;

use nalgebra::{DVector, Vector3};
use teleop_core::{arm_io::ArmIo, rnea::gravity_torque, ChainSpec, Data, Model};
use teleop_sim::{Environment, FtSensorSettings, Obstacle, Shape, SimArm, SimArmSettings};

fn slave() -> Arc<Model> {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/slave7.urdf");
    Arc::new(Model::from_urdf_file(p, &ChainSpec::default()).unwrap())
}

fn home() -> DVector<f64> {
    DVector::from_vec(vec![0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
}

fn with_sensor() -> SimArmSettings {
    SimArmSettings {
        sensor: Some(FtSensorSettings::default()),
        ..Default::default()
    }
}

#[test]
fn sensor_reads_the_tool_weight_at_rest() {
    let model = slave();
    let mut arm = SimArm::new(
        model.clone(),
        with_sensor(),
        Environment::default(),
        &home(),
    )
    .unwrap();
    let mut data = Data::new(&model);
    let g = gravity_torque(&model, &mut data, &home()).clone();
    arm.write_torques(&g).unwrap();
    arm.step(0.001);
    let w = arm.read_wrist_wrench().unwrap().wrench_in_sensor;
    // 0.15 kg probe below the sensor: 1.4715 N downwards in the base frame.
    let x = arm.tool_pose();
    let base_from_sensor_rot = x.rotation; // the tool frame is parallel to the sensor frame
    let f_base = base_from_sensor_rot * w.force;
    assert!(
        (f_base - Vector3::new(0.0, 0.0, -0.15 * 9.81)).norm() < 1e-3,
        "{f_base}"
    );
}

#[test]
fn sensor_sees_contact_force_transported_to_its_frame() {
    let model = slave();
    let mut arm = SimArm::new(
        model.clone(),
        with_sensor(),
        Environment::default(),
        &home(),
    )
    .unwrap();
    let x = arm.tool_pose();
    let p = x.translation.vector;
    // A floor just touching the tool sphere 2 mm deep.
    arm.environment = Environment::new(vec![Obstacle {
        shape: Shape::Plane {
            point: [0.0, 0.0, p.z - 0.015 + 0.002],
            normal: [0.0, 0.0, 1.0],
        },
        stiffness: 5000.0,
        damping: 0.0,
        friction: 0.0,
    }]);
    // Hold the arm still against gravity and the 10 N floor force, so the
    // tool does not accelerate: the sensor then sees contact minus weight.
    let mut data = Data::new(&model);
    let g = gravity_torque(&model, &mut data, &home()).clone();
    teleop_core::jacobian::tip_jacobian(&model, &mut data, &home());
    let push = nalgebra::Vector6::new(0.0, 0.0, 10.0, 0.0, 0.0, 0.0);
    let tau = g - data.jacobian.tr_mul(&push);
    arm.write_torques(&tau).unwrap();
    arm.step(0.00025);
    let w = arm.read_wrist_wrench().unwrap().wrench_in_sensor;
    let f_base = x.rotation * w.force;
    assert!(arm.state.qd.amax() < 1e-9, "the arm stays at rest");
    // 10 N up from the floor, 1.47 N of tool weight down.
    assert!((f_base.z - (10.0 - 0.15 * 9.81)).abs() < 0.05, "{f_base}");
    assert!(arm.contact.active);
}

#[test]
fn torques_saturate_at_the_effort_limit() {
    let model = slave();
    let mut arm = SimArm::new(
        model.clone(),
        SimArmSettings::default(),
        Environment::default(),
        &home(),
    )
    .unwrap();
    arm.write_torques(&DVector::from_element(7, 1000.0))
        .unwrap();
    arm.step(0.001);
    for (t, j) in arm.applied_torques().iter().zip(&model.joints) {
        assert_eq!(*t, j.limits.effort);
    }
    assert!(arm
        .write_torques(&DVector::from_element(7, f64::NAN))
        .is_err());
    assert!(arm.write_torques(&DVector::from_element(6, 0.0)).is_err());
}

#[test]
fn same_seed_same_trajectory_with_noise() {
    let run = |seed| {
        let mut s = with_sensor();
        s.seed = seed;
        s.sensor.as_mut().unwrap().noise_std = [0.5; 6];
        s.sensor.as_mut().unwrap().cutoff_hz = 100.0;
        let mut arm = SimArm::new(slave(), s, Environment::default(), &home()).unwrap();
        let mut trace = Vec::new();
        for k in 0..200 {
            let w = arm
                .read_wrist_wrench()
                .map(|w| w.wrench_in_sensor.force.x)
                .unwrap_or(0.0);
            arm.write_torques(&DVector::from_element(7, (k as f64 * 0.1).sin() + w * 0.01))
                .unwrap();
            arm.step(0.001);
            trace.push(arm.state.q.clone());
        }
        trace
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
}

#[test]
fn free_motion_without_friction_keeps_energy() {
    // No gravity, no friction, no torque, away from limits: the symplectic
    // integrator keeps kinetic energy within a small bounded error.
    let mut m = (*slave()).clone();
    m.gravity = Vector3::zeros();
    for j in &mut m.joints {
        j.damping = 0.0;
        j.limits.lower = f64::NEG_INFINITY;
        j.limits.upper = f64::INFINITY;
    }
    let model = Arc::new(m);
    let mut arm = SimArm::new(
        model.clone(),
        SimArmSettings::default(),
        Environment::default(),
        &home(),
    )
    .unwrap();
    let qd = DVector::from_vec(vec![0.3, -0.2, 0.4, 0.1, -0.5, 0.2, 0.6]);
    arm.reset(&home(), &qd);
    let mut data = Data::new(&model);
    let energy = |arm: &SimArm, data: &mut Data| {
        let mm = teleop_core::crba::crba(&model, data, &arm.state.q).clone();
        0.5 * arm.state.qd.dot(&(&mm * &arm.state.qd))
    };
    let e0 = energy(&arm, &mut data);
    for _ in 0..2000 {
        arm.step(0.001);
    }
    let e1 = energy(&arm, &mut data);
    assert!(((e1 - e0) / e0).abs() < 2e-3, "{e0} → {e1}");
}
