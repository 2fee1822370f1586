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
//!   robot's address, within [`STATE_TIMEOUT`] of the last state (the
//!   robot is read on a thread of its own: franka-rs waits a whole second,
//!   libfranka's UDP timeout, before it reports a silent robot); a reflex
//!   (the robot aborts the motion: a limit, a
//!   collision, a torque discontinuity, lost commands) too, unless `[arm]
//!   error_recovery` is on: then the robot's automatic error recovery runs
//!   (at most once a second), the slave holds, and torque control starts
//!   again.

mod link;

use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::time::{Duration, Instant};

use nalgebra::{DVector, Vector3};
use serde::{Deserialize, Serialize};
use teleop_core::arm_io::{ArmFault, ArmIo, JointState, WristWrench};
use teleop_core::{ChainSpec, Model};

use link::{robot_thread, FromRobot, ToRobot};

/// The FR3's joints.
pub const JOINTS: usize = 7;
/// States averaged for the external wrench's bias at start (0.1 s).
const BIAS_STATES: u32 = 100;
/// The least time between two automatic error recoveries (s).
const RECOVERY_INTERVAL: f64 = 1.0;
/// The longest wait for the robot's next state while it streams: past it
/// the robot is gone (it sends one every millisecond).
pub const STATE_TIMEOUT: Duration = Duration::from_millis(100);
/// The longest wait for a state when none is due yet: a motion starting,
/// an error recovery running (commands over TCP, not the 1 kHz stream).
const SLOW_TIMEOUT: Duration = Duration::from_secs(5);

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

