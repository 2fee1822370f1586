//! `remote-site`: the robot-side program of the teleoperation stack.
//!
//! Usage:
//!   remote-site table2 [--urdf FILE --tip LINK] [--json FILE]
//!   remote-site check-config config/remote.toml

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use remote_site::table2::{self, report_row, Options};
use remote_site::RemoteConfig;
use teleop_core::{ChainSpec, Model};

#[derive(Parser, Debug)]
#[command(
    name = "remote-site",
    version,
    about = "The remote (robot) site: slave controllers, redundancy resolution, analysis"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Reproduce the report's Table 2 by measurement: the five controllers in
    /// simulation over configurations spread across the workspace.
    Table2 {
        /// Slave URDF [default: robots/slave7.urdf of this repository].
        #[arg(long)]
        urdf: Option<PathBuf>,
        /// Base link [default: the URDF root].
        #[arg(long)]
        base: Option<String>,
        /// Tip link [default: the only leaf].
        #[arg(long)]
        tip: Option<String>,
        /// Number of configurations.
        #[arg(long, default_value_t = 20)]
        configs: usize,
        /// Seed of the configurations and perturbations.
        #[arg(long, default_value_t = 2)]
        seed: u64,
        /// Also write the table as JSON (one object per controller).
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Run the remote site as a Zenoh node with the simulated slave (the default pair and settings run as is).
    Run(Box<RunArgs>),
    /// Create a CA and certificates for both sites (and optional observers) for a first
    /// mutual-TLS setup; prints which file goes where.
    Certs {
        /// Folder to write into (created; an existing CA there is never overwritten).
        #[arg(long, default_value = "certs")]
        out: PathBuf,
        /// Host names and addresses the certificates are valid for (the names the
        /// operator dials, e.g. remote.lab.example or 10.0.0.2).
        #[arg(long = "host", default_values_t = ["localhost".to_string(), "127.0.0.1".to_string()])]
        hosts: Vec<String>,
        /// Common name (identity) of the operator site's certificate.
        #[arg(long, default_value = "operator")]
        operator: String,
        /// Common name (identity) of the remote site's certificate.
        #[arg(long, default_value = "remote")]
        remote: String,
        /// Also issue a certificate for an observer with this common name (repeatable).
        #[arg(long)]
        observer: Vec<String>,
    },
    /// Load and validate a remote-site configuration file, then print it with every default filled in.
    CheckConfig {
        /// TOML file, e.g. config/remote.toml.
        file: PathBuf,
    },
}

