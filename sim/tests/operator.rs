//! The simulated operator at the master (`SimMaster`): the scenario's events,
//! clutch and intent, as the operator program and the lock-step harness both
//! run them.

use std::sync::Arc;

use nalgebra::DVector;
use teleop_core::arm_io::{ArmIo, JointState};
use teleop_core::{ChainSpec, Model};
use teleop_sim::{Environment, Scenario, SimArm, SimMaster};

fn master(scenario: &str) -> SimMaster {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let model = Arc::new(
        Model::from_urdf_file(format!("{root}/robots/master6.urdf"), &ChainSpec::default())
            .unwrap(),
    );
    let q0 = DVector::zeros(model.nv());
    let arm = SimArm::new(model, Default::default(), Environment::default(), &q0).unwrap();
    let text = std::fs::read_to_string(format!("{root}/config/scenarios/{scenario}.toml")).unwrap();
    SimMaster::new(arm, Some(Scenario::from_toml(&text, scenario).unwrap()))
}

/// Runs the master for `seconds` at 1 kHz with zero torques; the largest
/// hand force on the handle after `after` seconds (N).
fn hand_force_after(m: &mut SimMaster, seconds: f64, after: f64) -> f64 {
    let mut state = JointState::zeros(m.dof());
    let zero = DVector::zeros(m.dof());
    let mut largest: f64 = 0.0;
    for k in 0..(seconds * 1000.0) as usize {
        m.read_state(&mut state).unwrap();
        m.write_torques(&zero).unwrap();
        m.finish_tick(1e-3);
        if k as f64 * 1e-3 > after {
            largest = largest.max(m.arm.external_wrench.force.norm());
        }
    }
    largest
}

#[test]
fn the_release_event_lets_go_of_the_handle_at_its_time() {
    // release.toml: the hand lets go at 1.2 s while moving.
    let mut m = master("release");
    let before = hand_force_after(&mut m, 1.15, 0.5);
    assert!(
        m.operator.hand.grasped && before > 0.05,
        "holding: {before} N"
    );
    let after = hand_force_after(&mut m, 0.5, 0.06);
    assert!(!m.operator.hand.grasped, "still grasped at 1.65 s");
    let released = m.operator.released_at.expect("released");
    assert!((released - 1.2).abs() < 1e-6, "released at {released} s");
    assert_eq!(after, 0.0, "a released hand pushes with {after} N");
}

#[test]
fn the_clutch_opens_when_the_scenario_says() {
    let mut m = master("clutch");
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/scenarios/clutch.toml"
    ))
    .unwrap();
    let sc = Scenario::from_toml(&text, "clutch").unwrap();
    let [open, _] = sc.clutch_open[0];
    let mut state = JointState::zeros(m.dof());
    let zero = DVector::zeros(m.dof());
    let mut seen_open = false;
    for k in 0..((open + 0.1) * 1000.0) as usize {
        let t = k as f64 * 1e-3;
        m.read_state(&mut state).unwrap();
        let s = m.read_switches().expect("a master has switches");
        assert_eq!(s.clutch_closed, !sc.clutch_open_at(t), "at {t} s");
        seen_open |= !s.clutch_closed;
        m.write_torques(&zero).unwrap();
        m.finish_tick(1e-3);
    }
    assert!(seen_open);
}
