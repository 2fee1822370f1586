//! The slave as a Franka FR3 over the Franka Control Interface (FCI),
//! through franka-rs (a Rust FCI client, libfranka's protocol v10).
//!
//! What differs from the simulated plants, and how this driver meets it:
//!
//! - **The robot clocks the loop.** It sends a state every millisecond and
//!   expects the torque for it before the next; [`ArmIo::clocks_the_loop`]
//!   tells the site loop not to keep a timer of its own, and
//!   [`ArmIo::wait_cycle`] blocks until the robot's next state. A late
//!   answer is the robot's to count (its `control_command_success_rate`,
//!   in the summary), not this driver's to hide.
//! - **Torques without gravity.** The robot adds its own gravity
//!   compensation; [`ArmIo::adds_gravity`] makes the node leave the
//!   controller's g(q) out of what it writes (`RemoteNode::tick`).
//! - **The torque-rate limit** libfranka's control loops apply (1 000 N·m/s
//!   per joint against the robot's last commanded torque `tau_J_d`) is
//!   applied here too, as libfranka's `limitRate`.
//! - **No wrist sensor**: the robot's estimate of the external wrench at its
//!   stiffness frame K (`K_F_ext_hat_K`), its mean over the first 0.1 s
//!   removed, is the wrist wrench (no reading in that first 0.1 s).
//! - **The model is the one the robot serves** (v10's robot-model command),
//!   and the start is where the arm is.
//! - **Faults**: a lost connection ends the run with an error naming the
//!   robot's address; a reflex (the robot aborts the motion: a limit, a
//!   collision, a torque discontinuity, lost commands) too, unless `[arm]
//!   error_recovery` is on: then the robot's automatic error recovery runs
//!   (at most once a second), the slave holds, and torque control starts
//!   again.

use std::time::{Duration, Instant};

use nalgebra::{DVector, Vector3};
use serde::{Deserialize, Serialize};
use teleop_core::arm_io::{ArmFault, ArmIo, JointState, WristWrench};
use teleop_core::{ChainSpec, Model};

/// The FR3's joints.
pub const JOINTS: usize = 7;
/// States averaged for the external wrench's bias at start (0.1 s).
const BIAS_STATES: u32 = 100;
/// The least time between two automatic error recoveries (s).
const RECOVERY_INTERVAL: f64 = 1.0;

/// What the robot did over a run (the remote's summary, `robot`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FrankaReport {
    /// The address the driver connected to.
    pub address: String,
    /// The FCI protocol the robot spoke.
    pub fci_version: String,
    /// States received (one per robot cycle read).
    pub states: u64,
    /// The longest time between two states read (ms): a stall of this
    /// site, or of the robot.
    pub max_cycle_ms: f64,
    /// The lowest `control_command_success_rate` the robot reported (1:
    /// every command in time).
    pub min_success_rate: f64,
    /// Reflexes (aborted motions), each named, and recoveries run.
    pub reflexes: Vec<String>,
    pub recoveries: u64,
    /// Torque commands the rate limit changed.
    pub rate_limited: u64,
    /// The external wrench's bias removed at start (N, N·m; K frame).
    pub wrench_bias: [f64; 6],
}

/// A Franka arm under torque control.
pub struct FrankaArm {
    address: String,
    /// The connection lives as long as the program: torque control
    /// borrows it, and the driver holds both.
    robot: &'static franka::Robot,
    control: Option<franka::ActiveTorqueControl<'static>>,
    state: Box<franka::RobotState>,
    /// A state read this cycle and not yet answered.
    fresh: bool,
    last_read: Option<Instant>,
    error_recovery: bool,
    last_recovery: Option<Instant>,
    /// The reflex the slave holds for, until torque control runs again.
    reflex: Option<String>,
    bias_sum: [f64; 6],
    bias_n: u32,
    failure: Option<String>,
    stopped: bool,
    pub report: FrankaReport,
}

impl std::fmt::Debug for FrankaArm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrankaArm")
            .field("address", &self.address)
            .field("report", &self.report)
            .finish_non_exhaustive()
    }
}

