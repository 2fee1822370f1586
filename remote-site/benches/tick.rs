//! One slave-controller tick on the 7-DOF slave, every redundancy objective on.
//! Usage: cargo bench -p remote-site --bench tick

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{DVector, Vector3};
use remote_site::lockstep::{default_slave, slave_home};
use remote_site::{ControllerKind, RemoteConfig, SlaveController, SlaveReference};
use std::hint::black_box;
use teleop_core::arm_io::WristWrench;
use teleop_core::{Twist, Wrench};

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
        let mut data = teleop_core::Data::new(&model);
        teleop_core::kinematics::forward_kinematics(&model, &mut data, &q0);
        let reference = SlaveReference {
            pose: data.base_from_tip,
            twist: Twist::new(Vector3::new(0.01, 0.0, 0.0), Vector3::zeros()),
            elbow: Some(Vector3::new(0.1, 0.2, 0.5)),
            time: 0.0,
            received: 0.0,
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

    // The remote site's tick (`RemoteNode::tick`: command in, arm read,
    // controller, torques out, state out) with the passivity layer off and on
    // (no credit from the operator: it acts), over an arm that stands still.
    let mut g = c.benchmark_group("slave7_node");
    for mode in [
        teleop_link::passivity::PassivityMode::Off,
        teleop_link::passivity::PassivityMode::On,
    ] {
        let mut cfg = RemoteConfig {
            redundancy: remote_site::lockstep::every_objective(),
            ..Default::default()
        };
        cfg.passivity.mode = mode;
        let mut node = remote_site::node::RemoteNode::new(model.clone(), cfg, &q0).unwrap();
        let s0 = node.step(0.0, &q0, &DVector::zeros(7), None);
        let wrenches = [-8.0, 8.0].map(|f| WristWrench {
            wrench_in_sensor: Wrench::new(Vector3::new(f, f, f), Vector3::zeros()),
        });
        let mut arm = teleop_sim::StillArm {
            q: q0.clone(),
            qd: DVector::from_element(7, 0.02),
            wrench: None,
        };
        let mut state = teleop_core::arm_io::JointState::zeros(7);
        let mut cmd = teleop_link::messages::MasterCommand {
            seq: 0,
            time: 0.0,
            pose: s0.pose,
            twist: Twist::new(Vector3::new(0.05, 0.0, 0.0), Vector3::zeros()),
            elbow: None,
            engaged: true,
            enabled: true,
            session: 3,
            energy_in: 0.0,
            passivity: true,
            gains: None,
            remote: node.session,
            wave: None,
        };
        let mut k = 0u64;
        g.bench_function(
            format!("impedance_node_tick_passivity_{}", mode.name()),
            |b| {
                b.iter(|| {
                    k += 1;
                    let now = k as f64 * 0.001;
                    cmd.seq = k;
                    cmd.time = now;
                    arm.wrench = Some(wrenches[(k % 2) as usize]);
                    let arrival = teleop_link::stream_filter::Arrival {
                        msg: cmd,
                        at: now,
                        age: 0.0,
                    };
                    black_box(node.tick(now, Some(&arrival), &mut arm, &mut state));
                })
            },
        );
    }
    g.finish();

    // The ROS 2 hand-over a remote tick adds at 100 Hz (`--ros2`): the
    // schedule check every tick, the sample and the queue every tenth.
    let mut g = c.benchmark_group("slave7_ros2");
    let session = teleop_link::transport::open(&Default::default()).unwrap();
    let ros2 = teleop_site::ros2::Ros2::start(
        &session,
        &teleop_site::ros2::Ros2Settings {
            enabled: true,
            ..Default::default()
        },
        teleop_site::ros2::Ros2Topics {
            node: "bench".into(),
            arm: "slave".into(),
            model: model.clone(),
            pose_topic: "slave/tool_pose".into(),
            wrench_topic: "slave/wrench".into(),
            joints: true,
            description: None,
        },
    )
    .unwrap();
    let mut node =
        remote_site::node::RemoteNode::new(model.clone(), RemoteConfig::default(), &q0).unwrap();
    let s = node.step(0.0, &q0, &DVector::zeros(7), None);
    let mut state = teleop_core::arm_io::JointState::zeros(7);
    state.q.copy_from(&q0);
    let mut sample = teleop_site::ros2::Ros2Sample::default();
    let mut k = 0u64;
    g.bench_function("offer_per_tick_at_100_hz", |b| {
        b.iter(|| {
            k += 1;
            let t = k as f64 * 0.001;
            if ros2.wants(t) {
                remote_site::run::ros2_sample_of(&mut sample, t, &state, &node, &s, None);
                black_box(ros2.offer(&sample));
            }
        })
    });
    g.finish();
    black_box(ros2.finish());
}

criterion_group! {
    name = group;
    config = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(500))
        .measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(group);
