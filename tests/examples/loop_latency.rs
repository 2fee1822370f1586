//! Usage: cargo run --release -p teleop-tests --example loop_latency -- [--json FILE]
//!
//! What the loop's own latency costs the plain probe method (passivity off)
//! against the wall scenario, in the lock-step harness (machine-independent):
//!
//! - the round trip at which it goes unstable against the 5 000 N/m wall,
//!   as one tick of loop (the remote's tick locked to the commands' phase)
//!   plus inserted delay, and as two ticks (a free-running remote's median
//!   over Zenoh) plus inserted delay;
//! - the stiffest wall it holds stably with no delay inserted, at one and at
//!   two ticks of loop.
//!
//! Prints Markdown tables (docs/MEASUREMENTS.md, "What the phase lock buys").

use teleop_link::passivity::PassivityMode;
use teleop_tests::{load, loop_run, DelayRun, Setup};

fn verdict(r: &DelayRun) -> &'static str {
    if r.stable {
        "stable"
    } else {
        "**unstable**"
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let json = args
        .iter()
        .position(|a| a == "--json")
        .and_then(|i| args.get(i + 1).cloned());
    let mut all: Vec<DelayRun> = Vec::new();
    for (name, setup) in [
        (
            "the shipped pair as the programs set it up (s, gains and starts derived from the arms)",
            Setup::from_arms(load("robots/master6.urdf"), load("robots/slave7.urdf"))
                .expect("the shipped pair"),
        ),
        (
            "the harness's fixed shipped pair (s = 1.5, the home starts)",
            Setup::default_pair(),
        ),
    ] {
        println!("## {name}");
        println!();
        sweep(&setup, &mut all);
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&all).unwrap()).unwrap();
        eprintln!("wrote {path}");
    }
}

fn sweep(setup: &Setup, all: &mut Vec<DelayRun>) {
    let off = PassivityMode::Off;

    println!("The 5 000 N/m wall, passivity off: inserted delay (ticks of 1 ms, split between the directions)");
    println!();
    println!("| loop | inserted | round trip at use | contact peak (N) | late oscillation (N p-p) | created energy, max (J) | verdict |");
    println!("|---|---|---|---|---|---|---|");
    let mut first_unstable = [None, None];
    for (k, loop_ticks) in [1u32, 2].into_iter().enumerate() {
        for inserted in 0..=8u32 {
            // The loop's extra tick sits at the remote (the command's wait).
            let up = (loop_ticks - 1) + inserted.div_ceil(2);
            let down = inserted / 2;
            let r = loop_run(setup.clone(), off, 5000.0, up, down);
            eprintln!("loop {loop_ticks} tick(s), +{inserted} ms: {}", verdict(&r));
            println!(
                "| {} | {inserted} ms | {:.0} ms | {:.1} | {:.1} | {:+.3} | {} |",
                if loop_ticks == 1 {
                    "1 tick (locked)"
                } else {
                    "2 ticks (free-running median)"
                },
                r.round_trip_ms,
                r.contact_peak,
                r.late_oscillation,
                r.created_max,
                verdict(&r)
            );
            let unstable = !r.stable;
            all.push(r);
            if unstable && first_unstable[k].is_none() {
                first_unstable[k] = Some(inserted);
                break;
            }
        }
    }
    println!();
    for (k, name) in ["1 tick", "2 ticks"].iter().enumerate() {
        if let Some(d) = first_unstable[k] {
            println!(
                "- loop of {name}: unstable from {d} ms inserted ({} ms round trip at use)",
                d + k as u32 + 1
            );
        }
    }
    println!();
    println!("The stiffest wall held stably, passivity off, no delay inserted");
    println!();
    println!("| loop | wall (N/m) | contact peak (N) | late oscillation (N p-p) | created energy, max (J) | verdict |");
    println!("|---|---|---|---|---|---|");
    let walls = [
        5_000.0, 6_000.0, 7_000.0, 8_000.0, 9_000.0, 10_000.0, 12_000.0, 15_000.0,
    ];
    for loop_ticks in [1u32, 2] {
        let mut stiffest = None;
        for &k in &walls {
            let r = loop_run(setup.clone(), off, k, loop_ticks - 1, 0);
            eprintln!("loop {loop_ticks} tick(s), wall {k} N/m: {}", verdict(&r));
            println!(
                "| {loop_ticks} tick(s) | {k:.0} | {:.1} | {:.1} | {:+.3} | {} |",
                r.contact_peak,
                r.late_oscillation,
                r.created_max,
                verdict(&r)
            );
            let stable = r.stable;
            all.push(r);
            if !stable {
                break;
            }
            stiffest = Some(k);
        }
        println!();
        println!(
            "- loop of {loop_ticks} tick(s): stiffest stable wall {}",
            stiffest.map_or("none of these".into(), |k| format!("{k:.0} N/m"))
        );
        println!();
    }
}
