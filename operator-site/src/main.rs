//! `operator-site`: the operator-side program of the teleoperation stack.
//!
//! Usage:
//!   operator-site demo                          # both sites over loopback TCP, the wall scenario
//!   operator-site run --connect tcp/HOST:7447   # the operator site alone
//!   operator-site check-config config/operator.toml

use std::path::PathBuf;
use std::process::{Command as Process, Stdio};

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use operator_site::OperatorConfig;
use teleop_link::delay::DelaySettings;
use teleop_link::transport::SessionSettings;

#[derive(Parser, Debug)]
#[command(
    name = "operator-site",
    version,
    about = "The operator site: probe-method master, mapping between dissimilar arms, clutch"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args, Debug, Clone)]
struct RunArgs {
    /// Operator-site configuration (TOML).
    #[arg(long, default_value = "config/operator.toml")]
    config: PathBuf,
    /// Take the slave's task gains (eq. 3.15) from this remote-site
    /// configuration instead of asking the remote site at session start.
    #[arg(long)]
    remote_config: Option<PathBuf>,
    /// How long to wait for the remote site's session-start answer (s).
    #[arg(long, default_value_t = 10.0)]
    info_timeout: f64,
    /// Master URDF.
    #[arg(long, default_value = "robots/master6.urdf")]
    urdf: PathBuf,
    /// Base link [the URDF root].
    #[arg(long)]
    base: Option<String>,
    /// Tip (handle) link [the only leaf].
    #[arg(long)]
    tip: Option<String>,
    /// Scenario for the simulated operator [the config's `scenario`].
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Zenoh endpoints to connect to (the remote site).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    connect: Vec<String>,
    /// Zenoh endpoints to listen on [none].
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh JSON5 configuration read first (routers, anything the options here do not set).
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Key-expression prefix of this cell.
    #[arg(long, default_value = "teleop/cell1")]
    prefix: String,
    /// Run length (s) [the scenario's].
    #[arg(long)]
    duration: Option<f64>,
    /// Write the summary as JSON.
    #[arg(long)]
    summary: Option<PathBuf>,
    /// Delay inserted in each site's receive path (ms).
    #[arg(long, default_value_t = 0.0)]
    delay_ms: f64,
    /// Jitter half-width inserted in the receive paths (ms).
    #[arg(long, default_value_t = 0.0)]
    jitter_ms: f64,
    /// Loss probability inserted in the receive paths, 0..1.
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Seed of the inserted jitter and loss.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Enable multicast scouting.
    #[arg(long)]
    multicast: bool,
    /// Passivity layer (both ports; the demo passes it to the remote site):
    /// auto (on when the delay or the measured round trip exceeds
    /// `passivity.auto_threshold_ms`), on, off [the config's].
    #[arg(long)]
    passivity: Option<String>,
    /// Rerun: off, spawn (start a viewer), connect[=URL] (a running viewer,
    /// default the local one), save=FILE.rrd [run: off; demo:
    /// save=demo.rrd, written as demo-operator.rrd and demo-remote.rrd].
    #[arg(long)]
    rerun: Option<String>,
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

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the operator site with the simulated master and operator.
    Run(RunArgs),
    /// One command, both sites on this machine as separate Zenoh sessions over
    /// loopback TCP (the remote site as a child process): the shipped arms,
    /// the wall scenario; prints and writes the summary.
    Demo(RunArgs),
    /// Load and validate an operator-site configuration file, then print it with every default filled in.
    CheckConfig {
        /// TOML file, e.g. config/operator.toml.
        file: PathBuf,
    },
}