/// A Franka arm under torque control. The robot is read and written on a
/// thread of its own ([`RobotLink`]); the control loop waits for its
/// states at most [`STATE_TIMEOUT`], whatever franka-rs waits.
pub struct FrankaArm {
    address: String,
    to_robot: SyncSender<ToRobot>,
    from_robot: Receiver<FromRobot>,
    state: Box<franka::RobotState>,
    /// A state read this cycle and not yet answered.
    fresh: bool,
    /// The robot is in a torque-control motion (the state asks for torques).
    in_motion: bool,
    /// The cycle of the last state, which the torques answer.
    cycle: u64,
    /// The next state is not due on the 1 kHz stream (start, recovery).
    slow: bool,
    last_read: Option<Instant>,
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
    /// Connects (on the robot's thread), sets the collision thresholds and
    /// reads where the arm is. Returns the driver, the URDF the robot
    /// serves and its joint positions.
    pub fn connect(s: &FrankaSettings) -> Result<(Self, String, [f64; JOINTS]), FrankaError> {
        let (ready_tx, ready_rx) = sync_channel(1);
        let (to_robot, commands) = sync_channel(1);
        let (states, from_robot) = sync_channel(1);
        let settings = s.clone();
        let started = std::thread::Builder::new()
            .name("franka".into())
            .spawn(move || robot_thread(&settings, &ready_tx, &commands, &states));
        let lost = |what: &'static str, why: String| FrankaError {
            address: s.address.clone(),
            what,
            source: Box::new(franka::FrankaError::Network(why)),
        };
        if let Err(e) = started {
            return Err(lost("no thread for it", e.to_string()));
        }
        let (urdf, version, state) = ready_rx
            .recv()
            .map_err(|_| lost("no connection", "its thread ended".into()))??;
        let q = state.q;
        Ok((
            Self {
                address: s.address.clone(),
                to_robot,
                from_robot,
                state: Box::new(state),
                fresh: false,
                in_motion: false,
                cycle: 0,
                slow: true,
                last_read: None,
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

    /// One message of the robot's thread; true when it ends the wait (a
    /// state, a reflex the node should see, or the end of the run).
    fn hear(&mut self, message: FromRobot) -> bool {
        match message {
            FromRobot::State {
                state,
                cycle,
                in_motion,
            } => {
                self.in_motion = in_motion;
                self.cycle = cycle;
                self.slow = false;
                self.took(state);
                true
            }
            FromRobot::Reflex { named, recovering } => {
                tracing::error!(
                    "remote site: the Franka robot at {} aborted the motion (a reflex): {named}",
                    self.address
                );
                self.report.reflexes.push(named.clone());
                self.in_motion = false;
                self.slow = true;
                if recovering {
                    // A tick without a state: the node sees the slave held.
                    self.reflex = Some(named);
                    true
                } else {
                    self.failure = Some(format!(
                        "the Franka robot at {} stopped with a reflex: {named} (`[arm] error_recovery = true` recovers and holds)",
                        self.address
                    ));
                    true
                }
            }
            FromRobot::Recovered => {
                self.report.recoveries += 1;
                tracing::warn!(
                    "remote site: the Franka robot at {} recovered; torque control starts again (the slave holds)",
                    self.address
                );
                self.reflex = None;
                self.slow = true;
                false
            }
            FromRobot::RecoveryRefused(e) => {
                tracing::warn!(
                    "remote site: the Franka robot at {}: error recovery refused: {e}",
                    self.address
                );
                false
            }
            FromRobot::Lost(e) => {
                self.failure = Some(format!(
                    "the Franka robot at {}: {e} (the connection is lost)",
                    self.address
                ));
                true
            }
            FromRobot::Stopped => false,
        }
    }

    fn took(&mut self, state: franka::RobotState) {
        let now = Instant::now();
        if let Some(t) = self.last_read {
            self.report.max_cycle_ms = self.report.max_cycle_ms.max((now - t).as_secs_f64() * 1e3);
        }
        self.last_read = Some(now);
        self.report.states += 1;
        if self.in_motion {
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
        self.fresh = false;
        if self.stopped || self.failure.is_some() {
            // Nothing to wait for: the loop paces itself on the robot's
            // period until it ends.
            std::thread::sleep(Duration::from_millis(1));
            return;
        }
        loop {
            let timeout = if self.slow {
                SLOW_TIMEOUT
            } else {
                STATE_TIMEOUT
            };
            match self.from_robot.recv_timeout(timeout) {
                Ok(message) => {
                    if self.hear(message) {
                        return;
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    self.failure = Some(format!(
                        "the Franka robot at {}: no state for {} ms (the connection is lost)",
                        self.address,
                        timeout.as_millis()
                    ));
                    return;
                }
                Err(RecvTimeoutError::Disconnected) => {
                    if self.failure.is_none() {
                        self.failure = Some(format!(
                            "the Franka robot at {}: its connection ended (the connection is lost)",
                            self.address
                        ));
                    }
                    return;
                }
            }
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
        if !(self.in_motion && self.fresh) {
            return Err(ArmFault::NoState);
        }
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
        match self
            .to_robot
            .try_send(ToRobot::Torques(self.cycle, limited))
        {
            Ok(()) => Ok(()),
            // The robot's thread has not taken the last answer: it is
            // between cycles (its next state says so), not gone.
            Err(TrySendError::Full(_)) => Err(ArmFault::NoState),
            Err(TrySendError::Disconnected(_)) => Err(ArmFault::Stopped),
        }
    }

    fn stop(&mut self) -> Result<(), ArmFault> {
        if self.stopped {
            return Ok(());
        }
        self.stopped = true;
        if self.failure.is_some() || self.to_robot.try_send(ToRobot::Stop).is_err() {
            return Ok(()); // the robot is gone, or its thread is ending
        }
        // The motion ends on the robot's thread at its next state.
        let until = Instant::now() + STATE_TIMEOUT;
        while let Some(left) = until.checked_duration_since(Instant::now()) {
            match self.from_robot.recv_timeout(left) {
                Ok(FromRobot::Stopped) | Err(_) => break,
                Ok(_) => {}
            }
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
) -> anyhow::Result<(FrankaArm, Model, DVector<f64>, String)> {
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
    Ok((robot, model, DVector::from_row_slice(&q), urdf))
}
