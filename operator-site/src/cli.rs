//! The operator site's command line: the shared groups of `teleop-site`
//! and what only the operator site has.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use teleop_site::cli::{OnOff, SiteArgs, SiteDefaults};
use teleop_site::config_file::{ArmDriver, Role};

use crate::io::hand::Hand;
use crate::master::adaptive::AdaptiveMode;

use crate::config::OperatorConfig;
use crate::run::RunOptions;

/// The operator site's defaults for the shared groups.
pub const DEFAULTS: SiteDefaults = SiteDefaults {
    site: "operator",
    config: "config/operator.toml",
    urdf: "robots/master6.urdf",
    listen: &[],
    connect: &["tcp/127.0.0.1:7450"],
};

#[derive(Parser, Debug)]
#[command(
    name = "operator-site",
    version,
    about = "The operator site: probe-method master, mapping between dissimilar arms, clutch",
    after_help = "`operator-site demo` runs both sites on this machine; docs/TWO_MACHINES.md for two."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run the operator site with the simulated master and operator.
    Run(Box<RunArgs>),
    /// One command, both sites on this machine as separate Zenoh sessions over
    /// loopback TCP (the remote site as a child process): the shipped arms
    /// (or --urdf for the master, --slave-urdf for the slave), the wall
    /// scenario; prints and writes the summary.
    Demo(Box<DemoArgs>),
    /// Load and validate an operator-site configuration file for a master
    /// arm, then print what the site would run with: every default filled
    /// in, the start chosen from the arm and why (the scale and the
    /// boundary follow from the slave's reach at session start).
    CheckConfig(CheckConfigArgs),
}

/// Options of `operator-site check-config`.
#[derive(Args, Debug)]
pub struct CheckConfigArgs {
    /// TOML file, e.g. config/operator.toml.
    pub file: PathBuf,
    #[command(flatten)]
    pub arm: teleop_site::cli::ArmArgs,
}

impl CheckConfigArgs {
    /// The configuration with the master's start written in, and a header
    /// that says where each choice came from.
    pub fn report(&self) -> Result<String> {
        let mut config = OperatorConfig::from_file(&self.file)?;
        let (urdf, model) = self.arm.load(&DEFAULTS)?;
        let master = crate::arm_setup::MasterArm::resolve(&model, &config)
            .map_err(|e| anyhow::anyhow!("{} with {}: {e}", self.file.display(), urdf.display()))?;
        config.arm.start = master.start.as_slice().to_vec();
        let mut out = teleop_site::cli::check_config_header(
            &self.file,
            "master",
            &urdf,
            &model,
            &master.to_string(),
        );
        let open = |set: bool| {
            if set {
                "from the configuration"
            } else {
                "set at session start from the slave's reach and shoulder"
            }
        };
        out += &format!(
            "#   scale      {}\n#   boundary   {}\n",
            open(config.mapping.position_scale.is_some()),
            open(config.boundary.center.is_some() && config.boundary.radius.is_some())
        );
        out += &toml::to_string_pretty(&config)?;
        Ok(out)
    }
}

/// Options of `operator-site demo`: those of `run` (`--urdf` and `--tip`
/// name the master), and the slave the remote site is started with.
#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// The slave's URDF for the remote site [robots/slave7.urdf].
    #[arg(long, value_name = "FILE")]
    pub slave_urdf: Option<PathBuf>,
    /// The slave's tip link [the only leaf].
    #[arg(long, value_name = "LINK")]
    pub slave_tip: Option<String>,
    /// The remote's tick locked to the phase of the commands (`remote-site run --phase-lock`) [on].
    #[arg(long, value_enum)]
    pub phase_lock: Option<OnOff>,
    /// The slave's driver (`remote-site run --driver`): sim, mujoco (a
    /// remote-site built with `--features mujoco`) or franka (an FR3 over
    /// FCI at `--robot`) [sim]. (`--plant` is the same option.)
    #[arg(long, value_enum, value_name = "DRIVER", alias = "plant")]
    pub slave: Option<ArmDriver>,
    /// The Franka robot's address for `--slave franka` (`remote-site run
    /// --robot`), HOST[:PORT].
    #[arg(long, value_name = "HOST[:PORT]")]
    pub robot: Option<String>,
    /// A run with faults (or an unstable channel) still exits 0: for runs
    /// that provoke them on purpose. The verdict is printed either way.
    #[arg(long)]
    pub expect_faults: bool,
    #[command(flatten)]
    pub run: RunArgs,
}

