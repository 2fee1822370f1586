//! Zero allocations per controller tick, every objective on: 10 000 ticks of
//! each controller under a counting global allocator (allocation-counter).

use nalgebra::{DVector, Vector3};
use remote_site::lockstep::{default_slave, slave_home};
use remote_site::{ControllerKind, RemoteConfig, SlaveController, SlaveReference};
use teleop_common::arm_io::WristWrench;
use teleop_common::{Twist, Wrench};

#[test]
fn controller_ticks_do_not_allocate() {
    let model = default_slave();
    let q0 = slave_home() + DVector::from_element(7, 0.1);
    let red = remote_site::lockstep::every_objective();
    for kind in ControllerKind::ALL {
        let mut cfg = RemoteConfig {
            redundancy: red.clone(),
            ..Default::default()
        };
        cfg.controller.kind = kind;
        let mut ctl = SlaveController::new(model.clone(), cfg, &q0).unwrap();
        let mut data = teleop_common::Data::new(&model);
        teleop_common::kinematics::forward_kinematics(&model, &mut data, &q0);
        let reference = SlaveReference {
            pose: data.base_from_tip,
            twist: Twist::new(Vector3::new(0.01, 0.0, 0.0), Vector3::zeros()),
            elbow: Some(Vector3::new(0.1, 0.2, 0.5)),
        };
        let mut bad = reference;
        bad.pose.translation.x = f64::NAN;
        let wrench = WristWrench {
            wrench_in_sensor: Wrench::new(Vector3::new(1.0, -2.0, 3.0), Vector3::zeros()),
        };
        let qds: Vec<DVector<f64>> = (0..10)
            .map(|k| DVector::from_element(7, 0.01 * k as f64))
            .collect();
        ctl.step(&q0, &qds[0], Some(&wrench), Some(&reference), 0.001);
        let info = allocation_counter::measure(|| {
            for k in 0..10_000 {
                // Every 100th tick a bad reference: the hold path must not allocate either.
                let r = if k % 100 == 99 { &bad } else { &reference };
                let w = (k % 3 != 0).then_some(&wrench);
                ctl.step(&q0, &qds[k % 10], w, Some(r), 0.001);
            }
        });
        assert_eq!(
            info.count_total,
            0,
            "{}: {} allocations in 10 000 ticks",
            kind.name(),
            info.count_total
        );
    }
}
