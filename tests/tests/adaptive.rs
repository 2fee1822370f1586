//! Adaptive impedance (report §3.3), in the lock-step harness: the
//! simulated hand stiffens at 10 s, relaxes at 20 s and pushes the slave
//! into a wall from 30 s (`config/scenarios/adaptive.toml`). The estimate
//! of the hand's stiffness at the handle tracks its true value (arm and
//! grip in series) within 10 % in each phase; with `apply` the slave's
//! stiffness follows it, within the slave's own bounds; the dither's tones
//! are notched out of the command, so the slave moves at them by ≤ 1 mm;
//! the remote's bounds keep every request acceptable; after the hand lets
//! go the dither stops and L + tank never grows; the estimate against an anisotropic hand and one with a reflex delay is what
//! the hand's closed-form impedance predicts.

use nalgebra::Complex;
use operator_site::master::adaptive::AdaptiveMode;
use teleop_sim::hand::HandSettings;
use teleop_sim::scenario::Event;
use teleop_tests::{scenario, CoupledRun, Setup};

fn run(mode: AdaptiveMode) -> teleop_tests::Summary {
    let mut setup = Setup::default_pair();
    setup.operator.adaptive.mode = mode;
    let s = CoupledRun::new(setup, scenario("adaptive")).unwrap().run();
    let a = s.adaptive.as_ref().expect("an adaptive summary");
    for p in &a.phases {
        println!(
            "{:?} {:5.1}–{:5.1} s: true {:7.1} estimated {:7.1} slave {:7.1} N/m; slave at the tones {:.3} {:.3} mm",
            mode,
            p.start_s,
            p.end_s,
            p.true_stiffness_n_per_m,
            p.estimated_stiffness_n_per_m,
            p.slave_stiffness_n_per_m,
            p.slave_motion_at_tones_mm[0],
            p.slave_motion_at_tones_mm[1],
        );
    }
    println!(
        "tank paid {:.4} J, {} rises cut; tracking max {:.2} mm rms {:.2} mm; contact peak {:.1} N; failure {:?}",
        a.tank_paid_j,
        a.cut_rises,
        1e3 * s.tracking_max,
        1e3 * s.tracking_rms,
        s.contact_peak,
        s.failure
    );
    s
}

/// The slave's motion at the tones (mm), in every phase: the notched command.
fn slave_at_tones_at_most(s: &teleop_tests::Summary, bound_mm: f64) {
    for p in &s.adaptive.as_ref().unwrap().phases {
        let m = p.slave_motion_at_tones_mm;
        assert!(
            m[0] <= bound_mm && m[1] <= bound_mm,
            "the slave moves {m:?} mm at the tones in {p:?}"
        );
    }
}

#[test]
fn the_estimate_tracks_the_hand_and_the_slave_follows() {
    let s = run(AdaptiveMode::Apply);
    assert!(s.failure.is_none(), "{:?}", s.failure);
    let a = s.adaptive.as_ref().unwrap();
    assert_eq!(a.phases.len(), 4);
    // The phases differ: stiffened, relaxed below the start, in between.
    let k: Vec<f64> = a.phases.iter().map(|p| p.true_stiffness_n_per_m).collect();
    assert!(
        k[1] > 2.5 * k[0] && k[2] < 0.6 * k[0] && k[3] > k[0],
        "{k:?}"
    );
    let floor = 50.0;
    for p in &a.phases {
        let rel = (p.estimated_stiffness_n_per_m - p.true_stiffness_n_per_m).abs()
            / p.true_stiffness_n_per_m;
        assert!(rel < 0.1, "estimate off by {:.0} % in {p:?}", 100.0 * rel);
        // The slave took the estimate (the remote acknowledged it), bounded below.
        let want = p.estimated_stiffness_n_per_m.max(floor);
        assert!(
            (p.slave_stiffness_n_per_m - want).abs() < 0.1 * want,
            "slave {} against the estimate {want} in {p:?}",
            p.slave_stiffness_n_per_m
        );
    }
    slave_at_tones_at_most(&s, 1.0);
    // The wall phase met the wall; out of contact the slave tracks.
    assert!(s.contact_peak > 1.0, "contact peak {} N", s.contact_peak);
    assert!(
        s.tracking_max_free < 0.02,
        "tracking max out of contact {}",
        s.tracking_max_free
    );
    assert!(
        s.slave_saturated_ticks == 0,
        "{} saturated ticks",
        s.slave_saturated_ticks
    );
}