/// Options of `operator-site run` and `demo`.
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Take the slave's task gains (eq. 3.15) from this remote-site
    /// configuration instead of asking the remote site at session start.
    #[arg(long, value_name = "FILE")]
    pub remote_config: Option<PathBuf>,
    /// How long to wait for the remote site's session-start answer (s).
    #[arg(long, default_value_t = 10.0, value_name = "SECONDS")]
    pub info_timeout: f64,
    /// Adaptive impedance (report §3.3): estimate the hand's stiffness at
    /// the handle (off | estimate | apply: also give it to the slave)
    /// [the configuration's `adaptive.mode`, off].
    #[arg(long, value_enum, value_name = "MODE")]
    pub adaptive: Option<AdaptiveMode>,
    /// The master: sim (the simulated arm, a simulated hand on it) or
    /// haptic-ros2 (a Cartesian haptic device through its own ROS 2 driver;
    /// `[device]` in the configuration; no simulated hand) [the config's
    /// `arm.driver`, sim].
    #[arg(long, value_enum, value_name = "DRIVER")]
    pub driver: Option<ArmDriver>,
    /// What moves the simulated master's hand: sim (the scenario alone),
    /// ros2-twist (a geometry_msgs/msg/Twist stream on `cmd_vel`, e.g.
    /// teleop_twist_keyboard or joy), keyboard (keys in this terminal). With
    /// a person's input the configuration's scenario is not run (`--scenario`
    /// still is).
    #[arg(long, value_enum, default_value_t = Hand::Sim)]
    pub hand: Hand,
    /// `--hand ros2-twist`: metres the hand's intent moves per metre of the Twist's linear part, > 0.
    #[arg(long, default_value_t = 0.2, value_name = "S")]
    pub twist_scale: f64,
    /// `--hand keyboard`: the intent's move per key press (m), > 0.
    #[arg(long, default_value_t = 0.01, value_name = "M")]
    pub key_step: f64,
    /// `--hand keyboard` and `ros2-twist`: the fastest the hand's intent
    /// follows the device (m/s, master frame), > 0: key presses and Twists
    /// move a target the intent walks to at this speed.
    #[arg(long, default_value_t = teleop_sim::operator::DEFAULT_INTENT_SPEED, value_name = "M/S")]
    pub intent_speed: f64,
    /// No status line while the run runs (on a terminal rewritten twice a
    /// second, otherwise one line every 2 s on standard error).
    #[arg(long)]
    pub no_progress: bool,
    /// The options both sites share (last, so that `--help` lists this
    /// site's own first, under Options).
    #[command(flatten)]
    pub site: SiteArgs,
}

impl RunArgs {
    /// The scenario to run: `--scenario`, else the configuration's.
    pub fn scenario_path(&self, config: &OperatorConfig) -> Option<PathBuf> {
        self.site
            .run
            .scenario
            .clone()
            .or(config.scenario.clone().map(PathBuf::from))
    }

