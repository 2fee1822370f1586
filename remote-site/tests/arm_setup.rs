//! What the remote site chooses for an arm the configuration does not describe.

use remote_site::arm_setup::{SlaveSetup, Source};
use remote_site::lockstep::{default_slave, slave_home};
use remote_site::RemoteConfig;
use teleop_core::{ChainSpec, Model};

#[test]
fn derived_gains_reproduce_the_shipped_tuning() {
    // slave7 at its home: the hand tuning the derivation is calibrated on
    // (M_d 3 kg and 0.5 kg·m², K 1000 N/m and 30 N·m/rad, ζ = 1), and no
    // joint's torque limit lowers it.
    let s = SlaveSetup::resolve(
        &default_slave(),
        &RemoteConfig::default(),
        Some(&slave_home()),
    )
    .unwrap();
    let d = s.derived.expect("derived");
    assert_eq!(d.scale, 1.0, "limited by {:?}", d.limiting_joint);
    let g = s.gains.impedance;
    for a in 0..3 {
        assert!((g.inertia[a] - 3.0).abs() < 1e-3, "{:?}", g.inertia);
        assert!((g.inertia[a + 3] - 0.5).abs() < 1e-3, "{:?}", g.inertia);
        assert!((g.stiffness[a] - 1000.0).abs() < 0.5, "{:?}", g.stiffness);
        assert!(
            (g.stiffness[a + 3] - 30.0).abs() < 0.05,
            "{:?}",
            g.stiffness
        );
        assert!(
            (g.damping[a] - 2.0 * (3000.0f64).sqrt()).abs() < 0.1,
            "{:?}",
            g.damping
        );
    }
    // The stiffness controller's gains default to the impedance K and D.
    assert_eq!(s.gains.task_stiffness, g.stiffness);
    assert_eq!(s.gains.task_damping, g.damping);
    assert_eq!(s.sensor, "slave_ft_sensor");
    assert!(matches!(s.gains_source, Source::Chosen(_)));
}

#[test]
fn configured_values_win_and_wrong_links_are_named() {
    let model = default_slave();
    let mut cfg = RemoteConfig::default();
    cfg.impedance.stiffness = Some([500.0; 6]);
    cfg.impedance.inertia = Some([2.0; 6]);
    cfg.redundancy.elbow_frame = Some("slave_elbow".into());
    cfg.arm.start = slave_home().as_slice().to_vec();
    let s = SlaveSetup::resolve(&model, &cfg, None).unwrap();
    assert_eq!(s.start, slave_home());
    assert_eq!(s.start_source, Source::Config);
    assert_eq!(s.elbow, "slave_elbow");
    assert_eq!(s.gains.impedance.stiffness, [500.0; 6]);
    // D follows the configured K and M_d for ζ = 1.
    assert!((s.gains.impedance.damping[0] - 2.0 * 1000.0f64.sqrt()).abs() < 1e-9);
    for (field, edit) in [
        (
            "redundancy.elbow_frame",
            Box::new(|c: &mut RemoteConfig| c.redundancy.elbow_frame = Some("elbow".into()))
                as Box<dyn Fn(&mut RemoteConfig)>,
        ),
        (
            "arm.sensor_frame",
            Box::new(|c: &mut RemoteConfig| c.arm.sensor_frame = Some("slave_link3".into())),
        ),
        (
            "arm.start",
            Box::new(|c: &mut RemoteConfig| c.arm.start = vec![0.0; 6]),
        ),
        (
            "arm.start[3]",
            Box::new(|c: &mut RemoteConfig| c.arm.start[3] = 0.5),
        ),
    ] {
        let mut c = cfg.clone();
        edit(&mut c);
        let err = SlaveSetup::resolve(&model, &c, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains(field), "{field}: {err}");
    }
}

#[test]
fn a_start_outside_the_safety_box_is_refused() {
    // slave7's tool starts about 0.37 m up at its home: a box ending at 0.2 m cannot hold it.
    let model = default_slave();
    let mut cfg = RemoteConfig::default();
    let s = SlaveSetup::resolve(&model, &cfg, Some(&slave_home())).unwrap();
    s.check_start(&model, &cfg).unwrap();
    cfg.safety.workspace_max[2] = 0.2;
    let err = s.check_start(&model, &cfg).unwrap_err().to_string();
    assert!(
        err.contains("safety.workspace_min / workspace_max") && err.contains("0.37"),
        "{err}"
    );
}

#[test]
fn a_slave_of_five_joints_is_refused_at_start() {
    // slave7 cut at its fifth joint's link.
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/slave7.urdf");
    let model = Model::from_urdf_file(p, &ChainSpec::new(None, Some("slave_link5"))).unwrap();
    assert_eq!(model.nv(), 5);
    let err = SlaveSetup::resolve(&model, &RemoteConfig::default(), None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("at least 6 joints"), "{err}");
}

#[test]
fn the_chosen_start_and_elbow_are_printed_with_their_reasons() {
    let s = SlaveSetup::resolve(&default_slave(), &RemoteConfig::default(), None).unwrap();
    let text = s.to_string();
    for want in [
        "start",
        "manipulability",
        "elbow",
        "base–tip line",
        "sensor",
        "reach",
        "impedance K",
    ] {
        assert!(text.contains(want), "{want} in\n{text}");
    }
    // Pinning writes every choice; the pinned configuration resolves to the same setup.
    let mut cfg = RemoteConfig::default();
    s.pin(&mut cfg);
    let again = SlaveSetup::resolve(&default_slave(), &cfg, None).unwrap();
    assert_eq!(again.start, s.start);
    assert_eq!(again.gains, s.gains);
    assert_eq!(again.start_source, Source::Config);
}