/// Without the notch the dither drives the slave by millimetres (what the
/// ≤ 1 mm bounds above tell apart).
#[test]
fn without_the_notch_the_dither_drives_the_slave() {
    let mut setup = Setup::default_pair();
    setup.operator.adaptive.mode = AdaptiveMode::Estimate;
    setup.operator.adaptive.notch = false;
    let mut sc = scenario("adaptive");
    sc.duration = 10.0;
    let s = CoupledRun::new(setup, sc).unwrap().run();
    let m = s.adaptive.as_ref().unwrap().phases[0].slave_motion_at_tones_mm;
    println!("no notch: the slave at the tones {m:?} mm");
    assert!(m[0] > 3.0, "{m:?}");
}

#[test]
fn estimate_mode_leaves_the_slave_alone() {
    let s = run(AdaptiveMode::Estimate);
    assert!(s.failure.is_none());
    slave_at_tones_at_most(&s, 1.0);
    let a = s.adaptive.as_ref().unwrap();
    assert!(a
        .phases
        .iter()
        .all(|p| p.slave_stiffness_n_per_m == a.phases[0].slave_stiffness_n_per_m));
    // The remote's own gains at the end: those it started with, untouched.
    let start = a.phases[0].slave_stiffness_n_per_m;
    assert!(
        (s.slave_stiffness_end - start).abs() < 1e-9 * start,
        "{} against {start}",
        s.slave_stiffness_end
    );
}

/// Eq. 3.15 with the gains the slave runs: on every tick of an `apply`
/// run, the master's translational K_pm and K_vm are α s² times the slave
/// gains of the epoch the last state echoed, as the remote recorded them
/// when it applied that epoch (epoch 0: the slave's own gains); a request
/// in flight changes nothing at the master.
#[test]
fn master_gains_follow_the_epoch_the_remote_echoes() {
    let mut setup = Setup::default_pair();
    setup.operator.adaptive.mode = AdaptiveMode::Apply;
    let s2 = setup.operator.mapping.scale().powi(2);
    let mut r = CoupledRun::new(setup, scenario("adaptive")).unwrap();
    let base = r.remote.base_gains;
    // What the remote applied per epoch (its own record), and what the
    // master's coupling must be for each.
    let mut applied = std::collections::HashMap::new();
    applied.insert(0u32, (base.0, base.1));
    let (mut requests, mut ahead) = (0, 0);
    for _ in 0..8000 {
        r.step();
        let g = &r.remote.controller.setup.gains.impedance;
        applied
            .entry(r.remote.gains_applied)
            .or_insert((g.stiffness, g.damping));
        let cmd = r.last_command.unwrap();
        let Some(echoed) = r.operator.last_slave().map(|s| s.gains_epoch) else {
            continue;
        };
        if let Some(req) = cmd.gains {
            requests += 1;
            ahead += (req.epoch > echoed) as u64;
        }
        let (k, d) = applied[&echoed];
        let alpha = r.operator.coupling.alpha;
        let m = &r.operator.master;
        for i in 0..3 {
            assert!(
                (m.stiffness[i] - alpha * s2 * k[i]).abs() < 1e-9 * m.stiffness[i],
                "epoch {echoed}: K_pm {} against α s² K_s {}",
                m.stiffness[i],
                alpha * s2 * k[i]
            );
            assert!((m.damping[i] - alpha * s2 * d[i]).abs() < 1e-9 * m.damping[i]);
        }
    }
    assert!(requests > 1000, "{requests} ticks with a request");
    assert!(ahead > 0, "no request was ever in flight");
    assert!(applied.len() > 10, "{} epochs applied", applied.len());
}

