//! SIGINT (Ctrl-C) and SIGTERM end either program cleanly: the remote holds
//! its slave still and then stops it, the operator tells the slave to hold,
//! each writes its summary and exits 0. Real processes over loopback Zenoh.

use std::time::Duration;

use nix::sys::signal::Signal;
use teleop_site::site_loop::RunEnd;
use teleop_tests::{loopback_endpoint, SiteProcess};

/// The remote (no duration: until a signal) and an operator following the
/// circle (for longer than the test lets it), both running.
fn sites(tag: &str) -> (SiteProcess, SiteProcess) {
    let (remote_ep, operator_ep) = (loopback_endpoint(), loopback_endpoint());
    let prefix = format!("teleop/signal-{tag}-{}", std::process::id());
    let remote = SiteProcess::remote(&remote_ep, &prefix, &[], &format!("{tag}-r"));
    remote.wait_running();
    let operator = SiteProcess::operator(
        &remote_ep,
        &operator_ep,
        &prefix,
        &[
            "--scenario",
            "config/scenarios/circle.toml",
            "--duration",
            "60",
        ],
        &format!("{tag}-o"),
    );
    operator.wait_running();
    (remote, operator)
}

#[test]
fn sigint_ends_the_operator_and_sigterm_the_remote_each_with_its_summary() {
    let _serial = teleop_tests::serial();
    let (remote, operator) = sites("int-term");
    // Let the slave follow for a while (the circle moves it).
    assert!(operator.wait_for("slave gains from", Duration::from_secs(30)));
    std::thread::sleep(Duration::from_secs(2));
    operator.signal(Signal::SIGINT);
    let o = operator.finish_operator();
    assert_eq!(o.run.ended_by, RunEnd::Signal, "{:?}", o.run);
    assert!(
        o.linked_ticks > 1000,
        "the slave was followed: {}",
        o.linked_ticks
    );
    assert!(
        o.run.ended_at_s < 50.0,
        "ended by the signal, not the duration"
    );
    assert!(o.arm.stop_reason.is_none(), "{:?}", o.arm);
    remote.signal(Signal::SIGTERM);
    let r = remote.finish_remote();
    assert_eq!(r.run.ended_by, RunEnd::Signal, "{:?}", r.run);
    assert_eq!(
        r.arm.stop_reason,
        Some(teleop_core::arm_io::StopReason::Shutdown),
        "{:?}",
        r.arm
    );
    let w = r.wind_down.expect("the remote wound down");
    assert!(
        w.joint_speed < remote_site::node::STILL_SPEED,
        "the slave was still when stopped: {w:?}"
    );
    assert_eq!(r.operator_restarts, 0);
}

#[test]
fn sigint_ends_the_remote_while_its_slave_moves_and_sigterm_the_operator() {
    let _serial = teleop_tests::serial();
    let (remote, operator) = sites("term-int");
    assert!(operator.wait_for("slave gains from", Duration::from_secs(30)));
    std::thread::sleep(Duration::from_secs(2));
    // The slave follows the circle at up to 0.27 m/s: the remote holds it,
    // and stops it once still (or after WIND_DOWN_MAX).
    remote.signal(Signal::SIGINT);
    let r = remote.finish_remote();
    assert_eq!(r.run.ended_by, RunEnd::Signal, "{:?}", r.run);
    let w = r.wind_down.expect("the remote wound down");
    println!("wind-down {w:?}; tool speed max {} m/s", r.tool_speed_max);
    assert!(
        r.tool_speed_max > 0.05,
        "the slave was moving: {}",
        r.tool_speed_max
    );
    assert!(
        w.stopped - w.began <= remote_site::node::WIND_DOWN_MAX + 0.01,
        "{w:?}"
    );
    assert!(
        w.joint_speed < remote_site::node::STILL_SPEED,
        "held still before the stop: {w:?}"
    );
    assert_eq!(
        r.arm.stop_reason,
        Some(teleop_core::arm_io::StopReason::Shutdown)
    );
    // The operator, its remote gone, keeps running until told to end.
    std::thread::sleep(Duration::from_millis(500));
    operator.signal(Signal::SIGTERM);
    let o = operator.finish_operator();
    assert_eq!(o.run.ended_by, RunEnd::Signal, "{:?}", o.run);
}

/// A second signal while the first winds the run down ends the program at
/// once: exit status 1 and no summary (SIGINT then SIGTERM, two signals
/// that cannot merge while pending, the second seen after the first set
/// the flag).
#[test]
fn a_second_signal_ends_the_program_at_once() {
    let _serial = teleop_tests::serial();
    let (remote, operator) = sites("twice");
    assert!(operator.wait_for("slave gains from", Duration::from_secs(30)));
    operator.signal(Signal::SIGINT);
    operator.signal(Signal::SIGTERM);
    let summary = operator.summary_path().to_path_buf();
    let (status, err) = operator.exit();
    assert_eq!(status.code(), Some(1), "{status}:\n{err}");
    assert!(!summary.exists(), "a summary was written: {err}");
    remote.signal(Signal::SIGTERM);
    let r = remote.finish_remote();
    assert_eq!(r.run.ended_by, RunEnd::Signal, "{:?}", r.run);
}
