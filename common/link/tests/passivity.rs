//! The passivity observer and controllers against closed forms and invariants.

use proptest::prelude::*;
use teleop_link::passivity::{channel_created, PassivitySettings, PortEnergy};

const DT: f64 = 0.001;
/// No bound on the slave's yielding reference.
const FREE: (f64, f64) = (f64::INFINITY, f64::INFINITY);

#[test]
fn books_split_the_power_by_sign_and_add_up_to_its_integral() {
    // Constant force against a constant velocity: P = −f·v = −(2·0.5 − 1·0.25) = −0.75 W out.
    let s = PassivitySettings::master();
    let mut p = PortEnergy::new(3.0);
    let v = [0.5, 0.25, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..1000 {
        let mut f = [2.0, -1.0, 0.0, 0.0, 0.0, 0.0];
        p.limit_force(&mut f, &v, DT, &s, false);
        assert_eq!(f, [2.0, -1.0, 0.0, 0.0, 0.0, 0.0], "off: untouched");
    }
    // 1 s of 0.75 W, in task joules (scale 3).
    assert!((p.energy_out - 2.25).abs() < 1e-9, "{}", p.energy_out);
    assert_eq!(p.energy_in, 0.0);
    // Reversed velocity: the same power flows in.
    let v = [-0.5, -0.25, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..500 {
        let mut f = [2.0, -1.0, 0.0, 0.0, 0.0, 0.0];
        p.limit_force(&mut f, &v, DT, &s, false);
    }
    assert!((p.energy_in - 1.125).abs() < 1e-9);
    assert!(
        (p.observed() + 2.25).abs() < 1e-9,
        "W = E_in(other) − E_out = −2.25"
    );
}

#[test]
fn master_controller_removes_exactly_the_deficit_with_damping_along_the_velocity() {
    let s = PassivitySettings {
        max_gain: 1e9,
        ..PassivitySettings::master()
    };
    let mut p = PortEnergy::new(1.0);
    p.receive_other(0.0005); // credit for half of the first step's outflow
    let v = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut f = [10.0, 3.0, 0.0, 0.0, 0.0, 0.0]; // f·v = 1 W out → 1 mJ per step
    p.limit_force(&mut f, &v, DT, &s, true);
    // β = deficit / (Δt |v|²) = 0.5e-3 / (1e-3 · 0.01) = 50; f_x = 10 − 50·0.1 = 5.
    assert!((f[0] - 5.0).abs() < 1e-9, "{f:?}");
    assert_eq!(f[1], 3.0, "no velocity on y: untouched");
    assert!((p.gain - 50.0).abs() < 1e-9);
    assert!(
        p.observed().abs() < 1e-15,
        "W back to zero: {}",
        p.observed()
    );
    assert!((p.dissipated - 0.5e-3).abs() < 1e-12);
    // No credit left: the next step may hand out nothing.
    let mut f = [10.0, 3.0, 0.0, 0.0, 0.0, 0.0];
    p.limit_force(&mut f, &v, DT, &s, true);
    assert!(f[0].abs() < 1e-9, "{f:?}");
}

#[test]
fn the_gain_cap_leaves_the_rest_of_the_deficit_for_later_steps() {
    let s = PassivitySettings {
        max_gain: 10.0,
        ..PassivitySettings::master()
    };
    let mut p = PortEnergy::new(1.0);
    let v = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut f = [10.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    p.limit_force(&mut f, &v, DT, &s, true);
    assert!((f[0] - 9.0).abs() < 1e-12, "β capped at 10: {f:?}");
    assert!(p.observed() < 0.0);
    assert_eq!(p.gain, 10.0);
}

#[test]
fn slave_observer_books_the_contact_power_and_the_reference_yields_along_the_force() {
    let s = PassivitySettings {
        max_gain: 1e9,
        drift_rate: 1e-9,
        ..PassivitySettings::slave()
    };
    let mut p = PortEnergy::new(1.0);
    let force = [-20.0, 0.0, 0.0, 0.0, 0.0, 0.0]; // the wall pushes back
    let v_tool = [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]; // the tool moves into it: 1 W into the wall
    let mut v = [0.05, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut offset = [0.0; 6];
    p.limit_velocity(&force, &v_tool, &mut v, &mut offset, DT, &s, false, FREE);
    assert_eq!(v[0], 0.05, "off: untouched");
    assert!((p.energy_out - 1e-3).abs() < 1e-15);
    // On, with no credit: the reference yields by γ F, γ = deficit / (Δt |F|²).
    let mut p = PortEnergy::new(1.0);
    p.limit_velocity(&force, &v_tool, &mut v, &mut offset, DT, &s, true, FREE);
    let gamma = 1e-3 / (DT * 400.0);
    assert!((v[0] - (0.05 - gamma * 20.0)).abs() < 1e-12, "{v:?}");
    assert!((offset[0] + gamma * 20.0 * DT).abs() < 1e-12, "{offset:?}");
    assert!((p.gain - gamma).abs() < 1e-12);
    assert!(
        (p.observed() + 1e-3).abs() < 1e-15,
        "the booked power is the contact's"
    );
}

#[test]
fn slave_offset_returns_to_zero_in_free_space_at_no_cost() {
    let s = PassivitySettings::slave();
    let mut p = PortEnergy::new(1.0);
    let force = [0.0; 6];
    let mut offset = [0.002, -0.001, 0.0, 0.01, 0.0, 0.0]; // λ|δ| < the speed cap
    let start = offset;
    for _ in 0..1000 {
        let mut v = [0.0; 6];
        p.limit_velocity(&force, &[0.0; 6], &mut v, &mut offset, DT, &s, true, FREE);
    }
    // d/dt δ = −λ δ, below the speed cap: δ(1 s) = δ(0) e^{−2} (explicit Euler: (1 − λΔt)^1000).
    let k = (1.0 - s.drift_rate * DT).powi(1000);
    for i in 0..6 {
        assert!((offset[i] - start[i] * k).abs() < 1e-12, "{i}: {offset:?}");
    }
    assert_eq!(p.energy_out, 0.0);
    assert_eq!(p.dissipated, 0.0);
}

#[test]
fn received_energy_is_monotone_and_finite() {
    let mut p = PortEnergy::new(1.0);
    p.receive_other(2.0);
    p.receive_other(1.0); // an old message
    p.receive_other(f64::NAN);
    p.receive_other(f64::INFINITY);
    assert_eq!(p.other_in, 2.0);
    p.receive_other(3.0);
    assert_eq!(p.other_in, 3.0);
}

/// A delayed channel between two ports (pure delay of `d` steps each way on
/// the exchanged energies) with arbitrary port flows; the slave's tool
/// follows its reference one tick late. Returns both books, the largest
/// energy the channel created and the largest deficit the slave observer saw.
fn delayed_pair(flows: &[(f64, f64, f64, f64)], d: usize) -> (PortEnergy, PortEnergy, f64, f64) {
    let s_m = PassivitySettings {
        max_gain: 1e12,
        ..PassivitySettings::master()
    };
    let s_s = PassivitySettings {
        max_gain: 1e12,
        ..PassivitySettings::slave()
    };
    let (mut m, mut s) = (PortEnergy::new(2.0), PortEnergy::new(1.0));
    let (mut m_hist, mut s_hist) = (vec![0.0; d + 1], vec![0.0; d + 1]);
    let mut offset = [0.0; 6];
    let mut worst = f64::MIN;
    let mut deficit: f64 = 0.0;
    let mut tool = [0.0; 6];
    for (k, &(f, v, force, vr)) in flows.iter().enumerate() {
        m.receive_other(s_hist[k % (d + 1)]);
        s.receive_other(m_hist[k % (d + 1)]);
        let mut fm = [f, 0.0, 0.0, 0.0, 0.0, 0.0];
        m.limit_force(&mut fm, &[v, 0.0, 0.0, 0.0, 0.0, 0.0], DT, &s_m, true);
        let mut vs = [vr, 0.0, 0.0, 0.0, 0.0, 0.0];
        s.limit_velocity(
            &[force, 0.0, 0.0, 0.0, 0.0, 0.0],
            &tool,
            &mut vs,
            &mut offset,
            DT,
            &s_s,
            true,
            FREE,
        );
        tool = vs;
        m_hist[k % (d + 1)] = m.energy_in;
        s_hist[k % (d + 1)] = s.energy_in;
        worst = worst.max(channel_created(&m, &s));
        deficit = deficit.max(-s.observed());
    }
    (m, s, worst, deficit)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn the_master_port_stays_passive_and_the_books_add_up(
        flows in prop::collection::vec((-50.0..50.0f64, -1.0..1.0f64, -50.0..50.0f64, -1.0..1.0f64), 1..400),
        d in 0usize..60,
    ) {
        let (m, _s, worst, deficit) = delayed_pair(&flows, d);
        // The master's controller acts on this tick's power: exact.
        prop_assert!(m.observed() >= -1e-9, "master W = {}", m.observed());
        // Whatever the channel created is the slave observer's (lagging) deficit, no more.
        prop_assert!(worst <= deficit + 1e-9, "created {worst} > slave deficit {deficit}");
    }
}

/// The slave's yield never makes a reference faster than the slave
/// accepts: a deficit too large for one tick is cut to the speed bound
/// (|v_r| = the bound, along the same direction) and what is left stays in
/// the books, worked off on the next ticks.
#[test]
fn the_slave_yield_stays_within_the_reference_speed_bound() {
    let s = PassivitySettings::slave();
    let force = [-20.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let v_tool = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0]; // 10 W into the wall, no credit
                                                 // A fresh port's yield from the reference `v0` along x: (v_r, δ, port).
    let yielded = |v0: f64, bound: (f64, f64)| {
        let mut p = PortEnergy::new(1.0);
        let (mut v, mut offset) = ([v0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0; 6]);
        p.limit_velocity(&force, &v_tool, &mut v, &mut offset, DT, &s, true, bound);
        (v, offset, p)
    };
    let unbounded = yielded(0.05, FREE).0[0];
    let limit = 0.3;
    assert!(
        unbounded < -limit,
        "the case needs a yield beyond the bound: {unbounded}"
    );
    let (v, offset, p) = yielded(0.05, (limit, 1.0));
    assert!((v[0] + limit).abs() < 1e-12, "cut to the bound: {v:?}");
    assert!(v[1..].iter().all(|x| *x == 0.0), "{v:?}");
    assert!((offset[0] - (v[0] - 0.05) * DT).abs() < 1e-15, "{offset:?}");
    assert!(p.observed() < 0.0, "the rest of the deficit stays booked");
    // A reference beyond the bound already is not made faster.
    assert_eq!(yielded(-0.4, (limit, 1.0)).0[0], -0.4);
}
