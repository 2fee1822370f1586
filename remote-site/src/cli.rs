//! The remote site's command line: the shared groups of `teleop-site` and
//! what only the remote site has.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Parser, Subcommand};
use teleop_site::cli::{OnOff, SiteArgs, SiteDefaults};
use teleop_site::config_file::{ArmDriver, Role};

use crate::config::{ControllerKind, RemoteConfig};
use crate::run::RunOptions;

/// The remote site's defaults for the shared groups.
pub const DEFAULTS: SiteDefaults = SiteDefaults {
    site: "remote",
    config: "config/remote.toml",
    urdf: "robots/slave7.urdf",
    listen: &["tcp/127.0.0.1:7450"],
    connect: &[],
};

#[derive(Parser, Debug)]
#[command(
    name = "remote-site",
    version,
    about = "The remote (robot) site: slave controllers, redundancy resolution, analysis",
    after_help = "Run `remote-site run` with no options for the shipped slave on this machine only; \
                  docs/TWO_MACHINES.md for an operator on another machine."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run the remote site with the simulated slave (the shipped arm and settings run as is).
    Run(Box<RunArgs>),
    /// Reproduce the report's Table 2 by measurement: the five controllers in
    /// simulation over configurations spread across the workspace.
    Table2(Table2Args),
    /// Create a CA and certificates for both sites (and optional observers) for a first
    /// mutual-TLS setup; prints which file goes where.
    Certs(CertsArgs),
    /// Load and validate a remote-site configuration file for an arm, then
    /// print what the site would run with: every default filled in, and what
    /// was chosen from the arm (start, elbow, sensor, gains) and why.
    CheckConfig(CheckConfigArgs),
}

/// Options of `remote-site check-config`.
#[derive(Args, Debug)]
pub struct CheckConfigArgs {
    /// TOML file, e.g. config/remote.toml.
    pub file: PathBuf,
    #[command(flatten)]
    pub arm: teleop_site::cli::ArmArgs,
}

impl CheckConfigArgs {
    /// The configuration with every choice for the arm written in, and a
    /// header that says where each came from.
    pub fn report(&self) -> Result<String> {
        let mut config = RemoteConfig::from_file(&self.file)?;
        let (urdf, model) = self.arm.load(&DEFAULTS)?;
        let setup = crate::arm_setup::SlaveSetup::resolve(&model, &config, None)
            .and_then(|s| s.check_start(&model, &config).map(|()| s))
            .map_err(|e| anyhow::anyhow!("{} with {}: {e}", self.file.display(), urdf.display()))?;
        setup.pin(&mut config);
        let mut out = teleop_site::cli::check_config_header(
            &self.file,
            "slave",
            &urdf,
            &model,
            &setup.to_string(),
        );
        out += &toml::to_string_pretty(&config)?;
        Ok(out)
    }
}

/// Options of `remote-site run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// Controller [the config's `controller.kind`].
    #[arg(long, value_enum)]
    pub controller: Option<ControllerKind>,
    /// Elbow link for the elbow objectives [the config's `redundancy.elbow_frame`, else chosen from the arm].
    #[arg(long, value_name = "LINK")]
    pub elbow: Option<String>,
    /// Lock the tick to the phase of the operator's commands [the config's `phase_lock.enabled`, on].
    #[arg(long, value_enum)]
    pub phase_lock: Option<OnOff>,
    /// The slave's driver: sim (the project's simulator), mujoco (MuJoCo
    /// 3.17; a build with the `mujoco` feature) or franka (an FR3 over FCI,
    /// at `--robot`) [the config's `arm.driver`, sim]. (`--plant` is the
    /// same option.)
    #[arg(long, value_enum, value_name = "DRIVER", alias = "plant")]
    pub driver: Option<ArmDriver>,
    /// The Franka robot's address for `--driver franka`: its FCI command
    /// port, HOST[:PORT] (1337 without one) [the config's `arm.robot`].
    #[arg(long, value_name = "HOST[:PORT]")]
    pub robot: Option<String>,
    /// The options both sites share (last, so that `--help` lists this
    /// site's own first, under Options).
    #[command(flatten)]
    pub site: SiteArgs,
}

