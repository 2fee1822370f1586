//! What Rerun logging costs the control tick: the remote node's tick
//! (impedance, every redundancy objective) alone, and the same tick plus
//! filling a viewer sample and handing it to the logging thread, which
//! writes an .rrd file meanwhile. Usage:
//! `cargo bench -p teleop-tests --bench viz_overhead` (target: median and
//! p99 within 5 %). The paced part runs the tick the way the sites do: on
//! a SCHED_FIFO thread when the process may (`--realtime auto`), with the
//! logger started before, so it stays time-shared; `REALTIME=off` measures
//! a time-shared control thread instead.

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use teleop_site::viz::{Sample, Sink, Viz, VizSettings};
use teleop_tests::tick_rig::Rig;

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * p) as usize).min(v.len() - 1)]
}

/// Paced repeats (20 s each).
const REPEATS: usize = 5;

fn start_viz(file: &std::path::Path) -> Viz {
    Viz::start(
        &VizSettings {
            sink: Sink::Save(file.to_path_buf()),
            ..Default::default()
        },
        Rig::scene(),
    )
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let file = std::env::temp_dir().join(format!("viz-overhead-{}.rrd", std::process::id()));
    let mut sample = Sample::default();
    let mut rig = Rig::new();

    // Per-tick times, logging off and on in alternating blocks of 250 ticks
    // paced at 1 kHz (as in a run: the logger works between ticks), on the
    // control thread's scheduling of a site run. First, on a fresh logger
    // (the unpaced loop below leaves it a backlog).
    let viz = start_viz(&file);
    let realtime = teleop_site::realtime::RealtimeArgs {
        realtime: match std::env::var("REALTIME").as_deref() {
            Ok("off") => teleop_site::realtime::RealtimeMode::Off,
            _ => teleop_site::realtime::RealtimeMode::Auto,
        },
        ..Default::default()
    };
    let scheduling = teleop_site::realtime::enter(&realtime).unwrap().label();
    println!(
        "remote tick at 1 kHz, control thread {scheduling}; {REPEATS} repeats of 10 000 ticks \
         with logging off and 10 000 on, alternating every 250:"
    );
    let (mut all_off, mut all_on) = (Vec::new(), Vec::new());
    let (mut d50, mut d99) = (Vec::new(), Vec::new());
    for repeat in 0..REPEATS {
        let (mut off, mut on) = (Vec::new(), Vec::new());
        let (mut with_sample, mut without_sample) = (Vec::new(), Vec::new());
        for block in 0..80 {
            for _ in 0..250 {
                let t = Instant::now();
                if block % 2 == 0 {
                    rig.tick(None);
                    off.push(t.elapsed().as_secs_f64() * 1e6);
                } else {
                    let carried = rig.tick(Some((&viz, &mut sample)));
                    let us = t.elapsed().as_secs_f64() * 1e6;
                    on.push(us);
                    if carried {
                        with_sample.push(us);
                    } else {
                        without_sample.push(us);
                    }
                }
                let spent = t.elapsed();
                if spent < Duration::from_millis(1) {
                    std::thread::sleep(Duration::from_millis(1) - spent);
                }
            }
        }
        let (off50, off99) = (percentile(&mut off, 0.5), percentile(&mut off, 0.99));
        let (on50, on99) = (percentile(&mut on, 0.5), percentile(&mut on, 0.99));
        d50.push(100.0 * (on50 / off50 - 1.0));
        d99.push(100.0 * (on99 / off99 - 1.0));
        println!(
            "  {}: off p50 {off50:5.2} µs p99 {off99:6.2} µs | on p50 {on50:5.2} µs p99 {on99:6.2} µs \
             | change p50 {:+5.1} % p99 {:+5.1} %",
            repeat + 1,
            d50[repeat],
            d99[repeat]
        );
        println!(
            "     on-ticks that handed a sample over: p50 {:5.2} µs p99 {:6.2} µs; the others: p50 {:5.2} µs p99 {:6.2} µs",
            percentile(&mut with_sample, 0.5),
            percentile(&mut with_sample, 0.99),
            percentile(&mut without_sample, 0.5),
            percentile(&mut without_sample, 0.99)
        );
        all_off.extend(off);
        all_on.extend(on);
    }
    let (off50, off99) = (
        percentile(&mut all_off, 0.5),
        percentile(&mut all_off, 0.99),
    );
    let (on50, on99) = (percentile(&mut all_on, 0.5), percentile(&mut all_on, 0.99));
    println!(
        "  all: off p50 {off50:5.2} µs p99 {off99:6.2} µs | on p50 {on50:5.2} µs p99 {on99:6.2} µs \
         | change p50 {:+5.1} % p99 {:+5.1} %  (target within 5 %)",
        100.0 * (on50 / off50 - 1.0),
        100.0 * (on99 / off99 - 1.0),
    );
    println!(
        "  median of the repeats' changes: p50 {:+.1} %, p99 {:+.1} %; dropped {}",
        percentile(&mut d50, 0.5),
        percentile(&mut d99, 0.5),
        viz.dropped()
    );
    let frames = viz.finish().unwrap();
    println!("  {frames} frames posed into {file:?}");

    // Back to back, unpaced: the tick's own cost (the queue overflows here:
    // simulated time runs far faster than the logger drains).
    let viz = start_viz(&file);
    let mut g = c.benchmark_group("remote_tick");
    g.bench_function("without_logging", |b| b.iter(|| rig.tick(None)));
    g.bench_function("with_logging", |b| {
        b.iter(|| rig.tick(Some((&viz, &mut sample))))
    });
    g.finish();
    viz.finish().unwrap();
    let _ = std::fs::remove_file(file);
}

criterion_group! {
    name = group;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = bench
}
criterion_main!(group);
