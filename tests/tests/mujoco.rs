//! Both sites with the slave in MuJoCo (feature `mujoco`; `.ci/run` runs it
//! with `--features teleop-tests/mujoco,…`). On the lock-step harness (the
//! programs' site ticks, the remote's arm a MuJoCo plant): the coupled wall
//! contact is the simulator's at the position scale chosen from the arms'
//! reach, and the passivity layer keeps the wall stable at 350 ms round
//! trip where the plain probe method is not. Over Zenoh: `operator-site
//! demo --slave mujoco` pushes the box of `config/scenarios/box_push.toml`
//! along its table, and the remote's Rerun recording, read back with
//! Rerun's own decoder, draws the box where MuJoCo moved it.
#![cfg(feature = "mujoco")]

mod recording;
use teleop_link::delay::DelaySettings;
use teleop_link::passivity::PassivityMode;
use teleop_sim::mujoco::{MujocoArm, MujocoSettings};
use teleop_tests::{coupled_delay_run, CoupledRun, DelayRun, SlavePlant};

/// The slave of `run` in MuJoCo: the same URDF, start, sensor link and
/// scenario walls (placed from the same tool start).
fn on_mujoco(mut run: CoupledRun) -> CoupledRun {
    let urdf = teleop_tests::repo().join("robots/slave7.urdf");
    let arm = MujocoArm::new(
        run.slave_arm.model.clone(),
        &std::fs::read_to_string(&urdf).unwrap(),
        &urdf.display().to_string(),
        MujocoSettings {
            sensor_frame: Some(run.remote.controller.setup.sensor.clone()),
            ..Default::default()
        },
        &run.slave_arm.environment,
        &run.slave_arm.state.q,
        run.period,
    )
    .unwrap();
    run.slave_plant = Some(SlavePlant(Box::new(arm)));
    run
}

/// The wall scenario on the lock-step harness with `setup`, on the
/// simulator and on MuJoCo.
fn wall_on_both(setup: teleop_tests::Setup) -> (DelayRun, DelayRun) {
    let sc = teleop_tests::scenario("wall");
    let sim = coupled_delay_run(CoupledRun::new(setup.clone(), sc.clone()).unwrap());
    let mj = coupled_delay_run(on_mujoco(CoupledRun::new(setup, sc).unwrap()));
    (sim, mj)
}

#[test]
fn the_coupled_wall_on_mujoco_is_the_simulators_at_the_scale_chosen_from_reach() {
    // s = 2.24: the scale the programs choose for the shipped pair. With
    // MuJoCo's stiff contact impedance (d = 0.9) this run bounced off the
    // wall: 24.5 N against the simulator's 6.3 N.
    let setup = teleop_tests::Setup::from_arms(
        teleop_tests::load("robots/master6.urdf"),
        teleop_tests::load("robots/slave7.urdf"),
    )
    .unwrap();
    assert!((setup.operator.mapping.scale() - 2.238).abs() < 1e-3);
    let (sim, mj) = wall_on_both(setup);
    println!(
        "wall at s = 2.24: contact peak {:.2} N on MuJoCo, {:.2} N on the simulator; hold p-p {:.3} / {:.3} N",
        mj.contact_peak, sim.contact_peak, mj.late_oscillation, sim.late_oscillation
    );
    assert!(
        (mj.contact_peak - sim.contact_peak).abs() < 0.15 * sim.contact_peak,
        "MuJoCo {} N against {} N",
        mj.contact_peak,
        sim.contact_peak
    );
    assert!(mj.stable && mj.late_oscillation < 0.5, "{mj:?}");
}

fn delayed(round_trip_ms: f64) -> DelaySettings {
    DelaySettings {
        delay_ms: round_trip_ms / 2.0,
        ..Default::default()
    }
}

#[test]
fn on_mujoco_the_passivity_layer_keeps_the_wall_stable_at_350_ms() {
    // The shipped pair as `tests/passivity.rs` runs it, the slave in MuJoCo.
    let run = |mode| {
        let mut setup = teleop_tests::Setup::default_pair();
        setup.delay = delayed(350.0);
        setup.operator.passivity.mode = mode;
        setup.remote.passivity.mode = mode;
        let sc = teleop_tests::scenario("wall");
        coupled_delay_run(on_mujoco(CoupledRun::new(setup, sc).unwrap()))
    };
    let off = run(PassivityMode::Off);
    let on = run(PassivityMode::On);
    println!(
        "350 ms on MuJoCo, layer off: {}",
        serde_json::to_string(&off).unwrap()
    );
    println!(
        "350 ms on MuJoCo, layer on: {}",
        serde_json::to_string(&on).unwrap()
    );
    assert!(
        !off.stable,
        "without the layer 350 ms oscillates on MuJoCo too"
    );
    assert!(off.created_max > 0.0, "and the channel creates energy");
    // The bounds of `tests/passivity.rs`.
    assert!(on.created_max <= teleop_tests::CREATED_LIMIT, "{on:?}");
    assert!(on.contact_peak < 12.0, "{on:?}");
    assert!(
        on.late_oscillation < teleop_tests::OSCILLATION_LIMIT,
        "{on:?}"
    );
}

