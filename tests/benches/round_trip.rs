//! The pose → wrench round trip over Zenoh on loopback TCP, against a bare
//! Zenoh ping with the same payload sizes, in one run (report of issue #5's
//! speed target: median ≤ 1.2×, p99 ≤ 1.5× the bare ping).
//!
//! - **bare**: a master-command-sized put to the remote session, whose subscriber
//!   callback puts a slave-state-sized reply back (as Zenoh's `z_ping`/`z_pong`);
//!   the pinging thread waits on a FIFO subscriber.
//! - **project**: an encoded [`MasterCommand`] through our [`Sender`]; the
//!   remote's [`Receiver`] decodes and checks it in Zenoh's callback and wakes
//!   the responder thread, which runs the remote node's tick (the impedance
//!   controller with every redundancy objective) and publishes the encoded
//!   [`SlaveState`] (pose, twist, wrench); the operator's receiver decodes,
//!   checks and wakes the pinging thread.
//!
//! Both pipelines share the same two sessions and publisher settings
//! (express, real-time priority, drop on congestion) and are sampled
//! interleaved, so machine noise hits both alike. A second pair of sessions
//! runs the project's pipeline over mutual TLS (certificates made at bench
//! time), sampled interleaved with the plain-TCP one: the cost of the
//! encryption (target: ≤ 1.2× plain TCP at p50).
//!
//! The transport table: the same project round trip under Zenoh's options
//! that bear on latency (batching off, QoS off, the low-latency unicast
//! transport, UDP links, mTLS with each), each a pair of sessions of its own,
//! all sampled interleaved, against the floor of a plain UDP socket echoed
//! by a thread (no Zenoh at all). `TELEOP_BENCH_FIFO=P` runs the whole bench
//! under SCHED_FIFO priority P, Zenoh's threads included (they inherit it).
//! Usage: `cargo bench -p teleop-tests --bench round_trip`;
//! `TELEOP_BENCH_TABLE_ONLY=1` skips criterion, `TELEOP_BENCH_SAMPLES=N` sets the table's samples.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{DVector, Vector3};
use remote_site::lockstep::{default_slave, every_objective, slave_home};
use remote_site::node::RemoteNode;
use remote_site::RemoteConfig;
use teleop_core::arm_io::WristWrench;
use teleop_core::{Twist, Wrench};
use teleop_link::delay::DelaySettings;
use teleop_link::messages::MasterCommand;
use teleop_link::security::SecuritySettings;
use teleop_link::site_clock::{LinkFaults, SiteClock};
use teleop_link::transport::{self, ReceivePath, Receiver, Sender, SessionSettings};
use teleop_link::wire::{decode_master, decode_slave, encode_master, encode_slave};
use teleop_link::wire::{MASTER_LEN, SLAVE_LEN};
use zenoh::Wait;

const PREFIX: &str = "bench/round_trip";

struct Rig {
    ping: Box<dyn FnMut() -> Duration>,
    project: Box<dyn FnMut() -> Duration>,
    stop: Arc<AtomicBool>,
    _keep: Vec<Box<dyn std::any::Any>>,
}

/// Both sites' security for the mTLS rig, and its certificates' folder.
fn mtls() -> (SecuritySettings, SecuritySettings, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("teleop-bench-certs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    teleop_link::security::certs::first_setup(
        &dir,
        "bench CA",
        &[("remote", "remote"), ("operator", "operator")],
        &["localhost".to_string()],
    )
    .unwrap();
    let site = |stem: &str, peer: &str| SecuritySettings {
        tls_ca: Some(dir.join("ca.pem")),
        tls_cert: Some(dir.join(format!("{stem}.pem"))),
        tls_key: Some(dir.join(format!("{stem}-key.pem"))),
        peer_identity: Some(peer.into()),
        ..Default::default()
    };
    (site("remote", "operator"), site("operator", "remote"), dir)
}

/// One way of running the link: its protocol and Zenoh options.
#[derive(Clone, Copy, Debug)]
struct Variant {
    name: &'static str,
    protocol: Protocol,
    /// Zenoh configuration keys over the project's own (JSON5 object).
    options: &'static str,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Protocol {
    Tcp,
    Udp,
    Tls,
}

