//! One remote tick with its plant: the impedance controller's step plus one
//! control period of physics, on the project's simulator and on MuJoCo
//! (feature `mujoco`), the slave holding a pose in free space.
//! Usage: cargo bench -p remote-site --features mujoco --bench plant

use criterion::{criterion_group, criterion_main, Criterion};
use remote_site::lockstep::{default_slave, fixed, slave_home, SlaveRig};
use remote_site::{ControllerKind, RemoteConfig};
use teleop_sim::Environment;

fn bench(c: &mut Criterion) {
    let model = default_slave();
    let config = RemoteConfig::default();
    let q0 = slave_home();
    let mut mujoco = remote_site::lockstep::default_mujoco_rig(
        ControllerKind::Impedance,
        &Environment::default(),
    );
    let reference = fixed(mujoco.arm.tool_pose());
    c.bench_function("mujoco/impedance_tick_with_plant", |b| {
        b.iter(|| mujoco.tick(Some(&reference)))
    });
    let mut sim = SlaveRig::new(
        model,
        config,
        ControllerKind::Impedance,
        &q0,
        Environment::default(),
    )
    .unwrap();
    let reference = fixed(sim.arm.tool_pose());
    c.bench_function("sim/impedance_tick_with_plant", |b| {
        b.iter(|| sim.tick(Some(&reference)))
    });
}

criterion_group! {
    name = group;
    config = Criterion::default().warm_up_time(std::time::Duration::from_millis(500)).measurement_time(std::time::Duration::from_secs(2));
    targets = bench
}
criterion_main!(group);