/// A remote that takes no request (its law derives its gains once, or its
/// bounds are tighter than the operator was told): the master's coupling
/// never leaves the slave's own gains, and the schedule falls back each
/// time a request goes unanswered.
#[test]
fn a_remote_that_refuses_every_request_leaves_the_masters_gains_alone() {
    for case in ["position_position", "stricter bounds"] {
        let mut setup = Setup::default_pair();
        setup.operator.adaptive.mode = AdaptiveMode::Apply;
        if case == "position_position" {
            setup.remote.controller.kind = remote_site::ControllerKind::PositionPosition;
        } else {
            // The remote lets nothing below its own stiffness.
            setup.remote.safety.min_gain_fraction = 1.0;
        }
        let mut r = CoupledRun::new(setup, scenario("adaptive")).unwrap();
        // The operator believes a remote that takes requests.
        r.operator
            .set_gain_bounds(&teleop_link::messages::GainBounds::default());
        let k0 = r.operator.master.stiffness;
        let mut requests = 0;
        for _ in 0..6000 {
            r.step();
            requests += r.last_command.unwrap().gains.is_some() as u64;
            assert_eq!(r.operator.master.stiffness, k0, "{case}");
        }
        let a = r.operator.adaptive.as_ref().unwrap();
        let refused = r.remote.faults.gains_refused;
        println!(
            "{case}: {requests} ticks with a request, {refused:?}, {} fallbacks",
            a.fallbacks
        );
        assert!(requests > 1000, "{case}: {requests}");
        assert!(
            refused.total() > 0 && a.fallbacks > 0,
            "{case}: {refused:?}"
        );
        assert_eq!(r.remote.gains_applied, 0, "{case}");
    }
}

/// The adaptive scenario's first 14 s, the hand letting go at 12 s.
fn released_at_12_s() -> teleop_sim::scenario::Scenario {
    let mut sc = scenario("adaptive");
    sc.duration = 14.0;
    sc.events.push(Event::Release { t: 12.0 });
    sc
}

/// The remote's own bounds (its session-start answer) against two slaves
/// the operator's schedule used to overrun: a position-position slave
/// (takes no request: none is sent, the master's gains stay) and an
/// impedance slave at 3 000 N/m (refuses below 2 % of it: the schedule
/// asks no lower, so nothing is refused and its gains follow). With the
/// command notched the slave moves at most 1 mm at the tones, and after
/// the hand lets go the dither stops and L + tank − the dither's work
/// since never grows by more than 1e-3 of its value at release, for both.
/// (The position-position slave broke both until the wrench sent to the
/// operator left out the tool's swing: the free master chattered on the
/// tool's inertial wrench, 0.8 mm at the tones and L rising 3 mJ.)
#[test]
fn the_remotes_bounds_hold_and_energy_never_grows_after_release() {
    for case in ["position_position", "stiff impedance"] {
        let mut setup = Setup::default_pair();
        setup.operator.adaptive.mode = AdaptiveMode::Apply;
        let stiff = 3000.0;
        if case == "position_position" {
            setup.remote.controller.kind = remote_site::ControllerKind::PositionPosition;
        } else {
            setup.remote.impedance.stiffness = Some([stiff, stiff, stiff, 30.0, 30.0, 30.0]);
        }
        let mut r = CoupledRun::new(setup, released_at_12_s()).unwrap();
        let k0 = r.operator.master.stiffness;
        let mut requests = 0;
        for _ in 0..14000 {
            r.step();
            requests += r.last_command.unwrap().gains.is_some() as u64;
            if case == "position_position" {
                assert_eq!(r.operator.master.stiffness, k0, "{case}");
            }
        }
        let refused = r.remote.faults.gains_refused;
        let applied = r.remote.gains_applied;
        let hand_on = r.operator.adaptive.as_ref().unwrap().hand_on;
        let end = r.remote.controller.setup.gains.impedance.stiffness[0];
        let s = r.finish();
        let l0 = s.liapunov_at_release.expect("the hand released");
        println!(
            "{case}: {requests} ticks with a request, {applied} applied, refused {refused:?}, slave at {end:.0} N/m; L + tank − W_d at release {l0:.4} J, largest rise after {:.2e} J",
            s.liapunov_max_increase
        );
        assert!(s.failure.is_none(), "{case}: {:?}", s.failure);
        assert!(!hand_on, "{case}: the release was not seen");
        assert_eq!(refused.total(), 0, "{case}: {refused:?}");
        if case == "position_position" {
            assert_eq!((requests, applied), (0, 0), "{case}");
        } else {
            assert!(applied > 10, "{case}: {applied} applied");
            // Down toward the hand, no lower than the remote's 2 %.
            assert!(
                end < 0.5 * stiff && end >= 0.02 * stiff - 1e-9,
                "{case}: {end}"
            );
        }
        // The first phase (the run ends inside the second).
        let m = s.adaptive.as_ref().unwrap().phases[0].slave_motion_at_tones_mm;
        println!("{case}: the slave at the tones {m:?} mm");
        assert!(m[0] <= 1.0 && m[1] <= 1.0, "{case}: {m:?} mm");
        assert!(
            s.liapunov_max_increase <= 1e-3 * l0,
            "{case}: L + tank − W_d rose by {} J (at release {l0} J)",
            s.liapunov_max_increase
        );
    }
}

