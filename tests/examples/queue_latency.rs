//! Diagnostic: the cost of handing a viewer sample (700 bytes) to a polling
//! consumer thread at 1 kHz from a SCHED_FIFO thread, std's bounded channel
//! against a wait-free SPSC ring (rtrb), by queue length.
//!
//! `cargo run --release -p teleop-tests --example queue_latency -- [both|none|sleeper] [LEN]`
//! (`none`: a plain copy, no consumer; `sleeper`: a consumer thread that
//! only sleeps; LEN default 2 048). On the development VM: with 2 048 slots
//! p99 ≈ 60 µs for both queues; with 16 or 256 slots ≈ 1 µs; a plain copy
//! or a sleeping neighbour ≈ 1 µs.
use std::time::{Duration, Instant};
use teleop_site::viz::Sample;

fn report(name: &str, mut v: Vec<f64>) {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    println!(
        "{name:10} p50 {:6.3} µs  p99 {:7.3} µs  p99.9 {:7.3} µs  max {:8.1} µs  ({n})",
        v[n / 2],
        v[n * 99 / 100],
        v[n * 999 / 1000],
        v[n - 1]
    );
}

fn main() {
    let realtime = teleop_site::realtime::RealtimeArgs {
        realtime: teleop_site::realtime::RealtimeMode::Require,
        realtime_priority: 80,
    };
    let cap: usize = std::env::args()
        .nth(2)
        .map(|a| a.parse().unwrap())
        .unwrap_or(2048);
    let (tx, rx) = std::sync::mpsc::sync_channel::<Sample>(cap);
    let (mut p, mut c) = rtrb::RingBuffer::<Sample>::new(cap);
    let arg = std::env::args().nth(1).unwrap_or_default();
    let consumer = arg != "none" && arg != "sleeper";
    let sleeper = arg == "sleeper";
    let mut sink = [Sample::default(); 64];
    std::thread::spawn(move || loop {
        if sleeper {
            std::thread::sleep(Duration::from_millis(4));
            continue;
        }
        if !consumer {
            std::thread::sleep(Duration::from_secs(1000));
        }
        std::thread::sleep(Duration::from_millis(4));
        while let Ok(s) = rx.try_recv() {
            std::hint::black_box(&s);
        }
        while let Ok(s) = c.pop() {
            std::hint::black_box(&s);
        }
    });
    println!(
        "{}",
        teleop_site::realtime::enter(&realtime).unwrap().label()
    );
    let sample = Sample::default();
    for round in 0..3 {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for k in 0..20_000 {
            let t = Instant::now();
            if !consumer {
                sink[k % 64] = sample;
                std::hint::black_box(&sink);
                a.push(t.elapsed().as_secs_f64() * 1e6);
            } else if (k / 1000 + round) % 2 == 0 {
                let _ = tx.try_send(sample);
                a.push(t.elapsed().as_secs_f64() * 1e6);
            } else {
                let _ = p.push(sample);
                b.push(t.elapsed().as_secs_f64() * 1e6);
            }
            std::thread::sleep(Duration::from_micros(1000));
        }
        report("std mpsc", a);
        if !b.is_empty() {
            report("rtrb", b);
        }
    }
}
