//! The command-line groups both site programs flatten (zenoh's `CommonArgs`
//! pattern): each flag is declared once, here. Where the two sites differ in
//! a default (the URDF, the configuration, which side listens), the group
//! leaves it unset and [`SiteDefaults`] fills it in.

use std::path::{Path, PathBuf};

use clap::Args;
use teleop_link::delay::DelaySettings;
use teleop_link::passivity::PassivityMode;
use teleop_link::security::SecuritySettings;
use teleop_link::site_clock::LinkFaults;
use teleop_link::Invalid;

use crate::interval_stats::StatsArgs;
use crate::realtime::RealtimeArgs;

/// What differs between the two sites' defaults.
#[derive(Clone, Copy, Debug)]
pub struct SiteDefaults {
    /// `operator` or `remote`: names the site in logs.
    pub site: &'static str,
    pub config: &'static str,
    pub urdf: &'static str,
    pub listen: &'static [&'static str],
    pub connect: &'static [&'static str],
}

/// Every option of `run` both programs share.
#[derive(Args, Clone, Debug, Default)]
pub struct SiteArgs {
    #[command(flatten)]
    pub run: RunSpec,
    #[command(flatten)]
    pub arm: ArmArgs,
    #[command(flatten)]
    pub link: LinkArgs,
    #[cfg(feature = "viz")]
    #[command(flatten)]
    pub viz: VizArgs,
    #[command(flatten)]
    pub security: SecurityArgs,
    #[command(flatten)]
    pub stats: StatsArgs,
    #[command(flatten)]
    pub realtime: RealtimeArgs,
    #[command(flatten)]
    pub faults: LinkFaults,
    #[command(flatten)]
    pub ros2: crate::ros2::Ros2Args,
}

impl SiteArgs {
    /// Checks every range the groups have; an error names the option.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.link.delay().validate()?;
        self.faults.validate()?;
        teleop_link::security::validate_prefix(&self.link.prefix)?;
        validate_duration(self.run.duration)?;
        Ok(())
    }
}

/// The run: configuration, scenario, length, summary.
#[derive(Args, Clone, Debug, Default)]
pub struct RunSpec {
    /// Site configuration (TOML) [config/operator.toml at the operator site,
    /// config/remote.toml at the remote site].
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Scenario (TOML): the simulated operator's hand at the operator site
    /// [the config's `scenario`], the walls in front of the slave at the
    /// remote site [none].
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Run length (s) [operator: the scenario's; remote: until killed].
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Also write the run's summary (JSON) to this file.
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
}

impl RunSpec {
    pub fn config_path(&self, d: &SiteDefaults) -> PathBuf {
        self.config.clone().unwrap_or_else(|| d.config.into())
    }
}

/// The arm: its URDF and the chain in it.
#[derive(Args, Clone, Debug, Default)]
#[command(next_help_heading = "Arm")]
pub struct ArmArgs {
    /// Arm URDF [robots/master6.urdf at the operator site, robots/slave7.urdf
    /// at the remote site].
    #[arg(long, value_name = "FILE")]
    pub urdf: Option<PathBuf>,
    /// Base link [the URDF root].
    #[arg(long, value_name = "LINK")]
    pub base: Option<String>,
    /// Tip link: the tool or the handle [the only leaf].
    #[arg(long, value_name = "LINK")]
    pub tip: Option<String>,
}

impl ArmArgs {
    pub fn urdf_path(&self, d: &SiteDefaults) -> PathBuf {
        self.urdf.clone().unwrap_or_else(|| d.urdf.into())
    }

    /// The chain these options name (base and tip links).
    pub fn chain(&self) -> teleop_core::ChainSpec {
        teleop_core::ChainSpec::new(self.base.as_deref(), self.tip.as_deref())
    }