/// Why the robot could not be used.
#[derive(Debug, thiserror::Error)]
#[error("the Franka robot at {address}: {what}: {source}")]
pub struct FrankaError {
    pub address: String,
    pub what: &'static str,
    #[source]
    pub source: Box<franka::FrankaError>,
}

/// The settings the driver takes from `[arm]`.
#[derive(Clone, Debug)]
pub struct FrankaSettings {
    pub address: String,
    pub error_recovery: bool,
    /// Joint torque (7) and Cartesian wrench (6) collision thresholds.
    pub collision_torque: [f64; 7],
    pub collision_wrench: [f64; 6],
    /// Refuse to start without a real-time kernel and scheduling
    /// (libfranka's default; `--realtime require`).
    pub enforce_realtime: bool,
}

impl FrankaSettings {
    /// libfranka's examples' collision thresholds.
    pub const COLLISION_TORQUE: [f64; 7] = [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0];
    pub const COLLISION_WRENCH: [f64; 6] = [20.0, 20.0, 20.0, 25.0, 25.0, 25.0];
}

impl FrankaArm {
    /// Connects, sets the collision thresholds and reads where the arm is.
    /// Returns the driver, the URDF the robot serves and its joint positions.
    pub fn connect(s: &FrankaSettings) -> Result<(Self, String, [f64; JOINTS]), FrankaError> {
        let err = |what| {
            let address = s.address.clone();
            move |source| FrankaError {
                address,
                what,
                source: Box::new(source),
            }
        };
        let realtime = if s.enforce_realtime {
            franka::RealtimeConfig::Enforce
        } else {
            franka::RealtimeConfig::Ignore
        };
        let robot = franka::Robot::new(&s.address, realtime).map_err(err("no connection"))?;
        let urdf = robot.robot_model().map_err(err("its model"))?;
        robot
            .set_collision_behavior_simple(
                s.collision_torque,
                s.collision_torque,
                s.collision_wrench,
                s.collision_wrench,
            )
            .map_err(err("collision thresholds refused"))?;
        let state = robot.read_once().map_err(err("no state"))?;
        let version = format!("{:?}", robot.fci_version());
        let q = state.q;
        let robot: &'static franka::Robot = Box::leak(Box::new(robot));
        Ok((
            Self {
                address: s.address.clone(),
                robot,
                control: None,
                state: Box::new(state),
                fresh: false,
                last_read: None,
                error_recovery: s.error_recovery,
                last_recovery: None,
                reflex: None,
                bias_sum: [0.0; 6],
                bias_n: 0,
                failure: None,
                stopped: false,
                report: FrankaReport {
                    address: s.address.clone(),
                    fci_version: version,
                    min_success_rate: 1.0,
                    ..Default::default()
                },
            },
            urdf,
            q,
        ))
    }

    /// A failed read or write: a reflex holds (and recovers, if allowed),
    /// anything else ends the run.
    fn fault(&mut self, e: franka::FrankaError) {
        self.control = None;
        self.fresh = false;
        match e {
            franka::FrankaError::Control(x) => {
                // Errors print as `["name", …]`: the names, comma-separated.
                let errors = x
                    .last_motion_errors
                    .to_string()
                    .replace(['[', ']', '"'], "");
                let named = if errors.trim().is_empty() {
                    x.message.clone()
                } else {
                    errors
                };
                tracing::error!(
                    "remote site: the Franka robot at {} aborted the motion (a reflex): {named}",
                    self.address
                );
                self.report.reflexes.push(named.clone());
                if self.error_recovery {
                    self.reflex = Some(named);
                } else {
                    self.failure = Some(format!(
                        "the Franka robot at {} stopped with a reflex: {named} (`[arm] error_recovery = true` recovers and holds)",
                        self.address
                    ));
                }
            }
            other => {
                self.failure = Some(format!(
                    "the Franka robot at {}: {other} (the connection is lost)",
                    self.address
                ));
            }
        }
    }

