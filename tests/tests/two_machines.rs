//! What two machines do to the link, with both sites as processes over real
//! Zenoh sessions on loopback: clocks that differ and drift, a lasting
//! latency step on the wire, one-way cuts, forged messages with the live
//! session identities, a remote killed and restarted, and the refusal to
//! run exposed without mutual TLS.
//!
//! The assertions are on what the code controls (counts, states, command
//! ages on the sender's clock), not on wall-clock reaction times, which this
//! VM's 75–180 ms stalls would decide.

use std::time::Duration;

use teleop_tests::{args, SiteProcess};

/// A fresh loopback endpoint and key prefix.
fn link(tag: &str) -> (u16, String, String) {
    let port = teleop_link::transport::free_port().unwrap();
    (
        port,
        format!("tcp/127.0.0.1:{port}"),
        format!("teleop/two-{tag}-{}", std::process::id()),
    )
}

fn remote(endpoint: &str, prefix: &str, duration: f64, extra: &[&str], tag: &str) -> SiteProcess {
    let mut a = args(&["run", "--listen", endpoint, "--prefix", prefix]);
    a.extend(args(&["--duration", &duration.to_string()]));
    a.extend(args(extra));
    SiteProcess::start("remote-site", &a, tag)
}

fn operator(
    endpoint: &str,
    prefix: &str,
    scenario: &str,
    duration: f64,
    extra: &[&str],
    tag: &str,
) -> SiteProcess {
    let mut a = args(&["run", "--connect", endpoint, "--prefix", prefix]);
    a.extend(args(&[
        "--scenario",
        scenario,
        "--duration",
        &duration.to_string(),
    ]));
    a.extend(args(extra));
    SiteProcess::start("operator-site", &a, tag)
}

/// The interval rows a site wrote with `--stats`.
fn rows(path: &std::path::Path) -> Vec<teleop_site::interval_stats::IntervalRow> {
    let r = teleop_site::interval_stats::read_rows(path).unwrap();
    let _ = std::fs::remove_file(path);
    r
}

