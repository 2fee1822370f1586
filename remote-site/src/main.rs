//! `remote-site`: the robot-side program of the teleoperation stack.
//!
//! Usage:
//!   remote-site run                      # the simulated slave, listening on this machine
//!   remote-site table2 [--urdf FILE --tip LINK] [--json FILE] [--driver mujoco]
//!   remote-site certs --host remote.lab.example
//!   remote-site check-config config/remote.toml [--urdf FILE --tip LINK]

use anyhow::{Context, Result};
use clap::Parser;
use remote_site::cli::{Cli, Command, DEFAULTS};
use teleop_site::config_file::ArmDriver;

fn main() -> Result<()> {
    teleop_site::logging::init();
    match Cli::parse().command {
        Command::Run(a) => {
            let options = a.options()?;
            tracing::info!(
                "remote site: listening on {}, keys {}/…; {}",
                options.session.listen.join(", "),
                options.prefix,
                options.session.security.describe()
            );
            if options.session.security.insecure {
                tracing::warn!("remote site: --insecure: no mutual TLS or peer identity on an endpoint other machines can reach");
            }
            let summary = remote_site::run::run(options)?;
            let text = serde_json::to_string_pretty(&summary)?;
            println!("{text}");
            if let Some(p) = &a.site.run.summary {
                std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
            }
            // The summary is written either way; a failed arm fails the program.
            if let Some(why) = summary.run.failure {
                anyhow::bail!("{why} (the summary above says what the run did before)");
            }
        }
        Command::Certs(c) => c.write()?,
        Command::Table2(t) => {
            let (urdf, model) = t.arm.load(&DEFAULTS)?;
            let mujoco = match t.driver {
                ArmDriver::Sim => None,
                ArmDriver::Mujoco => {
                    let file = teleop_site::shipped::read(&urdf)?;
                    Some(remote_site::table2::UrdfText {
                        text: file.text.into_owned(),
                        origin: file.origin,
                    })
                }
                other => anyhow::bail!(
                    "table2 --driver {}: Table 2 runs on sim or mujoco",
                    other.name()
                ),
            };
            let options = remote_site::table2::Options {
                configurations: t.configs,
                seed: t.seed,
                large_perturbations: t.large_perturbations,
                mujoco,
                model_errors: t.model_error.clone(),
                wrench_feedback: !t.no_wrench_feedback,
            };
            let model = std::sync::Arc::new(model);
            remote_site::table2::print_report(&model, &options, t.json.as_deref())?;
        }
        Command::CheckConfig(c) => print!("{}", c.report()?),
    }
    Ok(())
}