/// Options of `remote-site run`.
#[derive(clap::Args, Debug)]
struct RunArgs {
    /// Remote-site configuration (TOML).
    #[arg(long, default_value = "config/remote.toml")]
    config: PathBuf,
    /// Slave URDF.
    #[arg(long, default_value = "robots/slave7.urdf")]
    urdf: PathBuf,
    /// Base link [the URDF root].
    #[arg(long)]
    base: Option<String>,
    /// Tip link [the only leaf].
    #[arg(long)]
    tip: Option<String>,
    /// Elbow link for elbow tracking [config's redundancy.elbow_frame].
    #[arg(long)]
    elbow: Option<String>,
    /// Controller: position_position, hybrid, stiffness, impedance, roic [config's].
    #[arg(long)]
    controller: Option<String>,
    /// Zenoh endpoint to listen on. The default is this machine only; for an
    /// operator on another machine listen on e.g. tls/0.0.0.0:7447 with
    /// --tls-ca/--tls-cert/--tls-key and --peer-identity (or pass --insecure).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    listen: Vec<String>,
    /// Zenoh endpoints to connect to (e.g. a router).
    #[arg(long)]
    connect: Vec<String>,
    /// Zenoh JSON5 configuration read first (routers, anything the options here do not set).
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Key-expression prefix of this cell.
    #[arg(long, default_value = "teleop/cell1")]
    prefix: String,
    /// Run for this many seconds [until killed].
    #[arg(long)]
    duration: Option<f64>,
    /// Write the run summary as JSON.
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Scenario whose walls stand in front of the simulated slave.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Delay inserted in this site's receive path (ms).
    #[arg(long, default_value_t = 0.0)]
    delay_ms: f64,
    /// Jitter half-width inserted in the receive path (ms).
    #[arg(long, default_value_t = 0.0)]
    jitter_ms: f64,
    /// Loss probability inserted in the receive path, 0..1.
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Seed of the inserted jitter and loss.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Enable multicast scouting.
    #[arg(long)]
    multicast: bool,
    /// Passivity controller of the slave port: auto (follow the operator's
    /// request, made when the delay exceeds its threshold), on, off [the config's].
    #[arg(long)]
    passivity: Option<String>,
    /// Rerun: off, spawn (start a viewer), connect[=URL] (a running viewer,
    /// default the local one), save=FILE.rrd [off].
    #[arg(long, default_value = "off")]
    rerun: String,
    /// Rerun recording id shared by both sites, so one viewer shows one scene [the prefix].
    #[arg(long)]
    recording_id: Option<String>,
    #[command(flatten)]
    stats: teleop_site::interval_stats::StatsArgs,
    #[command(flatten)]
    security: teleop_site::cli::SecurityArgs,
    #[command(flatten)]
    realtime: teleop_site::realtime::RealtimeArgs,
    #[command(flatten)]
    faults: teleop_link::site_clock::LinkFaults,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Run(a) => {
            let mut config = RemoteConfig::from_file(&a.config)?;
            if let Some(e) = a.elbow {
                config.redundancy.elbow_frame = e;
            }
            if let Some(m) = &a.passivity {
                config.passivity.mode = teleop_link::passivity::PassivityMode::parse(m)
                    .map_err(|e| anyhow::anyhow!("--passivity: {e}"))?;
            }
            let security = a.security.over_file(&config.security, &a.config)?;
            let controller = match a.controller {
                Some(name) => Some(remote_site::ControllerKind::from_name(&name).ok_or_else(|| {
                    anyhow::anyhow!("--controller {name:?}: one of position_position, hybrid, stiffness, impedance, roic")
                })?),
                None => None,
            };
            let delay = teleop_link::delay::DelaySettings {
                delay_ms: a.delay_ms,
                jitter_ms: a.jitter_ms,
                loss: a.loss,
                seed: a.seed,
            };
            delay.validate().map_err(anyhow::Error::msg)?;
            a.faults.validate().map_err(anyhow::Error::msg)?;
            teleop_link::security::validate_prefix(&a.prefix).map_err(anyhow::Error::msg)?;
            teleop_link::site_clock::validate_duration(a.duration).map_err(anyhow::Error::msg)?;
            let recording_id = a.recording_id.clone().unwrap_or_else(|| a.prefix.clone());
            let options = remote_site::run::RunOptions {
                config,
                urdf: a.urdf,
                base: a.base,
                tip: a.tip,
                controller,
                session: teleop_link::transport::SessionSettings {
                    listen: a.listen,
                    connect: a.connect,
                    config_file: a.zenoh_config,
                    multicast: a.multicast,
                    security,
                    ..Default::default()
                },
                prefix: a.prefix,
                duration: a.duration,
                delay,
                viz: teleop_site::viz::VizSettings {
                    sink: a.rerun.parse().map_err(anyhow::Error::msg)?,
                    recording_id,
                    ..Default::default()
                },
                scenario: a.scenario,
                start: None,
                stats: a.stats,
                realtime: a.realtime,
                faults: a.faults,
            };
            eprintln!(
                "remote site: listening on {}, keys {}/…; {}",
                options.session.listen.join(", "),
                options.prefix,
                options.session.security.describe()
            );
            if options.session.security.insecure {
                eprintln!("remote site: WARNING: --insecure: no mutual TLS or peer identity on an endpoint other machines can reach");
            }
            let summary = remote_site::run::run(options)?;
            let text = serde_json::to_string_pretty(&summary)?;
            println!("{text}");
            if let Some(p) = a.summary {
                std::fs::write(&p, text).with_context(|| format!("writing {p:?}"))?;
            }
        }
        Command::Certs {
            out,
            hosts,
            operator,
            remote,
            observer,
        } => {
            let mut sites = vec![("remote", remote.as_str()), ("operator", operator.as_str())];
            let stems: Vec<String> = observer.iter().map(|o| format!("observer-{o}")).collect();
            for (stem, cn) in stems.iter().zip(&observer) {
                sites.push((stem.as_str(), cn.as_str()));
            }
            let w = teleop_link::security::certs::first_setup(&out, "teleop CA", &sites, &hosts)?;
            for f in &w.files {
                println!("wrote {}", f.display());
            }
            let d = out.display();
            println!(
                "\nremote site: --tls-ca {d}/ca.pem --tls-cert {d}/remote.pem --tls-key {d}/remote-key.pem \\\n    --listen tls/0.0.0.0:7447 --peer-identity {operator}\n\
                 operator site: --tls-ca {d}/ca.pem --tls-cert {d}/operator.pem --tls-key {d}/operator-key.pem \\\n    --connect tls/{}:7447 --peer-identity {remote}\n\
                 Copy ca.pem and operator*.pem to the operator's machine; keep ca-key.pem offline (it signs new certificates).",
                hosts.first().map(String::as_str).unwrap_or("localhost")
            );
        }
        Command::Table2 {
            urdf,
            base,
            tip,
            configs,
            seed,
            json,
        } => {
            let path = urdf.unwrap_or_else(|| {
                PathBuf::from(concat!(
                    env!("CARGO_MANIFEST_DIR"),
                    "/../robots/slave7.urdf"
                ))
            });
            let model = Arc::new(
                Model::from_urdf_file(&path, &ChainSpec::new(base.as_deref(), tip.as_deref()))
                    .with_context(|| format!("loading {path:?}"))?,
            );
            anyhow::ensure!(configs >= 2, "--configs must be at least 2 (got {configs})");
            let options = Options {
                configurations: configs,
                seed,
            };
            eprintln!(
                "measuring Table 2 on {:?} ({} joints), {configs} configurations…",
                model.name,
                model.nv()
            );
            let start = std::time::Instant::now();
            let rows = table2::run(&model, &options, |msg| eprintln!("  {msg}"));
            println!();
            println!("{:<18} {:>12} {:>9} {:>14} {:>9} {:>9} {:>9}   report: decoupled / stability / constant stiffness / complexity",
                "controller", "stiffness_cv", "coupling", "mean_eig_sprd", "converged", "settle_s", "tick_ns");
            for (kind, r) in &rows {
                let rep = report_row(*kind);
                println!(
                    "{:<18} {:>12.4} {:>9.4} {:>14.4} {:>9} {:>9.3} {:>9.0}   {} / {} / {} / {}",
                    kind.name(),
                    r.stiffness_cv,
                    r.coupling,
                    r.mean_eigenvalue_spread,
                    r.converged,
                    r.settle_s,
                    r.tick_ns,
                    rep[0],
                    rep[1],
                    rep[2],
                    rep[3]
                );
            }
            println!();
            println!("stiffness_cv: coefficient of variation across configurations of the tip stiffness along x, y, z (5 N probe, steady state), mean of the axes");
            println!("coupling: peak motion along the other axes / commanded step (1 cm along x, y, z; 0.05 rad about x, y, z), largest over steps and configurations");
            println!("mean_eig_sprd: (max − min)/|mean| of the mean eigenvalue trace(A)/2n of the closed loop linearised at rest (eq. 4.6 / 4.13)");
            println!("converged, settle_s: from a start perturbed ≤ 0.08 rad per joint, every configuration inside 1 mm / 0.01 rad and at rest for the last 0.5 s of 5 s, and the latest time the error left that band");
            println!("tick_ns: median wall time of one controller step on this machine");
            eprintln!("done in {:.1} s", start.elapsed().as_secs_f64());
            if let Some(path) = json {
                let map: serde_json::Map<String, serde_json::Value> = rows
                    .iter()
                    .map(|(k, r)| {
                        (
                            k.name().to_string(),
                            serde_json::to_value(r).expect("rows serialise"),
                        )
                    })
                    .collect();
                std::fs::write(&path, serde_json::to_string_pretty(&map)?)
                    .with_context(|| format!("writing {path:?}"))?;
            }
        }
        Command::CheckConfig { file } => {
            let cfg = RemoteConfig::from_file(&file)?;
            println!("{}", toml::to_string_pretty(&cfg)?);
        }
    }
    Ok(())
}
