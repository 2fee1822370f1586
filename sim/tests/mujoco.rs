//! The MuJoCo plant (feature `mujoco`) against the project's own model and
//! against MuJoCo's own contact forces: both engines put every link in the
//! same place and compute the same mass matrix from the same URDF; the wrist
//! sensor reads what MuJoCo's contacts push on the tool; a wall's contact
//! stiffness is measured, not assumed.

use std::sync::Arc;

use nalgebra::{DVector, Vector3};
use rand::{Rng, SeedableRng};
use teleop_core::arm_io::{ArmIo, JointState};
use teleop_core::kinematics::{forward_kinematics, frame_pose};
use teleop_core::{ChainSpec, Data, Model};
use teleop_sim::mujoco::{MujocoArm, MujocoSettings};
use teleop_sim::{Environment, Obstacle, Shape};

const URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/slave7.urdf");

fn slave() -> Arc<Model> {
    Arc::new(Model::from_urdf_file(URDF, &ChainSpec::default()).unwrap())
}

fn plant(model: &Arc<Model>, env: &Environment, q0: &DVector<f64>) -> MujocoArm {
    MujocoArm::new(
        model.clone(),
        &std::fs::read_to_string(URDF).unwrap(),
        URDF,
        MujocoSettings {
            sensor_frame: Some("slave_ft_sensor".into()),
            ..Default::default()
        },
        env,
        q0,
        0.001,
    )
    .unwrap()
}

#[test]
fn both_engines_put_every_link_in_the_same_place_with_the_same_mass_matrix() {
    let model = slave();
    let n = model.nv();
    let mut arm = plant(&model, &Environment::default(), &DVector::zeros(n));
    let mut data = Data::new(&model);
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    for _ in 0..20 {
        let q = DVector::from_fn(n, |i, _| {
            let l = &model.joints[i].limits;
            rng.random_range(l.lower.max(-2.5)..l.upper.min(2.5))
        });
        arm.set_state(&q, &DVector::zeros(n));
        forward_kinematics(&model, &mut data, &q);
        for (i, j) in model.joints.iter().enumerate() {
            let b = arm.body_index(&j.child_link).unwrap();
            let (ours, theirs) = (data.base_from_body[i], arm.body_pose(b));
            let d = (ours.translation.vector - theirs.translation.vector).norm();
            let r = (ours.rotation.matrix() - theirs.rotation.matrix()).norm();
            assert!(d < 1e-9 && r < 1e-9, "{}: {d} m, {r}", j.child_link);
        }
        let tip = model.frame_index(&model.tip_link).unwrap();
        let d = (frame_pose(&model, &data, tip).translation.vector
            - arm.tool_pose().translation.vector)
            .norm();
        assert!(d < 1e-9, "the tool: {d} m");
        let m_ours = teleop_core::crba::crba(&model, &mut data, &q).clone();
        let m_theirs = arm.mass_matrix();
        let e = (&m_ours - &m_theirs).abs().max();
        assert!(
            e < 1e-9 * m_ours.abs().max(),
            "M differs by {e}:\n{m_ours}\n{m_theirs}"
        );
    }
}

/// Holds the tool still against a plane under it with a Cartesian spring
/// (gravity cancelled by the project's RNEA) and returns, at rest: the
/// penetration (m), MuJoCo's contact force on the tool (base frame), the
/// wrist sensor's force turned into the base frame.
fn press(push: f64) -> (f64, Vector3<f64>, Vector3<f64>) {
    let model = slave();
    let n = model.nv();
    let q0 = teleop_core::arm_defaults::start_configuration(&model).q;
    let mut data = Data::new(&model);
    forward_kinematics(&model, &mut data, &q0);
    let p0 = data.base_from_tip.translation.vector;
    let r = MujocoSettings::default().tool_radius;
    // A block whose top is 2 mm under the tool's sphere (a plane there
    // would cut the elbow).
    let top = p0.z - r - 0.002;
    let env = Environment::new(vec![Obstacle {
        shape: Shape::Box {
            center: [p0.x, p0.y, top - 0.05],
            half_extents: [0.05, 0.05, 0.05],
            rpy: [0.0; 3],
        },
        stiffness: 5000.0,
        damping: 20.0,
        friction: 0.0,
    }]);
    let mut arm = plant(&model, &env, &q0);
    let mut state = JointState::zeros(n);
    let sensor = model.frame_index("slave_ft_sensor").unwrap();
    let target = p0 - Vector3::z() * push;
    let mut speed = f64::INFINITY;
    for _ in 0..4000 {
        arm.read_state(&mut state).unwrap();
        forward_kinematics(&model, &mut data, &state.q);
        teleop_core::jacobian::compute_tip_jacobian(&model, &mut data);
        let p = data.base_from_tip.translation.vector;
        let j = data.jacobian.clone();
        let v = j.fixed_rows::<3>(0) * &state.qd;
        speed = v.norm();
        let f = (target - p) * 2000.0 - v * 60.0; // the spring and its damper
        let g = teleop_core::rnea::gravity_torque(&model, &mut data, &state.q).clone();
        let tau = g + j.fixed_rows::<3>(0).transpose() * f - &state.qd * 2.0;
        arm.write_torques(&tau).unwrap();
        arm.finish_tick(0.001);
    }
    assert!(speed < 1e-3, "the tool at rest: {speed} m/s");
    let (all, on_tool) = arm.contact_forces();
    assert!(
        (all - on_tool).norm() < 1e-9,
        "only the tool touches: {all} on the arm"
    );
    forward_kinematics(&model, &mut data, &state.q);
    let w = arm.read_wrist_wrench().unwrap().wrench_in_sensor;
    let reading = frame_pose(&model, &data, sensor).rotation * w.force;
    let depth = top - (arm.tool_pose().translation.vector.z - r);
    (depth, on_tool, reading)
}