    /// The URDF these options name (or the site's) and the model of its chain.
    pub fn load(
        &self,
        d: &SiteDefaults,
    ) -> Result<(PathBuf, teleop_core::Model), crate::shipped::ModelLoadError> {
        let urdf = self.urdf_path(d);
        let model = crate::shipped::load_model(&urdf, &self.chain())?;
        Ok((urdf, model))
    }
}

/// The link: Zenoh endpoints, the cell's key prefix, inserted faults, passivity.
#[derive(Args, Clone, Debug, Default)]
#[command(next_help_heading = "Link")]
pub struct LinkArgs {
    /// Zenoh endpoints to listen on [remote: tcp/127.0.0.1:7450, this machine
    /// only; operator: none]. For an operator on another machine listen on
    /// e.g. tls/0.0.0.0:7450 with --tls-ca/--tls-cert/--tls-key and
    /// --peer-identity (or pass --insecure). (7447 is left to a Zenoh
    /// router: rmw_zenoh's, docs/ROS2.md.)
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to: the other site or a router [operator:
    /// tcp/127.0.0.1:7450; remote: none].
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh JSON5 configuration read first (routers, anything the options
    /// here do not set).
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Key-expression prefix of this cell (both sites use the same).
    #[arg(long, default_value = "teleop/cell1")]
    pub prefix: String,
    /// Enable multicast scouting.
    #[arg(long)]
    pub multicast: bool,
    /// Run as a Zenoh client of the router(s) in --connect (a lab's or a
    /// fleet's; docs/TWO_MACHINES.md) instead of a peer: listens nowhere.
    #[arg(long)]
    pub client: bool,
    /// Delay inserted in this site's receive path (ms), 0..10000.
    #[arg(long, default_value_t = 0.0, value_name = "MS")]
    pub delay_ms: f64,
    /// Jitter half-width inserted in the receive path (ms).
    #[arg(long, default_value_t = 0.0, value_name = "MS")]
    pub jitter_ms: f64,
    /// Loss probability inserted in the receive path, 0..1.
    #[arg(long, default_value_t = 0.0)]
    pub loss: f64,
    /// Seed of the inserted jitter and loss.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Passivity layer of this site's port: auto (operator: on when the delay
    /// or the measured round trip exceeds `passivity.auto_threshold_ms`;
    /// remote: as the operator requests), on, off [the config's].
    #[arg(long, value_enum)]
    pub passivity: Option<PassivityMode>,
}

impl LinkArgs {
    /// The delay, jitter and loss to insert.
    pub fn delay(&self) -> DelaySettings {
        DelaySettings {
            delay_ms: self.delay_ms,
            jitter_ms: self.jitter_ms,
            loss: self.loss,
            seed: self.seed,
        }
    }

    /// The endpoints, the site's defaults where none are given.
    pub fn endpoints(&self, d: &SiteDefaults) -> (Vec<String>, Vec<String>) {
        let or = |given: &Vec<String>, default: &[&str]| {
            if given.is_empty() {
                default.iter().map(|s| s.to_string()).collect()
            } else {
                given.clone()
            }
        };
        // A client listens nowhere: the remote's default listen is a peer's.
        let listen = if self.client {
            self.listen.clone()
        } else {
            or(&self.listen, d.listen)
        };
        (listen, or(&self.connect, d.connect))
    }
}

#[cfg(feature = "zenoh")]
impl LinkArgs {
    /// The Zenoh session's settings: the endpoints (the site's defaults
    /// where none are given), the Zenoh file, multicast, and `security`.
    pub fn session(
        &self,
        d: &SiteDefaults,
        security: SecuritySettings,
    ) -> teleop_link::transport::SessionSettings {
        let (listen, connect) = self.endpoints(d);
        teleop_link::transport::SessionSettings {
            listen,
            connect,
            config_file: self.zenoh_config.clone(),
            multicast: self.multicast,
            security,
            client: self.client,
            ..Default::default()
        }
    }
}

/// The Rerun viewer.
#[cfg(feature = "viz")]
#[derive(Args, Clone, Debug, Default)]
#[command(next_help_heading = "Viewer")]
pub struct VizArgs {
    /// Rerun: off, spawn (start a viewer), connect[=URL] (a running viewer,
    /// default the local one), save=FILE.rrd [run: off; demo: save=demo.rrd,
    /// written as demo-operator.rrd and demo-remote.rrd].
    #[arg(long, value_name = "SINK")]
    pub rerun: Option<crate::viz::Sink>,
    /// Rerun recording id shared by both sites, so one viewer shows one scene [the prefix].
    #[arg(long, value_name = "ID")]
    pub recording_id: Option<String>,
}

#[cfg(feature = "viz")]
impl VizArgs {
    /// The logger's settings: the sink (off unless asked), the recording id
    /// (the cell's prefix unless given).
    pub fn settings(&self, prefix: &str) -> crate::viz::VizSettings {
        crate::viz::VizSettings {
            sink: self.rerun.clone().unwrap_or(crate::viz::Sink::Off),
            recording_id: self.recording_id.clone().unwrap_or_else(|| prefix.into()),
            ..Default::default()
        }
    }
}

/// An on/off switch on the command line (`--phase-lock on`), typed once for
/// every program that takes or forwards one.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnOff {
    On,
    Off,
}

impl OnOff {
    pub fn is_on(self) -> bool {
        self == OnOff::On
    }

