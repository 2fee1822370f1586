//! Diagnostic: what slows the paced control tick when other threads of the
//! same process work. Phases of 5 000 remote-node ticks at 1 kHz: nothing
//! beside (0); the Rerun logger saving to a file (1); a thread that only
//! computes (2); a thread that maps and unmaps memory (3). Prints per phase
//! the tick's p50/p99/p99.9, the control thread's page faults, the
//! interrupts each CPU took (timer, reschedule, function call, TLB
//! shootdown), for the logger phases the hand-over's own cost and the
//! ticks with and without a hand-over, and at the end each thread's CPU time.
//!
//! `cargo run --release -p teleop-tests --example tick_interference -- [PHASES] [off|fifo] [pin]`
//! (PHASES e.g. `0101010101`; `fifo`: the control thread under SCHED_FIFO 80;
//! `pin`: the control thread on CPU 1, everything else on CPU 0; `QUEUE=N`
//! sets the logger's queue length, default the library's).
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use teleop_site::realtime::stat_field;
use teleop_site::viz::{Sample, Sink, Viz, VizSettings};
use teleop_tests::tick_rig::Rig;

fn interrupts() -> Vec<(String, Vec<u64>)> {
    let text = std::fs::read_to_string("/proc/interrupts").unwrap();
    text.lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace();
            let name = it.next()?.trim_end_matches(':').to_string();
            if !["TLB", "CAL", "RES", "LOC"].contains(&name.as_str()) {
                return None;
            }
            Some((name, it.take(2).map(|v| v.parse().unwrap_or(0)).collect()))
        })
        .collect()
}

fn tid() -> String {
    let link = std::fs::read_link("/proc/thread-self").unwrap();
    link.file_name().unwrap().to_string_lossy().into_owned()
}

fn pin(cpu: u32) {
    let ok = std::process::Command::new("taskset")
        .args(["-p", "-c", &cpu.to_string(), &tid()])
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap()
        .success();
    assert!(ok, "taskset failed");
}

/// CPU time (s) per thread name of this process.
fn thread_times() -> Vec<(String, f64)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc/self/task").unwrap() {
        let stat = std::fs::read_to_string(e.unwrap().path().join("stat")).unwrap();
        let field = |n| stat_field(&stat, n).unwrap().parse::<f64>().unwrap();
        // utime + stime (fields 14, 15), in clock ticks of 10 ms.
        let name = stat_field(&stat, 2).unwrap().to_string();
        out.push((name, (field(14) + field(15)) / 100.0));
    }
    out
}

fn minflt() -> u64 {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
    stat_field(&stat, 10).unwrap().parse().unwrap()
}

