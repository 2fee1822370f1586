//! Link faults in the lock-step harness, on a simulated clock: each site's
//! clock offset and drift, one-way cuts, a remote restart. Deterministic; the
//! process tests (`two_machines.rs`) show the same over Zenoh.

use teleop_link::delay::DelaySettings;
use teleop_link::site_clock::LinkFaults;
use teleop_sim::Scenario;
use teleop_tests::{scenario, CoupledRun, Setup};

/// The circle for `duration` s (turns until 0.5 s before the end).
fn long_circle(duration: f64) -> Scenario {
    let mut sc = scenario("circle");
    sc.duration = duration;
    if let Some(c) = &mut sc.circle {
        c.end = duration - 0.5;
    }
    sc
}

#[test]
fn five_thousand_ppm_drift_on_either_site_for_thirty_seconds_loses_nothing() {
    for (site, ppm) in [("remote", 5000.0), ("operator", -5000.0)] {
        let mut setup = Setup::default_pair();
        let faults = LinkFaults {
            clock_offset_ms: 3_000.0,
            clock_drift_ppm: ppm,
            cut_after: None,
        };
        match site {
            "remote" => setup.remote_faults = faults,
            _ => setup.operator_faults = faults,
        }
        let mut run = CoupledRun::new(setup, long_circle(30.0)).unwrap();
        let mut at_20 = (0, 0);
        for k in 0..30_000 {
            if k == 20_000 {
                at_20 = (
                    run.to_remote.filter.counts.accepted,
                    run.to_operator.filter.counts.accepted,
                );
            }
            run.step();
        }
        // The last 10 s: every command and every state accepted (≥ 99 % asked).
        let last = (
            run.to_remote.filter.counts.accepted - at_20.0,
            run.to_operator.filter.counts.accepted - at_20.1,
        );
        println!(
            "{site} {ppm} ppm: accepted in the last 10 s {last:?}; remote {:?}, operator {:?}",
            run.to_remote.filter.clock(),
            run.to_operator.filter.clock()
        );
        assert!(last.0 >= 9_900 && last.1 >= 9_900, "{site}: {last:?}");
        assert_eq!(run.to_remote.filter.counts.stale, 0);
        assert_eq!(run.to_operator.filter.counts.stale, 0);
        // Each receiver sees the drift (its own clock's rate against the other's).
        let d = run.to_remote.filter.clock().drift_ppm.unwrap();
        let want = if site == "remote" { ppm } else { -ppm };
        assert!((d - want).abs() < 100.0, "remote sees {d} ppm, want {want}");
        // The four-timestamp offset follows the remote clock: offset + drift·t.
        let theta = run.operator.clock.remote_offset_ms.unwrap();
        let t = 29.0;
        let expect = if site == "remote" {
            3_000.0 + ppm * 1e-3 * t
        } else {
            -(3_000.0 + ppm * 1e-3 * t)
        };
        assert!(
            (theta - expect).abs() < 10.0,
            "{site}: θ {theta} ms, expected about {expect} ms"
        );
        let s = run.finish();
        assert!(s.tracking_rms < 5e-3, "tracking rms {} m", s.tracking_rms);
    }
}

/// Steps the wall scenario to `cut` and on to the end; returns (the first
/// time the slave held after the cut, the contact force at the cut, its
/// largest value after).
fn cut_run(setup: Setup, cut: f64) -> (CoupledRun, Option<f64>, f64, f64) {
    let sc = scenario("wall");
    let ticks = (sc.duration / 1e-3).round() as usize;
    let mut run = CoupledRun::new(setup, sc).unwrap();
    let (mut hold, mut at_cut, mut after) = (None, 0.0, 0.0f64);
    for _ in 0..ticks {
        let t = run.time();
        run.step();
        let f = run.slave_arm.contact.wrench_at_tool.force.norm();
        if t < cut {
            at_cut = f;
        } else {
            after = after.max(f);
            if run.remote.controller.status.holding {
                hold.get_or_insert(t);
            } else {
                assert!(
                    hold.is_none(),
                    "the slave followed again at {t} s after holding"
                );
            }
        }
    }
    (run, hold, at_cut, after)
}

/// A cut at 2.5 s (in contact) at the remote (`remote_cut`) or the operator,
/// with `delay_ms` each way.
fn cut_setup(remote_cut: bool, delay_ms: f64) -> Setup {
    let mut setup = Setup::default_pair();
    setup.delay = DelaySettings {
        delay_ms,
        ..Default::default()
    };
    if remote_cut {
        setup.remote_faults.cut_after = Some(2.5);
    } else {
        setup.operator_faults.cut_after = Some(2.5);
    }
    setup
}

#[test]
fn a_remote_that_stops_hearing_the_operator_holds_within_the_watchdog_and_a_tick() {
    let cut = 2.5;
    // 20 ms each way (the review's M7 case): the watchdog measures from the
    // command's send time, and the constant delay is in the clock offset.
    let (run, hold, _, _) = cut_run(cut_setup(true, 20.0), cut);
    let hold = hold.expect("the slave held");
    println!("cut at {cut} s, 20 ms delay: held at {hold} s");
    assert!(
        hold - cut <= 0.05 + 1e-3 + 1e-9,
        "held {} s after",
        hold - cut
    );
    assert!(run.to_remote.cut > 3000);
    // In steady contact (no delay: with 20 ms the contact bounces), the hold
    // pushes no harder than the slave did at the cut.
    let (_, hold, at_cut, after) = cut_run(cut_setup(true, 0.0), cut);
    println!(
        "no delay: held at {hold:?} s; contact {at_cut:.2} N at the cut, ≤ {after:.2} N after"
    );
    assert!(at_cut > 1.0, "in contact at the cut ({at_cut} N)");
    assert!(after <= at_cut + 0.1, "contact {at_cut} → {after} N");
}

