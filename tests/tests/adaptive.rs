//! Adaptive impedance (report §3.3), in the lock-step harness: the
//! simulated hand stiffens at 10 s and relaxes at 20 s
//! (`config/scenarios/adaptive.toml`). The estimate of the hand's stiffness
//! at the handle tracks its true value (arm and grip in series) within 20 %
//! in each phase; with `apply` the slave's stiffness follows it, within the
//! slave's own bounds; nothing goes unstable.

use operator_site::adaptive::AdaptiveMode;
use teleop_tests::{scenario, CoupledRun, Setup};

fn run(mode: AdaptiveMode) -> teleop_tests::Summary {
    let mut setup = Setup::default_pair();
    setup.operator.adaptive.mode = mode;
    let s = CoupledRun::new(setup, scenario("adaptive")).unwrap().run();
    let a = s.adaptive.as_ref().expect("an adaptive summary");
    for p in &a.phases {
        println!(
            "{:?} {:5.1}–{:5.1} s: true {:7.1} estimated {:7.1} slave {:7.1} N/m",
            mode,
            p.start_s,
            p.end_s,
            p.true_stiffness_n_per_m,
            p.estimated_stiffness_n_per_m,
            p.slave_stiffness_n_per_m
        );
    }
    println!(
        "tank paid {:.4} J, {} rises cut; tracking max {:.2} mm; failure {:?}",
        a.tank_paid_j,
        a.cut_rises,
        1e3 * s.tracking_max,
        s.failure
    );
    s
}

#[test]
fn the_estimate_tracks_the_hand_and_the_slave_follows() {
    let s = run(AdaptiveMode::Apply);
    assert!(s.failure.is_none(), "{:?}", s.failure);
    let a = s.adaptive.as_ref().unwrap();
    assert_eq!(a.phases.len(), 3);
    // The three phases differ: stiffened, then relaxed below the start.
    let k: Vec<f64> = a.phases.iter().map(|p| p.true_stiffness_n_per_m).collect();
    assert!(k[1] > 2.5 * k[0] && k[2] < 0.6 * k[0], "{k:?}");
    let floor = 50.0;
    for p in &a.phases {
        let rel = (p.estimated_stiffness_n_per_m - p.true_stiffness_n_per_m).abs()
            / p.true_stiffness_n_per_m;
        assert!(rel < 0.2, "estimate off by {:.0} % in {p:?}", 100.0 * rel);
        // The slave took the estimate (the remote acknowledged it), bounded below.
        let want = p.estimated_stiffness_n_per_m.max(floor);
        assert!(
            (p.slave_stiffness_n_per_m - want).abs() < 0.1 * want,
            "slave {} against the estimate {want} in {p:?}",
            p.slave_stiffness_n_per_m
        );
    }
    assert!(s.tracking_max < 0.02, "tracking max {}", s.tracking_max);
    assert!(
        s.slave_saturated_ticks == 0,
        "{} saturated ticks",
        s.slave_saturated_ticks
    );
}

#[test]
fn estimate_mode_leaves_the_slave_alone() {
    let s = run(AdaptiveMode::Estimate);
    assert!(s.failure.is_none());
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

/// Eq. 3.15 in the same step: on every tick of an `apply` run, the master's
/// translational K_pm and K_vm are α s² times the gains the command asks
/// the slave for.
#[test]
fn master_gains_follow_the_request_in_the_same_tick() {
    let mut setup = Setup::default_pair();
    setup.operator.adaptive.mode = AdaptiveMode::Apply;
    let s2 = setup.operator.mapping.scale().powi(2);
    let mut r = CoupledRun::new(setup, scenario("adaptive")).unwrap();
    let mut requests = 0;
    for _ in 0..8000 {
        r.step();
        let cmd = r.last_command.unwrap();
        if let Some(g) = cmd.gains {
            requests += 1;
            let alpha = r.operator.coupling.alpha;
            let m = &r.operator.master;
            for i in 0..3 {
                assert!(
                    (m.stiffness[i] - alpha * s2 * g.stiffness[i]).abs() < 1e-9 * m.stiffness[i]
                );
                assert!((m.damping[i] - alpha * s2 * g.damping[i]).abs() < 1e-9 * m.damping[i]);
            }
        }
    }
    assert!(requests > 1000, "{requests} ticks with a request");
}