fn options(a: &RunArgs) -> Result<operator_site::run::RunOptions> {
    let mut config = OperatorConfig::from_file(&a.config)?;
    if let Some(m) = &a.passivity {
        config.passivity.mode = teleop_link::passivity::PassivityMode::parse(m)
            .map_err(|e| anyhow::anyhow!("--passivity: {e}"))?;
    }
    let security = a.security.over_file(&config.security, &a.config)?;
    let slave_gains = a.remote_config.as_ref().map(remote_gains).transpose()?;
    anyhow::ensure!(
        a.info_timeout.is_finite() && a.info_timeout > 0.0,
        "--info-timeout must be a positive number of seconds, got {}",
        a.info_timeout
    );
    let scenario_path = a
        .scenario
        .clone()
        .or(config.scenario.clone().map(PathBuf::from));
    let scenario = match &scenario_path {
        Some(p) => Some(teleop_sim::Scenario::from_file(p).map_err(anyhow::Error::msg)?),
        None => None,
    };
    let delay = DelaySettings {
        delay_ms: a.delay_ms,
        jitter_ms: a.jitter_ms,
        loss: a.loss,
        seed: a.seed,
    };
    delay.validate().map_err(anyhow::Error::msg)?;
    a.faults.validate().map_err(anyhow::Error::msg)?;
    teleop_link::security::validate_prefix(&a.prefix).map_err(anyhow::Error::msg)?;
    teleop_link::site_clock::validate_duration(a.duration).map_err(anyhow::Error::msg)?;
    let viz = teleop_site::viz::VizSettings {
        sink: a
            .rerun
            .as_deref()
            .unwrap_or("off")
            .parse()
            .map_err(anyhow::Error::msg)?,
        recording_id: a.recording_id.clone().unwrap_or_else(|| a.prefix.clone()),
        ..Default::default()
    };
    Ok(operator_site::run::RunOptions {
        config,
        urdf: a.urdf.clone(),
        base: a.base.clone(),
        tip: a.tip.clone(),
        slave_gains,
        info_timeout: a.info_timeout,
        scenario,
        session: SessionSettings {
            listen: a.listen.clone(),
            connect: a.connect.clone(),
            config_file: a.zenoh_config.clone(),
            multicast: a.multicast,
            security,
            ..Default::default()
        },
        prefix: a.prefix.clone(),
        duration: a.duration,
        delay,
        viz,
        stats: a.stats.clone(),
        realtime: a.realtime.clone(),
        faults: a.faults,
    })
}

