//! Attacks from a peer on the link, the sites as separate processes on
//! loopback without access control (`--insecure` on loopback needs no
//! flag): what a forger with the live session can no longer do. Each attack
//! is refused and counted, and the slave stays within a millimetre of where
//! the operator holds it. (With mutual TLS and access control none of these
//! messages would reach the sites at all: `tests/security.rs`.)

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use teleop_link::messages::{GainRequest, MasterCommand};
use teleop_link::transport;
use teleop_link::wire::{decode_info, decode_master, encode_master, MASTER_LEN};
use teleop_tests::ros2_peer::session;
use teleop_tests::{args, loopback_endpoint, SiteProcess};
use zenoh::Wait;

/// A scenario file of a hand resting on the handle for `seconds`.
fn rest_scenario(tag: &str, seconds: f64) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("rest-{tag}-{}.toml", std::process::id()));
    std::fs::write(
        &p,
        format!(
            "name = \"rest\"\nduration = {seconds}\nseed = 1\nintent = [{{ t = 0.0, offset = [0.0, 0.0, 0.0] }}]\n"
        ),
    )
    .unwrap();
    p
}

/// A command as the attacker heard it: when, and its bytes.
type Heard = (Instant, [u8; MASTER_LEN]);

/// Every command the operator sends, as the attacker hears it, and what
/// the attacker forged itself (a session hears its own puts, and a
/// forger's session may be routed to the capturing one).
#[derive(Default)]
struct Hearing {
    live: Vec<Heard>,
    forged: std::collections::HashSet<[u8; MASTER_LEN]>,
    /// The fastest delivery seen: min(arrival − send time), our clock
    /// since `epoch` against the operator's.
    offset: f64,
}

#[derive(Clone)]
struct Capture {
    heard: Arc<Mutex<Hearing>>,
    epoch: Instant,
}

impl Capture {
    fn start(s: &zenoh::Session, prefix: &str) -> (Self, zenoh::pubsub::Subscriber<()>) {
        let c = Self {
            heard: Arc::new(Mutex::new(Hearing {
                offset: f64::INFINITY,
                ..Default::default()
            })),
            epoch: Instant::now(),
        };
        let (log, epoch) = (c.heard.clone(), c.epoch);
        let sub = s
            .declare_subscriber(format!("{prefix}/master"))
            .callback(move |sample| {
                let b = sample.payload().to_bytes();
                let Ok(bytes) = <[u8; MASTER_LEN]>::try_from(&b[..]) else {
                    return;
                };
                let Ok(cmd) = decode_master(&bytes) else {
                    return;
                };
                let at = Instant::now();
                let mut g = log.lock().unwrap();
                if g.forged.contains(&bytes) {
                    return;
                }
                g.offset = g.offset.min((at - epoch).as_secs_f64() - cmd.time);
                g.live.push((at, bytes));
            })
            .wait()
            .unwrap();
        (c, sub)
    }

    fn latest(&self) -> Option<MasterCommand> {
        let g = self.heard.lock().unwrap();
        g.live.last().and_then(|(_, b)| decode_master(b).ok())
    }

    /// The newest live command heard, brought to the present: its send
    /// time the operator's clock now (by the fastest delivery seen) and
    /// its number where the operator's count is now (at the rate heard).
    /// On a loaded machine what this session hears lags the remote by
    /// tens to hundreds of milliseconds; a command numbered from the
    /// newest one heard would fall behind the remote's and be refused as
    /// out of order before any check the attack is about.
    fn present(&self) -> MasterCommand {
        let g = self.heard.lock().unwrap();
        let decode = |h: &Heard| decode_master(&h.1).unwrap();
        let (first, last) = (decode(&g.live[0]), decode(g.live.last().unwrap()));
        let now = self.epoch.elapsed().as_secs_f64() - g.offset;
        let rate = if last.time > first.time {
            (last.seq - first.seq) as f64 / (last.time - first.time)
        } else {
            1000.0
        };
        MasterCommand {
            seq: last.seq + (rate * (now - last.time)).max(0.0).round() as u64,
            time: now.max(last.time),
            ..last
        }
    }

