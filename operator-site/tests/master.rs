//! The master never exceeds its force limit; the tick allocates nothing; the
//! configuration is validated.

use std::sync::Arc;

use nalgebra::{DVector, IsometryMatrix3, Vector3};
use operator_site::{OperatorConfig, OperatorInput, OperatorNode};
use teleop_core::{ChainSpec, Model, Twist, Wrench};
use teleop_link::messages::SlaveState;

fn master() -> Arc<Model> {
    Arc::new(
        Model::from_urdf_file(
            concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/master6.urdf"),
            &ChainSpec::default(),
        )
        .unwrap(),
    )
}

fn config() -> OperatorConfig {
    OperatorConfig::from_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/operator.toml"
    )))
    .unwrap()
}

fn node() -> OperatorNode {
    OperatorNode::new(
        master(),
        config(),
        &[1000.0, 1000.0, 1000.0, 30.0, 30.0, 30.0],
        &[109.5, 109.5, 109.5, 7.75, 7.75, 7.75],
    )
    .unwrap()
}

fn slave_state(seq: u64, pose: IsometryMatrix3<f64>, wrench: Wrench) -> SlaveState {
    SlaveState {
        seq,
        time: seq as f64 * 0.001,
        pose,
        twist: Twist::default(),
        wrench,
        holding: false,
        fault: 0,
        last_master_seq: seq,
        last_master_time: 0.0,
        last_master_received: 0.0,
        energy_in: 0.0,
        passivity: false,
        session: 5,
        gains_epoch: 0,
        wave: None,
    }
}

#[test]
fn master_never_exceeds_its_force_limit_whatever_the_slave_reports() {
    let mut n = node();
    let q = DVector::from_element(6, 0.1);
    let qd = DVector::zeros(6);
    let limit = n.config.master.force_limit;
    let axis = n.config.master.axis_limit;
    let start = IsometryMatrix3::translation(0.5, 0.0, 0.4);
    let absurd: [f64; 4] = [1e3, 1e6, 1e12, -1e9];
    for (k, f) in absurd.iter().enumerate() {
        // A huge wrench and a far pose: the handle force stays inside its limits.
        let pose = IsometryMatrix3::translation(0.5 + f.signum() * 10.0, 0.0, 0.4);
        let w = Wrench::new(Vector3::new(*f, -f, *f), Vector3::new(*f, 0.0, -f));
        for t in 0..400 {
            let now = (k * 400 + t) as f64 * 0.001;
            n.receive(
                &slave_state((k * 400 + t) as u64, if t == 0 { start } else { pose }, w),
                now,
                now,
            );
            n.step(now, &q, &qd, &OperatorInput::default());
            let felt = n.master.status.felt;
            assert!(
                felt.force.norm() <= limit * (1.0 + 1e-12),
                "{}",
                felt.force.norm()
            );
            for i in 0..6 {
                assert!(felt.to_vector()[i].abs() <= axis[i] * (1.0 + 1e-12));
            }
            assert!(n.master.tau.iter().all(|t| t.is_finite()));
        }
        assert!(n.master.status.limited);
    }
}

#[test]
fn reflected_force_ramps_to_zero_when_the_slave_falls_silent() {
    let mut n = node();
    let q = DVector::from_element(6, 0.1);
    let qd = DVector::zeros(6);
    n.master.update_kinematics(&q, &qd);
    let w = Wrench::new(Vector3::new(4.0, 0.0, 0.0), Vector3::zeros());
    let pose = IsometryMatrix3::translation(0.5, 0.0, 0.4);
    for t in 0..500 {
        n.receive(&slave_state(t, pose, w), t as f64 * 0.001, t as f64 * 0.001);
        n.step(t as f64 * 0.001, &q, &qd, &OperatorInput::default());
    }
    let before = n.master.status.reflected.force.norm();
    assert!((before - 4.0 * n.map.force_scale).abs() < 1e-9, "{before}");
    // Silence: after the timeout the reflection ramps down over `reflection_ramp`.
    let mut last = before;
    for t in 500..1000 {
        n.step(t as f64 * 0.001, &q, &qd, &OperatorInput::default());
        let now = n.master.status.reflected.force.norm();
        assert!(
            now <= last + 1e-12,
            "the reflected force must not grow in silence"
        );
        last = now;
    }
    assert!(last == 0.0);
}

