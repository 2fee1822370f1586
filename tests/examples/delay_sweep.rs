//! Usage: cargo run --release -p teleop-tests --example delay_sweep -- [--quick] [--json FILE]
//!
//! Stability against a stiff wall versus round-trip delay, with the
//! passivity layer off and on (lock-step harness, the wall scenario, the
//! shipped arms and gains). Prints a Markdown table; `--quick` runs fewer
//! delays, `--json` writes every run's numbers.

use teleop_common::delay::DelaySettings;
use teleop_common::passivity::PassivityMode;
use teleop_tests::{delay_run, DelayRun};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let quick = args.iter().any(|a| a == "--quick");
    let json = args
        .iter()
        .position(|a| a == "--json")
        .and_then(|i| args.get(i + 1).cloned());
    if let Some(i) = args.iter().position(|a| a == "--series") {
        let rt: f64 = args[i + 1].parse().expect("--series ROUND_TRIP_MS MODE");
        let mode = PassivityMode::parse(&args[i + 2]).expect("auto|on|off");
        let delay = DelaySettings {
            delay_ms: rt / 2.0,
            ..Default::default()
        };
        let r = delay_run("wall", mode, delay);
        if args.iter().any(|a| a == "--books") {
            println!("{}", serde_json::to_string_pretty(&r).unwrap());
            return;
        }
        for (t, f) in r.contact_series {
            println!("{t:.2} {f:.3}");
        }
        return;
    }
    let round_trips: &[f64] = if quick {
        &[0.0, 20.0, 100.0, 350.0]
    } else {
        &[0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 70.0, 100.0, 200.0, 350.0, 700.0]
    };
    let bound = teleop_tests::colgate_brown_round_trip();
    println!(
        "Colgate–Brown bound for the plain probe method: b > K (T/2 + d) ⇒ unstable above ≈ {:.0} ms round trip",
        bound * 1e3
    );
    println!();
    println!("| round trip | layer | contact peak (N) | late oscillation (N p-p) | created energy (J) | dissipated M/S (J) | tracking rms (mm) | verdict |");
    println!("|---|---|---|---|---|---|---|---|");
    let mut all: Vec<DelayRun> = Vec::new();
    let mut cases: Vec<(f64, PassivityMode, DelaySettings)> = Vec::new();
    for &rt in round_trips {
        for mode in [PassivityMode::Off, PassivityMode::On] {
            cases.push((
                rt,
                mode,
                DelaySettings {
                    delay_ms: rt / 2.0,
                    ..Default::default()
                },
            ));
        }
    }
    cases.push((
        100.0,
        PassivityMode::On,
        DelaySettings {
            delay_ms: 50.0,
            jitter_ms: 20.0,
            loss: 0.1,
            seed: 7,
        },
    ));
    for (rt, mode, delay) in cases {
        let r = delay_run("wall", mode, delay);
        let note = if delay.jitter_ms > 0.0 {
            format!("{rt:.0} ms ± 20 ms, 10 % loss")
        } else {
            format!("{rt:.0} ms")
        };
        println!(
            "| {note} | {} | {:.1} | {:.1} | {:+.3} | {:.2} / {:.2} | {:.1} | {} |",
            mode.name(),
            r.contact_peak,
            r.late_oscillation,
            r.created,
            r.dissipated_master,
            r.dissipated_slave,
            r.tracking_rms * 1e3,
            if r.stable { "stable" } else { "**unstable**" }
        );
        all.push(r);
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&all).unwrap()).unwrap();
        println!("\nwritten to {path}");
    }
}