    /// Sends `cmd`, kept out of what this capture counts as live.
    fn forge(&self, tx: &zenoh::pubsub::Publisher<'_>, cmd: &MasterCommand) {
        let mut b = [0u8; MASTER_LEN];
        encode_master(cmd, &mut b);
        self.heard.lock().unwrap().forged.insert(b);
        tx.put(b.to_vec()).wait().unwrap();
    }

    /// Waits (up to `secs`) for an engaged command: the slave follows.
    fn engaged(&self, secs: f64) -> MasterCommand {
        let t0 = Instant::now();
        loop {
            if let Some(c) = self.latest().filter(|c| c.engaged) {
                return c;
            }
            assert!(
                t0.elapsed().as_secs_f64() < secs,
                "no engaged command within {secs} s"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// The review's A3–A5, B and H against a slave held at rest by a live
/// operator: a gain request without damping, an epoch that would lock
/// adaptation out, six 4 cm steps stamped 19 ms further ahead each, five
/// copies walking the clock estimate down, and after the operator has
/// stopped, a replay of its captured commands. Each is refused and counted
/// by its reason; the slave never leaves its place by more than a millimetre.
#[test]
fn forged_gains_steps_clock_walks_and_replays_move_nothing() {
    let _serial = teleop_tests::serial();
    let (remote_ep, operator_ep) = (loopback_endpoint(), loopback_endpoint());
    let prefix = format!("teleop/attacks-{}", std::process::id());
    let scenario = rest_scenario("attacks", 8.0);
    let remote = SiteProcess::remote(
        &remote_ep,
        &prefix,
        &["--duration", "14", "--rerun", "off"],
        "attacks",
    );
    let attacker = session(&[&remote_ep, &operator_ep], &[]); // an attacker on the path
    let info = transport::fetch(
        &attacker,
        &format!("{prefix}/info"),
        Duration::from_secs(10),
        decode_info,
    )
    .expect("the remote's info");
    let operator = SiteProcess::operator(
        &remote_ep,
        &operator_ep,
        &prefix,
        &["--scenario", scenario.to_str().unwrap(), "--rerun", "off"],
        "attacks",
    );
    let (capture, _sub) = Capture::start(&attacker, &prefix);
    let tx = attacker
        .declare_publisher(format!("{prefix}/master"))
        .wait()
        .unwrap();
    let live = capture.engaged(15.0);
    std::thread::sleep(Duration::from_millis(500));
    // Each forgery numbered a little ahead of where the live stream is now
    // (the remote takes a step of up to 100 numbers, plus its rate).
    let ahead = |k: u64| {
        let c = capture.present();
        MasterCommand {
            seq: c.seq + k,
            ..c
        }
    };
    // A5: K = K₀ with no damping (then an epoch that would lock requests out).
    let k0 = info.stiffness;
    capture.forge(
        &tx,
        &MasterCommand {
            gains: Some(GainRequest {
                epoch: 1,
                stiffness: k0,
                damping: nalgebra::Vector6::zeros(),
            }),
            ..ahead(40)
        },
    );
    std::thread::sleep(Duration::from_millis(300));
    capture.forge(
        &tx,
        &MasterCommand {
            gains: Some(GainRequest {
                epoch: u32::MAX,
                stiffness: k0,
                damping: info.damping,
            }),
            ..ahead(40)
        },
    );
    std::thread::sleep(Duration::from_millis(300));
    // A3: six 4 cm steps 1 ms apart, each stamped 19 ms further ahead.
    let base = ahead(40);
    for i in 1..=6u64 {
        let mut c = MasterCommand {
            seq: base.seq + i,
            time: base.time + 0.019 * i as f64,
            ..base
        };
        c.pose.translation.vector.y += 0.04 * i as f64;
        capture.forge(&tx, &c);
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(300));
    // A4: five copies 1 ms apart, each stamped 15 ms further ahead.
    let base = ahead(40);
    for i in 1..=5u64 {
        capture.forge(
            &tx,
            &MasterCommand {
                seq: base.seq + i,
                time: base.time + 0.015 * i as f64,
                ..base
            },
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let op = operator.finish_operator();
    // B: 0.8 s after the operator's last command, its own commands from
    // the start of the hold replayed byte for byte at 1 kHz.
    std::thread::sleep(Duration::from_millis(800));
    let replay: Vec<[u8; MASTER_LEN]> = {
        let g = capture.heard.lock().unwrap();
        g.live
            .iter()
            .filter(|(_, b)| decode_master(b).is_ok_and(|c| c.seq >= live.seq))
            .take(1500)
            .map(|(_, b)| *b)
            .collect()
    };
    for b in &replay {
        tx.put(b.to_vec()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    let r = remote.finish_remote();
    let _ = std::fs::remove_file(&scenario);
    let (faults, rejected) = (&r.faults, &r.rejected);
    println!(
        "remote: faults {faults:?}\nrejected {rejected:?}\ndisplacement {} m, holding {} ticks; operator linked {}; {} replayed",
        r.displacement_max_m, r.holding_ticks, op.linked_ticks, replay.len()
    );
    let refused = &faults.gains_refused;
    assert_eq!(refused.underdamped, 1, "{refused:?}");
    assert_eq!(refused.epoch_jump, 1, "{refused:?}");
    // A3: the first within the future bound, stopped by the step bound; the
    // rest refused by the filter. A4: four of five refused.
    assert!(faults.reference_jump >= 1, "{faults:?}");
    assert!(rejected.future >= 5 + 4, "{rejected:?}");
    // B: the replay is older than the session's last command.
    // (What the attacker hears is lossy on a loaded machine: the operator
    // drops what a slow peer cannot take. 300 heard commands replayed are
    // 0.3 s of the operator's stream.)
    assert!(replay.len() >= 300, "{} captured", replay.len());
    assert!(
        rejected.out_of_order + rejected.duplicate >= replay.len() as u64,
        "{rejected:?}"
    );
    // The walk-down made the real stream stale for 1.9 s before; only this
    // machine's stalls may leave a few stale commands now.
    assert!(rejected.stale < 300, "{rejected:?}");
    let moved = r.displacement_max_m;
    assert!(moved < 1e-3, "the slave moved {moved} m");
    assert_eq!(faults.joint_too_fast, 0, "{faults:?}");
}

/// The review's D3, D5, D6 and D8 end to end: a haptic device's driver over
/// ROS 2 (rmw_zenoh's format) whose dead-man stops repeating while the
/// handle moves, one 6 cm glitch, a second publisher 3 cm away, an hour of
/// stamp lag. None of it moves the slave; at the end the real driver moves
/// the handle 1 mm and the slave follows that (×s), and no further.
#[test]
fn a_devices_silent_dead_man_glitch_and_intruder_move_nothing() {
    use teleop_tests::ros2_peer::{now_s, DeviceDriver};
    let _serial = teleop_tests::serial();
    let (remote_ep, operator_ep) = (loopback_endpoint(), loopback_endpoint());
    let prefix = format!("teleop/device-attacks-{}", std::process::id());
    let remote = SiteProcess::remote(&remote_ep, &prefix, &["--duration", "13"], "device-attacks");
    let operator = SiteProcess::operator(
        &remote_ep,
        &operator_ep,
        &prefix,
        &["--driver", "haptic-ros2", "--duration", "11"],
        "device-attacks",
    );
    let s = session(&[&operator_ep], &[]);
    let (mut driver, mut intruder) = (DeviceDriver::new(&s, 1), DeviceDriver::new(&s, 9));
    let t0 = Instant::now();
    let mut last_enable = -1.0;
    let mut glitched = false;
    loop {
        let t = t0.elapsed().as_secs_f64();
        if t > 9.5 {
            break;
        }
        // Where the driver's handle is (m, device frame), and whether its
        // dead-man repeats `true`.
        // (A dead-man that stops repeating lets go `enable_timeout`, 0.2 s,
        // after its last `true`: the handle starts moving 0.3 s after it.)
        let (x, enabled) = match t {
            t if t < 3.0 => (0.0, true),
            t if t < 3.3 => (0.0, false),
            t if t < 4.0 => (0.02 * (t - 3.3) / 0.7, false), // released while it moves
            t if t < 8.5 => (0.02, true),
            t => (0.02 + 0.001 * ((t - 8.5) / 0.5).min(1.0), true),
        };
        if enabled && t - last_enable >= 0.02 {
            driver.enable(true);
            last_enable = t;
        }
        let stamp = if (6.5..7.0).contains(&t) {
            now_s() - 3600.0
        } else {
            now_s()
        };
        if t > 5.0 && !glitched {
            // One sample 6 cm off, then back.
            driver.handle([x + 0.06, 0.0, 0.0], stamp, "device_base");
            glitched = true;
        } else {
            driver.handle([x, 0.0, 0.0], stamp, "device_base");
        }
        if (5.5..6.5).contains(&t) {
            intruder.handle([0.05, 0.0, 0.0], now_s(), "device_base");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let op = operator.finish_operator();
    let r = remote.finish_remote();
    let dev = op.device.as_ref().expect("the device's report");
    println!(
        "device {dev:?}\nremote displacement {} final {:?}",
        r.displacement_max_m, r.final_tool_position
    );
    assert!(dev.counts.jumps >= 1, "{dev:?}");
    assert!(dev.counts.other_publisher > 100, "{dev:?}");
    assert!(dev.counts.clock_offset > 100, "{dev:?}");
    assert!(dev.ticks.released_ticks > 500, "{dev:?}");
    // The slave followed the driver's last millimetre (× the map's scale)
    // and nothing else: its largest excursion is where it ended.
    let s_map = op.position_scale;
    let moved = r.displacement_max_m;
    assert!(
        (moved - 0.001 * s_map).abs() < 0.3 * 0.001 * s_map + 1e-3,
        "the slave moved {moved} m at most; the driver asked for {} m",
        0.001 * s_map
    );
}

/// The review's N10: a NaN Twist and a 1 000 m/s one on `cmd_vel` ended the
/// operator (the simulated master diverged). They are refused and counted,
/// the run goes on to its summary, and the slave never hurries.
#[test]
fn non_finite_and_absurd_twists_are_refused_not_fatal() {
    use teleop_tests::ros2_peer::TwistStream;
    let _serial = teleop_tests::serial();
    let (remote_ep, operator_ep) = (loopback_endpoint(), loopback_endpoint());
    let prefix = format!("teleop/twist-attacks-{}", std::process::id());
    let remote = SiteProcess::remote(&remote_ep, &prefix, &["--duration", "9"], "twist-attacks");
    let operator = SiteProcess::operator(
        &remote_ep,
        &operator_ep,
        &prefix,
        &["--hand", "ros2-twist", "--duration", "7"],
        "twist-attacks",
    );
    let s = session(&[&operator_ep], &[]);
    let mut twist = TwistStream::new(&s);
    std::thread::sleep(Duration::from_millis(3000));
    for v in [
        [f64::NAN, 0.0, 0.0],
        [1000.0, 0.0, 0.0],
        [0.0, f64::INFINITY, 0.0],
    ] {
        for _ in 0..20 {
            twist.send(v);
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    for _ in 0..50 {
        twist.send([0.05, 0.0, 0.0]);
        std::thread::sleep(Duration::from_millis(20));
    }
    let op = operator.finish_operator();
    let r = remote.finish_remote();
    println!(
        "twists refused {:?}, remote tool speed {} m/s",
        op.twists_refused, r.tool_speed_max
    );
    assert!(op.twists_refused >= Some(60), "{:?}", op.twists_refused);
    assert!(r.tool_speed_max < 0.3);
    assert_eq!(r.faults.joint_too_fast, 0);
}

/// The review's N11: two remotes on one prefix, the operator connected to
/// both. Either the operator refuses to start, naming them, or (the second
/// joined after its start) reports the second; at most one slave moves,
/// and the other refuses every command addressed to its twin.
#[test]
fn a_second_remote_on_the_prefix_is_refused_and_never_driven() {
    let _serial = teleop_tests::serial();
    let (a_ep, b_ep) = (loopback_endpoint(), loopback_endpoint());
    let prefix = format!("teleop/two-remotes-{}", std::process::id());
    let remote = |ep: &str, tag: &str| SiteProcess::remote(ep, &prefix, &["--duration", "10"], tag);
    let (a, b) = (remote(&a_ep, "twin-a"), remote(&b_ep, "twin-b"));
    let operator = SiteProcess::start(
        "operator-site",
        &args(&[
            "run",
            "--connect",
            &a_ep,
            "--connect",
            &b_ep,
            "--prefix",
            &prefix,
            "--scenario",
            "config/scenarios/circle.toml",
            "--duration",
            "6",
        ]),
        "twins",
    );
    let (status, err) = operator.exit();
    let (ra, rb) = (a.finish_remote(), b.finish_remote());
    let moved = |r: &teleop_tests::RemoteSummary| r.displacement_max_m;
    println!(
        "operator {status}; displacement {} / {} m; commands for the other {} / {}",
        moved(&ra),
        moved(&rb),
        ra.other_remote_commands,
        rb.other_remote_commands
    );
    let refused_at_start = !status.success() && err.contains("remote sites are on prefix");
    if !refused_at_start {
        assert!(status.success(), "{err}");
    }
    // Never both: at most one slave travelled the circle.
    let (ma, mb) = (moved(&ra), moved(&rb));
    assert!(ma.min(mb) < 1e-3, "both slaves moved: {ma} and {mb} m");
    if !refused_at_start {
        let other = ra.other_remote_commands + rb.other_remote_commands;
        assert!(other > 1000, "{other} commands refused as another remote's");
    }
}

/// What a link without authentication allows, as a test (the review's N7,
/// docs/TWO_MACHINES.md "What an unauthenticated link allows"): a forger
/// that hears the live commands sends plausible ones of its own (the live
/// session, sequence numbers ahead of the operator's, the current time,
/// small steps) and the slave follows them, within the `[safety]` limits.
/// Only mutual TLS with access control stops this (tests/security.rs).
#[test]
fn without_authentication_a_plausible_forgery_moves_the_slave() {
    let _serial = teleop_tests::serial();
    let (remote_ep, operator_ep) = (loopback_endpoint(), loopback_endpoint());
    let prefix = format!("teleop/plausible-{}", std::process::id());
    let scenario = rest_scenario("plausible", 5.0);
    let remote = SiteProcess::remote(&remote_ep, &prefix, &["--duration", "8"], "plausible");
    // An attacker on the path, its sessions open (and hearing) before the
    // operator starts: on a loaded machine, sessions opened after it had
    // heard nothing of its 5 s. They link to the operator when it listens.
    let attacker = session(&[&remote_ep, &operator_ep], &[]);
    let (capture, _sub) = Capture::start(&attacker, &prefix);
    // The forgeries go out from a session of their own, as the other
    // attacks' from the capturing one: either way the capture leaves them out.
    let forger = session(&[&remote_ep, &operator_ep], &[]);
    remote.wait_running();
    let operator = SiteProcess::operator(
        &remote_ep,
        &operator_ep,
        &prefix,
        &["--scenario", scenario.to_str().unwrap()],
        "plausible",
    );
    operator.wait_running();
    // Linked to both sites before it forges (a forgery sent before its
    // link to the remote is up reaches nobody).
    let linked = Instant::now();
    for s in [&attacker, &forger] {
        while s.info().peers_zid().wait().count() < 2 {
            assert!(
                linked.elapsed() < Duration::from_secs(20),
                "the attacker never linked to both sites"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    let tx = forger
        .declare_publisher(format!("{prefix}/master"))
        .wait()
        .unwrap();
    capture.engaged(15.0);
    std::thread::sleep(Duration::from_millis(500));
    let t0 = Instant::now();
    let (mut forged_seq, mut forged_time) = (0, f64::NEG_INFINITY);
    for _ in 1..=800u64 {
        let dt = t0.elapsed().as_secs_f64();
        // 50 ahead of where the live stream is now, sent now: numbered from
        // the newest command heard, a forger whose hearing lags (a loaded
        // machine: all 800 refused as out of order in 2 of 3 full runs)
        // falls behind the stream it means to overtake.
        let now_live = capture.present();
        forged_seq = (forged_seq + 1).max(now_live.seq + 50);
        forged_time = (forged_time + 1e-6).max(now_live.time);
        let mut c = MasterCommand {
            seq: forged_seq,
            time: forged_time,
            ..now_live
        };
        c.pose.translation.vector.y += 0.15 * dt;
        c.twist.linear.y = 0.15;
        capture.forge(&tx, &c);
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = operator.finish_operator();
    let r = remote.finish_remote();
    let _ = std::fs::remove_file(&scenario);
    let moved = r.displacement_max_m;
    let heard = capture.heard.lock().unwrap().live.len();
    println!("a plausible forgery moved the slave {moved} m ({heard} live commands heard)");
    assert!(
        moved > 0.03,
        "the forgery moved the slave only {moved} m; faults {:?}, rejected {:?}",
        r.faults,
        r.rejected
    );
}
