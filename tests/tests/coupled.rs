//! Coupled runs of the two sites in lock step (no network): report §3.2
//! requirement 6, tracking, transparency, clutch, boundary.

use teleop_tests::{scenario, CoupledRun, Setup, Summary};

fn run(setup: Setup, name: &str) -> Summary {
    let s = CoupledRun::new(setup, scenario(name)).unwrap().run();
    println!(
        "{name}: tracking rms {:.4} max {:.4} m, final {:.2e} m, contact peak {:.2} N, felt {:.3} vs σF {:.3} N, L at release {:?}, L max increase {:.3e}, master force max {:.2} N",
        s.tracking_rms, s.tracking_max, s.final_error, s.contact_peak, s.felt_force, s.expected_felt_force,
        s.liapunov_at_release, s.liapunov_max_increase, s.master_force_max
    );
    s
}

#[test]
fn released_master_converges_and_liapunov_never_increases() {
    // Requirement 6 of report §3.2: free space, the operator lets go.
    let s = run(Setup::default_pair(), "release");
    let l0 = s.liapunov_at_release.expect("the hand released");
    assert!(l0 > 0.0);
    assert!(
        s.liapunov_max_increase <= 1e-3 * l0,
        "L increased by {} (L at release {l0})",
        s.liapunov_max_increase
    );
    let last = s.liapunov.last().unwrap().1;
    assert!(last < 0.01 * l0, "L {l0} → {last}");
    assert!(s.final_error < 1e-3, "e = {} m", s.final_error);
    assert!(s.coupling_violation.is_none());
}

#[test]
fn gains_that_break_eq_3_15_are_reported() {
    let mut setup = Setup::default_pair();
    // K_pm not a multiple of K_ps on z and rx.
    setup.master_gains = Some((
        [30.0, 30.0, 80.0, 0.5, 0.9, 0.9],
        [3.3, 3.3, 3.3, 0.23, 0.23, 0.23],
    ));
    let s = run(setup, "release");
    let why = s.coupling_violation.expect("the violation is reported");
    assert!(why.contains("z") && why.contains("rx"), "{why}");
    // And the checked constructor refuses the same gains.
    let mut cfg = Setup::default_pair().operator;
    cfg.master.alpha = 0.0;
    cfg.master.stiffness = [30.0, 30.0, 80.0, 0.5, 0.9, 0.9];
    let err = operator_site::OperatorNode::new(
        Setup::default_pair().master,
        cfg,
        &[1000.0; 6],
        &[110.0; 6],
    )
    .unwrap_err();
    let why = err.to_string();
    assert!(
        matches!(&err, operator_site::config::CouplingError::Stiffness { axes, .. } if axes.iter().any(|&(i, _)| i == 2)),
        "{why}"
    );
    assert!(
        why.contains("eq. 3.15") && why.contains("offending axes"),
        "{why}"
    );
}

#[test]
fn circle_is_tracked_by_both_pairs() {
    for (label, setup) in [
        ("master6 → slave7", Setup::default_pair()),
        ("slave7 → slave7", Setup::identical_pair()),
    ] {
        let s = run(setup, "circle");
        assert!(
            s.tracking_rms < 3e-3 && s.tracking_max < 5e-3,
            "{label}: rms {} max {}",
            s.tracking_rms,
            s.tracking_max
        );
    }
}

#[test]
fn wall_force_felt_is_sigma_times_the_wall_force() {
    let s = run(Setup::default_pair(), "wall");
    assert!(s.expected_felt_force > 1.0, "the run must push the wall");
    // Felt = σF + α s F: the coupling spring's share, predicted exactly.
    let ratio = s.felt_force / s.expected_felt_force;
    println!(
        "felt/σF = {ratio:.4}, predicted (σ + αs)/σ = {:.4}",
        s.predicted_felt_ratio
    );
    assert!(s.predicted_felt_ratio > 1.0);
    assert!(
        (ratio - s.predicted_felt_ratio).abs() < 0.005,
        "felt {} vs σF {} ({ratio}, predicted {})",
        s.felt_force,
        s.expected_felt_force,
        s.predicted_felt_ratio
    );
    assert!(s.contact_peak < 50.0);
}

#[test]
fn clutch_reindexing_does_not_move_the_slave() {
    let mut r = CoupledRun::new(Setup::default_pair(), scenario("clutch")).unwrap();
    let at = |r: &mut CoupledRun, t: f64| {
        while r.time() < t {
            r.step();
        }
        r.remote.controller.status.tool_pose.translation.vector
    };
    let before_open = at(&mut r, 1.5);
    let while_open = at(&mut r, 2.79);
    let after_close = at(&mut r, 2.9);
    let held = (while_open - before_open).norm();
    let jump = (after_close - while_open).norm();
    println!(
        "slave moved {held:.2e} m while the clutch was open and {jump:.2e} m across re-engaging"
    );
    assert!(held < 1e-3 && jump < 1e-3);
    // The master did move while open (the operator brought the handle back).
    let s = r.finish();
    assert!(s.tracking_rms < 5e-3);
}

#[test]
fn boundary_keeps_the_target_reachable() {
    // A boundary of 0.55 m around the slave's shoulder, inside what the master can reach.
    let mut setup = Setup::default_pair();
    setup.operator.boundary.radius = Some(0.55);
    let s = run(setup, "joint_limit");
    assert!(s.reached_boundary, "the scenario drives past the boundary");
    assert!(
        s.slave_joint_margin > 0.0,
        "slave joints stay inside their limits ({})",
        s.slave_joint_margin
    );
    assert!(
        s.tracking_max < 0.01,
        "no wind-up: the target stays near the slave ({})",
        s.tracking_max
    );
}

#[test]
fn coupled_runs_are_deterministic() {
    let a = serde_json::to_string(&run(Setup::default_pair(), "wall")).unwrap();
    let b = serde_json::to_string(&run(Setup::default_pair(), "wall")).unwrap();
    assert_eq!(a, b);
}

#[test]
fn inserted_delay_adds_to_the_round_trip() {
    let base = run(Setup::default_pair(), "free_motion");
    let mut setup = Setup::default_pair();
    setup.delay = teleop_link::delay::DelaySettings {
        delay_ms: 20.0,
        jitter_ms: 0.0,
        loss: 0.0,
        seed: 3,
    };
    let delayed = run(setup, "free_motion");
    let added = delayed.round_trip_p50 - base.round_trip_p50;
    println!(
        "round trip p50 {:.4} s → {:.4} s (+{:.4} s)",
        base.round_trip_p50, delayed.round_trip_p50, added
    );
    // 20 ms each way; ticks quantise to 1 ms.
    assert!((added - 0.040).abs() <= 0.0021, "added {added}");
    assert!(
        delayed.tracking_max < 0.05,
        "still tracks ({})",
        delayed.tracking_max
    );
}
