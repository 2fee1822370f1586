//! Usage: cargo run --release -p teleop-tests --example coupled -- [SCENARIO] [SUMMARY.json]
//!
//! Runs a scenario from config/scenarios/ (default: wall) with both sites in
//! lock step (master6 → slave7, shipped configurations) and prints the summary.

use teleop_tests::{scenario, CoupledRun, Setup};

fn main() {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "wall".to_string());
    let run =
        CoupledRun::new(Setup::default_pair(), scenario(&name)).unwrap_or_else(|e| panic!("{e}"));
    let s = run.run();
    println!("scenario {name}");
    println!(
        "  tracking error       rms {:.2} mm, max {:.2} mm",
        s.tracking_rms * 1e3,
        s.tracking_max * 1e3
    );
    println!("  contact force peak   {:.2} N", s.contact_peak);
    println!(
        "  felt at the handle   {:.3} N (σ × wall force {:.3} N)",
        s.felt_force, s.expected_felt_force
    );
    println!("  master force max     {:.2} N", s.master_force_max);
    if let Some(l) = s.liapunov_at_release {
        println!(
            "  Liapunov L           {:.3e} J at release, largest increase after {:.1e} J",
            l, s.liapunov_max_increase
        );
    }
    if let Some(v) = &s.coupling_violation {
        println!("  eq. 3.15 violated:   {v}");
    }
    if let Some(path) = args.next() {
        std::fs::write(&path, serde_json::to_string_pretty(&s).unwrap()).unwrap();
        println!("  summary written to {path}");
    }
}