#[test]
fn master_tick_does_not_allocate() {
    let mut n = node();
    // The passivity controller on, so its path is counted too.
    n.config.passivity.mode = teleop_link::passivity::PassivityMode::On;
    let q = DVector::from_element(6, 0.1);
    let qd = DVector::from_element(6, 0.05);
    let s = slave_state(
        1,
        IsometryMatrix3::translation(0.5, 0.0, 0.4),
        Wrench::new(Vector3::new(1.0, 2.0, 3.0), Vector3::zeros()),
    );
    n.receive(&s, 0.0, 0.0);
    n.step(0.0, &q, &qd, &OperatorInput::default());
    let info = allocation_counter::measure(|| {
        for k in 0..10_000 {
            let now = k as f64 * 0.001;
            if k % 2 == 0 {
                n.receive(&s, now, now);
            }
            let input = OperatorInput {
                engaged: k % 1000 < 900,
                ..Default::default()
            };
            std::hint::black_box(n.step(now, &q, &qd, &input));
        }
    });
    assert_eq!(info.count_total, 0);
}

#[test]
fn wrong_configuration_values_are_refused_with_field_and_range() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/operator.toml"
    ))
    .unwrap();
    for (from, to, field) in [
        (
            "force_scale = 0.5",
            "force_scale = -0.5",
            "mapping.force_scale",
        ),
        (
            "force_limit = 10.0",
            "force_limit = 0.0",
            "master.force_limit",
        ),
        ("# radius = 0.78", "radius = nan", "boundary.radius"),
        ("period = 0.001", "period = 5.0", "period"),
        ("[boundary]", "[boundary]\nextra = 1", "extra"),
        (
            "force_limit = 3.3 ",
            "force_limit = -3.3 ",
            "device.force_limit",
        ),
        (
            "torque_limit = 0.0 ",
            "torque_limit = -1.0 ",
            "device.torque_limit",
        ),
        ("rate_hz = 1000.0 ", "rate_hz = 2000.0 ", "device.rate_hz"),
        (
            "topics = \"device\"",
            "topics = \"dev-ice\"",
            "device.topics",
        ),
    ] {
        assert!(text.contains(from), "{from}");
        let err = OperatorConfig::from_toml(&text.replacen(from, to, 1), "operator.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("operator.toml") && err.contains(field),
            "{err}"
        );
    }
    assert_eq!(config().master.alpha, 0.004);
}

/// Eq. 3.15 is an energy match: α ½ eᵀ K_ps e (slave, task axes) equals
/// ½ e_mᵀ K_pm e_m (master) for e_m = R_mapᵀ e, translation over s. With the
/// map turned 90° about z, anisotropic slave gains must land on the master's
/// swapped axes; turned 45°, no diagonal master gain exists and the node
/// refuses, naming the setting.
#[test]
fn coupling_gains_follow_the_maps_rotation() {
    let k_s = [800.0, 1200.0, 1000.0, 20.0, 40.0, 30.0];
    let d_s = [90.0, 110.0, 100.0, 6.0, 9.0, 7.0];
    let mut cfg = config();
    cfg.mapping.rotation_rpy = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
    let node = OperatorNode::new(master(), cfg.clone(), &k_s, &d_s).unwrap();
    let map = operator_site::TaskMap::new(&cfg.mapping);
    let (alpha, s) = (node.coupling.alpha, cfg.mapping.scale());
    for seed in 0..5 {
        let e = nalgebra::Vector6::from_fn(|i, _| ((seed * 6 + i) as f64 * 1.7).sin());
        let slave_energy = 0.5 * alpha * (0..6).map(|i| k_s[i] * e[i] * e[i]).sum::<f64>();
        let lin = map.rotation.inverse() * Vector3::new(e[0], e[1], e[2]) / s;
        let ang = map.rotation.inverse() * Vector3::new(e[3], e[4], e[5]);
        let e_m = [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z];
        let k_m = node.coupling.stiffness;
        let master_energy = 0.5 * (0..6).map(|i| k_m[i] * e_m[i] * e_m[i]).sum::<f64>();
        assert!(
            (slave_energy - master_energy).abs() < 1e-9 * slave_energy,
            "α·slave {slave_energy} vs master {master_energy} (K_pm {k_m:?})"
        );
    }
    cfg.mapping.rotation_rpy = [0.0, 0.0, std::f64::consts::FRAC_PI_4];
    let err = OperatorNode::new(master(), cfg, &k_s, &d_s).err().unwrap();
    assert!(err.to_string().contains("mapping.rotation_rpy"), "{err}");
}

