//! The passivity layer against a stiff wall under delay (lock-step harness,
//! the wall scenario, shipped arms and gains): without it the plain probe
//! method goes unstable once the round trip passes a few tens of
//! milliseconds; with it the channel creates no energy, the contact force
//! stays bounded and oscillations die out, up to 700 ms.

use teleop_link::delay::DelaySettings;
use teleop_link::passivity::PassivityMode;
use teleop_tests::{delay_run, DelayRun, OSCILLATION_LIMIT};

fn delayed(round_trip_ms: f64) -> DelaySettings {
    DelaySettings {
        delay_ms: round_trip_ms / 2.0,
        ..Default::default()
    }
}

/// Contact force bound with the layer on (N): the undelayed hold peaks at
/// 4.7 N; without the layer a 20 ms round trip already hits 23 N.
const CONTACT_BOUND: f64 = 12.0;

fn assert_passive_and_bounded(r: &DelayRun) {
    println!("{}", serde_json::to_string(r).unwrap());
    assert!(
        r.created_max <= teleop_tests::CREATED_LIMIT,
        "{} ms: the channel created {} J",
        r.round_trip_ms,
        r.created_max
    );
    assert!(
        r.contact_peak < CONTACT_BOUND,
        "{} ms: contact peak {} N",
        r.round_trip_ms,
        r.contact_peak
    );
    assert!(
        r.late_oscillation < OSCILLATION_LIMIT,
        "{} ms: still oscillating {} N p-p",
        r.round_trip_ms,
        r.late_oscillation
    );
}

#[test]
fn without_the_layer_a_delayed_wall_goes_unstable_and_the_channel_creates_energy() {
    let (bound, _) = teleop_tests::colgate_brown_round_trip();
    println!("Colgate–Brown round-trip bound {:.1} ms", bound * 1e3);
    for rt in [0.0, 2.0] {
        let r = delay_run("wall", PassivityMode::Off, delayed(rt));
        println!("{}", serde_json::to_string(&r).unwrap());
        assert!(r.stable, "{rt} ms, below the bound, is stable");
    }
    // The sweep finds the threshold between 2 and 3 ms inserted (at 3 and
    // 4 ms a 0.3 N limit cycle, at the edge of the verdict; from 5 ms
    // 10 N); the bound says 3.5 ms.
    assert!((0.002..0.008).contains(&bound), "{bound}");
    for rt in [5.0, 8.0, 20.0, 100.0, 350.0, 700.0] {
        let r = delay_run("wall", PassivityMode::Off, delayed(rt));
        println!("{}", serde_json::to_string(&r).unwrap());
        assert!(!r.stable, "{rt} ms without the layer should oscillate");
        assert!(r.created_max > 0.0, "{rt} ms: the channel created energy");
    }
}

#[test]
fn with_the_layer_the_channel_stays_passive_from_0_to_700_ms() {
    for rt in [0.0, 20.0, 100.0, 350.0, 700.0] {
        let r = delay_run("wall", PassivityMode::On, delayed(rt));
        assert_passive_and_bounded(&r);
    }
}

#[test]
fn with_the_layer_jitter_and_loss_change_nothing_essential() {
    let r = delay_run(
        "wall",
        PassivityMode::On,
        DelaySettings {
            delay_ms: 50.0,
            jitter_ms: 20.0,
            loss: 0.1,
            seed: 7,
        },
    );
    assert_passive_and_bounded(&r);
}