impl RunArgs {
    /// The configuration file with the options laid over it, checked.
    pub fn options(&self) -> Result<RunOptions> {
        let a = &self.site;
        a.validate()?;
        let config_path = a.run.config_path(&DEFAULTS);
        let mut config = RemoteConfig::from_file(&config_path)?;
        if let Some(k) = self.controller {
            config.controller.kind = k;
        }
        if let Some(e) = &self.elbow {
            config.redundancy.elbow_frame = Some(e.clone());
        }
        if let Some(m) = a.link.passivity {
            config.passivity.mode = m;
        }
        if let Some(on) = self.phase_lock {
            config.phase_lock.enabled = on.is_on();
        }
        if let Some(d) = self.driver {
            config.arm.driver = d;
        }
        if let Some(r) = &self.robot {
            // An address for another driver is a mistake the user should
            // hear about, not an option silently unused.
            anyhow::ensure!(
                config.arm.driver == ArmDriver::Franka,
                "--robot {r}: only `--driver franka` talks to a robot; the driver is `{}` \
                 (from {} or the command line)",
                config.arm.driver.name(),
                config_path.display()
            );
            config.arm.robot = Some(r.clone());
        }
        config
            .arm
            .driver
            .check_for(Role::Slave)
            .map_err(|e| anyhow::anyhow!("{}: {e}", config_path.display()))?;
        config.ros2 = a.ros2.over(config.ros2)?;
        let security = a.security.over_file(&config.security, &config_path)?;
        let scenario = match &a.run.scenario {
            Some(p) => {
                let file = teleop_site::shipped::read(p)?;
                Some(teleop_sim::Scenario::from_toml(&file.text, &file.origin)?)
            }
            None => None,
        };
        Ok(RunOptions {
            config,
            urdf: a.arm.urdf_path(&DEFAULTS),
            chain: a.arm.chain(),
            session: a.link.session(&DEFAULTS, security),
            prefix: a.link.prefix.clone(),
            duration: a.run.duration,
            delay: a.link.delay(),
            scenario,
            start: None,
            viz: a.viz.settings(&a.link.prefix),
            stats: a.stats.clone(),
            realtime: a.realtime.clone(),
            faults: a.faults,
        })
    }
}

/// Options of `remote-site table2`.
#[derive(Args, Debug)]
pub struct Table2Args {
    #[command(flatten)]
    pub arm: teleop_site::cli::ArmArgs,
    /// Number of configurations.
    #[arg(long, default_value_t = 20)]
    pub configs: usize,
    /// Seed of the configurations and perturbations.
    #[arg(long, default_value_t = 2)]
    pub seed: u64,
    /// Starts perturbed by 0.5–1 rad per joint, per configuration (the
    /// global-stability proxy; 10 s of simulation each).
    #[arg(long, default_value_t = 4)]
    pub large_perturbations: usize,
    /// Also write the table as JSON (one object per controller).
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// sim: every column on the project's simulator; mujoco: also the
    /// stiffness and coupling columns on MuJoCo, same configurations (a
    /// build with the `mujoco` feature). (`--plant` is the same option.)
    #[arg(
        long,
        value_enum,
        value_name = "DRIVER",
        default_value = "sim",
        alias = "plant"
    )]
    pub driver: ArmDriver,
    /// Also run the stiffness, coupling and stability columns on a plant
    /// off the controllers' model (comma-separated): inertia (links ±20 %),
    /// payload (0.5 kg at the tool, unmodelled), tilt (gravity 2° off).
    #[arg(long, value_enum, value_name = "ERROR", value_delimiter = ',')]
    pub model_error: Vec<crate::table2::model_error::ModelError>,
    /// The impedance and ROIC laws as printed: no wrist wrench fed back
    /// (the project feeds it back, errata 3, for their constant stiffness).
    #[arg(long)]
    pub no_wrench_feedback: bool,
}

/// Options of `remote-site certs`.
#[derive(Args, Debug)]
pub struct CertsArgs {
    /// Folder to write into (created; an existing CA there is never overwritten).
    #[arg(long, default_value = "certs")]
    pub out: PathBuf,
    /// Host names and addresses the certificates are valid for (the names the
    /// operator dials, e.g. remote.lab.example or 10.0.0.2).
    #[arg(long = "host", default_values_t = ["localhost".to_string(), "127.0.0.1".to_string()])]
    pub hosts: Vec<String>,
    /// Common name (identity) of the operator site's certificate.
    #[arg(long, default_value = "operator")]
    pub operator: String,
    /// Common name (identity) of the remote site's certificate.
    #[arg(long, default_value = "remote")]
    pub remote: String,
    /// Also issue a certificate for an observer with this common name (repeatable).
    #[arg(long)]
    pub observer: Vec<String>,
}

impl CertsArgs {
    /// Writes the CA and the certificates, and says which file goes where.
    pub fn write(&self) -> Result<()> {
        let mut sites = vec![
            ("remote", self.remote.as_str()),
            ("operator", self.operator.as_str()),
        ];
        let stems: Vec<String> = self
            .observer
            .iter()
            .map(|o| format!("observer-{o}"))
            .collect();
        for (stem, cn) in stems.iter().zip(&self.observer) {
            sites.push((stem.as_str(), cn.as_str()));
        }
        let w =
            teleop_link::security::certs::first_setup(&self.out, "teleop CA", &sites, &self.hosts)?;
        for f in &w.files {
            println!("wrote {}", f.display());
        }
        let d = self.out.display();
        let (operator, remote) = (&self.operator, &self.remote);
        println!(
            "\nremote site: --tls-ca {d}/ca.pem --tls-cert {d}/remote.pem --tls-key {d}/remote-key.pem \\\n    --listen tls/0.0.0.0:7450 --peer-identity {operator}\n\
             operator site: --tls-ca {d}/ca.pem --tls-cert {d}/operator.pem --tls-key {d}/operator-key.pem \\\n    --connect tls/{}:7450 --peer-identity {remote}\n\
             Copy ca.pem and operator*.pem to the operator's machine; keep ca-key.pem offline (it signs new certificates).",
            self.hosts.first().map(String::as_str).unwrap_or("localhost")
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_is_consistent() {
        // clap's own checks: unique names and groups, valid defaults.
        <Cli as clap::CommandFactory>::command().debug_assert();
    }
}
