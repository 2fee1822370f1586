//! The slave as a Franka FR3 over the Franka Control Interface: the remote
//! site's `--driver franka` (franka-rs, a Rust FCI client) against
//! franka-sim (an FCI server over MuJoCo, written apart from this project:
//! `teleop_tests::franka_sim`), each test with a server of its own, the
//! sites as separate processes over Zenoh on loopback.
//!
//! franka-sim paces its physics to the wall clock; on a loaded machine it
//! falls behind (it logs its real-time factor), and every test prints it.

use std::time::{Duration, Instant};

use teleop_tests::franka_sim::FrankaSim;
use teleop_tests::{loopback_endpoint, RemoteSummary, SiteProcess};

fn remote(sim: &FrankaSim, ep: &str, prefix: &str, extra: &[&str], tag: &str) -> SiteProcess {
    let mut a = vec!["--driver", "franka", "--robot"];
    let address = sim.address();
    a.push(&address);
    a.extend(extra);
    SiteProcess::remote(ep, prefix, &a, tag)
}

fn robot(r: &RemoteSummary) -> &remote_site::franka::FrankaReport {
    r.robot.as_ref().expect("a Franka run reports the robot")
}

fn say(sim: &FrankaSim, r: &RemoteSummary) {
    let f = robot(r);
    println!(
        "franka-sim real-time factor {:?}; {} states, longest cycle {:.1} ms, lowest success rate {:.3}, {} rate-limited, reflexes {:?}; remote late ticks {}",
        sim.realtime_factor(),
        f.states,
        f.max_cycle_ms,
        f.min_success_rate,
        f.rate_limited,
        f.reflexes,
        r.run.late_ticks
    );
}

/// With no operator the slave holds where the arm stood, its torques
/// without gravity (the robot adds it): sent with it too, the arm would be
/// lifted by its own weight and leave its place.
#[test]
fn an_fr3_holds_still_where_it_stands() {
    let _serial = teleop_tests::serial();
    let Some(sim) = FrankaSim::start("hold", &[]) else {
        return;
    };
    let ep = loopback_endpoint();
    let prefix = format!("teleop/fr3-hold-{}", std::process::id());
    let r = remote(&sim, &ep, &prefix, &["--duration", "5"], "fr3-hold").finish_remote();
    say(&sim, &r);
    let f = robot(&r);
    assert_eq!(f.fci_version, "V10");
    assert!(f.reflexes.is_empty(), "{:?}", f.reflexes);
    // The robot clocked the loop: one tick per state.
    assert!(f.states > 2500, "{} states in 5 s", f.states);
    assert!(
        r.run.ticks.abs_diff(f.states) <= 1,
        "{} ticks, {} states",
        r.run.ticks,
        f.states
    );
    assert!(
        r.displacement_max_m <= 1e-3,
        "the slave drifted {} m",
        r.displacement_max_m
    );
}

/// The operator's simulated master traces the circle; the FR3 follows it
/// over Zenoh and FCI.
#[test]
fn an_fr3_follows_the_circle_from_the_operator() {
    let _serial = teleop_tests::serial();
    let Some(sim) = FrankaSim::start("circle", &[]) else {
        return;
    };
    let (ep, op_ep) = (loopback_endpoint(), loopback_endpoint());
    let prefix = format!("teleop/fr3-circle-{}", std::process::id());
    let rem = remote(&sim, &ep, &prefix, &["--duration", "10"], "fr3-circle");
    rem.wait_running();
    let op = SiteProcess::operator(
        &ep,
        &op_ep,
        &prefix,
        &["--scenario", "config/scenarios/circle.toml"],
        "fr3-circle",
    )
    .finish_operator();
    let r = rem.finish_remote();
    say(&sim, &r);
    println!(
        "operator: tracking rms {:.4} m, max {:.4} m, linked {} ticks, round trip p50 {:.2} ms; slave moved {:.3} m",
        op.tracking_rms_m,
        op.tracking_max_m,
        op.linked_ticks,
        op.round_trip_p50_ms,
        r.displacement_max_m
    );
    assert!(robot(&r).reflexes.is_empty(), "{:?}", robot(&r).reflexes);
    assert!(op.linked_ticks > 3000, "{} linked ticks", op.linked_ticks);
    assert!(
        r.displacement_max_m > 0.03,
        "the slave moved {} m",
        r.displacement_max_m
    );
    assert!(
        op.tracking_rms_m <= 5e-3,
        "tracking rms {} m",
        op.tracking_rms_m
    );
}

/// franka-sim killed mid-run: the remote ends with an error that names the
/// robot's address and the 100 ms it waited for a state (the robot's
/// thread, not franka-rs's one-second UDP timeout, decides), and writes its
/// summary.
#[test]
fn a_robot_that_disappears_ends_the_remote_naming_it() {
    let _serial = teleop_tests::serial();
    let Some(mut sim) = FrankaSim::start("killed", &[]) else {
        return;
    };
    let ep = loopback_endpoint();
    let prefix = format!("teleop/fr3-killed-{}", std::process::id());
    let rem = remote(&sim, &ep, &prefix, &["--duration", "30"], "fr3-killed");
    rem.wait_running();
    std::thread::sleep(Duration::from_secs(2));
    let address = sim.address();
    let killed = Instant::now();
    sim.kill_now();
    let summary = rem.summary_path().to_path_buf();
    let (status, err) = rem.exit();
    let took = killed.elapsed();
    println!("the remote exited {status} {took:?} after the kill");
    assert!(!status.success(), "{err}");
    assert!(
        err.contains(&format!("the Franka robot at {address}")),
        "{err}"
    );
    let r: RemoteSummary = teleop_tests::read_summary(&summary);
    let failure = r.run.failure.clone().unwrap_or_default();
    assert!(failure.contains(&address), "{failure}");
    assert!(failure.contains("no state for 100 ms"), "{failure}");
    assert!(robot(&r).states > 1000);
    // The exit itself (the summary, the session closed) on top, and this
    // VM's stalls: well under franka-rs's own 1 s before it would say.
    assert!(took < Duration::from_millis(900), "{took:?}");
}