#[test]
fn the_wrist_sensor_reads_what_the_contacts_push_and_the_wall_stiffness_is_measured() {
    let tool_weight = Vector3::new(0.0, 0.0, -9.81 * 0.15); // slave_tool's 0.15 kg, distal to the sensor
    let mut stiffness = Vec::new();
    for push in [0.01, 0.02] {
        let (depth, contact, reading) = press(push);
        // The contact pushes the tool up, out of the plane.
        assert!(
            contact.z > 5.0 && contact.xy().norm() < 1e-2 * contact.z,
            "{contact}"
        );
        // The sensor reads the tool's wrench on it: the contact plus the tool's weight.
        let e = (reading - (contact + tool_weight)).norm();
        assert!(
            e < 1e-3 * contact.norm(),
            "sensor {reading}, contact {contact}: {e} N apart"
        );
        assert!(depth > 0.0, "no penetration: {depth}");
        stiffness.push(contact.z / depth);
        eprintln!(
            "push {push} m: contact {:.3} N, penetration {:.4} mm, K = {:.0} N/m",
            contact.z,
            depth * 1e3,
            contact.z / depth
        );
    }
    // MuJoCo's soft contact with solref (−K_E, −B_E): linear in the depth,
    // its stiffness measured here (the controllers' bound of eq. 5.23 uses it).
    let (k1, k2) = (stiffness[0], stiffness[1]);
    assert!((k1 - k2).abs() < 0.05 * k2, "not linear: {k1} vs {k2} N/m");
}

/// The wrist sensor in motion: set both engines to the same random state,
/// apply the same joint torques (gravity plus up to ±5 N·m) for one control
/// period, and compare what each one's sensor reads: MuJoCo's `force` and
/// `torque` pair against the project's model of the tool's Newton–Euler
/// equation (`ft_sensor`). MuJoCo computes its sensors before its last
/// step's integration, half a step behind: a few per cent, not a sign or
/// a frame.
#[test]
fn the_sensor_reads_what_the_projects_sensor_model_reads_in_motion() {
    use teleop_sim::{FtSensorSettings, SimArm, SimArmSettings};
    let model = slave();
    let n = model.nv();
    let q0 = DVector::from_vec(vec![0.0, 0.3813, 0.0, -1.6271, 0.0, 1.8675, 0.0]);
    let mut mj = plant(&model, &Environment::default(), &q0);
    let settings = SimArmSettings {
        sensor: Some(FtSensorSettings {
            frame: "slave_ft_sensor".into(),
            ..Default::default()
        }),
        viscous_friction: vec![0.0; n],
        coulomb_friction: vec![0.0; n],
        ..Default::default()
    };
    let mut sim = SimArm::new(model.clone(), settings, Environment::default(), &q0).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let mut data = Data::new(&model);
    let zero = DVector::zeros(n);
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        let q = DVector::from_fn(n, |i, _| q0[i] + rng.random_range(-0.2..0.2));
        let qd = DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0));
        let tau = teleop_core::rnea::rnea(&model, &mut data, &q, &zero, &zero).clone()
            + DVector::from_fn(n, |_, _| rng.random_range(-5.0..5.0));
        mj.set_state(&q, &qd);
        sim.reset(&q, &qd);
        mj.write_torques(&tau).unwrap();
        sim.write_torques(&tau).unwrap();
        mj.finish_tick(0.001);
        sim.finish_tick(0.001);
        let a = mj.read_wrist_wrench().unwrap().wrench_in_sensor;
        let b = sim.read_wrist_wrench().unwrap().wrench_in_sensor;
        let ef = (a.force - b.force).norm() / b.force.norm();
        let et = (a.torque - b.torque).norm() / b.torque.norm();
        worst = worst.max(ef).max(et);
        assert!(
            ef < 0.08 && et < 0.08,
            "MuJoCo {a:?} against the model's {b:?}: {ef:.3}, {et:.3}"
        );
    }
    println!(
        "sensor in motion: MuJoCo within {:.1} % of the model",
        100.0 * worst
    );
}
