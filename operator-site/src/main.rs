//! `operator-site`: the operator-side program of the teleoperation stack.
//!
//! Usage: operator-site check-config config/operator.toml

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use operator_site::OperatorConfig;

#[derive(Parser, Debug)]
#[command(
    name = "operator-site",
    version,
    about = "The operator site: probe-method master, mapping, clutch"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Load and validate an operator-site configuration file, then print it with every default filled in.
    CheckConfig {
        /// TOML file, e.g. config/operator.toml.
        file: PathBuf,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::CheckConfig { file } => {
            let cfg = OperatorConfig::from_file(&file)?;
            println!("{}", toml::to_string_pretty(&cfg)?);
        }
    }
    Ok(())
}
