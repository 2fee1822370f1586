//! What the operator feels (`teleop_tests::transparency`): the physics the
//! transparency pictures show, asserted in the lock-step harness on the
//! shipped pair. The felt stiffness is |Z_t| ω at the lowest line (0.1 Hz),
//! task units.

use teleop_link::passivity::PassivityMode;
use teleop_tests::transparency::{measure, TransparencyRun};

fn felt_stiffness(r: &TransparencyRun) -> f64 {
    let l = &r.lines[0];
    l.z_t[0] * 2.0 * std::f64::consts::PI * l.hz
}

/// The slave's task stiffness on x (the shipped impedance gains).
fn slave_stiffness() -> f64 {
    teleop_tests::served_slave_stiffness()[0]
}

#[test]
fn without_delay_the_wall_is_felt_through_the_slaves_stiffness_and_free_space_is_not() {
    let k_s = slave_stiffness();
    let free = measure(PassivityMode::Off, 0.0, 0, 0, 3);
    for k_e in [500.0, 5000.0] {
        let wall = measure(PassivityMode::Off, k_e, 0, 0, 3);
        println!("{}", serde_json::to_string(&wall).unwrap());
        // The environment as the slave meets it: the wall itself.
        let l = &wall.lines[0];
        let k_env = l.z_e[0] * 2.0 * std::f64::consts::PI * l.hz;
        assert!(
            (k_env / k_e - 1.0).abs() < 0.02,
            "Z_e: {k_env} N/m for {k_e}"
        );
        // Felt: the wall in series with the slave's own spring, K_E ∥ K_s.
        let series = k_e * k_s / (k_e + k_s);
        let k = felt_stiffness(&wall);
        assert!(
            (k / series - 1.0).abs() < 0.1,
            "felt {k} N/m, K_E ∥ K_s = {series}"
        );
        for line in &wall.lines[..7] {
            assert!(
                line.coherence_t > 0.99 && line.coherence_e > 0.99,
                "{line:?}"
            );
        }
        assert!(
            felt_stiffness(&free) < 0.01 * k,
            "free space {} N/m",
            felt_stiffness(&free)
        );
    }
}

#[test]
fn the_wave_channel_renders_the_wall_as_its_own_impedance_over_the_delay() {
    // Undelayed, the wall is felt, free space far below it.
    let (free, wall) = (
        measure(PassivityMode::Wave, 0.0, 0, 0, 3),
        measure(PassivityMode::Wave, 5000.0, 0, 0, 3),
    );
    let series = 5000.0 * slave_stiffness() / (5000.0 + slave_stiffness());
    assert!(
        felt_stiffness(&wall) > 0.6 * series,
        "{}",
        felt_stiffness(&wall)
    );
    assert!(felt_stiffness(&free) < 0.1 * felt_stiffness(&wall));
    // Delayed, a stiff wall is felt as the channel's spring, 2 b / T_rt
    // (the wave impedance over half the round trip), whatever the wall.
    for (up, down) in [(24, 25), (87, 87)] {
        let r = measure(PassivityMode::Wave, 5000.0, up, down, 3);
        let spring = 2.0 * r.wave_impedance / (r.round_trip_ms * 1e-3);
        let k = felt_stiffness(&r);
        println!(
            "{} ms: felt {k:.1} N/m, 2b/T {spring:.1} N/m",
            r.round_trip_ms
        );
        assert!(
            (0.85..1.15).contains(&(k / spring)),
            "felt {k} N/m against {spring}"
        );
        assert!(
            r.created_max_j <= teleop_tests::CREATED_LIMIT,
            "{}",
            r.created_max_j
        );
    }
}

#[test]
fn at_350_ms_both_delay_robust_channels_stay_passive_and_the_plain_method_does_not() {
    for (mode, passive) in [
        (PassivityMode::Off, false),
        (PassivityMode::On, true),
        (PassivityMode::Wave, true),
    ] {
        let r = measure(mode, 5000.0, 174, 175, 3);
        println!(
            "{}: created {:.4} J, first contact {:.1} N, chatter {:.3} N",
            r.channel, r.created_max_j, r.first_contact_peak_n, r.chatter_n
        );
        assert_eq!(
            r.created_max_j <= teleop_tests::CREATED_LIMIT,
            passive,
            "{}",
            r.channel
        );
    }
}