#[test]
fn five_thousand_ppm_of_drift_for_thirty_seconds_keeps_both_streams_alive() {
    // 30 s at 5 000 ppm moves the offset 150 ms: the only-falling estimate
    // made one direction stale for good after 10 s (50 ms / 5 000 ppm).
    let _s = teleop_tests::serial();
    let (_, e, p) = link("drift");
    let tmp = std::env::temp_dir();
    let (rstats, ostats) = (
        tmp.join(format!("drift-r-{}.jsonl", std::process::id())),
        tmp.join(format!("drift-o-{}.jsonl", std::process::id())),
    );
    let r = remote(
        &e,
        &p,
        32.0,
        &[
            "--clock-offset-ms",
            "250000",
            "--clock-drift-ppm",
            "5000",
            "--stats",
            rstats.to_str().unwrap(),
            "--stats-every",
            "5",
        ],
        "drift",
    );
    let o = operator(
        &e,
        &p,
        "config/scenarios/circle.toml",
        30.0,
        &["--stats", ostats.to_str().unwrap(), "--stats-every", "5"],
        "drift",
    );
    let (o, r) = (o.finish_operator(), r.finish_remote());
    println!("operator {:?}\nremote {:?}", o.link, r.link);
    // In each site's last whole intervals (from 20 s on, past 100 ms of
    // offset growth) the filter refused nothing and let all but a stall's
    // worth through as fresh. (The only-falling offset estimate made every
    // message stale from 10 s on.) Those are what the filter controls and
    // are asserted tightly. The number of messages is the machine's as much
    // as the code's: a sender catching up after a stall sends a burst its
    // bounded queue may partly drop (29 ms stalls and 120 late ticks in one
    // interval were measured here), so it is held to 90 % of the ticks.
    let (rrows, orows) = (rows(&rstats), rows(&ostats));
    let stall = |rows: &[teleop_site::interval_stats::IntervalRow], t: f64| {
        rows.iter()
            .filter(|r| (r.t_s - t).abs() < 5.0)
            .map(|r| r.worst_lateness_ms)
            .fold(0.0, f64::max)
    };
    for (site, rows, other) in [("remote", &rrows, &orows), ("operator", &orows, &rrows)] {
        let last: Vec<_> = rows
            .iter()
            .filter(|r| r.t_s > 20.0 && r.ticks > 4000)
            .collect();
        assert!(!last.is_empty(), "{site}: intervals {rows:?}");
        for row in last {
            let stalled = stall(rows, row.t_s).max(stall(other, row.t_s)).ceil();
            println!(
                "{site} at {:.0} s: accepted {} of {} ticks, stale or reordered {}, refused {} (worst stall {stalled} ms)",
                row.t_s, row.accepted, row.ticks, row.reordered, row.refused
            );
            assert_eq!(row.refused, 0, "{site}: {row:?}");
            assert!(row.reordered as f64 <= 2.0 * stalled, "{site}: {row:?}");
            assert!(
                row.accepted as f64 >= 0.9 * row.ticks as f64,
                "{site}: {row:?}"
            );
        }
    }
    // Each site estimated the drift, in opposite signs.
    let dr = r.link.clock.drift_ppm.expect("the remote's drift estimate");
    let dop = o
        .link
        .clock
        .drift_ppm
        .expect("the operator's drift estimate");
    assert!((dr - 5000.0).abs() < 250.0, "remote sees {dr:?} ppm");
    assert!((dop + 5000.0).abs() < 250.0, "operator sees {dop:?} ppm");
    // The operator's four-timestamp offset and the remote's windowed minimum
    // are two estimates of one quantity (plus the fastest one-way delay).
    let theta = o.clock_sync.remote_offset_ms.expect("θ");
    let window = r
        .link
        .clock
        .offset_ms
        .expect("the remote's offset estimate");
    assert!(
        (theta - window).abs() < 20.0,
        "θ {theta:?} ms against the remote's estimate {window:?} ms"
    );
    assert!(
        theta > 250_000.0,
        "the injected 250 s offset shows: {theta:?}"
    );
    assert!(
        teleop_tests::hand_tracking(&o) < teleop_tests::HAND_TRACKING_BOUND,
        "tracking {} at s = {}",
        o.tracking_rms_m,
        o.position_scale
    );
    assert_eq!(o.link.counts.future, 0);
    assert_eq!(r.link.counts.future, 0);
}

#[test]
fn a_lasting_latency_step_on_the_wire_is_followed_and_the_slave_re_engages() {
    // 60 ms more from the operator to the remote, from 3 s on, for good.
    let _s = teleop_tests::serial();
    let (port, e, p) = link("step");
    let proxy = teleop_tests::LatencyStepProxy::start(
        port,
        Duration::from_secs(3),
        Duration::from_millis(60),
    );
    let r = remote(&e, &p, 11.0, &[], "step");
    std::thread::sleep(Duration::from_millis(300));
    let via = format!("tcp/127.0.0.1:{}", proxy.port);
    let o = operator(&via, &p, "config/scenarios/circle.toml", 9.5, &[], "step");
    let (o, r) = (o.finish_operator(), r.finish_remote());
    println!("operator {o:?}\nremote {r:?}");
    let c = &r.link.counts;
    // Stale while the offset window still remembered the fast path (≈ 2 s),
    // then accepted again: a filter that never lets its offset rise would
    // refuse every command after the step.
    let stale = c.stale;
    assert!(stale > 1000 && stale < 3000, "stale {stale}");
    assert!(c.accepted > 5000, "accepted {}", c.accepted);
    // The slave held while the commands were stale, then re-engaged: its
    // hold made it refuse a target that had moved on (`engage_too_far`),
    // the operator re-indexed, and it followed the circle again.
    assert!(r.faults.engage_too_far >= 1, "{:?}", r.faults);
    let following = r.run.ticks - r.holding_ticks;
    assert!(following > 6000, "followed {following} ticks");
    assert!(r.tool_speed_max < 0.35, "no jump: {}", r.tool_speed_max);
    assert!(
        teleop_tests::hand_tracking(&o) < teleop_tests::HAND_TRACKING_BOUND,
        "tracking {} at s = {}",
        o.tracking_rms_m,
        o.position_scale
    );
    assert!(r.followed_command_age_max_s <= 0.05 + 1e-9);
}