/// The slave's impedance gains from its configuration file (`--remote-config`).
fn remote_gains(path: &PathBuf) -> Result<([f64; 6], [f64; 6])> {
    #[derive(serde::Deserialize)]
    struct Imp {
        impedance: Gains,
    }
    #[derive(serde::Deserialize)]
    struct Gains {
        stiffness: [f64; 6],
        damping: [f64; 6],
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {path:?}"))?;
    let v: toml::Value = toml::from_str(&text).with_context(|| format!("parsing {path:?}"))?;
    let imp: Imp = v
        .try_into()
        .with_context(|| format!("{path:?}: [impedance] stiffness and damping"))?;
    Ok((imp.impedance.stiffness, imp.impedance.damping))
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::CheckConfig { file } => {
            let cfg = OperatorConfig::from_file(&file)?;
            println!("{}", toml::to_string_pretty(&cfg)?);
        }
        Command::Run(a) => {
            let o = options(&a)?;
            eprintln!(
                "operator site: connecting to {}, keys {}/…; {}",
                o.session.connect.join(", "),
                o.prefix,
                o.session.security.describe()
            );
            if o.session.security.insecure {
                eprintln!("operator site: WARNING: --insecure: no mutual TLS or peer identity on an endpoint other machines can reach");
            }
            let s = operator_site::run::run(o)?;
            let text = serde_json::to_string_pretty(&s)?;
            println!("{text}");
            if let Some(p) = a.summary {
                std::fs::write(&p, text).with_context(|| format!("writing {p:?}"))?;
            }
        }
        Command::Demo(mut a) => {
            let port = teleop_link::transport::free_port()?;
            let endpoint = format!("tcp/127.0.0.1:{port}");
            a.connect = vec![endpoint.clone()];
            a.prefix = format!("teleop/demo-{}", std::process::id());
            // Rerun: each site writes its own file (one recording id: the
            // viewer opening both shows one scene), or both talk to one viewer.
            let requested: teleop_site::viz::Sink = a
                .rerun
                .as_deref()
                .unwrap_or("save=demo.rrd")
                .parse()
                .map_err(anyhow::Error::msg)?;
            let (operator_sink, remote_sink, files) = match &requested {
                teleop_site::viz::Sink::Save(p) => {
                    let stem = p.with_extension("");
                    let f = |site: &str| format!("{}-{site}.rrd", stem.display());
                    (
                        format!("save={}", f("operator")),
                        format!("save={}", f("remote")),
                        Some((f("operator"), f("remote"))),
                    )
                }
                teleop_site::viz::Sink::Spawn => ("spawn".into(), "connect".into(), None),
                teleop_site::viz::Sink::Connect(None) => ("connect".into(), "connect".into(), None),
                teleop_site::viz::Sink::Connect(Some(u)) => {
                    (format!("connect={u}"), format!("connect={u}"), None)
                }
                teleop_site::viz::Sink::Off => ("off".into(), "off".into(), None),
            };
            a.rerun = Some(operator_sink);
            let recording_id = a
                .recording_id
                .clone()
                .unwrap_or_else(|| format!("teleop-demo-{}", std::process::id()));
            a.recording_id = Some(recording_id.clone());
            let mut o = options(&a)?;
            let duration = o
                .duration
                .or(o.scenario.as_ref().map(|s| s.duration))
                .unwrap_or(6.0);
            o.duration = Some(duration);
            let scenario = a
                .scenario
                .clone()
                .or(o.config.scenario.clone().map(PathBuf::from));
            let remote_bin = std::env::current_exe()?.with_file_name("remote-site");
            anyhow::ensure!(remote_bin.is_file(), "the demo starts {remote_bin:?}; build it first (cargo build --release -p remote-site)");
            let remote_summary =
                std::env::temp_dir().join(format!("remote-summary-{}.json", std::process::id()));
            let mut cmd = Process::new(&remote_bin);
            cmd.args([
                "run",
                "--listen",
                &endpoint,
                "--prefix",
                &a.prefix,
                "--duration",
            ])
            .arg(format!("{}", duration + 1.0))
            .arg("--summary")
            .arg(&remote_summary)
            .args([
                "--delay-ms",
                &a.delay_ms.to_string(),
                "--jitter-ms",
                &a.jitter_ms.to_string(),
                "--loss",
                &a.loss.to_string(),
                "--seed",
                &(a.seed + 1).to_string(),
            ])
            .stdout(Stdio::null());
            if let Some(m) = &a.passivity {
                cmd.args(["--passivity", m]);
            }
            cmd.args(["--rerun", &remote_sink, "--recording-id", &recording_id]);
            cmd.args(a.realtime.to_args());
            if let Some(s) = &scenario {
                cmd.arg("--scenario").arg(s);
            }
            let mut child = cmd
                .spawn()
                .with_context(|| format!("starting {remote_bin:?}"))?;
            eprintln!(
                "demo: remote site (pid {}) on {endpoint}, operator site connecting; {duration} s of {}",
                child.id(),
                scenario
                    .as_ref()
                    .map_or("free motion".into(), |p| p.display().to_string())
            );
            let s = operator_site::run::run(o);
            let status = child.wait()?;
            let s = s?;
            let remote: serde_json::Value = std::fs::read_to_string(&remote_summary)
                .ok()
                .and_then(|t| serde_json::from_str(&t).ok())
                .unwrap_or(serde_json::Value::Null);
            let _ = std::fs::remove_file(&remote_summary);
            println!("demo summary (both sites, real Zenoh sessions over loopback TCP)");
            println!(
                "  tracking error          rms {:.2} mm, max {:.2} mm",
                s.tracking_rms_m * 1e3,
                s.tracking_max_m * 1e3
            );
            println!("  contact force (slave)   peak {:.2} N", s.contact_peak_n);
            println!("  force felt (operator)   peak {:.2} N", s.felt_peak_n);
            println!(
                "  round trip              p50 {:.2} ms, p99 {:.2} ms",
                s.round_trip_p50_ms, s.round_trip_p99_ms
            );
            let r = |k: &str| remote["passivity"][k].as_f64().unwrap_or(f64::NAN);
            let created =
                s.passivity.energy_out + r("energy_out") - s.passivity.energy_in - r("energy_in");
            println!(
                "  passivity ({:<4})        channel created {:+.3} J; dissipated operator {:.3} J, remote yielded {} ticks",
                s.passivity_mode,
                created,
                s.passivity.dissipated,
                remote["passivity"]["active_steps"]
            );
            println!(
                "  late ticks              operator {}, remote {}",
                s.late_ticks, remote["late_ticks"]
            );
            let c = &s.clock_sync;
            if let (Some(theta), Some(up), Some(down)) =
                (c.remote_offset_ms, c.up_delay_ms, c.down_delay_ms)
            {
                println!(
                    "  clocks and delays       remote clock {theta:+.1} ms from ours; one way {up:.1} ms out, {down:.1} ms back (NTP exchange)"
                );
            }
            let remote_rejected: u64 = remote["rejected"]
                .as_object()
                .map(|m| {
                    m.iter()
                        .filter(|(k, _)| *k != "accepted" && *k != "other_sender")
                        .filter_map(|(_, v)| v.as_u64())
                        .sum()
                })
                .unwrap_or(0);
            println!(
                "  rejected messages       operator {}, remote {}",
                s.rejected.rejected(),
                remote_rejected
            );
            let all = serde_json::json!({
                "operator": s,
                "remote": remote,
                "remote_exit": status.code(),
                "channel_created_j": created,
            });
            let path = a
                .summary
                .unwrap_or_else(|| PathBuf::from("demo-summary.json"));
            std::fs::write(&path, serde_json::to_string_pretty(&all)?)
                .with_context(|| format!("writing {path:?}"))?;
            println!("  summary written to {path:?}");
            if let Some((op, re)) = files {
                println!("  Rerun recording: {op} and {re} (one recording id); open both with");
                println!("    rerun {op} {re}        (viewer: pip install rerun-sdk==0.36.3)");
            }
        }
    }
    Ok(())
}
