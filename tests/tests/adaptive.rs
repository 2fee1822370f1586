//! Adaptive impedance (report §3.3), in the lock-step harness: the
//! simulated hand stiffens at 10 s and relaxes at 20 s
//! (`config/scenarios/adaptive.toml`). The estimate of the hand's stiffness
//! at the handle tracks its true value (arm and grip in series) within 20 %
//! in each phase; with `apply` the slave's stiffness follows it, within the
//! slave's own bounds; nothing goes unstable.

use operator_site::master::adaptive::AdaptiveMode;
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