/// The whole operator tick with adaptive impedance applied (handle wrench,
/// estimate, dither, gain schedule, the request in the command) allocates
/// nothing, gain changes included.
#[test]
fn adaptive_tick_does_not_allocate() {
    use teleop_core::arm_io::{ArmFault, ArmIo, JointState, WristWrench};
    use teleop_link::stream_filter::Arrival;
    /// A master shaken at the dither's tones, a hand pushing back on it.
    struct Handle(f64);
    impl ArmIo for Handle {
        fn dof(&self) -> usize {
            6
        }
        fn read_state(&mut self, state: &mut JointState) -> Result<(), ArmFault> {
            let t = self.0;
            state
                .q
                .fill(0.1 + 0.01 * ((5.65 * t).sin() + (13.2 * t).sin()));
            state
                .qd
                .fill(0.01 * (5.65 * (5.65 * t).cos() + 13.2 * (13.2 * t).cos()));
            Ok(())
        }
        fn read_wrist_wrench(&mut self) -> Option<WristWrench> {
            let f = -2.0 * ((5.65 * self.0).sin() + (13.2 * self.0 + 0.2).sin());
            Some(WristWrench {
                wrench_in_sensor: Wrench::new(Vector3::repeat(f), Vector3::zeros()),
            })
        }
        fn finish_tick(&mut self, period: f64) {
            self.0 += period;
        }
        fn write_torques(&mut self, _tau: &DVector<f64>) -> Result<(), ArmFault> {
            Ok(())
        }
        fn stop(&mut self) -> Result<(), ArmFault> {
            Ok(())
        }
    }
    let mut cfg = config();
    cfg.adaptive.mode = operator_site::master::adaptive::AdaptiveMode::Apply;
    let mut n = OperatorNode::new(
        master(),
        cfg,
        &[1000.0, 1000.0, 1000.0, 30.0, 30.0, 30.0],
        &[109.5, 109.5, 109.5, 7.75, 7.75, 7.75],
    )
    .unwrap();
    let mut arm = operator_site::MasterIo::arm(Handle(0.0), 6);
    let s = slave_state(
        1,
        IsometryMatrix3::translation(0.5, 0.0, 0.4),
        Wrench::default(),
    );
    n.tick(0.0, None, &mut arm);
    let info = allocation_counter::measure(|| {
        for k in 1..10_000 {
            let now = k as f64 * 0.001;
            let arrival = Arrival {
                msg: SlaveState { seq: k, ..s },
                at: now,
                age: 0.0,
            };
            std::hint::black_box(n.tick(now, Some(&arrival), &mut arm));
        }
    });
    let a = n.adaptive.as_ref().unwrap();
    assert!(
        a.scheduler.epoch >= 5,
        "the gains changed {} times",
        a.scheduler.epoch
    );
    assert_eq!(info.count_total, 0);
}