/// The wall scenario with a cut at 2.5 s (in contact) at `site`.
fn cut_run(site: &str) -> (teleop_tests::OperatorSummary, teleop_tests::RemoteSummary) {
    let (_, e, p) = link(&format!("cut-{site}"));
    let cut = ["--cut-after", "2.5"];
    let r = remote(
        &e,
        &p,
        8.0,
        &[
            &["--scenario", "config/scenarios/wall.toml"][..],
            if site == "remote" { &cut[..] } else { &[] },
        ]
        .concat(),
        &format!("cut-{site}"),
    );
    let o = operator(
        &e,
        &p,
        "config/scenarios/wall.toml",
        6.5,
        if site == "operator" { &cut[..] } else { &[] },
        &format!("cut-{site}"),
    );
    let (o, r) = (o.finish_operator(), r.finish_remote());
    println!("operator {o:?}\nremote {r:?}");
    (o, r)
}

#[test]
fn a_remote_that_stops_hearing_the_operator_holds_and_pushes_no_harder() {
    let _s = teleop_tests::serial();
    let (_, r) = cut_run("remote");
    let c = r.cut.as_ref().expect("the cut's report");
    assert!(c.contact_at_cut_n > 1.0, "in contact at the cut: {c:?}");
    // No tick after the cut followed a command older than T_w: the last
    // following tick came at most T_w after the cut (the last command heard
    // arrived before it), and every later tick held.
    let at = c.at_s;
    if let Some(last) = c.last_follow_s {
        assert!(
            last <= at + 0.05 + 1e-6,
            "followed at {last} s, cut at {at} s"
        );
    }
    assert!(c.first_hold_s.is_some(), "the slave held: {c:?}");
    assert!(r.followed_command_age_max_s <= 0.05 + 1e-9);
    // The hold does not push into the wall: the contact force stays at most
    // what it was at the cut.
    assert!(
        c.contact_max_after_n <= c.contact_at_cut_n + 0.5,
        "contact {c:?}"
    );
    assert!(r.hold_contact_rise_max_n <= 0.5);
    assert!(r.link.cut > 3000, "the cut dropped the commands");
}

#[test]
fn an_operator_that_stops_hearing_the_slave_disengages_it() {
    // Only the remote → operator direction is lost (the review's H2): the
    // operator must not keep the slave following a handle that feels nothing.
    let _s = teleop_tests::serial();
    let (o, r) = cut_run("operator");
    let c = o.cut.as_ref().expect("the cut's report");
    let at = c.at_s;
    // The last command that engaged the slave left at most T_w after the
    // cut, on the operator's own clock; none did after.
    let last = c.last_follow_s.expect("a command engaged before the cut");
    assert!(
        last <= at + 0.05 + 1e-6,
        "engaged at {last} s, cut at {at} s"
    );
    assert!(o.engaged_state_age_max_s <= 0.05 + 1e-9);
    // The remote heard the disengaging commands and held until the end,
    // pushing no harder than when the hold began.
    assert!(r.holding_ticks > 3500, "held {}", r.holding_ticks);
    assert!(
        r.hold_contact_rise_max_n <= 0.5,
        "{}",
        r.hold_contact_rise_max_n
    );
    assert!(o.link.cut > 3000);
}

/// The newest message seen on `key`, decoded.
struct Sniffer<T> {
    latest: std::sync::Arc<std::sync::Mutex<Option<T>>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

fn sniff<T: Send + 'static>(
    session: &zenoh::Session,
    key: String,
    decode: fn(&[u8]) -> Result<T, teleop_link::wire::Reject>,
) -> Sniffer<T> {
    use zenoh::Wait;
    let latest = std::sync::Arc::new(std::sync::Mutex::new(None));
    let l = latest.clone();
    let sub = session
        .declare_subscriber(key)
        .callback(move |s| {
            if let Ok(m) = decode(&s.payload().to_bytes()) {
                *l.lock().unwrap() = Some(m);
            }
        })
        .wait()
        .unwrap();
    Sniffer { latest, _sub: sub }
}