/// Zenoh's standard unicast transport: QoS on, batching on (the project's
/// settings before the transport table).
const STANDARD: &str = "{transport: {unicast: {lowlatency: false, qos: {enabled: true}}}}";
const PLAIN: Variant = Variant {
    name: "TCP, standard transport (QoS on, batching on)",
    protocol: Protocol::Tcp,
    options: STANDARD,
};
const MTLS: Variant = Variant {
    name: "mTLS, standard transport",
    protocol: Protocol::Tls,
    options: STANDARD,
};
/// The sites' default (`transport::open` with no file).
const DEFAULT: &str = "{}";
const VARIANTS: &[Variant] = &[
    PLAIN,
    Variant {
        name: "TCP, standard transport, batching off",
        protocol: Protocol::Tcp,
        options: "{transport: {unicast: {lowlatency: false, qos: {enabled: true}}, link: {tx: {queue: {batching: {enabled: false}}}}}}",
    },
    Variant {
        name: "TCP, standard transport, QoS off",
        protocol: Protocol::Tcp,
        options: "{transport: {unicast: {lowlatency: false, qos: {enabled: false}}}}",
    },
    Variant {
        name: "TCP, low-latency transport (QoS off): the sites' default",
        protocol: Protocol::Tcp,
        options: DEFAULT,
    },
    Variant {
        name: "UDP, standard transport",
        protocol: Protocol::Udp,
        options: STANDARD,
    },
    Variant {
        name: "UDP, low-latency transport (QoS off)",
        protocol: Protocol::Udp,
        options: DEFAULT,
    },
    MTLS,
    Variant {
        name: "mTLS, low-latency transport (QoS off): the sites' default",
        protocol: Protocol::Tls,
        options: DEFAULT,
    },
];

fn rig(v: Variant) -> Rig {
    let port = transport::free_port().unwrap();
    let (remote_security, operator_security, endpoint) = match v.protocol {
        Protocol::Tls => {
            let (r, o, _) = mtls();
            (r, o, format!("tls/localhost:{port}"))
        }
        p => (
            SecuritySettings::default(),
            SecuritySettings::default(),
            format!(
                "{}/127.0.0.1:{port}",
                if p == Protocol::Udp { "udp" } else { "tcp" }
            ),
        ),
    };
    let file = std::env::temp_dir().join(format!(
        "teleop-bench-zenoh-{}-{port}.json5",
        std::process::id()
    ));
    // Listening nowhere unless told (Zenoh's peer default is every interface).
    let options = format!("{{listen: {{endpoints: []}}, {}", &v.options[1..]);
    std::fs::write(&file, options).unwrap();
    let remote = transport::open(&SessionSettings {
        listen: vec![endpoint.clone()],
        security: remote_security,
        prefix: PREFIX.into(),
        config_file: Some(file.clone()),
        ..Default::default()
    })
    .unwrap();
    let operator = transport::open(&SessionSettings {
        connect: vec![endpoint],
        security: operator_security,
        prefix: PREFIX.into(),
        config_file: Some(file.clone()),
        ..Default::default()
    })
    .unwrap();
    let _ = std::fs::remove_file(&file);
    let epoch = Instant::now();
    let site_clock = SiteClock::new(epoch, &LinkFaults::default());
    let clock = move || site_clock.now();
    let stop = Arc::new(AtomicBool::new(false));

    // Bare Zenoh: echo in the remote's callback.
    let pong_tx = Sender::new(&remote, &format!("{PREFIX}/bare/pong")).unwrap();
    let reply = [7u8; SLAVE_LEN];
    let pong_sub = remote
        .declare_subscriber(format!("{PREFIX}/bare/ping"))
        .callback(move |_sample| {
            pong_tx.send(&reply);
        })
        .wait()
        .unwrap();
    let ping_tx = Sender::new(&operator, &format!("{PREFIX}/bare/ping")).unwrap();
    let ping_rx = operator
        .declare_subscriber(format!("{PREFIX}/bare/pong"))
        .wait()
        .unwrap();
    let ping_payload = [3u8; MASTER_LEN];
    let ping = move || loop {
        let t = Instant::now();
        ping_tx.send(&ping_payload);
        if let Ok(Some(_)) = ping_rx.recv_timeout(Duration::from_millis(200)) {
            return t.elapsed();
        }
    };

    // The project's pipeline: the remote node answers each command as it comes.
    let model = default_slave();
    let q = slave_home();
    let qd = DVector::zeros(model.nv());
    let config = RemoteConfig {
        redundancy: every_objective(),
        ..Default::default()
    };
    let mut node = RemoteNode::new(model, config, &q).unwrap();
    let s0 = node.step(0.0, &q, &qd, None);
    let slave_tx = Sender::new(&remote, &format!("{PREFIX}/slave")).unwrap();
    let (wake_tx, wake_rx) = std::sync::mpsc::channel();
    let stop_r = stop.clone();
    let responder = std::thread::spawn(move || {
        let rx: Receiver<MasterCommand> = wake_rx.recv().unwrap();
        let wrench = WristWrench {
            wrench_in_sensor: Wrench::new(Vector3::new(1.0, -2.0, 3.0), Vector3::zeros()),
        };
        let mut bytes = [0u8; SLAVE_LEN];
        while !stop_r.load(Ordering::Relaxed) {
            std::thread::park_timeout(Duration::from_millis(20));
            if let Some(a) = rx.take_waiting(clock()) {
                node.receive(&a.msg, a.sent_here(), a.at);
                let s = node.step(clock(), &q, &qd, Some(&wrench));
                encode_slave(&s, &mut bytes);
                slave_tx.send(&bytes);
            }
        }
    });
    let path = ReceivePath::new(DelaySettings::default(), site_clock);
    let master_rx = Receiver::with_wake(
        &remote,
        &format!("{PREFIX}/master"),
        path,
        Box::new(|b| decode_master(b).map(|m| (m, m.session, m.seq, m.time))),
        Some(responder.thread().clone()),
    )
    .unwrap();
    wake_tx.send(master_rx).unwrap();
    let slave_rx = Receiver::with_wake(
        &operator,
        &format!("{PREFIX}/slave"),
        path,
        Box::new(|b| decode_slave(b).map(|s| (s, s.session, s.seq, s.time))),
        Some(std::thread::current()),
    )
    .unwrap();
    let master_tx = Sender::new(&operator, &format!("{PREFIX}/master")).unwrap();
    let mut seq = 0u64;
    let mut bytes = [0u8; MASTER_LEN];
    let project = move || loop {
        seq += 1;
        let cmd = MasterCommand {
            seq,
            time: clock(),
            pose: s0.pose,
            twist: Twist::new(Vector3::new(0.01, 0.0, 0.0), Vector3::zeros()),
            elbow: None,
            engaged: true,
            enabled: true,
            session: 1,
            energy_in: 0.0,
            passivity: false,
            gains: None,
            remote: s0.session,
            wave: None,
        };
        let t = Instant::now();
        encode_master(&cmd, &mut bytes);
        master_tx.send(&bytes);
        // A message this machine's scheduler held back past the receive
        // filter's age limit is refused (as it must be): send the next one.
        while t.elapsed() < Duration::from_millis(200) {
            if let Some(a) = slave_rx.take_waiting(clock()) {
                if a.msg.last_master_seq == seq {
                    return t.elapsed();
                }
            }
            std::thread::park_timeout(Duration::from_millis(1));
        }
    };
    Rig {
        ping: Box::new(ping),
        project: Box::new(project),
        stop,
        _keep: vec![
            Box::new(pong_sub),
            Box::new(responder),
            Box::new(operator),
            Box::new(remote),
        ],
    }
}