/// What the estimator's two-tone fit reads from the hand's impedance
/// Z_h(jω_k) (F = −Z_h x): −Re Z = K − M ω² at the two tones.
fn two_tone_fit(z: [Complex<f64>; 2], hz: [f64; 2]) -> f64 {
    let w = hz.map(|f| std::f64::consts::TAU * f);
    let (re1, re2) = (-z[0].re, -z[1].re);
    let m = (re2 - re1) / (w[1] * w[1] - w[0] * w[0]);
    -re1 + m * w[0] * w[0]
}

/// Two hands the estimator's model (one K, B, M for all axes, no delay)
/// does not describe, in `estimate` mode over the scenario's first phase:
/// - an arm 2.5× stiffer along y and 0.4× along z: the estimate lies
///   between what the fit reads on the softest and the stiffest axis;
/// - half the arm's impedance through a 60 ms reflex: the estimate is what
///   the fit reads from the delayed hand's closed-form impedance, to 5 %,
///   whatever that is against the hand's static stiffness (reported).
#[test]
fn an_anisotropic_hand_and_a_reflex_delay_read_as_their_impedance_predicts() {
    let hz = [0.9, 2.1];
    let cases = [
        ("anisotropic", [1.0, 2.5, 0.4], 0.0),
        ("reflex 60 ms", [1.0; 3], 0.06),
    ];
    for (name, axes, delay) in cases {
        let hand = HandSettings {
            arm_axes: axes,
            reflex_delay: delay,
            ..Default::default()
        };
        let mut sc = scenario("adaptive");
        sc.duration = 10.0;
        sc.hand = hand.clone();
        let mut setup = Setup::default_pair();
        setup.operator.adaptive.mode = AdaptiveMode::Estimate;
        let s = CoupledRun::new(setup, sc).unwrap().run();
        assert!(s.failure.is_none(), "{name}: {:?}", s.failure);
        let est = s.adaptive.as_ref().unwrap().phases[0].estimated_stiffness_n_per_m;
        let z = hz.map(|f| hand.impedance(std::f64::consts::TAU * f));
        let per_axis: Vec<f64> = (0..3)
            .map(|i| two_tone_fit([z[0][i], z[1][i]], hz))
            .collect();
        let k = hand.arm_stiffness;
        let statics: Vec<f64> = axes
            .iter()
            .map(|a| a * k * hand.grip_stiffness / (a * k + hand.grip_stiffness))
            .collect();
        println!(
            "{name}: estimate {est:.1} N/m; the fit on each axis's closed form {per_axis:.1?}; static stiffness per axis {statics:.1?}"
        );
        let lo = per_axis.iter().cloned().fold(f64::MAX, f64::min);
        let hi = per_axis.iter().cloned().fold(f64::MIN, f64::max);
        if delay == 0.0 {
            assert!(est > lo && est < hi, "{name}: {est} outside [{lo}, {hi}]");
        } else {
            assert!(
                (est - per_axis[0]).abs() < 0.05 * per_axis[0],
                "{name}: {est} against {}",
                per_axis[0]
            );
        }
    }
}