#[test]
fn the_demo_on_mujoco_pushes_the_box_and_the_recording_shows_it_moving() {
    let _serial = teleop_tests::serial();
    let dir = std::env::temp_dir().join(format!("teleop-mujoco-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let save = format!("save={}", dir.join("run.rrd").display());
    let (s, stderr) = mujoco_demo("config/scenarios/box_push.toml", &["--rerun", &save]);
    assert!(
        stderr.contains("the slave in MuJoCo 3.17.0"),
        "the remote ran MuJoCo:\n{stderr}"
    );
    let remote = &s.remote;
    assert_eq!(remote.faults.joint_too_fast, 0, "{remote:?}");
    let ticks = s.operator.run.ticks;
    let holding = remote.holding_ticks;
    // Linked and following for most of the 7 s (the link's start, the
    // engage and the last half second aside).
    assert!(
        ticks > 6000 && holding * 4 < ticks,
        "{holding} of {ticks} ticks holding"
    );
    let (entities, _) = recording::read(&[dir.join("run-remote.rrd")]);
    let path = "remote/environment/scene_1_box";
    let b = entities.get(path).unwrap_or_else(|| {
        panic!(
            "{path} missing; have {:?}",
            entities.keys().collect::<Vec<_>>()
        )
    });
    assert!(b.boxes > 0, "the box is drawn");
    assert!(
        b.transforms.len() > 200,
        "the box placed {} times",
        b.transforms.len()
    );
    let x0 = b.transforms[0].1[0];
    let far = b
        .transforms
        .iter()
        .map(|t| t.1[0] - x0)
        .fold(0.0f32, f32::max);
    let sideways = b
        .transforms
        .iter()
        .map(|t| (t.1[1] - b.transforms[0].1[1]).abs())
        .fold(0.0f32, f32::max);
    println!("the box: pushed {far:.4} m along x, {sideways:.4} m sideways");
    assert!(far > 0.03, "the recorded box moved {far} m along x");
    assert!(
        sideways < 0.02,
        "the recorded box slid {sideways} m sideways"
    );
    // The table does not move: drawn once, never placed.
    let table = &entities["remote/environment/scene_0_block"];
    assert!(table.boxes > 0 && table.transforms.is_empty(), "{table:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The demo on MuJoCo (`--slave mujoco`, the wall scenario) over Zenoh with
/// `args`; its summary.
fn wall_demo(args: &[&str]) -> teleop_tests::DemoSummary {
    let mut all = vec!["--rerun", "off"];
    all.extend_from_slice(args);
    mujoco_demo("config/scenarios/wall.toml", &all).0
}

/// The demo on MuJoCo with `scenario` over Zenoh with `args`; its summary
/// and standard error, the remote site having ended cleanly.
fn mujoco_demo(scenario: &str, args: &[&str]) -> (teleop_tests::DemoSummary, String) {
    let mut all = vec!["--slave", "mujoco", "--scenario", scenario];
    all.extend_from_slice(args);
    let run = teleop_tests::run_demo(&all);
    assert_eq!(
        run.summary.remote_exit,
        Some(0),
        "the remote site ended cleanly"
    );
    (run.summary, run.stderr)
}

#[test]
fn over_zenoh_at_350_ms_the_layer_keeps_the_channel_passive_on_mujoco() {
    let _serial = teleop_tests::serial();
    // At 350 ms the hand rebounds off the delayed wall fast enough to trip
    // the slave's reference checks (docs/OPERATIONS.md): faults expected.
    let on = wall_demo(&["--delay-ms", "175", "--passivity", "on", "--expect-faults"]);
    let off = wall_demo(&["--delay-ms", "175", "--passivity", "off", "--expect-faults"]);
    use operator_site::demo::Verdict;
    assert!(
        matches!(on.verdict, Verdict::Faults { .. }),
        "{:?}",
        on.verdict
    );
    assert!(
        matches!(off.verdict, Verdict::Unstable { .. }),
        "{:?}",
        off.verdict
    );
    let created = |s: &teleop_tests::DemoSummary| s.channel_created_j;
    let peak = |s: &teleop_tests::DemoSummary| s.remote.contact_peak_n;
    println!(
        "350 ms over Zenoh on MuJoCo: layer on created {:.3} J, peak {:.2} N; off created {:.3} J, peak {:.2} N",
        created(&on),
        peak(&on),
        created(&off),
        peak(&off)
    );
    let rt = on.operator.round_trip_p50_ms;
    assert!((340.0..360.0).contains(&rt), "round trip {rt} ms");
    assert!(
        created(&on) <= teleop_tests::CREATED_LIMIT,
        "with the layer the channel created {} J",
        created(&on)
    );
    assert!(
        created(&off) > 0.1,
        "without it the channel creates energy: {} J",
        created(&off)
    );
}

#[test]
fn over_zenoh_the_slave_leans_its_elbow_on_an_obstacle_and_stays_stable() {
    let _serial = teleop_tests::serial();
    let (s, _) = mujoco_demo("config/scenarios/elbow_obstacle.toml", &["--rerun", "off"]);
    let remote = &s.remote;
    let links = remote.link_contact_peak_n;
    let faults = remote.faults.total();
    let track = s.operator.tracking_max_m;
    println!("elbow over Zenoh: {links:.1} N on the links, {faults} fault ticks, tracking max {track:.4} m");
    // The elbow meets the sphere (the free path would pass 2.7 cm into it);
    // the slave keeps following, without a fault, and the tool still
    // reaches the operator's target (the redundant joint gives way).
    assert!(links > 5.0, "the elbow met the obstacle with {links} N");
    assert_eq!(faults, 0, "{remote:?}");
    assert!(track < 0.01, "the tool followed within {track} m");
}