    pub fn name(self) -> &'static str {
        match self {
            OnOff::On => "on",
            OnOff::Off => "off",
        }
    }
}

/// Checks a run length (`--duration`): a positive, finite number of seconds.
pub fn validate_duration(duration: Option<f64>) -> Result<(), Invalid> {
    match duration {
        Some(d) if !(d.is_finite() && d > 0.0) => Err(Invalid::new(
            "--duration",
            d,
            "must be a positive number of seconds",
        )),
        _ => Ok(()),
    }
}

/// The security options of both programs (`--tls-ca` …); each overrides the
/// configuration file's `[security]` field of the same name.
#[derive(Clone, Debug, Default, clap::Args)]
#[command(next_help_heading = "Security")]
pub struct SecurityArgs {
    /// CA certificate (PEM) that signed both sites' certificates: turns on mutual TLS
    /// (needs --tls-cert and --tls-key, and tls/ endpoints) [config's security.tls_ca].
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// This site's certificate (PEM) [config's security.tls_cert].
    #[arg(long, value_name = "FILE")]
    pub tls_cert: Option<PathBuf>,
    /// This site's private key (PEM) [config's security.tls_key].
    #[arg(long, value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
    /// Log in to the peer as this user (password from --password-file or $TELEOP_PASSWORD).
    #[arg(long, value_name = "NAME")]
    pub user: Option<String>,
    /// File whose first line is this site's password.
    #[arg(long, value_name = "FILE")]
    pub password_file: Option<PathBuf>,
    /// `user:password` lines this site accepts: peers must log in.
    #[arg(long, value_name = "FILE")]
    pub credentials: Option<PathBuf>,
    /// The one identity (certificate common name / user name) allowed to publish to this
    /// site: turns on Zenoh access control [config's security.peer_identity].
    #[arg(long, value_name = "NAME")]
    pub peer_identity: Option<String>,
    /// With --peer-identity: give other authenticated peers nothing, not even a view.
    #[arg(long)]
    pub no_observers: bool,
    /// Allow an endpoint other machines can reach without mutual TLS and a peer
    /// identity (a warning at start and in the summary).
    #[arg(long)]
    pub insecure: bool,
}

impl SecurityArgs {
    /// [`SecurityArgs::over`] the settings of the configuration file `path`,
    /// checked: an error names the field and where it may have come from.
    pub fn over_file(
        &self,
        file: &SecuritySettings,
        path: &Path,
    ) -> anyhow::Result<SecuritySettings> {
        let s = self.over(file);
        s.validate("security")
            .map_err(|e| anyhow::anyhow!("{e} (from --tls-*/--user/… or {})", path.display()))?;
        Ok(s)
    }

    /// The file's settings with these options laid over them.
    pub fn over(&self, file: &SecuritySettings) -> SecuritySettings {
        let mut s = file.clone();
        let pick = |cli: &Option<PathBuf>, f: &mut Option<PathBuf>| {
            if cli.is_some() {
                f.clone_from(cli);
            }
        };
        pick(&self.tls_ca, &mut s.tls_ca);
        pick(&self.tls_cert, &mut s.tls_cert);
        pick(&self.tls_key, &mut s.tls_key);
        pick(&self.password_file, &mut s.password_file);
        pick(&self.credentials, &mut s.credentials_file);
        if self.user.is_some() {
            s.user.clone_from(&self.user);
        }
        if self.peer_identity.is_some() {
            s.peer_identity.clone_from(&self.peer_identity);
        }
        if self.no_observers {
            s.observers = false;
        }
        s.insecure = self.insecure;
        s
    }
}

/// The header `check-config --urdf` prints above the configuration it
/// resolved: the file, the arm (`role`: master or slave) and its chain,
/// then `choices` (one choice per line) as comments.
pub fn check_config_header(
    file: &std::path::Path,
    role: &str,
    urdf: &std::path::Path,
    model: &teleop_core::Model,
    choices: &str,
) -> String {
    let mut out = format!(
        "# {} for {role} `{}` ({}, {} joints from {} to {}):\n",
        file.display(),
        model.name,
        urdf.display(),
        model.nv(),
        model.base_link,
        model.tip_link
    );
    for line in choices.lines() {
        out += &format!("#   {line}\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_durations_are_refused_naming_the_option() {
        assert_eq!(
            validate_duration(Some(f64::NAN)).unwrap_err().field,
            "--duration"
        );
        assert!(validate_duration(Some(-1.0)).is_err());
        assert!(validate_duration(Some(2.0)).is_ok() && validate_duration(None).is_ok());
    }

    #[test]
    fn endpoints_default_per_site_and_given_ones_replace_them() {
        let d = SiteDefaults {
            site: "remote",
            config: "config/remote.toml",
            urdf: "robots/slave7.urdf",
            listen: &["tcp/127.0.0.1:7447"],
            connect: &[],
        };
        let mut l = LinkArgs::default();
        assert_eq!(l.endpoints(&d), (vec!["tcp/127.0.0.1:7447".into()], vec![]));
        l.listen = vec!["tcp/127.0.0.1:9000".into()];
        assert_eq!(l.endpoints(&d).0, vec!["tcp/127.0.0.1:9000".to_string()]);
    }
}