#[test]
fn forged_messages_with_the_live_session_ids_are_refused_and_counted() {
    use teleop_link::wire::*;
    use zenoh::Wait;
    let _s = teleop_tests::serial();
    let (_, e, p) = link("forge");
    let op_port = teleop_link::transport::free_port().unwrap();
    let op_listen = format!("tcp/127.0.0.1:{op_port}");
    let r = remote(&e, &p, 9.0, &[], "forge");
    let o = operator(
        &e,
        &p,
        "config/scenarios/circle.toml",
        7.5,
        &["--listen", &op_listen],
        "forge",
    );
    // The attacker reaches both sites (no access control: the default on
    // loopback) and reads both streams to copy their session ids.
    // Two sessions: one reads, one forges (a session hears its own puts).
    let attacker = || {
        teleop_link::transport::open(&teleop_link::transport::SessionSettings {
            connect: vec![e.clone(), op_listen.clone()],
            ..Default::default()
        })
        .unwrap()
    };
    let (reader, session) = (attacker(), attacker());
    let masters = sniff(&reader, format!("{p}/master"), decode_master);
    let slaves = sniff(&reader, format!("{p}/slave"), decode_slave);
    let block = zenoh::qos::CongestionControl::Block;
    let to_remote = session
        .declare_publisher(format!("{p}/master"))
        .congestion_control(block)
        .wait()
        .unwrap();
    let to_operator = session
        .declare_publisher(format!("{p}/slave"))
        .congestion_control(block)
        .wait()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    let n = 100;
    for k in 0..3 * n {
        let m = masters
            .latest
            .lock()
            .unwrap()
            .expect("the operator's stream");
        let s = slaves.latest.lock().unwrap().expect("the remote's stream");
        // Far future, 30 sequence numbers ahead (within the jump allowance,
        // and ahead of the real stream when it lands: the copy is a few ms
        // old); a sequence jump with a current time; far past, 30 ahead.
        let (dseq, time) = match k % 3 {
            0 => (30, 1e9),
            1 => (1_000_000, 0.0),
            _ => (30, -1e9),
        };
        let mut mb = [0u8; MASTER_LEN];
        encode_master(
            &teleop_link::messages::MasterCommand {
                seq: m.seq + dseq,
                time: if k % 3 == 1 { m.time } else { time },
                pose: nalgebra::IsometryMatrix3::translation(0.45, 0.2, 0.35),
                ..m
            },
            &mut mb,
        );
        to_remote.put(mb.to_vec()).wait().unwrap();
        let mut sb = [0u8; SLAVE_LEN];
        encode_slave(
            &teleop_link::messages::SlaveState {
                seq: s.seq + dseq,
                time: if k % 3 == 1 { s.time } else { time },
                wrench: teleop_core::Wrench::new(
                    nalgebra::Vector3::new(80.0, 0.0, 0.0),
                    nalgebra::Vector3::zeros(),
                ),
                ..s
            },
            &mut sb,
        );
        to_operator.put(sb.to_vec()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(3));
    }
    let (o, r) = (o.finish_operator(), r.finish_remote());
    println!("operator {:?}\nremote {:?}", o.link, r.link);
    for (site, c) in [("remote", &r.link.counts), ("operator", &o.link.counts)] {
        assert_eq!(c.future, n, "{site}: far-future forgeries {c:?}");
        assert_eq!(c.seq_jump, n, "{site}: sequence jumps {c:?}");
        assert!(c.stale >= n, "{site}: far-past forgeries {c:?}");
        assert_eq!(c.other_sender, 0, "{site}: the live session ids were used");
        assert!(c.accepted > 6000, "{site}: the real stream went on {c:?}");
    }
    assert!(
        teleop_tests::hand_tracking(&o) < teleop_tests::HAND_TRACKING_BOUND,
        "tracking {} at s = {}",
        o.tracking_rms_m,
        o.position_scale
    );
    // An 80 N forged wrench was never felt.
    assert!(o.felt_peak_n < 20.0, "felt {}", o.felt_peak_n);
    assert_eq!(r.faults.target_too_far, 0);
}

