//! One operator-site tick (`OperatorNode::tick`: state in, arm read, the
//! probe-method master and the map, torques out, command out) on master6,
//! over an arm that stands still; and the same tick with a Cartesian haptic
//! device as the master (`MasterIo::Device`), over a device that stands
//! still.
//! Usage: cargo bench -p operator-site --bench master_tick

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{DVector, IsometryMatrix3, Vector3};
use operator_site::{MasterIo, OperatorConfig, OperatorNode};
use teleop_core::arm_io::{ArmFault, HandleState, HapticDevice};
use teleop_core::{ChainSpec, Model, Twist, Wrench};
use teleop_link::messages::SlaveState;

fn bench(c: &mut Criterion) {
    let model = Arc::new(
        Model::from_urdf_file(
            concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/master6.urdf"),
            &ChainSpec::default(),
        )
        .unwrap(),
    );
    let mut n = OperatorNode::new(
        model,
        OperatorConfig::default(),
        &[1000.0, 1000.0, 1000.0, 30.0, 30.0, 30.0],
        &[109.5, 109.5, 109.5, 7.75, 7.75, 7.75],
    )
    .unwrap();
    let mut arm = MasterIo::arm(
        teleop_sim::StillArm {
            q: DVector::from_element(6, 0.1),
            qd: DVector::from_element(6, 0.05),
            wrench: None,
        },
        6,
    );
    let s = SlaveState {
        seq: 1,
        time: 0.0,
        pose: IsometryMatrix3::translation(0.5, 0.0, 0.4),
        twist: Twist::default(),
        wrench: Wrench::new(Vector3::new(1.0, 2.0, 3.0), Vector3::zeros()),
        holding: false,
        fault: 0,
        last_master_seq: 0,
        last_master_time: 0.0,
        last_master_received: 0.0,
        energy_in: 0.0,
        passivity: false,
        session: 5,
        gains_epoch: 0,
        wave: None,
    };
    let mut now = 0.0;
    // The passivity layer off, then on with no credit from the slave (its
    // controller acts on every tick that hands the operator energy).
    for mode in [
        teleop_link::passivity::PassivityMode::Off,
        teleop_link::passivity::PassivityMode::On,
    ] {
        n.config.passivity.mode = mode;
        c.bench_function(
            &format!("master6/operator_tick_passivity_{}", mode.name()),
            |b| {
                b.iter(|| {
                    now += 0.001;
                    let arrival = teleop_link::stream_filter::Arrival {
                        msg: s,
                        at: now,
                        age: 0.0,
                    };
                    std::hint::black_box(n.tick(now, Some(&arrival), &mut arm))
                })
            },
        );
    }
    n.config.passivity.mode = teleop_link::passivity::PassivityMode::Off;
    let mut device = MasterIo::device(StillDevice);
    c.bench_function("haptic/operator_tick_device", |b| {
        b.iter(|| {
            now += 0.001;
            let arrival = teleop_link::stream_filter::Arrival {
                msg: s,
                at: now,
                age: 0.0,
            };
            std::hint::black_box(n.tick(now, Some(&arrival), &mut device))
        })
    });
}

/// A haptic device held still at its centre, its dead-man held.
struct StillDevice;

impl HapticDevice for StillDevice {
    fn read_handle(&mut self, out: &mut HandleState) -> Result<(), ArmFault> {
        *out = HandleState::default();
        Ok(())
    }
    fn write_wrench(&mut self, wrench: &Wrench) -> Result<(), ArmFault> {
        std::hint::black_box(wrench);
        Ok(())
    }
}

criterion_group! {
    name = group;
    config = Criterion::default().warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(group);