#[test]
fn auto_mode_leaves_an_undelayed_run_alone_and_acts_under_delay() {
    let plain = delay_run("wall", PassivityMode::Off, delayed(0.0));
    let auto = delay_run("wall", PassivityMode::Auto, delayed(0.0));
    assert_eq!(auto.dissipated_master, 0.0);
    assert_eq!(auto.slave_books.active_steps, 0);
    assert_eq!(
        plain.contact_peak, auto.contact_peak,
        "bit for bit the same run"
    );
    // Above one tick of round trip (the 1.5 ms threshold): 1 ms inserted,
    // 2 ms at use, where the plain method over Zenoh already creates energy.
    let small = delay_run("wall", PassivityMode::Auto, delayed(1.0));
    println!("auto at 2 ms: {}", serde_json::to_string(&small).unwrap());
    assert!(small.slave_books.active_steps > 0 || small.dissipated_master > 0.0);
    assert_passive_and_bounded(&small);
    let delayed_auto = delay_run("wall", PassivityMode::Auto, delayed(100.0));
    assert!(delayed_auto.dissipated_master > 0.0);
    assert!(delayed_auto.slave_books.active_steps > 0);
    assert_passive_and_bounded(&delayed_auto);
}

#[test]
fn the_wave_channel_holds_the_wall_from_0_to_700_ms() {
    for rt in [0.0, 20.0, 100.0, 350.0, 700.0] {
        let r = delay_run("wall", PassivityMode::Wave, delayed(rt));
        assert_passive_and_bounded(&r);
    }
}

/// Over Zenoh (both sites' programs, `operator-site demo`), 350 ms of round
/// trip inserted, the wave channel keeps the wall within the bounds the
/// layer is held to above; the plain method there is not (its run below).
#[test]
fn over_zenoh_at_350_ms_the_wave_channel_holds_the_wall() {
    let _serial = teleop_tests::serial();
    let demo = |mode: &str| {
        let run = teleop_tests::run_demo(&[
            "--scenario",
            "config/scenarios/wall.toml",
            "--rerun",
            "off",
            "--delay-ms",
            "175",
            "--passivity",
            mode,
            "--expect-faults",
        ]);
        assert_eq!(run.summary.remote_exit, Some(0), "{}", run.stderr);
        println!(
            "{mode}: contact peak {:.2} N, channel created {:.4} J, round trip p50 {:.1} ms",
            run.summary.remote.contact_peak_n,
            run.summary.channel_created_j,
            run.summary.operator.round_trip.p50_ms
        );
        run.summary
    };
    let wave = demo("wave");
    assert_eq!(wave.operator.passivity_mode, "wave");
    assert!(
        (340.0..370.0).contains(&wave.operator.round_trip.p50_ms),
        "the round trip at use: {} ms",
        wave.operator.round_trip.p50_ms
    );
    assert!(
        wave.remote.contact_peak_n < CONTACT_BOUND,
        "contact peak {} N",
        wave.remote.contact_peak_n
    );
    assert!(
        wave.channel_created_j <= teleop_tests::CREATED_LIMIT,
        "the channel created {} J",
        wave.channel_created_j
    );
    let off = demo("off");
    assert!(
        off.remote.contact_peak_n > CONTACT_BOUND
            || off.channel_created_j > teleop_tests::CREATED_LIMIT,
        "the plain method at 350 ms: peak {} N, created {} J",
        off.remote.contact_peak_n,
        off.channel_created_j
    );
}

/// The wave channel's side effect, position drift, and its correction: a
/// free-motion excursion (4 cm out, 3 cm across, back) at 350 ms of round
/// trip, then 5 s of rest. The slave's reference integrates the waves and
/// drifts from the master's mapped pose; the correction brings it back.
#[test]
fn the_wave_channels_drift_is_bounded_by_its_correction() {
    let drift_at_rest = |rate: f64| {
        teleop_tests::transparency::drift_at_rest(PassivityMode::Wave, (175.0, 175.0), Some(rate))
    };
    let (corrected, uncorrected) = (drift_at_rest(0.5), drift_at_rest(1e-9));
    println!(
        "drift at rest: {:.1} mm corrected, {:.1} mm without",
        corrected * 1e3,
        uncorrected * 1e3
    );
    assert!(corrected < 0.005, "{} m after 5 s at rest", corrected);
    assert!(
        uncorrected > 4.0 * corrected,
        "the correction is what closes it"
    );
}