#[test]
fn a_remote_killed_and_restarted_mid_run_does_not_move_the_slave() {
    let _s = teleop_tests::serial();
    let (_, e, p) = link("restart");
    // Three quarters of a circle, then the hand holds still: the old
    // target is centimetres from the restarted slave's home.
    let sc = std::env::temp_dir().join(format!("restart-{}.toml", std::process::id()));
    std::fs::write(
        &sc,
        "name = \"restart\"\nduration = 11.0\nseed = 1\n\
         circle = { radius = 0.03, period = 3.0, start = 0.5, end = 2.75 }\n",
    )
    .unwrap();
    let mut first = remote(&e, &p, 30.0, &[], "restart-1");
    std::thread::sleep(Duration::from_millis(300));
    let o = operator(&e, &p, sc.to_str().unwrap(), 11.0, &[], "restart");
    std::thread::sleep(Duration::from_millis(4000));
    first.kill();
    std::thread::sleep(Duration::from_millis(300));
    let second = remote(&e, &p, 5.5, &[], "restart-2");
    let (r, o) = (second.finish_remote(), o.finish_operator());
    let _ = std::fs::remove_file(&sc);
    println!("operator {o:?}\nrestarted remote {r:?}");
    assert_eq!(o.remote_restarts, 1, "the operator noticed the new session");
    assert_eq!(o.remote_session, Some(r.session), "and follows it");
    assert!(o.coupling_refused.is_none(), "eq. 3.15 re-checked and held");
    // The restarted slave did not move toward the old target in its first second.
    let moved = r.start_displacement_max_m;
    assert!(moved < 5e-3, "moved {moved} m in the first second");
    // It followed the operator again (re-indexed), and never jumped.
    let following = r.run.ticks - r.holding_ticks;
    assert!(following > 3000, "followed {following} ticks");
    assert!(r.tool_speed_max < 0.05, "speed {}", r.tool_speed_max);
}

#[test]
fn an_exposed_listener_without_mutual_tls_is_refused_unless_insecure() {
    let _s = teleop_tests::serial();
    let port = teleop_link::transport::free_port().unwrap();
    let open = format!("tcp/0.0.0.0:{port}");
    let base = [
        "run",
        "--listen",
        &open,
        "--duration",
        "0.5",
        "--prefix",
        "teleop/exposed",
    ];
    let (status, err) = SiteProcess::start("remote-site", &args(&base), "exposed").exit();
    println!("{err}");
    assert!(!status.success(), "refused");
    assert!(err.contains(&open) && err.contains("--insecure") && err.contains("remote-site certs"));
    // The operator site applies the same rule to its own endpoints.
    let (status, err) = SiteProcess::start(
        "operator-site",
        &args(&[
            "run",
            "--listen",
            &open,
            "--connect",
            "tcp/127.0.0.1:9",
            "--duration",
            "0.5",
        ]),
        "exposed-op",
    )
    .exit();
    assert!(!status.success() && err.contains("--insecure"), "{err}");
    // With --insecure it runs, and says so at start and in its summary.
    let mut a = args(&base);
    a.push("--insecure".into());
    let summary = SiteProcess::start("remote-site", &a, "insecure").finish_remote();
    assert!(summary.insecure);
    assert!(summary.security.as_str().contains("INSECURE"));
}