    /// After a reflex: the robot's automatic error recovery, at most once
    /// per [`RECOVERY_INTERVAL`].
    fn recover(&mut self) {
        if self
            .last_recovery
            .is_some_and(|t| t.elapsed().as_secs_f64() < RECOVERY_INTERVAL)
        {
            return;
        }
        self.last_recovery = Some(Instant::now());
        match self.robot.automatic_error_recovery() {
            Ok(()) => {
                self.report.recoveries += 1;
                tracing::warn!(
                    "remote site: the Franka robot at {} recovered; torque control starts again (the slave holds)",
                    self.address
                );
                self.reflex = None;
            }
            Err(e) => tracing::warn!(
                "remote site: the Franka robot at {}: error recovery refused: {e}",
                self.address
            ),
        }
    }

    fn took(&mut self, state: franka::RobotState) {
        let now = Instant::now();
        if let Some(t) = self.last_read {
            self.report.max_cycle_ms = self.report.max_cycle_ms.max((now - t).as_secs_f64() * 1e3);
        }
        self.last_read = Some(now);
        self.report.states += 1;
        if self.control.is_some() {
            self.report.min_success_rate = self
                .report
                .min_success_rate
                .min(state.control_command_success_rate);
        }
        if self.bias_n < BIAS_STATES {
            for (s, v) in self.bias_sum.iter_mut().zip(state.K_F_ext_hat_K) {
                *s += v;
            }
            self.bias_n += 1;
            if self.bias_n == BIAS_STATES {
                self.report.wrench_bias = self.bias_sum.map(|s| s / BIAS_STATES as f64);
            }
        }
        *self.state = state;
        self.fresh = true;
    }
}

impl ArmIo for FrankaArm {
    fn dof(&self) -> usize {
        JOINTS
    }

    fn clocks_the_loop(&self) -> bool {
        true
    }

    fn adds_gravity(&self) -> bool {
        true
    }

    fn wait_cycle(&mut self) {
        if self.stopped || self.failure.is_some() {
            self.fresh = false;
            // Nothing to wait for: the loop paces itself on the robot's
            // period until it ends.
            std::thread::sleep(Duration::from_millis(1));
            return;
        }
        if self.reflex.is_some() {
            self.recover();
        }
        if self.control.is_none() && self.reflex.is_none() {
            match self.robot.start_torque_control() {
                Ok(c) => self.control = Some(c),
                Err(e) => return self.fault(e),
            }
        }
        let read = match &mut self.control {
            Some(c) => c.read_once().map(|(s, _)| s),
            // Holding for a reflex: the robot's state, outside a motion.
            None => self.robot.read_once(),
        };
        match read {
            Ok(s) => self.took(s),
            Err(e) => self.fault(e),
        }
    }

    fn read_state(&mut self, state: &mut JointState) -> Result<(), ArmFault> {
        if !self.fresh {
            return Err(ArmFault::NoState);
        }
        for i in 0..JOINTS {
            state.q[i] = self.state.q[i];
            state.qd[i] = self.state.dq[i];
        }
        Ok(())
    }

    fn read_wrist_wrench(&mut self) -> Option<WristWrench> {
        if self.bias_n < BIAS_STATES {
            return None;
        }
        let w = &self.state.K_F_ext_hat_K;
        let b = &self.report.wrench_bias;
        Some(WristWrench {
            wrench_in_sensor: teleop_core::Wrench {
                force: Vector3::new(w[0] - b[0], w[1] - b[1], w[2] - b[2]),
                torque: Vector3::new(w[3] - b[3], w[4] - b[4], w[5] - b[5]),
            },
        })
    }