fn main() {
    let pinned = std::env::args().nth(3).as_deref() == Some("pin");
    if pinned {
        pin(0);
    }
    let mut rig = Rig::new();
    let file = std::env::temp_dir().join("tick-interference.rrd");
    let mode = Arc::new(AtomicU8::new(0));
    let m2 = mode.clone();
    std::thread::spawn(move || {
        let mut x = 1.0f64;
        loop {
            match m2.load(Ordering::Relaxed) {
                2 => {
                    for _ in 0..10_000 {
                        x = (x * 1.000001).sin() + 1.0;
                    }
                    std::hint::black_box(x);
                }
                3 => {
                    let v = vec![1u8; 4 << 20];
                    std::hint::black_box(&v);
                    drop(v);
                    std::thread::sleep(Duration::from_micros(500));
                }
                _ => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    });
    // The logger thread is made before the control thread may turn
    // real-time (threads inherit their creator's policy); phases without
    // Rerun leave it idle.
    let viz = Viz::start(
        &VizSettings {
            sink: Sink::Save(file.clone()),
            queue: std::env::var("QUEUE")
                .map(|q| q.parse().unwrap())
                .unwrap_or(VizSettings::default().queue),
            ..Default::default()
        },
        Rig::scene(),
    )
    .unwrap();
    let realtime = teleop_site::realtime::RealtimeArgs {
        realtime: match std::env::args().nth(2).as_deref() {
            Some("fifo") => teleop_site::realtime::RealtimeMode::Require,
            _ => teleop_site::realtime::RealtimeMode::Off,
        },
        realtime_priority: 80,
    };
    let scheduling = teleop_site::realtime::enter(&realtime).unwrap();
    if pinned {
        pin(1);
    }
    println!("control thread: {}", scheduling.label());
    let mut sample = Sample::default();
    let names = ["alone", "rerun", "compute", "mmap"];
    let order: Vec<u8> = std::env::args()
        .nth(1)
        .unwrap_or("0123012301230123".into())
        .bytes()
        .map(|b| b - b'0')
        .collect();
    let mut results: Vec<Vec<f64>> = vec![Vec::new(); 4];
    for &phase in &order {
        mode.store(phase, Ordering::Relaxed);
        std::thread::sleep(Duration::from_millis(200));
        let before = interrupts();
        let faults_before = minflt();
        let mut times = Vec::with_capacity(5000);
        let mut carried = Vec::with_capacity(5000);
        let mut offers = Vec::with_capacity(5000);
        for _ in 0..5000 {
            let t = Instant::now();
            let (now, s) = rig.step();
            let t0 = Instant::now();
            if phase == 1 && rig.hand_over(now, &s, &viz, &mut sample) {
                offers.push(t0.elapsed().as_secs_f64() * 1e6);
                carried.push(true);
            } else {
                carried.push(false);
            }
            std::hint::black_box(&s);
            let spent = t.elapsed();
            times.push(spent.as_secs_f64() * 1e6);
            if spent < Duration::from_millis(1) {
                std::thread::sleep(Duration::from_millis(1) - spent);
            }
        }
        let after = interrupts();
        let faults = minflt() - faults_before;
        let mut sorted = times.clone();
        sorted.sort_by(f64::total_cmp);
        let deltas: Vec<String> = before
            .iter()
            .zip(&after)
            .map(|((n, b), (_, a))| format!("{n} {}/{}", a[0] - b[0], a[1] - b[1]))
            .collect();
        println!(
            "{:8} p50 {:6.2} µs  p99 {:6.2} µs  p99.9 {:6.2}  | faults {faults} | {}",
            names[phase as usize],
            sorted[2500],
            sorted[4950],
            sorted[4995],
            deltas.join("  ")
        );
        if phase == 1 {
            offers.sort_by(f64::total_cmp);
            println!(
                "         hand-over alone p50 {:6.2} p99 {:6.2} max {:6.2}",
                offers[offers.len() / 2],
                offers[offers.len() * 99 / 100],
                offers[offers.len() - 1]
            );
            let mut with: Vec<f64> = times
                .iter()
                .zip(&carried)
                .filter(|(_, c)| **c)
                .map(|(t, _)| *t)
                .collect();
            let mut without: Vec<f64> = times
                .iter()
                .zip(&carried)
                .filter(|(_, c)| !**c)
                .map(|(t, _)| *t)
                .collect();
            with.sort_by(f64::total_cmp);
            without.sort_by(f64::total_cmp);
            println!(
                "         ticks with a sample p50 {:6.2} p99 {:6.2} ({}); without p50 {:6.2} p99 {:6.2} ({})",
                with[with.len() / 2], with[with.len() * 99 / 100], with.len(),
                without[without.len() / 2], without[without.len() * 99 / 100], without.len()
            );
        }
        results[phase as usize].extend(times);
    }
    println!("all phases together:");
    for (i, mut v) in results.into_iter().enumerate() {
        if v.is_empty() {
            continue;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        println!(
            "{:8} p50 {:6.2} µs  p99 {:6.2} µs  ({n} ticks)",
            names[i],
            v[n / 2],
            v[n * 99 / 100]
        );
    }
    for (name, t) in thread_times() {
        println!("  thread {name:16} {t:7.2} s CPU");
    }
    println!(
        "dropped {}, frames {}",
        viz.dropped(),
        viz.finish().unwrap()
    );
    let _ = std::fs::remove_file(file);
}
