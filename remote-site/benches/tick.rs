//! One slave-controller tick on the 7-DOF slave, every redundancy objective on.
//! Usage: cargo bench -p remote-site --bench tick

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{DVector, Vector3};
use remote_site::lockstep::{default_slave, slave_home};
use remote_site::{ControllerKind, RemoteConfig, SlaveController, SlaveReference};
use std::hint::black_box;
use teleop_common::arm_io::WristWrench;
use teleop_common::{Twist, Wrench};

fn bench(c: &mut Criterion) {
    let model = default_slave();
    let q0 = slave_home() + DVector::from_element(7, 0.1);
    let mut g = c.benchmark_group("slave7");
    for kind in ControllerKind::ALL {
        let mut cfg = RemoteConfig {
            redundancy: remote_site::lockstep::every_objective(),
            ..Default::default()
        };
        cfg.controller.kind = kind;
        let mut ctl = SlaveController::new(model.clone(), cfg, &q0).unwrap();
        let qd = DVector::from_element(7, 0.05);
        let mut data = teleop_common::Data::new(&model);
        teleop_common::kinematics::forward_kinematics(&model, &mut data, &q0);
        let reference = SlaveReference {
            pose: data.base_from_tip,
            twist: Twist::new(Vector3::new(0.01, 0.0, 0.0), Vector3::zeros()),
            elbow: Some(Vector3::new(0.1, 0.2, 0.5)),
        };
        let wrench = WristWrench {
            wrench_in_sensor: Wrench::new(
                Vector3::new(1.0, -2.0, 3.0),
                Vector3::new(0.1, 0.0, 0.0),
            ),
        };
        g.bench_function(format!("{}_tick_all_objectives", kind.name()), |b| {
            b.iter(|| {
                ctl.step(&q0, &qd, Some(&wrench), Some(&reference), 0.001);
                black_box(&ctl.tau);
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = group;
    config = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(group);