#[test]
fn endpoints_from_a_zenoh_config_file_obey_the_same_rules() {
    let _s = teleop_tests::serial();
    let dir = std::env::temp_dir().join(format!("zcfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let port = teleop_link::transport::free_port().unwrap();
    // An exposed listener hidden in the file, none on the command line; as a
    // list, and as a per-mode object.
    let exposed = dir.join("exposed.json5");
    for (tag, endpoints) in [
        ("list", format!("[\"tcp/0.0.0.0:{port}\"]")),
        ("per-mode", format!("{{ peer: [\"tcp/0.0.0.0:{port}\"] }}")),
    ] {
        std::fs::write(
            &exposed,
            format!("{{ listen: {{ endpoints: {endpoints} }} }}"),
        )
        .unwrap();
        let (status, err) = SiteProcess::start(
            "operator-site",
            &args(&[
                "run",
                "--zenoh-config",
                exposed.to_str().unwrap(),
                "--connect",
                "tcp/127.0.0.1:9",
                "--duration",
                "0.5",
            ]),
            &format!("zcfg-{tag}"),
        )
        .exit();
        assert!(!status.success(), "{tag}: refused");
        assert!(err.contains(&format!("tcp/0.0.0.0:{port}")), "{tag}: {err}");
    }
    // With mutual TLS on, a clear-text endpoint in the file is refused
    // (the review's M5: only the command line's were checked).
    let certs = dir.join("certs");
    teleop_link::security::certs::first_setup(
        &certs,
        "test CA",
        &[("remote", "remote")],
        &["localhost".to_string()],
    )
    .unwrap();
    let side_door = dir.join("side-door.json5");
    std::fs::write(
        &side_door,
        format!("{{ connect: {{ endpoints: [\"tcp/127.0.0.1:{port}\"] }} }}"),
    )
    .unwrap();
    let c = |f: &str| certs.join(f).display().to_string();
    let tls_port = teleop_link::transport::free_port().unwrap();
    let (status, err) = SiteProcess::start(
        "remote-site",
        &args(&[
            "run",
            "--listen",
            &format!("tls/localhost:{tls_port}"),
            "--zenoh-config",
            side_door.to_str().unwrap(),
            "--tls-ca",
            &c("ca.pem"),
            "--tls-cert",
            &c("remote.pem"),
            "--tls-key",
            &c("remote-key.pem"),
            "--duration",
            "0.5",
        ]),
        "zcfg-tls",
    )
    .exit();
    assert!(!status.success(), "refused");
    assert!(
        err.contains(&format!("tcp/127.0.0.1:{port}")) && err.contains("tls/"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_prefix_with_wildcards_and_a_duration_that_is_not_a_number_are_refused() {
    let _s = teleop_tests::serial();
    for (extra, want) in [
        (["--prefix", "teleop/**"], "--prefix"),
        (["--duration", "NaN"], "--duration"),
    ] {
        let mut a = args(&["run", "--duration", "0.5"]);
        a.extend(args(&extra));
        let (status, err) = SiteProcess::start("remote-site", &a, "bad-arg").exit();
        assert!(!status.success() && err.contains(want), "{extra:?}: {err}");
        let mut a = args(&["run", "--connect", "tcp/127.0.0.1:9", "--duration", "0.5"]);
        a.extend(args(&extra));
        let (status, err) = SiteProcess::start("operator-site", &a, "bad-arg").exit();
        assert!(!status.success() && err.contains(want), "{extra:?}: {err}");
    }
}

#[test]
fn oversized_payloads_are_dropped_before_they_are_copied() {
    use zenoh::Wait;
    let _s = teleop_tests::serial();
    let (_, e, p) = link("oversize");
    let r = remote(&e, &p, 8.0, &[], "oversize");
    let o = operator(&e, &p, "config/scenarios/circle.toml", 7.0, &[], "oversize");
    std::thread::sleep(Duration::from_millis(1500));
    let session = teleop_link::transport::open(&teleop_link::transport::SessionSettings {
        connect: vec![e.clone()],
        ..Default::default()
    })
    .unwrap();
    let tx = session
        .declare_publisher(format!("{p}/master"))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .unwrap();
    // Over our 1 KiB limit, under Zenoh's 64 KiB: refused by the callback
    // before it is copied, counted as malformed.
    for _ in 0..100 {
        tx.put(vec![0x54u8; 2048]).wait().unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    // Over Zenoh's 64 KiB: they never reach the site's code (not counted),
    // and the operator's link goes on. (They did not arrive either with the
    // limit removed from both sessions: what drops them in Zenoh was not
    // isolated, so this checks the outcome, not the setting.)
    for size in [200 << 10, 10 << 20] {
        let sent = tx.put(vec![0u8; size]).wait();
        println!("put {size} bytes: {sent:?}");
        std::thread::sleep(Duration::from_millis(300));
    }
    let (o, r) = (o.finish_operator(), r.finish_remote());
    let c = &r.link.counts;
    println!("remote {c:?}");
    assert_eq!(c.malformed, 100, "{c:?}");
    assert!(c.accepted > 5000, "the operator's link went on: {c:?}");
    assert!(
        teleop_tests::hand_tracking(&o) < teleop_tests::HAND_TRACKING_BOUND,
        "tracking {} at s = {}",
        o.tracking_rms_m,
        o.position_scale
    );
}
