//! The pair matrix (`teleop_tests::pairs`): every serial arm of
//! `example-robot-data` as the slave against the shipped master and as the
//! master against the shipped slave, and a few third-party pairs, with only
//! their URDFs and tips. Prints a Markdown table (the one in docs/PAIRS.md)
//! and, with `--json FILE`, writes the rows.
//!
//!   cargo run --release -p teleop-tests --bin pair-matrix [-- --json pairs.json]

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use teleop_tests::pairs;

/// Runs the pair matrix and prints its table.
#[derive(Parser, Debug)]
#[command(name = "pair-matrix", about)]
struct Args {
    /// Folder of example-robot-data's robots [asked of Python's example_robot_data].
    #[arg(long, value_name = "DIR")]
    robots: Option<PathBuf>,
    /// Also write the rows as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let dir = match args.robots {
        Some(d) => d,
        None => pairs::robots_dir().map_err(anyhow::Error::msg)?,
    };
    let start = std::time::Instant::now();
    let rows = pairs::matrix(&dir, |r| {
        eprintln!(
            "[{:5.1} s] {} → {}: circle {:.2} mm rms, wall {:.1} N{}",
            start.elapsed().as_secs_f64(),
            r.master,
            r.slave,
            r.circle_rms * 1e3,
            r.wall_peak,
            r.failure
                .as_deref()
                .map(|f| format!(" ({f})"))
                .unwrap_or_default()
        );
    });
    print!("{}", pairs::table(&rows));
    let met = rows.iter().filter(|r| r.meets_targets()).count();
    println!("\n{met} of {} pairs meet the targets.", rows.len());
    if let Some(p) = &args.json {
        std::fs::write(p, serde_json::to_string_pretty(&rows)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