/// A plain UDP socket echoed by a thread: the floor under any transport.
/// Blocking: both threads sleep in `recv` and are woken, as Zenoh's are;
/// busy: both spin on non-blocking sockets (no wake-ups, a core each).
fn udp_floor(busy: bool) -> (Box<dyn FnMut() -> Duration>, Arc<AtomicBool>) {
    let echo = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let ping = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    ping.connect(echo.local_addr().unwrap()).unwrap();
    ping.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    echo.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    ping.set_nonblocking(busy).unwrap();
    echo.set_nonblocking(busy).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_e = stop.clone();
    std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        let reply = [7u8; SLAVE_LEN];
        while !stop_e.load(Ordering::Relaxed) {
            if let Ok((_, from)) = echo.recv_from(&mut buf) {
                let _ = echo.send_to(&reply, from);
            }
        }
    });
    let payload = [3u8; MASTER_LEN];
    let mut buf = [0u8; 2048];
    let f = move || loop {
        let t = Instant::now();
        ping.send(&payload).unwrap();
        while t.elapsed() < Duration::from_millis(200) {
            if ping.recv(&mut buf).is_ok() {
                return t.elapsed();
            }
        }
    };
    (Box::new(f), stop)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 * p) as usize).min(sorted.len() - 1)]
}