    /// The configuration file with the options laid over it, checked.
    pub fn options(&self) -> Result<RunOptions> {
        for (name, v) in [
            ("--twist-scale", self.twist_scale),
            ("--key-step", self.key_step),
            ("--intent-speed", self.intent_speed),
        ] {
            anyhow::ensure!(
                v.is_finite() && v > 0.0,
                "{name} {v}: must be finite and > 0"
            );
        }
        let a = &self.site;
        a.validate()?;
        anyhow::ensure!(
            self.info_timeout.is_finite() && self.info_timeout > 0.0,
            "--info-timeout {}: must be a positive number of seconds",
            self.info_timeout
        );
        let config_path = a.run.config_path(&DEFAULTS);
        let mut config = OperatorConfig::from_file(&config_path)?;
        if let Some(m) = a.link.passivity {
            config.passivity.mode = m;
        }
        if let Some(m) = self.adaptive {
            config.adaptive.mode = m;
        }
        if let Some(d) = self.driver {
            config.arm.driver = d;
        }
        config
            .arm
            .driver
            .check_for(Role::Master)
            .map_err(|e| anyhow::anyhow!("{}: {e}", config_path.display()))?;
        let haptic = config.arm.driver == ArmDriver::HapticRos2;
        anyhow::ensure!(
            !haptic || self.hand == Hand::Sim,
            "--hand {:?} with the haptic-ros2 driver: the device is the master, there is no simulated hand to move",
            self.hand
        );
        config.ros2 = a.ros2.over(config.ros2)?;
        let security = a.security.over_file(&config.security, &config_path)?;
        let slave_gains = self
            .remote_config
            .as_deref()
            .map(remote_gains)
            .transpose()?;
        // A person at a device drives the hand: the configuration's scripted
        // scenario would fight them (an explicit --scenario still runs).
        let path = if haptic {
            anyhow::ensure!(
                self.site.run.scenario.is_none(),
                "--scenario with the haptic-ros2 driver: the master is the haptic device, there is no simulated hand to run it"
            );
            anyhow::ensure!(
                config.adaptive.mode == AdaptiveMode::Off,
                "adaptive.mode {:?} with the haptic-ros2 driver: adaptive impedance needs the hand's force on the handle, which a haptic device's driver does not publish (set it off)",
                config.adaptive.mode
            );
            None
        } else if self.hand == Hand::Sim {
            self.scenario_path(&config)
        } else {
            self.site.run.scenario.clone()
        };
        let scenario = match path {
            Some(p) => {
                let file = teleop_site::shipped::read(&p)?;
                Some(teleop_sim::Scenario::from_toml(&file.text, &file.origin)?)
            }
            None => None,
        };
        Ok(RunOptions {
            config,
            urdf: a.arm.urdf_path(&DEFAULTS),
            chain: a.arm.chain(),
            slave_gains,
            info_timeout: self.info_timeout,
            scenario,
            session: a.link.session(&DEFAULTS, security),
            prefix: a.link.prefix.clone(),
            duration: a.run.duration,
            delay: a.link.delay(),
            viz: a.viz.settings(&a.link.prefix),
            stats: a.stats.clone(),
            realtime: a.realtime.clone(),
            faults: a.faults,
            hand: self.hand,
            twist_scale: self.twist_scale,
            key_step: self.key_step,
            intent_speed: self.intent_speed,
            progress: !self.no_progress,
        })
    }
}

/// The slave's impedance gains from its configuration file (`--remote-config`).
fn remote_gains(path: &Path) -> Result<([f64; 6], [f64; 6])> {
    #[derive(serde::Deserialize)]
    struct Imp {
        impedance: Gains,
    }
    #[derive(serde::Deserialize)]
    struct Gains {
        stiffness: [f64; 6],
        damping: [f64; 6],
    }
    let file = teleop_site::shipped::read(path)?;
    let v: toml::Value =
        toml::from_str(&file.text).with_context(|| format!("parsing {}", file.origin))?;
    let imp: Imp = v.try_into().with_context(|| {
        format!(
            "{}: --remote-config needs [impedance] stiffness and damping written in the file \
             (the remote site derives them from its arm otherwise; \
             `remote-site check-config FILE --urdf …` prints them)",
            file.origin
        )
    })?;
    Ok((imp.impedance.stiffness, imp.impedance.damping))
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