/// franka-sim enforcing the FCI's communication constraints (a motion
/// aborts after 20 lost command cycles): the remote stopped (SIGSTOP) for
/// 60 ms loses 60. The reflex is named in the summary; with `[arm]
/// error_recovery` the robot recovers, the slave holds meanwhile, and the
/// run goes on under torque control to its end.
#[test]
fn a_reflex_is_named_and_recovered_from() {
    let _serial = teleop_tests::serial();
    let Some(sim) = FrankaSim::start("reflex", &["--enforce-comm-constraints"]) else {
        return;
    };
    let ep = loopback_endpoint();
    let prefix = format!("teleop/fr3-reflex-{}", std::process::id());
    let config = std::env::temp_dir().join(format!("fr3-reflex-{}.toml", std::process::id()));
    std::fs::write(
        &config,
        "[arm]\ndriver = \"franka\"\nerror_recovery = true\n",
    )
    .unwrap();
    let rem = remote(
        &sim,
        &ep,
        &prefix,
        &["--duration", "4.5", "--config", config.to_str().unwrap()],
        "fr3-reflex",
    );
    rem.wait_running();
    std::thread::sleep(Duration::from_millis(1500));
    rem.signal(nix::sys::signal::Signal::SIGSTOP);
    std::thread::sleep(Duration::from_millis(60));
    rem.signal(nix::sys::signal::Signal::SIGCONT);
    let r = rem.finish_remote();
    let _ = std::fs::remove_file(&config);
    say(&sim, &r);
    let f = robot(&r);
    println!("held by the robot {} ticks", r.arm.held_by_arm_ticks);
    // (A loaded machine may stall the remote past 20 ms on its own too:
    // each reflex is the same kind, and each is recovered from.)
    assert!(!f.reflexes.is_empty(), "no reflex");
    assert!(
        f.reflexes
            .iter()
            .all(|x| x.contains("communication_constraints_violation")),
        "{:?}",
        f.reflexes
    );
    assert_eq!(f.recoveries, f.reflexes.len() as u64);
    assert!(r.arm.held_by_arm_ticks > 0);
    assert!(r.run.failure.is_none(), "{:?}", r.run.failure);
    // Under torque control again after the recovery: the run went on to
    // its end, the slave where it was.
    assert!(r.run.ended_at_s > 4.4, "ended at {} s", r.run.ended_at_s);
    assert!(
        r.displacement_max_m <= 1e-3,
        "the slave moved {} m",
        r.displacement_max_m
    );
}

/// The commands cut 3 s into the circle (the remote hears nothing more):
/// the slave stops following within the watchdog's 50 ms and the FR3
/// holds where it is.
#[test]
fn a_cut_link_holds_the_fr3() {
    let _serial = teleop_tests::serial();
    let Some(sim) = FrankaSim::start("cut", &[]) else {
        return;
    };
    let (ep, op_ep) = (loopback_endpoint(), loopback_endpoint());
    let prefix = format!("teleop/fr3-cut-{}", std::process::id());
    let rem = remote(
        &sim,
        &ep,
        &prefix,
        &["--duration", "6.5", "--cut-after", "3"],
        "fr3-cut",
    );
    rem.wait_running();
    let _ = SiteProcess::operator(
        &ep,
        &op_ep,
        &prefix,
        &[
            "--scenario",
            "config/scenarios/circle.toml",
            "--duration",
            "5.5",
        ],
        "fr3-cut",
    )
    .exit();
    let r = rem.finish_remote();
    say(&sim, &r);
    let c = r.cut.as_ref().expect("the cut's report");
    println!("{c:?}; hold drift {} m", r.hold_drift_max_m);
    assert!(robot(&r).reflexes.is_empty(), "{:?}", robot(&r).reflexes);
    if let Some(last) = c.last_follow_s {
        assert!(
            last <= c.at_s + 0.05 + 1e-6,
            "followed at {last} s, cut at {} s",
            c.at_s
        );
    }
    assert!(c.first_hold_s.is_some(), "the slave held: {c:?}");
    assert!(r.link.cut > 1000, "the cut dropped {} commands", r.link.cut);
    // (0.84 mm measured: the hold begins with the arm moving at the
    // circle's speed; following, it would travel centimetres.)
    assert!(
        r.hold_drift_max_m <= 2e-3,
        "hold drift {} m",
        r.hold_drift_max_m
    );
}

/// `--robot` names a robot only the Franka driver talks to: given with
/// another driver the remote refuses to start and says why, instead of
/// running the simulator while the user believes the robot is driven.
#[test]
fn a_robot_address_without_the_franka_driver_is_refused() {
    let out = std::process::Command::new(teleop_tests::process::bin("remote-site"))
        .current_dir(teleop_tests::repo())
        .args(["run", "--driver", "sim", "--robot", "127.0.0.1:1337"])
        .args(["--duration", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("--robot 127.0.0.1:1337") && err.contains("`--driver franka`"),
        "{err}"
    );
}