    fn write_torques(&mut self, tau: &DVector<f64>) -> Result<(), ArmFault> {
        if tau.len() != JOINTS {
            return Err(ArmFault::DofMismatch {
                expected: JOINTS,
                found: tau.len(),
            });
        }
        if !tau.iter().all(|t| t.is_finite()) {
            return Err(ArmFault::NonFiniteCommand);
        }
        if self.stopped {
            return Err(ArmFault::Stopped);
        }
        if self.reflex.is_some() {
            // The robot holds itself until it recovers.
            return Ok(());
        }
        let (Some(c), true) = (&mut self.control, self.fresh) else {
            return Err(ArmFault::NoState);
        };
        self.fresh = false;
        let mut wanted = [0.0; JOINTS];
        for (w, t) in wanted.iter_mut().zip(tau.iter()) {
            *w = *t;
        }
        let limited =
            franka::limit_rate_torques(&franka::MAX_TORQUE_RATE, &wanted, &self.state.tau_J_d)
                .map_err(|_| ArmFault::NonFiniteCommand)?;
        if limited != wanted {
            self.report.rate_limited += 1;
        }
        match c.write_once(&franka::Torques::new(limited)) {
            Ok(()) => Ok(()),
            Err(e) => {
                self.fault(e);
                Err(ArmFault::NoState)
            }
        }
    }

    fn stop(&mut self) -> Result<(), ArmFault> {
        self.stopped = true;
        if let Some(mut c) = self.control.take() {
            // The motion ends; the robot's own controller holds the arm.
            c.write_once(&franka::motion_finished(franka::Torques::new(
                [0.0; JOINTS],
            )))
            .map_err(|_| ArmFault::Stopped)?;
        }
        Ok(())
    }

    fn holds_itself(&self) -> Option<&str> {
        self.reflex.as_deref()
    }

    fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }
}

/// The slave for `driver = "franka"`: the robot at `arm.robot` connected, its model (the URDF it
/// serves) and where it stands, the start.
pub fn connect_slave(
    arm: &teleop_site::config_file::ArmSection,
    chain: &ChainSpec,
    enforce_realtime: bool,
) -> anyhow::Result<(FrankaArm, Model, DVector<f64>)> {
    let address = arm.robot.clone().ok_or_else(|| {
        anyhow::anyhow!(
            "arm.driver = \"franka\" needs the robot's address: `--robot HOST[:PORT]` or `[arm] robot = \"HOST[:PORT]\"`"
        )
    })?;
    let fixed = |v: &Option<Vec<f64>>, field: &str, default: &[f64]| -> anyhow::Result<Vec<f64>> {
        let v = v.clone().unwrap_or_else(|| default.to_vec());
        anyhow::ensure!(
            v.len() == default.len() && v.iter().all(|x| x.is_finite() && *x > 0.0),
            "arm.{field} = {v:?}: {} positive numbers",
            default.len()
        );
        Ok(v)
    };
    let torque = fixed(
        &arm.collision_torque,
        "collision_torque",
        &FrankaSettings::COLLISION_TORQUE,
    )?;
    let wrench = fixed(
        &arm.collision_wrench,
        "collision_wrench",
        &FrankaSettings::COLLISION_WRENCH,
    )?;
    let settings = FrankaSettings {
        address: address.clone(),
        error_recovery: arm.error_recovery,
        collision_torque: torque.try_into().expect("checked length"),
        collision_wrench: wrench.try_into().expect("checked length"),
        enforce_realtime,
    };
    tracing::info!("remote site: connecting to the Franka robot at {address}");
    let (robot, urdf, q) = FrankaArm::connect(&settings)?;
    // The FR3's URDF has sensor links beside the chain: its flange is the tip.
    let chain = match &chain.tip {
        None if urdf.contains("\"link8\"") => ChainSpec::new(chain.base.as_deref(), Some("link8")),
        _ => chain.clone(),
    };
    let model = Model::from_urdf_str(&urdf, &chain, None)
        .map_err(|e| anyhow::anyhow!("the URDF the Franka robot at {address} serves: {e}"))?;
    tracing::info!(
        "remote site: Franka robot at {address}, FCI {}: its model `{}` ({} joints), standing at q = {:.3?}",
        robot.report.fci_version,
        model.name,
        model.nv(),
        q
    );
    Ok((robot, model, DVector::from_row_slice(&q)))
}
