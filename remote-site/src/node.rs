//! One remote-site control tick: turn the latest master command into a
//! reference (or hold), run the slave controller, and report the slave's
//! state for the operator.
//!
//! Watchdog: a command older than `timeout` (default 50 ms) counts as
//! silence and the slave holds its current pose at zero velocity. A command
//! with the clutch open or the operator's enable off also holds.
//!
//! Passivity (slave port of [`teleop_common::passivity`]): the port is the
//! contact. The observer books the power the environment exchanges with the
//! tool, F_s·ẋ_s (the environment is the passive termination); the
//! controller's output is the reference twist, which yields along F_s when
//! the observer runs short, the yield accumulating in a pose offset δ added
//! to the commanded pose. Two choices that do not work, tried and measured:
//! booking F_s·v_r (the reference's velocity) lets a bouncing contact run
//! on — the soft impedance (≈ 3 Hz with M_d) lags the reference at the
//! bounce frequency, so v_r is not the contact's velocity; booking the
//! coupling force K e + D ė makes free motion cost energy the light master
//! coupling never supplies, and the slave stops following.

use std::sync::Arc;

use nalgebra::{DVector, Rotation3, Vector3, Vector6};
use teleop_common::arm_io::WristWrench;
use teleop_common::messages::{MasterCommand, SlaveInfo, SlaveState};
use teleop_common::passivity::{PassivityMode, PortEnergy};
use teleop_common::Model;

use crate::config::{ControllerKind, RemoteConfig};
use crate::controller::{Fault, SlaveController, SlaveReference};

/// The remote site's logic, transport-agnostic.
#[derive(Debug)]
pub struct RemoteNode {
    pub controller: SlaveController,
    /// A command older than this is silence (s) [0.05].
    pub timeout: f64,
    last_command: Option<MasterCommand>,
    received_at: f64,
    seq: u64,
    /// The slave port's passivity observer and controller.
    pub passivity: PortEnergy,
    /// The reference offset δ the passivity controller accumulated (task frame: m, rad).
    pub passivity_offset: [f64; 6],
    /// Whether the passivity controller may act on this tick.
    pub passivity_active: bool,
    /// F_s and ẋ_s of the last tick (task frame).
    last_wrench: [f64; 6],
    last_tool_twist: [f64; 6],
}

/// Fault as a wire code (0: none).
pub fn fault_code(f: Option<Fault>) -> u8 {
    match f {
        None => 0,
        Some(Fault::InvalidState) => 1,
        Some(Fault::NonFiniteReference) => 2,
        Some(Fault::TargetOutsideWorkspace) => 3,
        Some(Fault::TargetTooFar) => 4,
        Some(Fault::ReferenceTooFast) => 5,
        Some(Fault::BadWrench) => 6,
        Some(Fault::NonFiniteTorque) => 7,
    }
}

impl RemoteNode {
    pub fn new(model: Arc<Model>, config: RemoteConfig, q0: &DVector<f64>) -> Result<Self, String> {
        Ok(Self {
            controller: SlaveController::new(model, config, q0)?,
            timeout: 0.05,
            last_command: None,
            received_at: f64::NEG_INFINITY,
            seq: 0,
            passivity: PortEnergy::new(1.0),
            passivity_offset: [0.0; 6],
            passivity_active: false,
            last_wrench: [0.0; 6],
            last_tool_twist: [0.0; 6],
        })
    }

    /// What the operator must know: the task gains the master's α refers to
    /// (impedance gains for impedance and ROIC, stiffness gains otherwise).
    pub fn info(&self, start_pose: nalgebra::IsometryMatrix3<f64>) -> SlaveInfo {
        let c = &self.controller.config;
        let (k, d, m) = match c.controller.kind {
            ControllerKind::Impedance | ControllerKind::Roic => (
                c.impedance.stiffness,
                c.impedance.damping,
                c.impedance.inertia,
            ),
            _ => (c.stiffness.stiffness, c.stiffness.damping, [1.0; 6]),
        };
        SlaveInfo {
            stiffness: Vector6::from_row_slice(&k),
            damping: Vector6::from_row_slice(&d),
            inertia: Vector6::from_row_slice(&m),
            start_pose,
        }
    }

    /// The operator's elbow target of the command in force, if it sends one.
    pub fn elbow_target(&self) -> Option<nalgebra::Vector3<f64>> {
        self.last_command.and_then(|c| c.elbow)
    }

    /// A fresh command arrived (already checked by the transport).
    pub fn receive(&mut self, cmd: &MasterCommand, now: f64) {
        if self.last_command.is_some_and(|c| c.session != cmd.session) {
            // A new operator session: its energy books start over, so must ours.
            self.passivity = PortEnergy::new(1.0);
        }
        self.passivity.receive_other(cmd.energy_in);
        self.last_command = Some(*cmd);
        self.received_at = now;
    }

    /// One tick at `now`: torques in `self.controller.tau`, and the state to send.
    pub fn step(
        &mut self,
        now: f64,
        q: &DVector<f64>,
        qd: &DVector<f64>,
        wrench: Option<&WristWrench>,
    ) -> SlaveState {
        let fresh = now - self.received_at <= self.timeout;
        let period = self.controller.config.controller.period;
        let settings = &self.controller.config.passivity;
        let reference = match &self.last_command {
            Some(c) if fresh && c.engaged && c.enabled => {
                self.passivity_active = match settings.mode {
                    PassivityMode::On => true,
                    PassivityMode::Off => false,
                    PassivityMode::Auto => c.passivity,
                };
                let mut v: [f64; 6] = c.twist.to_vector().into();
                let d = &mut self.passivity_offset;
                self.passivity.limit_velocity(
                    &self.last_wrench,
                    &self.last_tool_twist,
                    &mut v,
                    d,
                    period,
                    settings,
                    self.passivity_active,
                );
                let mut pose = c.pose;
                pose.translation.vector += Vector3::new(d[0], d[1], d[2]);
                pose.rotation = Rotation3::new(Vector3::new(d[3], d[4], d[5])) * pose.rotation;
                Some(SlaveReference {
                    pose,
                    twist: teleop_common::Twist::from_vector(&Vector6::from(v)),
                    elbow: c.elbow,
                })
            }
            _ => None,
        };
        self.controller
            .step(q, qd, wrench, reference.as_ref(), period);
        let st = &self.controller.status;
        self.last_wrench = st.wrench.to_vector().into();
        self.last_tool_twist = st.tool_twist.to_vector().into();
        self.seq += 1;
        SlaveState {
            seq: self.seq,
            time: now,
            pose: st.tool_pose,
            twist: st.tool_twist,
            wrench: st.wrench,
            holding: st.holding,
            fault: fault_code(st.fault),
            last_master_seq: self.last_command.map_or(0, |c| c.seq),
            last_master_time: self.last_command.map_or(0.0, |c| c.time),
            energy_in: self.passivity.energy_in,
            passivity: self.passivity_active && reference.is_some(),
        }
    }
}