#[test]
fn an_operator_that_stops_hearing_the_slave_disengages_and_the_slave_holds() {
    // The review's H2: only the remote → operator direction is lost.
    let cut = 2.5;
    let (run, hold, _, _) = cut_run(cut_setup(false, 20.0), cut);
    let hold = hold.expect("the slave held");
    println!("operator cut at {cut} s, 20 ms delay: slave held at {hold} s");
    // The operator stops engaging T_w after its last state; the command
    // saying so takes the 20 ms delay and the remote's next tick.
    assert!(
        hold - cut <= 0.05 + 0.020 + 2e-3 + 1e-9,
        "held {} s after the cut",
        hold - cut
    );
    let cmd = run.last_command.unwrap();
    assert!(!cmd.engaged, "a blind operator does not engage the slave");
    let (_, hold, at_cut, after) = cut_run(cut_setup(false, 0.0), cut);
    println!("no delay: held at {hold:?} s; contact {at_cut:.2} → ≤ {after:.2} N");
    assert!(at_cut > 1.0, "in contact at the cut ({at_cut} N)");
    assert!(after <= at_cut + 0.1, "contact {at_cut} → {after} N");
}

#[test]
fn states_that_return_re_engage_without_a_jump() {
    // The slave → operator direction lost for 0.4 s, then back: the
    // operator re-indexes on the slave's pose before the slave follows again.
    let mut run = CoupledRun::new(Setup::default_pair(), long_circle(6.0)).unwrap();
    let mut lost_from = None;
    let mut worst_step = 0.0f64;
    let mut prev: Option<nalgebra::Vector3<f64>> = None;
    for k in 0..6000 {
        let t = k as f64 * 1e-3;
        // Drop what reaches the operator between 2.0 and 2.4 s.
        run.to_operator.cut_after = (2.0..2.4).contains(&t).then_some(0.0);
        run.step();
        let p = run.slave_arm.tool_pose().translation.vector;
        if let Some(q) = prev {
            worst_step = worst_step.max((p - q).norm());
        }
        prev = Some(p);
        if run.remote.controller.status.holding && t > 2.0 {
            lost_from.get_or_insert(t);
        }
    }
    // Once at the start, once when the states came back.
    assert_eq!(run.operator.reindexes, 2);
    let s = run.finish();
    println!("held from {lost_from:?}; largest tool step per tick {worst_step} m");
    assert!(lost_from.is_some_and(|t| t < 2.1), "the slave held");
    // Following a circle at ≈ 0.2 m/s moves the tool ≈ 0.2 mm a tick; a jump to
    // a stale index would move it centimetres within a few ticks.
    assert!(worst_step < 1e-3, "largest step {worst_step} m in one tick");
    assert!(s.final_error < 0.01, "following again: {}", s.final_error);
}

#[test]
fn a_restarted_remote_does_not_move_toward_the_old_target() {
    // The remote is down from 3.0 to 3.3 s mid-circle and comes back with its
    // arm moved (as if homed); the operator's map still points at the old pose.
    let mut run = CoupledRun::new(Setup::default_pair(), long_circle(6.0)).unwrap();
    for _ in 0..3000 {
        run.step();
    }
    run.remote_running = false;
    for _ in 0..300 {
        run.step();
    }
    let mut q = remote_site::lockstep::slave_home();
    q[0] += 0.25; // turned about its base while it was down
    run.slave_arm.reset(&q, &nalgebra::DVector::zeros(q.len()));
    let start = run.slave_arm.tool_pose().translation.vector;
    let old_target = run.last_command.unwrap().pose.translation.vector;
    run.restart_remote().unwrap();
    run.remote_running = true;
    println!(
        "restarted {:.1} cm from the old target",
        100.0 * (old_target - start).norm()
    );
    assert!((old_target - start).norm() > 0.08, "the old target is far");
    let (mut moved, mut engaged_at) = (0.0f64, None);
    for k in 0..2700 {
        run.step();
        let p = run.slave_arm.tool_pose().translation.vector;
        if run.remote.controller.status.holding && engaged_at.is_none() {
            moved = moved.max((p - start).norm());
        } else {
            engaged_at.get_or_insert(k as f64 * 1e-3);
        }
    }
    assert_eq!(run.operator.remote.restarts, 1);
    let engaged_at = engaged_at.expect("the slave followed again");
    println!("held still ({moved} m) until it followed again {engaged_at} s after the restart");
    assert!(
        moved < 5e-3,
        "moved {moved} m before the operator re-indexed"
    );
    assert_eq!(
        run.remote.faults.engage_too_far, 0,
        "the first target was where the tool was"
    );
    let s = run.finish();
    assert!(s.final_error < 0.01, "following again: {}", s.final_error);
}
