//! Usage: cargo run --release -p teleop-tests --example delay_sweep -- [--quick] [--json FILE]
//!
//! Stability against a stiff wall versus round-trip delay, with the
//! passivity layer off and on (lock-step harness, the wall scenario, the
//! shipped arms and gains). Prints a Markdown table; `--quick` runs fewer
//! delays, `--json` writes every run's numbers.

use teleop_link::delay::DelaySettings;
use teleop_link::passivity::PassivityMode;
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
        &[
            0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 20.0, 50.0, 100.0, 200.0, 350.0, 700.0,
        ]
    };
    let (bound, with_arm) = teleop_tests::colgate_brown_round_trip();
    println!(
        "Colgate–Brown bound for the plain probe method, b > K (T/2 + d): unstable above ≈ {:.1} ms round trip \
         with the handle's own damping ({:.0} ms if the operator's arm damping acted on the handle)",
        bound * 1e3,
        with_arm * 1e3
    );
    println!();
    println!("| round trip | layer | contact peak (N) | late oscillation (N p-p) | created energy, max (J) | master dissipated (J) | slave yield ticks | tracking rms (mm) | verdict |");
    println!("|---|---|---|---|---|---|---|---|---|");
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
            "| {note} | {} | {:.1} | {:.1} | {:+.3} | {:.3} | {} | {:.1} | {} |",
            mode.name(),
            r.contact_peak,
            r.late_oscillation,
            r.created_max,
            r.dissipated_master,
            r.slave_books.active_steps,
            r.tracking_rms * 1e3,
            if r.stable { "stable" } else { "**unstable**" }
        );
        all.push(r);
    }
    println!();
    println!("Free-space tracking (free_motion scenario), layer on: rms |x_m − x_s| in the task frame, which includes the lag of one delay");
    println!();
    println!("| round trip | tracking rms, off (mm) | tracking rms, on (mm) |");
    println!("|---|---|---|");
    for &rt in &[0.0, 20.0, 100.0, 350.0, 700.0] {
        let d = DelaySettings {
            delay_ms: rt / 2.0,
            ..Default::default()
        };
        let off = delay_run("free_motion", PassivityMode::Off, d);
        let on = delay_run("free_motion", PassivityMode::On, d);
        println!(
            "| {rt:.0} ms | {:.1} | {:.1} |",
            off.tracking_rms * 1e3,
            on.tracking_rms * 1e3
        );
        all.push(off);
        all.push(on);
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&all).unwrap()).unwrap();
        println!("\nwritten to {path}");
    }
}
