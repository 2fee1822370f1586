//! `operator-site`: the operator-side program of the teleoperation stack.
//!
//! Usage:
//!   operator-site demo                          # both sites over loopback TCP, the wall scenario
//!   operator-site run --connect tcp/HOST:7450   # the operator site alone
//!   operator-site check-config config/operator.toml [--urdf FILE --tip LINK]

use anyhow::{Context, Result};
use clap::Parser;
use operator_site::cli::{Cli, Command};

fn main() -> Result<()> {
    teleop_site::logging::init();
    match Cli::parse().command {
        Command::CheckConfig(c) => print!("{}", c.report()?),
        Command::Run(a) => {
            let o = a.options()?;
            tracing::info!(
                "operator site: connecting to {}, keys {}/…; {}",
                o.session.connect.join(", "),
                o.prefix,
                o.session.security.describe()
            );
            if o.session.security.insecure {
                tracing::warn!("operator site: --insecure: no mutual TLS or peer identity on an endpoint other machines can reach");
            }
            let s = operator_site::run::run(o)?;
            let text = serde_json::to_string_pretty(&s)?;
            println!("{text}");
            if let Some(p) = &a.site.run.summary {
                std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
            }
            // The summary is written either way; a failed master fails the program.
            if let Some(why) = s.run.failure {
                anyhow::bail!("{why} (the summary above says what the run did before)");
            }
        }
        Command::Demo(a) => operator_site::demo::run(*a)?,
    }
    Ok(())
}
