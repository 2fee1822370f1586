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
//! encryption (target: ≤ 1.2× plain TCP at p50). Usage:
//! `cargo bench -p teleop-tests --bench round_trip`.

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

fn rig(tls: bool) -> Rig {
    let port = transport::free_port().unwrap();
    let (remote_security, operator_security, endpoint) = if tls {
        let (r, o, _) = mtls();
        (r, o, format!("tls/localhost:{port}"))
    } else {
        (
            SecuritySettings::default(),
            SecuritySettings::default(),
            format!("tcp/127.0.0.1:{port}"),
        )
    };
    let remote = transport::open(&SessionSettings {
        listen: vec![endpoint.clone()],
        security: remote_security,
        prefix: PREFIX.into(),
        ..Default::default()
    })
    .unwrap();
    let operator = transport::open(&SessionSettings {
        connect: vec![endpoint],
        security: operator_security,
        prefix: PREFIX.into(),
        ..Default::default()
    })
    .unwrap();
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

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 * p) as usize).min(sorted.len() - 1)]
}

fn bench(c: &mut Criterion) {
    let mut r = rig(false);
    let mut t = rig(true);
    // Both links up and warm before anything is measured.
    for _ in 0..2000 {
        (r.ping)();
        (r.project)();
        (t.project)();
    }
    let mut g = c.benchmark_group("round_trip");
    g.bench_function("bare_zenoh_ping_same_sizes", |b| {
        b.iter_custom(|n| (0..n).map(|_| (r.ping)()).sum())
    });
    g.bench_function("project_pose_to_wrench", |b| {
        b.iter_custom(|n| (0..n).map(|_| (r.project)()).sum())
    });
    g.bench_function("project_pose_to_wrench_mtls", |b| {
        b.iter_custom(|n| (0..n).map(|_| (t.project)()).sum())
    });
    g.finish();

    // Interleaved samples for the median and the tail.
    let n = 20_000;
    let (mut bare, mut ours) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let mut tls = Vec::with_capacity(n);
    for _ in 0..n {
        bare.push((r.ping)().as_secs_f64() * 1e6);
        ours.push((r.project)().as_secs_f64() * 1e6);
        tls.push((t.project)().as_secs_f64() * 1e6);
    }
    bare.sort_by(f64::total_cmp);
    ours.sort_by(f64::total_cmp);
    tls.sort_by(f64::total_cmp);
    let (t50, t99) = (percentile(&tls, 0.5), percentile(&tls, 0.99));
    let (b50, b99) = (percentile(&bare, 0.5), percentile(&bare, 0.99));
    let (o50, o99) = (percentile(&ours, 0.5), percentile(&ours, 0.99));
    println!("round trip over loopback TCP, {n} interleaved samples each:");
    println!("  bare Zenoh ping   p50 {b50:7.1} µs   p99 {b99:7.1} µs");
    println!("  project           p50 {o50:7.1} µs   p99 {o99:7.1} µs");
    println!(
        "  ratio             p50 {:.3} (target ≤ 1.2)   p99 {:.3} (target ≤ 1.5)",
        o50 / b50,
        o99 / b99
    );
    println!("  project, mTLS     p50 {t50:7.1} µs   p99 {t99:7.1} µs");
    println!(
        "  mTLS / plain TCP  p50 {:.3} (target ≤ 1.2)   p99 {:.3}",
        t50 / o50,
        t99 / o99
    );
    r.stop.store(true, Ordering::Relaxed);
    t.stop.store(true, Ordering::Relaxed);
}

criterion_group! {
    name = group;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    targets = bench
}
criterion_main!(group);