fn bench(c: &mut Criterion) {
    if let Ok(p) = std::env::var("TELEOP_BENCH_FIFO") {
        let args = teleop_site::realtime::RealtimeArgs {
            realtime: teleop_site::realtime::RealtimeMode::Require,
            realtime_priority: p.parse().expect("TELEOP_BENCH_FIFO: a priority 1..98"),
        };
        teleop_site::realtime::enter(&args).expect("SCHED_FIFO for the bench");
        println!("whole bench under SCHED_FIFO {p} (Zenoh's threads inherit it)");
    }
    let table_only = std::env::var_os("TELEOP_BENCH_TABLE_ONLY").is_some();
    let mut rigs: Vec<Rig> = VARIANTS.iter().map(|v| rig(*v)).collect();
    let (mut floor, floor_stop) = udp_floor(false);
    // Every link up and warm before anything is measured.
    for _ in 0..2000 {
        (rigs[0].ping)();
        floor();
        for r in &mut rigs {
            (r.project)();
        }
    }
    if !table_only {
        let mut g = c.benchmark_group("round_trip");
        g.bench_function("udp_socket_floor", |b| {
            b.iter_custom(|n| (0..n).map(|_| floor()).sum())
        });
        let (plain, rest) = rigs.split_at_mut(1);
        let r = &mut plain[0];
        g.bench_function("bare_zenoh_ping_same_sizes", |b| {
            b.iter_custom(|n| (0..n).map(|_| (r.ping)()).sum())
        });
        g.bench_function("project_pose_to_wrench", |b| {
            b.iter_custom(|n| (0..n).map(|_| (r.project)()).sum())
        });
        let low = &mut rest[2];
        g.bench_function("project_pose_to_wrench_lowlatency", |b| {
            b.iter_custom(|n| (0..n).map(|_| (low.project)()).sum())
        });
        let tls = &mut rest[6];
        g.bench_function("project_pose_to_wrench_mtls", |b| {
            b.iter_custom(|n| (0..n).map(|_| (tls.project)()).sum())
        });
        g.finish();
    }

    // Interleaved samples for the medians and the tails.
    let n: usize = std::env::var("TELEOP_BENCH_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    let mut samples = vec![Vec::with_capacity(n); VARIANTS.len()];
    let (mut bare, mut udp) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        udp.push(floor().as_secs_f64() * 1e6);
        bare.push((rigs[0].ping)().as_secs_f64() * 1e6);
        for (r, out) in rigs.iter_mut().zip(&mut samples) {
            out.push((r.project)().as_secs_f64() * 1e6);
        }
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (percentile(v, 0.5), percentile(v, 0.99))
    };
    let (u50, u99) = stats(&mut udp);
    let (b50, b99) = stats(&mut bare);
    let rows: Vec<(f64, f64)> = samples.iter_mut().map(stats).collect();
    let (o50, o99) = rows[0];
    // The busy floor alone: its spinning echo thread would hold a core
    // from everything sampled with it.
    let (mut busy, busy_stop) = udp_floor(true);
    let mut spin: Vec<f64> = (0..n.min(5000))
        .map(|_| busy().as_secs_f64() * 1e6)
        .collect();
    busy_stop.store(true, Ordering::Relaxed);
    let (s50, s99) = stats(&mut spin);
    println!("round trip on loopback, {n} interleaved samples each (µs):");
    println!("| link | p50 | p99 | p50 ÷ UDP floor |");
    println!("|---|---|---|---|");
    println!(
        "| plain UDP socket, both ends spinning (not interleaved) | {s50:.1} | {s99:.1} | {:.2} |",
        s50 / u50
    );
    println!("| plain UDP socket, echo thread (the floor) | {u50:.1} | {u99:.1} | 1.0 |");
    println!(
        "| bare Zenoh ping, TCP, standard transport | {b50:.1} | {b99:.1} | {:.1} |",
        b50 / u50
    );
    for (v, (p50, p99)) in VARIANTS.iter().zip(&rows) {
        println!(
            "| project round trip: {} | {p50:.1} | {p99:.1} | {:.1} |",
            v.name,
            p50 / u50
        );
    }
    println!(
        "project ÷ bare ping (TCP, standard transport): p50 {:.3} (target ≤ 1.2), p99 {:.3} (target ≤ 1.5)",
        o50 / b50,
        o99 / b99
    );
    let ((l50, l99), (t50, t99)) = (rows[3], rows[7]);
    println!(
        "mTLS ÷ TCP (the default transport): p50 {:.3} (target ≤ 1.2), p99 {:.3}",
        t50 / l50,
        t99 / l99
    );
    floor_stop.store(true, Ordering::Relaxed);
    for r in &rigs {
        r.stop.store(true, Ordering::Relaxed);
    }
}

criterion_group! {
    name = group;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = bench
}
criterion_main!(group);
